//! The figures, each drawn on any plotters backend (PNG and SVG).

use std::collections::BTreeMap;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::{PLOTTED, Runs, Shown};
use crate::analysis::bins::{bin_of, data_edges};
use crate::metrics::Metric;
use crate::model::Scenario;

type Drawn = Result<(), String>;

pub(super) fn e<E: std::fmt::Debug>(x: E) -> String {
    format!("{x:?}")
}

pub(super) const FONT: &str = "sans-serif";

/// Draws the series legend of `chart` at `pos` in the report's one style:
/// `size`-point labels on a white, bordered box.
pub(super) fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
    size: u32,
) -> Drawn {
    chart
        .configure_series_labels()
        .position(pos)
        .label_font((FONT, size))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(e)
}

/// Tick labels for an axis spanning `[lo, hi]`: as many decimals as the tick
/// spacing needs, thousands as `k`, and an exact `0`.
fn ticker(lo: f64, hi: f64) -> impl Fn(&f64) -> String {
    let step = ((hi - lo) / 6.0).abs().max(1e-300);
    move |v: &f64| {
        if v.abs() < step * 1e-6 {
            return "0".into();
        }
        if v.abs() >= 1e4 && step >= 100.0 {
            let dec = (-(step / 1e3).log10().floor()).max(0.0) as usize;
            return format!("{:.dec$}k", v / 1e3);
        }
        if v.abs() < 1e-3 && step < 1e-4 {
            return format!("{v:.1e}");
        }
        let dec = (-step.log10().floor()).clamp(0.0, 8.0) as usize;
        format!("{v:.dec$}")
    }
}

/// `[lo, hi]` of `values` (and `extra`), padded so it is never empty.
pub(super) fn span(values: impl Iterator<Item = f64>, extra: Option<f64>) -> (f64, f64) {
    let (mut lo, mut hi) =
        values.chain(extra).fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 * (1.0 + lo.abs()) {
        let pad = 0.05 * lo.abs().max(1e-6);
        lo -= pad;
        hi += pad;
    }
    let pad = 0.03 * (hi - lo);
    (lo - pad, hi + pad)
}

/// One axis of a chart: its range and its label (with unit).
pub(super) struct Axis<'a> {
    lo: f64,
    hi: f64,
    desc: &'a str,
}

pub(super) fn axis(lo: f64, hi: f64, desc: &str) -> Axis<'_> {
    Axis { lo, hi, desc }
}

pub(super) type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A captioned chart on `area` with labelled axes, tick labels fitted to the
/// ranges, and a grid unless `grid` is false; `small` for the three-up panels.
pub(super) fn frame<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &str,
    small: bool,
    grid: bool,
    x: Axis,
    y: Axis,
) -> Result<Chart<'a, DB>, String> {
    let (cap, label, desc, margin) = if small { (17, 13, 15, 10) } else { (19, 14, 16, 14) };
    let mut c = ChartBuilder::on(area)
        .margin(margin)
        .caption(caption, (FONT, cap))
        .x_label_area_size(48)
        .y_label_area_size(if small { 62 } else { 78 })
        .build_cartesian_2d(x.lo..x.hi, y.lo..y.hi)
        .map_err(e)?;
    let (fx, fy) = (ticker(x.lo, x.hi), ticker(y.lo, y.hi));
    let mut mesh = c.configure_mesh();
    if !grid {
        mesh.disable_mesh();
    }
    mesh.x_desc(x.desc)
        .y_desc(y.desc)
        .x_labels(6)
        .y_labels(6)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .label_style((FONT, label))
        .axis_desc_style((FONT, desc))
        .draw()
        .map_err(e)?;
    Ok(c)
}

/// Colour of a noise level `f ∈ [0, 1]`: blue (low) to red (high).
fn noise_colour(f: f64) -> HSLColor {
    HSLColor(0.66 * (1.0 - f.clamp(0.0, 1.0)), 0.85, 0.45)
}

