//! The force and joint-error traces of re-simulated runs.

use super::*;
use crate::sim::TraceRow;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// At most about `n` points of a time series that keep its shape: per run
/// of consecutive points, the first, the lowest, the highest and the last
/// in time order, so a spike narrower than the stride is drawn whole and
/// the line never breaks where it jumps.
fn thin(v: &[(f64, f64)], n: usize) -> Vec<(f64, f64)> {
    let step = (4 * v.len()).div_ceil(n.max(4)).max(1);
    if step <= 4 {
        return v.to_vec();
    }
    let mut out = Vec::with_capacity(4 * v.len() / step + 4);
    for c in v.chunks(step) {
        let lo = c.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1)).expect("a chunk has points");
        let hi = c.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1)).expect("a chunk has points");
        let (first, last) = (c[0], c[c.len() - 1]);
        let (a, b) = if lo.0 <= hi.0 { (lo, hi) } else { (hi, lo) };
        for p in [first, a, b, last] {
            if out.last() != Some(&p) {
                out.push(p);
            }
        }
    }
    out
}

/// What a trace figure draws besides the runs: the tolerance on the
/// steady-state error (`None`: the settling band) and the parameters the
/// study varies, named in each run's heading.
#[derive(Clone, Debug, Default)]
pub struct TraceContext {
    /// The bound on `ss_error_max_abs` (N), if the tolerance has one.
    pub bound: Option<f64>,
    /// The varied parameters.
    pub varied: Vec<String>,
}

impl TraceContext {
    /// The context of `study`'s runs.
    pub fn of(study: &crate::study::Study) -> Self {
        TraceContext {
            bound: study.tolerance.bounds.get(&Metric::SsErrorMaxAbs).copied(),
            varied: study.vary.iter().map(|(n, _)| n.clone()).collect(),
        }
    }
}

/// `x` with five significant digits, trailing zeros dropped (`0.99953`,
/// `6000`, `1.2346e-7` stays readable as `0.00000012346`).
fn sig5(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let decimals = (4 - x.abs().log10().floor() as i32).clamp(0, 15) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
}

/// Force and joint-error traces of re-simulated runs, one row each.
pub fn traces<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    shown: &[Shown],
    scen: &[Scenario],
    title: &str,
    ctx: &TraceContext,
) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let area = root.titled(title, (FONT, 26)).map_err(e)?;
    let rows = area.split_evenly((shown.len(), 1));
    for ((row, sh), s) in rows.iter().zip(shown).zip(scen) {
        let row = heading(row, sh, s, ctx)?;
        // Force over the run, force zoomed on contact, then the joint errors.
        let w = row.dim_in_pixel().0 as i32;
        let (left, right) = row.split_horizontally(w * 38 / 100);
        let (zoom, right) = right.split_horizontally(w * 22 / 100);
        let (mid, last) = right.split_horizontally(right.dim_in_pixel().0 as i32 / 2);
        let fd = s.desired_force;
        // The tolerance on the steady-state error when the study bounds it,
        // else the settling band.
        let band = match ctx.bound {
            Some(b) => (b, format!("tolerance ±{b} N")),
            None => (s.settle_band_pct / 100.0 * fd, format!("settling band ±{} %", s.settle_band_pct)),
        };
        force_panel(&left, &sh.trace, s, &band, &sh.marks)?;
        contact_panel(&zoom, &sh.trace, fd, band.0)?;
        joint_panels(&mid, &last, &sh.trace)?;
    }
    Ok(())
}

/// The run, and every parameter its study varies, across the top of its
/// row (broken after a comma into lines of about 165 characters); returns
/// the rest of the row.
fn heading<DB: DrawingBackend>(
    row: &DrawingArea<DB, Shift>,
    sh: &Shown,
    s: &Scenario,
    ctx: &TraceContext,
) -> Result<DrawingArea<DB, Shift>, DrawError> {
    let params: Vec<String> = ctx
        .varied
        .iter()
        .filter_map(|p| {
            let unit = crate::report::unit_suffix(crate::model::param_unit(p));
            s.get(p).map(|v| format!("{p} = {}{unit}", sig5(v)))
        })
        .collect();
    // Each marked requirement: its robustness and where it was decided.
    let marks: String = sh
        .marks
        .iter()
        .map(|m| format!("; {} ρ = {} {} at t = {:.3} s", m.name, crate::analysis::sig3(m.rho), m.unit, m.at))
        .collect();
    let heading = format!(
        "{}: {} (steady-state |error| max {:.3} N{marks}){}{}",
        sh.label,
        sh.tag,
        sh.value,
        if params.is_empty() { "" } else { "; " },
        params.join(", ")
    );
    let mut lines = vec![String::new()];
    for (i, part) in heading.split(", ").enumerate() {
        let line = lines.last_mut().expect("one line");
        let sep = if i == 0 { "" } else { ", " };
        if line.len() + part.len() > 165 && !line.is_empty() {
            line.push(',');
            lines.push(part.to_string());
        } else {
            line.push_str(sep);
            line.push_str(part);
        }
    }
    let (head, rest) = row.split_vertically(6 + 20 * lines.len() as i32);
    for (k, line) in lines.iter().enumerate() {
        head.draw_text(line, &(FONT, 16).into_font().color(&BLACK), (12, 4 + 20 * k as i32)).map_err(e)?;
    }
    Ok(rest)
}

