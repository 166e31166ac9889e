//! Sobol' indices of one gain set as bars with their intervals.

use super::*;

/// One factor's indices for [`sobol_bars`]: name, (S1, lo, hi), (ST, lo, hi).
pub type Bar = (String, [Option<f64>; 3], [Option<f64>; 3]);

/// Sobol' indices of one gain set: one panel per output, S1 (blue) and ST
/// (orange) side by side per factor, whiskers at the bootstrap interval.
pub fn sobol_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[(String, Vec<Bar>)],
    gain: &str,
) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let area = root
        .titled(&format!("gain set {gain}: Sobol' indices (S1 blue, ST orange, 95 % bootstrap whiskers)"), (FONT, 24))
        .map_err(e)?;
    let areas = area.split_evenly((panels.len().max(1), 1));
    for (a, (metric, bars)) in areas.iter().zip(panels) {
        let n = bars.len().max(1);
        // Estimates and intervals as they are: a negative S1 or an ST above 1
        // says the estimate is noise, so the axis shows it rather than clip.
        let all = bars.iter().flat_map(|(_, s1, st)| s1.iter().chain(st).flatten().copied());
        let (ymin, ymax) = all.fold((0.0f64, 1.05f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let (ymin, ymax) = (ymin.max(-1.5), ymax.min(2.5));
        let mut c = ChartBuilder::on(a)
            .caption(metric, (FONT, 20))
            .margin(12)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..n as f64, ymin..ymax)
            .map_err(e)?;
        let names: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
        c.configure_mesh()
            .disable_x_mesh()
            .x_labels(n * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                if (x - x.floor() - 0.5).abs() < 1e-6 && i < names.len() { names[i].clone() } else { String::new() }
            })
            .x_label_style((FONT, 15))
            .y_desc("share of variance")
            .label_style((FONT, 14))
            .draw()
            .map_err(e)?;
        let blue = RGBColor(50, 100, 200);
        let orange = RGBColor(230, 130, 30);
        for (i, (_, s1, st)) in bars.iter().enumerate() {
            for (k, (v, colour)) in [(s1, blue), (st, orange)].into_iter().enumerate() {
                let x0 = i as f64 + 0.12 + 0.38 * k as f64;
                let Some(y) = v[0] else { continue };
                let y = y.clamp(ymin, ymax);
                c.draw_series(std::iter::once(Rectangle::new([(x0, 0.0), (x0 + 0.36, y)], colour.filled())))
                    .map_err(e)?;
                if let (Some(lo), Some(hi)) = (v[1], v[2]) {
                    let xm = x0 + 0.18;
                    let (lo, hi) = (lo.clamp(ymin, ymax), hi.clamp(ymin, ymax));
                    c.draw_series(std::iter::once(PathElement::new(vec![(xm, lo), (xm, hi)], BLACK.stroke_width(2))))
                        .map_err(e)?;
                    for yy in [lo, hi] {
                        c.draw_series(std::iter::once(PathElement::new(vec![(xm - 0.08, yy), (xm + 0.08, yy)], BLACK)))
                            .map_err(e)?;
                    }
                }
            }
        }
    }
    Ok(())
}