/// Colour of a goodness `f ∈ [0, 1]`: red (0) to green (1).
/// Viridis (matplotlib's perceptually uniform map) at `f ∈ [0, 1]`, by
/// linear interpolation between nine of its colours: dark violet at 0,
/// yellow at 1, readable in grey and by colour-blind eyes.
fn viridis(f: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 45, 123),
        (59, 82, 139),
        (44, 114, 142),
        (33, 145, 140),
        (40, 174, 128),
        (94, 201, 98),
        (173, 220, 48),
        (253, 231, 37),
    ];
    let x = if f.is_finite() { f.clamp(0.0, 1.0) } else { 0.0 } * 8.0;
    let i = (x.floor() as usize).min(7);
    let t = x - i as f64;
    let mix = |a: u8, b: u8| (a as f64 + t * (b as f64 - a as f64)).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Black or white, whichever reads on `c`.
fn ink_on(c: RGBColor) -> RGBColor {
    let lum = 0.299 * c.0 as f64 + 0.587 * c.1 as f64 + 0.114 * c.2 as f64;
    if lum > 128.0 { BLACK } else { WHITE }
}

/// A vertical colour bar of [`viridis`] from `lo` (bottom) to `hi` (top);
/// `reversed`, yellow at `lo` (as for an error, where small is good).
fn colour_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    lo: f64,
    hi: f64,
    label: &str,
    reversed: bool,
) -> Drawn {
    let mut chart = ChartBuilder::on(area)
        .margin_top(40)
        .margin_bottom(60)
        .margin_right(10)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_y_mesh()
        .disable_x_axis()
        .y_desc(label)
        .label_style((FONT, 13))
        .y_label_formatter(&ticker(lo, hi))
        .draw()
        .map_err(e)?;
    let steps = 64;
    chart
        .draw_series((0..steps).map(|s| {
            let (a, b) = (s as f64 / steps as f64, (s + 1) as f64 / steps as f64);
            let f = (a + b) / 2.0;
            let colour = viridis(if reversed { 1.0 - f } else { f });
            Rectangle::new([(0.0, lo + a * (hi - lo)), (1.0, lo + b * (hi - lo))], colour.filled())
        }))
        .map_err(e)?;
    Ok(())
}

/// Lines of explanatory text in a panel.
fn text_block<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, lines: &[&str]) -> Drawn {
    for (i, l) in lines.iter().enumerate() {
        area.draw(&Text::new(*l, (30, 60 + 26 * i as i32), (FONT, 17).into_font())).map_err(e)?;
    }
    Ok(())
}

pub(super) fn message<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str, text: &str) -> Drawn {
    area.draw(&Text::new(title.to_string(), (20, 20), (FONT, 20).into_font())).map_err(e)?;
    area.draw(&Text::new(text.to_string(), (20, 50), (FONT, 16).into_font())).map_err(e)?;
    Ok(())
}

fn hist_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    label: &str,
    values: &[f64],
    missing: usize,
    bound: Option<f64>,
) -> Drawn {
    if values.is_empty() {
        return message(area, label, &format!("no values ({missing} runs without one)"));
    }
    let (lo, hi) = span(values.iter().copied(), bound);
    let bins = ((values.len() as f64).sqrt() as usize).clamp(10, 40);
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0u32; bins];
    for v in values {
        counts[(((v - lo) / w) as usize).min(bins - 1)] += 1;
    }
    let top = *counts.iter().max().unwrap_or(&1) as f64 * 1.12;
    let caption = if missing > 0 { format!("{label}  ({missing} runs without a value)") } else { label.to_string() };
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
            .label(format!("tolerance {b}"))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(3)));
        legend(&mut chart, SeriesLabelPosition::MiddleRight, 14)?;
    }
    Ok(())
}

/// The runs of `idx` that touched the wall, and how many did not (their
/// force errors are `F_d` itself and would flood the figures).
fn touching(runs: &Runs, idx: &[usize]) -> (Vec<usize>, usize) {
    let contact = runs.metric(Metric::ContactTime);
    let shown: Vec<usize> = idx.iter().copied().filter(|&i| contact[i].is_some() || runs.diverged[i]).collect();
    let untouched = idx.len() - shown.len();
    (shown, untouched)
}

