//! Pass rate and median steady-state error over two binned factors.

use super::*;

/// The two axes of a [`heatmap`]: each a label and every run's value.
pub struct HeatAxes<'a> {
    /// The horizontal axis: label, values by run row.
    pub x: (String, &'a [f64]),
    /// The vertical axis.
    pub y: (String, &'a [f64]),
    /// What the title says the axes are (`wall stiffness × noise`).
    pub what: String,
}

impl<'a> HeatAxes<'a> {
    /// Wall stiffness × the varied noise level.
    pub fn stiffness_noise(runs: &'a Runs) -> Self {
        HeatAxes {
            x: ("wall stiffness (N/m)".into(), &runs.stiffness),
            y: (runs.noise_label.into(), &runs.noise),
            what: "wall stiffness × noise".into(),
        }
    }
}

/// Pass rate and median steady-state error over binned `axes`.
pub fn heatmap<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    runs: &Runs,
    idx: &[usize],
    bound: Option<f64>,
    gain: &str,
    axes: &HeatAxes,
) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let area = root.titled(&format!("gain set {gain}: over {}", axes.what), (FONT, 26)).map_err(e)?;
    let panels = area.split_evenly((1, 2));
    let (xs, ys) = (axes.x.1, axes.y.1);
    let ke = data_edges(idx.iter().map(|&i| xs[i]), 6);
    let ne = data_edges(idx.iter().map(|&i| ys[i]), 5);
    let bin = bin_of;
    let (nk, nn) = (ke.len() - 1, ne.len() - 1);
    let mut cells: Vec<Vec<usize>> = vec![Vec::new(); nk * nn];
    for &i in idx {
        cells[bin(&ke, xs[i]) * nn + bin(&ne, ys[i])].push(i);
    }
    let ss = runs.metric(Metric::SsErrorMaxAbs);
    let median = |c: &[usize]| {
        let mut v: Vec<f64> = c.iter().filter_map(|&i| ss[i]).collect();
        v.sort_by(f64::total_cmp);
        (!v.is_empty()).then(|| v[v.len() / 2])
    };
    // Colour scale of the error: darkest at the tolerance (or at the worst cell without one).
    let red_at = bound
        .filter(|b| *b > 0.0)
        .unwrap_or_else(|| cells.iter().filter_map(|c| median(c)).fold(0.0, f64::max))
        .max(1e-12);
    for (whole, which) in panels.iter().zip([0, 1]) {
        let (panel, bar) = whole.split_horizontally(whole.dim_in_pixel().0 as i32 - 110);
        match which {
            0 => colour_bar(&bar, 0.0, 1.0, "pass rate", false)?,
            _ => colour_bar(&bar, 0.0, red_at, "median |error| max (N)", true)?,
        }
        let panel = &panel;
        let caption = match (which, bound) {
            (0, _) => "pass rate (runs per cell in brackets)".to_string(),
            (_, Some(b)) => format!("median steady-state |error| max (N), dark at the tolerance {b}"),
            _ => "median steady-state |error| max (N)".to_string(),
        };
        let x = axis(ke[0], ke[nk], &axes.x.0);
        let mut chart = frame(panel, &caption, false, false, x, axis(ne[0], ne[nn], &axes.y.0))?;
        for a in 0..nk {
            for b in 0..nn {
                let c = &cells[a * nn + b];
                // Viridis: yellow where the controller does well (a high pass
                // rate, a small error), dark violet at or past the tolerance.
                let (fill, text) = if c.is_empty() {
                    (RGBColor(235, 235, 235), "–".to_string())
                } else if which == 0 {
                    let rate = c.iter().filter(|&&i| runs.pass[i]).count() as f64 / c.len() as f64;
                    (viridis(rate), format!("{} ({})", crate::analysis::sig3(rate), c.len()))
                } else {
                    match median(c) {
                        Some(m) => (viridis(1.0 - m / red_at), crate::analysis::sig3(m)),
                        None => (RGBColor(200, 200, 200), "none".to_string()),
                    }
                };
                chart
                    .draw_series([Rectangle::new([(ke[a], ne[b]), (ke[a + 1], ne[b + 1])], fill.filled())])
                    .map_err(e)?;
                chart
                    .draw_series([Rectangle::new([(ke[a], ne[b]), (ke[a + 1], ne[b + 1])], WHITE.stroke_width(1))])
                    .map_err(e)?;
                let centre = ((ke[a] + ke[a + 1]) / 2.0, (ne[b] + ne[b + 1]) / 2.0);
                let ink = ink_on(fill);
                let style =
                    TextStyle::from((FONT, 15).into_font()).color(&ink).pos(plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Center,
                        plotters::style::text_anchor::VPos::Center,
                    ));
                chart.draw_series([Text::new(text, centre, style)]).map_err(e)?;
            }
        }
    }
    Ok(())
}
