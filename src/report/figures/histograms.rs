//! Histograms of the response metrics of one gain set, the tolerance drawn in.

use super::*;

fn hist_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    label: &str,
    values: &[f64],
    missing: usize,
    bound: Option<f64>,
    bound_label: &str,
    missing_what: &str,
) -> Drawn {
    if values.is_empty() {
        return message(area, label, &format!("no values ({missing} runs without one)"));
    }
    let ((lo, hi), outside) = robust_span(values, bound);
    let bins = ((values.len() as f64).sqrt() as usize).clamp(10, 40);
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0u32; bins];
    for v in values.iter().filter(|v| (lo..=hi).contains(*v)) {
        counts[(((v - lo) / w) as usize).min(bins - 1)] += 1;
    }
    let top = *counts.iter().max().unwrap_or(&1) as f64 * 1.12;
    let mut notes = Vec::new();
    if missing > 0 {
        notes.push(format!("{missing} {missing_what}"));
    }
    if outside > 0 {
        notes.push(format!("{outside} beyond the axis"));
    }
    let caption = if notes.is_empty() { label.to_string() } else { format!("{label}  ({})", notes.join("; ")) };
    let mut chart = frame(area, &caption, false, true, axis(lo, hi, label), axis(0.0, top, "runs"))?;
    chart
        .draw_series(counts.iter().enumerate().map(|(i, &c)| {
            let x0 = lo + i as f64 * w;
            Rectangle::new([(x0, 0.0), (x0 + w, c as f64)], RGBColor(70, 110, 180).mix(0.8).filled())
        }))
        .map_err(e)?;
    if let Some(b) = bound {
        chart
            .draw_series(LineSeries::new([(b, 0.0), (b, top)], RED.stroke_width(3)))
            .map_err(e)?
            .label(bound_label.replace("{}", &crate::model::short(b)))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(3)));
        legend(&mut chart, SeriesLabelPosition::MiddleRight, 14)?;
    }
    Ok(())
}

fn values_of(runs: &Runs, idx: &[usize], metric: Metric) -> (Vec<f64>, usize) {
    let col = runs.metric(metric);
    let v: Vec<f64> = idx.iter().filter_map(|&i| col[i]).collect();
    let missing = idx.len() - v.len();
    (v, missing)
}

/// Histograms of the response metrics of gain set `gain`, tolerance drawn in.
pub fn histograms<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    runs: &Runs,
    idx: &[usize],
    bounds: &BTreeMap<Metric, f64>,
    gain: &str,
) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let diverged = idx.iter().filter(|&&i| runs.diverged[i]).count();
    let passed = idx.iter().filter(|&&i| runs.pass[i]).count();
    let (shown, untouched) = engaging(runs, idx);
    let title = format!(
        "gain set {gain}: {} runs, {passed} pass, {diverged} diverged{}",
        idx.len(),
        unengaged_note(untouched, shown.len())
    );
    let area = root.titled(&title, (FONT, 26)).map_err(e)?;
    if shown.is_empty() {
        return message(&area, "no run engaged", "No run of this gain set engaged the force loop: nothing to plot.");
    }
    let panels = area.split_evenly((2, 3));
    for (p, (m, label)) in panels.iter().zip(PLOTTED) {
        let (v, missing) = values_of(runs, &shown, m);
        hist_panel(p, label, &v, missing, bounds.get(&m).copied(), "tolerance {}", "runs without a value")?;
    }
    text_block(
        &panels[5],
        &[
            "Histograms over the runs of this gain set",
            "that engaged the force loop.",
            "Red line: the study's tolerance on the metric.",
            "Runs without a value: diverged, never reached",
            "90 % of F_d (rise) or never stayed in the band",
            "(settling).",
        ],
    )
}

/// The robustness ρ of each requirement over the runs of gain set `gain`
/// (one panel per requirement, at most six), the line at ρ = 0 drawn in:
/// runs to its right meet the requirement. The axis spans the 1st to 99th
/// percentile, 0, and the failures down to one such width below 0; the runs
/// outside it and those without a value (not completed, or ±∞) are counted
/// in the caption.
pub fn requirement_histograms<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    runs: &Runs,
    idx: &[usize],
    requirements: &[crate::requirement::Requirement],
    gain: &str,
) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let title = format!("gain set {gain}: robustness ρ of each requirement over its {} runs", idx.len());
    let area = root.titled(&title, (FONT, 26)).map_err(e)?;
    let shown = requirements.len().min(6);
    let panels = area.split_evenly((shown.div_ceil(3), shown.min(3)));
    for (k, (p, r)) in panels.iter().zip(requirements).enumerate() {
        let col = &runs.requirements[k];
        let mut v: Vec<f64> = idx.iter().filter_map(|&i| col[i]).filter(|x| x.is_finite()).collect();
        let mut missing = idx.len() - v.len();
        if v.len() >= 20 {
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            let at = |q: f64| sorted[((q * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1)];
            // Failures (ρ < 0) stay on the axis down to one width below 0.
            let (p1, p99) = (at(0.01), at(0.99));
            let lo = p1.min(0.0).min(sorted[0].max(-(p99 - p1).abs()));
            let hi = p99.max(0.0);
            let before = v.len();
            v.retain(|x| (lo..=hi).contains(x));
            missing += before - v.len();
        }
        let label = format!("{}: ρ ({})", r.name, r.unit());
        hist_panel(
            p,
            &label,
            &v,
            missing,
            Some(0.0),
            "ρ = 0: meets it to the right",
            "runs off the axis or without a value",
        )?;
    }
    Ok(())
}