/// `; 4316 never touched the wall (not shown)`, or nothing.
fn untouched_note(untouched: usize, shown: usize) -> String {
    if untouched == 0 {
        String::new()
    } else {
        format!("; {shown} that touched the wall shown, {untouched} that never did left out")
    }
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
    let (shown, untouched) = touching(runs, idx);
    let title = format!(
        "gain set {gain}: {} runs, {passed} pass, {diverged} diverged{}",
        idx.len(),
        untouched_note(untouched, shown.len())
    );
    let area = root.titled(&title, (FONT, 26)).map_err(e)?;
    let panels = area.split_evenly((2, 3));
    for (p, (m, label)) in panels.iter().zip(PLOTTED) {
        let (v, missing) = values_of(runs, &shown, m);
        hist_panel(p, label, &v, missing, bounds.get(&m).copied())?;
    }
    text_block(
        &panels[5],
        &[
            "Histograms over the runs of this gain set",
            "that touched the wall.",
            "Red line: the study's tolerance on the metric.",
            "Runs without a value: diverged, never reached",
            "90 % of F_d (rise) or never stayed in the band",
            "(settling).",
        ],
    )
}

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
    let (shown, untouched) = touching(runs, idx);
    let idx = shown.as_slice();
    let title = format!(
        "gain set {gain}: metrics against {}{}",
        xlabel.split(" (").next().unwrap_or(xlabel),
        untouched_note(untouched, idx.len())
    );
    let area = root.titled(&title, (FONT, 26)).map_err(e)?;
    let panels = area.split_evenly((2, 3));
    let (xlo, xhi) = span(idx.iter().map(|&i| xs[i]), None);
    let (nlo, nhi) = {
        let (a, b) = idx
            .iter()
            .map(|&i| runs.noise[i])
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
        (a, if b > a { b } else { a + 1.0 })
    };
    // Failing runs: black crosses on the noise colours, red on plain dots.
    let cross = if by_stiffness { BLACK } else { RED };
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
        let (ylo, yhi) = span(pts.iter().map(|x| x.1), bound);
        let mut chart = frame(p, label, false, true, axis(xlo, xhi, xlabel), axis(ylo, yhi, label))?;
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
    bar.draw_series([Cross::new((nlo + 0.05 * (nhi - nlo), 0.15), 5, BLACK.stroke_width(2))]).map_err(e)?;
    bar.draw_series([Text::new(
        "run fails the tolerance;  red line: tolerance",
        (nlo + 0.1 * (nhi - nlo), 0.2),
        (FONT, 15).into_font(),
    )])
    .map_err(e)?;
    Ok(())
}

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

