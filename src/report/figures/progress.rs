//! The tuner's and the worst-case search's progress against evaluations.

use super::*;

/// The tuner's objective (lower is better) against evaluations, with its
/// running best, then each tuned gain's value against evaluations (the best
/// so far's marked), one panel each.
pub fn tune_progress<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    objective: &[f64],
    gains: &[(String, Vec<f64>)],
) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let area = root.titled("tuning: the objective and each tuned gain against evaluations", (FONT, 24)).map_err(e)?;
    let n = 1 + gains.len();
    let areas = area.split_evenly((n.div_ceil(2), 2.min(n)));
    // The running best's index at each evaluation.
    let mut best_at = Vec::with_capacity(objective.len());
    let mut b = 0usize;
    for (i, v) in objective.iter().enumerate() {
        if *v < objective[b] || objective[b].is_nan() {
            b = i;
        }
        best_at.push(b);
    }
    let x_max = objective.len().max(2) as f64;
    let panels: Vec<(&str, &[f64])> = std::iter::once(("objective (lower is better)", objective))
        .chain(gains.iter().map(|(n, v)| (n.as_str(), v.as_slice())))
        .collect();
    for (k, (a, (name, v))) in areas.iter().zip(panels).enumerate() {
        let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        let (lo, mut hi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(*x), h.max(*x)));
        // The objective's axis ends at its candidates' upper quartile (or the
        // start, if higher): a few wild early candidates would otherwise
        // squash the curve that matters against the axis.
        if k == 0 && finite.len() >= 8 {
            let mut sorted = finite.clone();
            sorted.sort_by(f64::total_cmp);
            let q75 = sorted[(sorted.len() * 3) / 4];
            let start = v.first().copied().filter(|x| x.is_finite()).unwrap_or(q75);
            hi = hi.min(q75.max(start) + 0.25 * (q75.max(start) - lo));
        }
        let (lo, hi) = if lo.is_finite() { (lo, if hi > lo { hi } else { lo + 1.0 }) } else { (0.0, 1.0) };
        let above = finite.iter().filter(|x| **x > hi).count();
        let caption = if above > 0 { format!("{name} ({above} above the axis)") } else { name.to_string() };
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(a)
            .caption(caption, (FONT, 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(1.0..x_max, (lo - pad)..(hi + pad))
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("evaluation")
            .label_style((FONT, 15))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&ticker(lo, hi))
            .draw()
            .map_err(e)?;
        chart
            .draw_series(
                v.iter()
                    .enumerate()
                    .filter(|(_, x)| x.is_finite() && **x <= hi + pad)
                    .map(|(i, x)| Circle::new(((i + 1) as f64, *x), 2, RGBColor(120, 120, 120).filled())),
            )
            .map_err(e)?
            .label("candidates")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, RGBColor(120, 120, 120).filled()));
        chart
            .draw_series(LineSeries::new(
                best_at.iter().enumerate().map(|(i, &k)| ((i + 1) as f64, v[k])),
                RGBColor(200, 60, 30).stroke_width(2),
            ))
            .map_err(e)?
            .label("best so far")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(200, 60, 30).stroke_width(2)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 15))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

/// One line of [`search_progress`]: a method's name and the objective of each
/// of its evaluations, in order.
pub type Progress = (&'static str, Vec<f64>);

/// The worst objective found so far against evaluations, one panel per gain
/// set, one line per method; the tolerance edge (objective 0) dashed.
pub fn search_progress<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, panels: &[(String, Vec<Progress>)]) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let area = root.titled("worst violation margin found so far against evaluations", (FONT, 24)).map_err(e)?;
    let cols = panels.len().clamp(1, 2);
    let areas = area.split_evenly((panels.len().div_ceil(cols).max(1), cols));
    let colours = [RGBColor(200, 60, 30), RGBColor(40, 90, 200)];
    for (a, (gain, lines)) in areas.iter().zip(panels) {
        let best: Vec<Vec<(f64, f64)>> = lines
            .iter()
            .map(|(_, v)| {
                let mut m = f64::NEG_INFINITY;
                v.iter()
                    .enumerate()
                    .map(|(i, x)| {
                        m = m.max(*x);
                        ((i + 1) as f64, m)
                    })
                    .collect()
            })
            .collect();
        let n = lines.iter().map(|(_, v)| v.len()).max().unwrap_or(1).max(1) as f64;
        let (lo, hi) = span(best.iter().flatten().map(|p| p.1).filter(|v| v.is_finite()), Some(0.0));
        let mut chart = frame(
            a,
            &format!("gain set {gain}"),
            true,
            true,
            axis(1.0, n, "evaluations"),
            axis(lo, hi, "worst margin so far"),
        )?;
        chart
            .draw_series(DashedLineSeries::new([(1.0, 0.0), (n, 0.0)], 8, 6, BLACK.stroke_width(1)))
            .map_err(e)?
            .label("tolerance edge")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1)));
        for (((name, _), pts), colour) in lines.iter().zip(&best).zip(colours.iter().cycle()) {
            let c = *colour;
            chart
                .draw_series(LineSeries::new(pts.iter().copied().filter(|p| p.1.is_finite()), c.stroke_width(2)))
                .map_err(e)?
                .label(*name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight, 14)?;
    }
    Ok(())
}