/// The violet of a requirement's deciding sample and its window.
const MARK: RGBColor = RGBColor(130, 50, 190);

/// The normal force over the run: true and measured, the desired force and
/// the `band` (half-width, label) around it, the steady-state window shaded,
/// and each marked requirement's window (a violet bracket named by the
/// requirement) and deciding sample (a violet line and a dot on the force).
fn force_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    tr: &[TraceRow],
    s: &Scenario,
    band: &(f64, String),
    marks: &[crate::report::Mark],
) -> Drawn {
    let (band, band_label) = (band.0, band.1.clone());
    let t_end = tr.last().map_or(1.0, |r| r.t).max(1e-9);
    let fd = s.desired_force;
    let peak = tr.iter().map(|r| r.f_n).fold(0.0, f64::max);
    // Headroom above the force for each marked requirement's bracket.
    let ytop = (peak.max(fd + band) * (1.15 + 0.08 * marks.len() as f64)).max(1.0);
    let x = axis(0.0, t_end, "time (s)");
    let mut chart = frame(area, "normal force", true, true, x, axis(0.0, ytop, "normal force (N)"))?;
    // The steady-state window the errors are measured over, shaded.
    let ss0 = (t_end - s.ss_window).max(0.0);
    chart
        .draw_series(std::iter::once(Rectangle::new([(ss0, 0.0), (t_end, ytop)], RGBColor(255, 245, 200).filled())))
        .map_err(e)?
        .label("steady-state window")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], RGBColor(255, 235, 160).filled()));
    let measured: Vec<(f64, f64)> = tr.iter().map(|r| (r.t, (-r.fhat_x).clamp(0.0, ytop))).collect();
    chart
        .draw_series(LineSeries::new(thin(&measured, 3000), RGBColor(160, 160, 160).stroke_width(1)))
        .map_err(e)?
        .label("measured −f̂x")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RGBColor(160, 160, 160).stroke_width(2)));
    let truth = thin(&tr.iter().map(|r| (r.t, r.f_n)).collect::<Vec<_>>(), 3000);
    // A thick line's steep segments leave gaps in plotters: a one-pixel
    // pass underneath fills them.
    chart.draw_series(LineSeries::new(truth.iter().copied(), BLUE.stroke_width(1))).map_err(e)?;
    chart
        .draw_series(LineSeries::new(truth, BLUE.stroke_width(2)))
        .map_err(e)?
        .label("true f_n")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    chart
        .draw_series(LineSeries::new([(0.0, fd), (t_end, fd)], BLACK.stroke_width(1)))
        .map_err(e)?
        .label("desired F_d")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1)));
    let red = RGBColor(200, 30, 30);
    for b in [fd - band, fd + band] {
        chart.draw_series(LineSeries::new([(0.0, b), (t_end, b)], red.stroke_width(1))).map_err(e)?;
    }
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .map_err(e)?
        .label(band_label)
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], red.stroke_width(1)));
    // Each marked requirement over the curves: its window as a bracket
    // across the top, named at its left end, and its deciding sample as a
    // line through the panel with a dot on the force.
    for (k, m) in marks.iter().enumerate() {
        let y = ytop * (0.965 - 0.07 * k as f64);
        // Decided at time 0 by an atom: no window, the name at the sample.
        let (a, b) = m.window.unwrap_or((m.at, m.at));
        let (a, b) = (a.clamp(0.0, t_end), b.clamp(0.0, t_end));
        if m.window.is_some() {
            let tick = 0.025 * ytop;
            let bracket = chart
                .draw_series(LineSeries::new([(a, y - tick), (a, y), (b, y), (b, y - tick)], MARK.stroke_width(3)))
                .map_err(e)?;
            if k == 0 {
                bracket
                    .label("requirement's window")
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], MARK.stroke_width(3)));
            }
        }
        let at = m.at.clamp(0.0, t_end);
        chart.draw_series(LineSeries::new([(at, 0.0), (at, ytop)], MARK.mix(0.6).stroke_width(1))).map_err(e)?;
        let f_at = tr.iter().min_by(|p, q| (p.t - at).abs().total_cmp(&(q.t - at).abs())).map_or(0.0, |r| r.f_n);
        let dot = chart.draw_series(std::iter::once(Circle::new((at, f_at), 5, MARK.filled()))).map_err(e)?;
        if k == 0 {
            dot.label("deciding sample").legend(|(x, y)| Circle::new((x + 10, y), 4, MARK.filled()));
        }
        let right = a > 0.7 * t_end;
        let (x, pos) = if right {
            (b - 0.01 * t_end, Pos::new(HPos::Right, VPos::Bottom))
        } else {
            (a + 0.01 * t_end, Pos::new(HPos::Left, VPos::Bottom))
        };
        let font = (FONT, 13).into_font().color(&MARK).pos(pos);
        chart.draw_series(std::iter::once(Text::new(m.name.clone(), (x, y + 0.005 * ytop), font))).map_err(e)?;
    }
    // Below the force (which sits at F_d and above), where it covers no curve.
    legend(&mut chart, SeriesLabelPosition::LowerMiddle, 13)?;
    Ok(())
}