/// Force and joint-error traces of the best, median and worst runs.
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
        // The run, and every parameter its study varies, across the row.
        let params: Vec<String> = ctx
            .varied
            .iter()
            .filter_map(|p| {
                let unit = crate::model::PARAMS.iter().find(|q| q.name == p).map_or("", |q| q.unit);
                let unit = if unit.is_empty() || unit == "1" { String::new() } else { format!(" {unit}") };
                s.get(p).map(|v| format!("{p} = {}{unit}", sig5(v)))
            })
            .collect();
        let heading = format!(
            "{}: {} (steady-state |error| max {:.3} N){}{}",
            sh.label,
            sh.tag,
            sh.value,
            if params.is_empty() { "" } else { "; " },
            params.join(", ")
        );
        // Two lines at most, broken after a comma, left-aligned.
        let (head, row) = row.split_vertically(46);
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
        for (k, line) in lines.iter().take(2).enumerate() {
            head.draw_text(line, &(FONT, 16).into_font().color(&BLACK), (12, 4 + 20 * k as i32)).map_err(e)?;
        }
        // Force over the run, force zoomed on contact, then the joint errors.
        let w = row.dim_in_pixel().0 as i32;
        let (left, right) = row.split_horizontally(w * 38 / 100);
        let (zoom, right) = right.split_horizontally(w * 22 / 100);
        let (mid, last) = right.split_horizontally(right.dim_in_pixel().0 as i32 / 2);
        let tr = &sh.trace;
        let t_end = tr.last().map_or(1.0, |r| r.t).max(1e-9);
        let fd = s.desired_force;
        // The tolerance on the steady-state error when the study bounds it,
        // else the settling band.
        let (band, band_label) = match ctx.bound {
            Some(b) => (b, format!("tolerance ±{b} N")),
            None => (s.settle_band_pct / 100.0 * fd, format!("settling band ±{} %", s.settle_band_pct)),
        };
        let peak = tr.iter().map(|r| r.f_n).fold(0.0, f64::max);
        let ytop = (peak.max(fd + band) * 1.15).max(1.0);
        let x = axis(0.0, t_end, "time (s)");
        let mut chart = frame(&left, "normal force", true, true, x, axis(0.0, ytop, "normal force (N)"))?;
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
        // Below the force (which sits at F_d and above), where it covers no curve.
        legend(&mut chart, SeriesLabelPosition::LowerMiddle, 13)?;

        // The first contact, zoomed: from 50 ms before it to 0.45 s after.
        match tr.iter().position(|r| r.f_n > 0.0) {
            Some(c) => {
                let tc = tr[c].t;
                let (z0, z1) = ((tc - 0.05).max(0.0), (tc + 0.45).min(t_end));
                let near: Vec<(f64, f64)> =
                    tr.iter().filter(|r| r.t >= z0 && r.t <= z1).map(|r| (r.t, r.f_n)).collect();
                let zpeak = near.iter().map(|p| p.1).fold(fd + band, f64::max);
                let caption = format!("contact at t = {tc:.3} s");
                let mut z = frame(
                    &zoom,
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
            None => message(&zoom, "contact", "never touched the wall")?,
        }

        // Joint errors: the two revolute joints in degrees, the prismatic in
        // mm, one pixel wide (a thick line's steep segments leave gaps).
        let ang: Vec<[(f64, f64); 2]> = tr
            .iter()
            .map(|r| [(r.t, (r.q[0] - r.q_ref[0]).to_degrees()), (r.t, (r.q[2] - r.q_ref[2]).to_degrees())])
            .collect();
        let (alo, ahi) = span(ang.iter().flat_map(|a| [a[0].1, a[1].1]), Some(0.0));
        let x = axis(0.0, t_end, "time (s)");
        let mut chart = frame(&mid, "revolute joint errors", true, true, x, axis(alo, ahi, "q − q_ref (°)"))?;
        for (j, (name, colour)) in [("θ1", RGBColor(200, 80, 0)), ("θ3", RGBColor(0, 130, 90))].into_iter().enumerate()
        {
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
        let mut chart = frame(&last, "prismatic joint error", true, true, x, axis(dlo, dhi, "d2 − d2_ref (mm)"))?;
        // One pixel wide: a thick line's steep segments leave gaps in plotters.
        chart.draw_series(LineSeries::new(thin(&d2, 3000), RGBColor(120, 60, 160).stroke_width(1))).map_err(e)?;
    }
    Ok(())
}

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
    for (a, (name, v)) in areas.iter().zip(panels) {
        let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        let (lo, hi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(*x), h.max(*x)));
        let (lo, hi) = if lo.is_finite() { (lo, if hi > lo { hi } else { lo + 1.0 }) } else { (0.0, 1.0) };
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(a)
            .caption(name, (FONT, 20))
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
                    .filter(|(_, x)| x.is_finite())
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

/// One failure box over a scatter of two of the parameters it restricts:
/// what [`failure_box`] draws.
pub struct BoxView {
    /// The figure's title.
    pub title: String,
    /// Axis labels (parameter and unit), x then y.
    pub labels: [String; 2],
    /// Per run shown: its x and y (discrete parameters already jittered),
    /// whether it fails and whether it lies inside the box on every
    /// parameter the box restricts.
    pub points: Vec<(f64, f64, bool, bool)>,
    /// The box's sides on the two axes, `(lo, hi)`, already widened by the
    /// jitter on a discrete axis; `None` where the box leaves a side open.
    pub sides: [(Option<f64>, Option<f64>); 2],
    /// The axis ranges `(lo, hi)` (the varied ranges, with the jitter).
    pub ranges: [(f64, f64); 2],
    /// Per axis, the values of a discrete parameter (ticks only there).
    pub discrete: [Option<Vec<f64>>; 2],
    /// Lines under the legend: what the box restricts on the other axes.
    pub notes: Vec<String>,
}

/// A scatter of one gain set's runs in the two most restricted parameters of
/// a failure box (failing runs red, darker inside the box on every
/// parameter it restricts; passing runs grey) with the box drawn over them
/// and the legend beside the chart.
pub fn failure_box<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, v: &BoxView) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let pad = |(lo, hi): (f64, f64)| {
        let p = 0.03 * (hi - lo).max(1e-12);
        (lo - p, hi + p)
    };
    let ((x0, x1), (y0, y1)) = (pad(v.ranges[0]), pad(v.ranges[1]));
    let area = root.titled(&v.title, (FONT, 22)).map_err(e)?;
    let (w, _) = area.dim_in_pixel();
    let (plot, side) = area.split_horizontally(w.saturating_sub(330));
    let mut c = ChartBuilder::on(&plot)
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(78)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    let (fx, fy) = (ticker(x0, x1), ticker(y0, y1));
    // A discrete axis gets a tick at each of its values and nowhere else.
    let tick = |d: &Option<Vec<f64>>, f: &dyn Fn(&f64) -> String, x: &f64| match d {
        Some(vals) => {
            let step = vals.windows(2).map(|w| (w[1] - w[0]).abs()).fold(f64::INFINITY, f64::min);
            vals.iter()
                .find(|u| (*u - x).abs() < 1e-6 * step.min(1e300).max(u.abs()))
                .map_or_else(String::new, |u| if u.fract() == 0.0 { format!("{u:.0}") } else { format!("{u}") })
        }
        None => f(x),
    };
    let nx = v.discrete[0].as_ref().map_or(6, |d| d.len() + 1);
    let ny = v.discrete[1].as_ref().map_or(6, |d| d.len() + 1);
    c.configure_mesh()
        .disable_mesh()
        .x_desc(v.labels[0].as_str())
        .y_desc(v.labels[1].as_str())
        .x_labels(nx)
        .y_labels(ny)
        .x_label_formatter(&|x| tick(&v.discrete[0], &fx, x))
        .y_label_formatter(&|y| tick(&v.discrete[1], &fy, y))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(e)?;
    let grey = RGBColor(150, 150, 150).mix(0.45);
    let pale = RGBColor(240, 130, 130).mix(0.8);
    let red = RGBColor(190, 0, 0);
    // Passing runs first, so no failure hides under them.
    c.draw_series(v.points.iter().filter(|p| !p.2).map(|p| Circle::new((p.0, p.1), 2, grey.filled()))).map_err(e)?;
    c.draw_series(v.points.iter().filter(|p| p.2 && !p.3).map(|p| Circle::new((p.0, p.1), 3, pale.filled())))
        .map_err(e)?;
    c.draw_series(v.points.iter().filter(|p| p.2 && p.3).map(|p| Circle::new((p.0, p.1), 3, red.filled())))
        .map_err(e)?;
    let at = |s: Option<f64>, open: f64| s.unwrap_or(open);
    let (bx0, bx1) = (at(v.sides[0].0, x0), at(v.sides[0].1, x1));
    let (by0, by1) = (at(v.sides[1].0, y0), at(v.sides[1].1, y1));
    c.draw_series(std::iter::once(PathElement::new(
        vec![(bx0, by0), (bx1, by0), (bx1, by1), (bx0, by1), (bx0, by0)],
        BLACK.stroke_width(3),
    )))
    .map_err(e)?;
    // The legend, beside the chart so it hides no run.
    let font = (FONT, 15).into_font();
    let entries: [(&str, ShapeStyle); 3] =
        [("passes", grey.filled()), ("fails, outside the box", pale.filled()), ("fails, inside the box", red.filled())];
    let mut y = 40;
    for (text, style) in entries {
        side.draw(&Circle::new((16, y), 5, style)).map_err(e)?;
        side.draw(&Text::new(text, (30, y - 9), font.clone())).map_err(e)?;
        y += 26;
    }
    side.draw(&PathElement::new(vec![(6, y), (26, y)], BLACK.stroke_width(3))).map_err(e)?;
    side.draw(&Text::new("the box (an open side", (30, y - 9), font.clone())).map_err(e)?;
    side.draw(&Text::new("runs to the axis edge)", (30, y + 9), font.clone())).map_err(e)?;
    y += 50;
    for line in &v.notes {
        side.draw(&Text::new(line.as_str(), (6, y), font.clone())).map_err(e)?;
        y += 22;
    }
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
