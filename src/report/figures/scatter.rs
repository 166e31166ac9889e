//! Each response metric against wall stiffness, coloured by noise level.

use super::*;

/// Each response metric against wall stiffness, coloured by noise level,
/// failing runs crossed (against the noise level when the stiffness is fixed).
pub fn scatter<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    runs: &Runs,
    idx: &[usize],
    bounds: &BTreeMap<Metric, f64>,
    gain: &str,
) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let varies = |v: &[f64]| idx.iter().any(|&i| v[i] != v[idx[0]]);
    let by_stiffness = varies(&runs.stiffness) || !varies(&runs.noise);
    let (xs, xlabel): (&[f64], &str) =
        if by_stiffness { (&runs.stiffness, "wall stiffness (N/m)") } else { (&runs.noise, runs.noise_label) };
    let (shown, untouched) = engaging(runs, idx);
    let idx = shown.as_slice();
    let title = format!(
        "gain set {gain}: metrics against {}{}",
        xlabel.split(" (").next().unwrap_or(xlabel),
        unengaged_note(untouched, idx.len())
    );
    let area = root.titled(&title, (FONT, 26)).map_err(e)?;
    if idx.is_empty() {
        return message(&area, "no run engaged", "No run of this gain set engaged the force loop: nothing to plot.");
    }
    let panels = area.split_evenly((2, 3));
    let (xlo, xhi) = span(idx.iter().map(|&i| xs[i]), None);
    let (nlo, nhi) = {
        let (a, b) = idx
            .iter()
            .map(|&i| runs.noise[i])
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
        (a, if b > a { b } else { a + 1.0 })
    };
    // Failing runs: red crosses, on the noise colours or on plain dots.
    let cross = RED;
    let shade = |i: usize| {
        if by_stiffness { noise_colour((runs.noise[i] - nlo) / (nhi - nlo)) } else { noise_colour(0.0) }
    };
    for (p, (m, label)) in panels.iter().zip(PLOTTED) {
        let col = runs.metric(m);
        let pts: Vec<(usize, f64)> = idx.iter().filter_map(|&i| col[i].map(|v| (i, v))).collect();
        if pts.is_empty() {
            message(p, label, "no values")?;
            continue;
        }
        let bound = bounds.get(&m).copied();
        let ((ylo, yhi), outside) = robust_span(&pts.iter().map(|x| x.1).collect::<Vec<_>>(), bound);
        let pts: Vec<(usize, f64)> = pts.into_iter().filter(|(_, v)| (ylo..=yhi).contains(v)).collect();
        let caption = if outside > 0 { format!("{label}  ({outside} beyond the axis)") } else { label.to_string() };
        let mut chart = frame(p, &caption, false, true, axis(xlo, xhi, xlabel), axis(ylo, yhi, label))?;
        chart.draw_series(pts.iter().map(|&(i, v)| Circle::new((xs[i], v), 3, shade(i).filled()))).map_err(e)?;
        chart
            .draw_series(
                pts.iter()
                    .filter(|(i, _)| !runs.pass[*i])
                    .map(|&(i, v)| Cross::new((xs[i], v), 5, cross.stroke_width(2))),
            )
            .map_err(e)?;
        if let Some(b) = bound {
            chart.draw_series(LineSeries::new([(xlo, b), (xhi, b)], RED.stroke_width(2))).map_err(e)?;
        }
    }
    let legend = &panels[5];
    if !by_stiffness {
        return text_block(
            legend,
            &[
                "Each dot is a run.",
                "Red ×: the run fails the tolerance.",
                "Red line: the tolerance.",
                "The wall stiffness is fixed in this study.",
            ],
        );
    }
    // Legend: noise colour bar and markers.
    let mut bar = ChartBuilder::on(legend)
        .margin(30)
        .caption(format!("colour: {}", runs.noise_label), (FONT, 17))
        .x_label_area_size(40)
        .build_cartesian_2d(nlo..nhi, 0.0..1.0)
        .map_err(e)?;
    bar.configure_mesh()
        .disable_y_mesh()
        .disable_y_axis()
        .disable_x_mesh()
        .x_labels(5)
        .x_label_formatter(&ticker(nlo, nhi))
        .label_style((FONT, 14))
        .draw()
        .map_err(e)?;
    let steps = 60;
    bar.draw_series((0..steps).map(|s| {
        let f = s as f64 / steps as f64;
        let x0 = nlo + f * (nhi - nlo);
        Rectangle::new([(x0, 0.35), (x0 + (nhi - nlo) / steps as f64, 1.0)], noise_colour(f).filled())
    }))
    .map_err(e)?;
    bar.draw_series([Cross::new((nlo + 0.05 * (nhi - nlo), 0.15), 5, cross.stroke_width(2))]).map_err(e)?;
    bar.draw_series([Text::new(
        "run fails the tolerance;  red line: tolerance",
        (nlo + 0.1 * (nhi - nlo), 0.2),
        (FONT, 15).into_font(),
    )])
    .map_err(e)?;
    Ok(())
}