/// The first contact, zoomed: from 50 ms before it to 0.45 s after, with
/// the band of half-width `band` around the desired force `fd`.
fn contact_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, tr: &[TraceRow], fd: f64, band: f64) -> Drawn {
    let t_end = tr.last().map_or(1.0, |r| r.t).max(1e-9);
    let red = RGBColor(200, 30, 30);
    match tr.iter().position(|r| r.f_n > 0.0) {
        Some(c) => {
            let tc = tr[c].t;
            let (z0, z1) = ((tc - 0.05).max(0.0), (tc + 0.45).min(t_end));
            let near: Vec<(f64, f64)> = tr.iter().filter(|r| r.t >= z0 && r.t <= z1).map(|r| (r.t, r.f_n)).collect();
            let zpeak = near.iter().map(|p| p.1).fold(fd + band, f64::max);
            let caption = format!("contact at t = {tc:.3} s");
            let mut z = frame(
                area,
                &caption,
                true,
                true,
                axis(z0, z1.max(z0 + 1e-3), "time (s)"),
                axis(0.0, zpeak * 1.1, "f_n (N)"),
            )?;
            for b in [fd - band, fd + band] {
                z.draw_series(LineSeries::new([(z0, b), (z1, b)], red.stroke_width(1))).map_err(e)?;
            }
            z.draw_series(LineSeries::new(near.iter().copied(), BLUE.stroke_width(1))).map_err(e)?;
            z.draw_series(LineSeries::new(near, BLUE.stroke_width(2))).map_err(e)?;
        }
        None => message(area, "contact", "never touched the wall")?,
    }
    Ok(())
}

/// The joint errors: the two revolute joints in degrees (`mid`), the
/// prismatic in mm (`last`), one pixel wide (a thick line's steep segments
/// leave gaps).
fn joint_panels<DB: DrawingBackend>(
    mid: &DrawingArea<DB, Shift>,
    last: &DrawingArea<DB, Shift>,
    tr: &[TraceRow],
) -> Drawn {
    let t_end = tr.last().map_or(1.0, |r| r.t).max(1e-9);
    let ang: Vec<[(f64, f64); 2]> = tr
        .iter()
        .map(|r| [(r.t, (r.q[0] - r.q_ref[0]).to_degrees()), (r.t, (r.q[2] - r.q_ref[2]).to_degrees())])
        .collect();
    let (alo, ahi) = span(ang.iter().flat_map(|a| [a[0].1, a[1].1]), Some(0.0));
    let x = axis(0.0, t_end, "time (s)");
    let mut chart = frame(mid, "revolute joint errors", true, true, x, axis(alo, ahi, "q − q_ref (°)"))?;
    for (j, (name, colour)) in [("θ1", RGBColor(200, 80, 0)), ("θ3", RGBColor(0, 130, 90))].into_iter().enumerate() {
        let pts: Vec<(f64, f64)> = ang.iter().map(|a| a[j]).collect();
        chart
            .draw_series(LineSeries::new(thin(&pts, 3000), colour.stroke_width(1)))
            .map_err(e)?
            .label(name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2)));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;

    let d2: Vec<(f64, f64)> = tr.iter().map(|r| (r.t, (r.q[1] - r.q_ref[1]) * 1e3)).collect();
    let (dlo, dhi) = span(d2.iter().map(|p| p.1), Some(0.0));
    let x = axis(0.0, t_end, "time (s)");
    let mut chart = frame(last, "prismatic joint error", true, true, x, axis(dlo, dhi, "d2 − d2_ref (mm)"))?;
    // One pixel wide: a thick line's steep segments leave gaps in plotters.
    chart.draw_series(LineSeries::new(thin(&d2, 3000), RGBColor(120, 60, 160).stroke_width(1))).map_err(e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_a_one_sample_spike_and_both_ends() {
        let mut v: Vec<(f64, f64)> = (0..10_000).map(|i| (i as f64, 0.0)).collect();
        v[5003].1 = 7.0;
        let t = thin(&v, 400);
        assert!(t.len() <= 420, "{}", t.len());
        assert!(t.contains(&(5003.0, 7.0)), "the spike is kept");
        assert_eq!((t[0], *t.last().unwrap()), (v[0], v[9999]));
        assert!(t.windows(2).all(|w| w[0].0 < w[1].0), "in time order");
        assert_eq!(thin(&v[..100], 400), v[..100].to_vec());
    }
}
