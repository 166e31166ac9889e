//! The figures, each drawn on any plotters backend (PNG and SVG), one file
//! per figure kind beside the shared frame, axes, colours and legends here.

use std::collections::BTreeMap;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::{PLOTTED, Runs, Shown};
use crate::analysis::bins::{bin_of, data_edges};
use crate::metrics::Metric;
use crate::model::Scenario;

mod estimate;
mod failure_box;
mod heatmap;
mod histograms;
mod progress;
mod scatter;
mod sobol;
mod traces;

pub use estimate::{EstimateView, estimate_samples};
pub use failure_box::{BoxView, DrawnBox, failure_box};
pub use heatmap::{HeatAxes, heatmap};
pub use histograms::{histograms, requirement_histograms};
pub use progress::{search_progress, tune_progress};
pub use scatter::scatter;
pub use sobol::sobol_bars;
pub use traces::{TraceContext, traces};

/// Drawing a figure failed: what the plotting backend said (its error
/// type is generic over the backend, so its message is kept).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct DrawError(pub String);

type Drawn = Result<(), DrawError>;

pub(super) fn e<E: std::fmt::Debug>(x: E) -> DrawError {
    DrawError(format!("{x:?}"))
}

pub(super) const FONT: &str = "sans-serif";

/// Writes the RGB `pixels` of a `size` figure as the PNG `path`, at zlib's
/// default level with adaptive filters: a line plot's file is a third to a
/// quarter of what plotters' own (fastest) encoder writes, for a few tens
/// of milliseconds.
pub(crate) fn write_png(path: &std::path::Path, size: (u32, u32), pixels: &[u8]) -> std::io::Result<()> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut enc = png::Encoder::new(file, size.0, size.1);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Default);
    enc.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    let mut w = enc.write_header().map_err(std::io::Error::other)?;
    w.write_image_data(pixels).map_err(std::io::Error::other)?;
    w.finish().map_err(std::io::Error::other)
}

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

/// An axis range that shows the data rather than its outliers: the span of
/// `values` and `bound`, cut to `[q1 − ½ r, max(q99 + ½ r, 3 · bound)]`
/// where `q1`, `q99` are the 1st and 99th percentiles and `r = q99 − q1`
/// (never cut inside `bound`), with how many values fall outside it (the
/// figure says so). A run whose rise time is 3 s where nearly all take
/// 0.2 s no longer squashes the rest into one bin.
pub(super) fn robust_span(values: &[f64], bound: Option<f64>) -> ((f64, f64), usize) {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < 20 {
        return (span(values.iter().copied(), bound), 0);
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| crate::analysis::stats::quantile_sorted(&v, p).expect("values");
    let (q1, q99) = (q(0.01), q(0.99));
    let r = q99 - q1;
    let mut lo_cap = q1 - 0.5 * r;
    let mut hi_cap = (q99 + 0.5 * r).max(bound.map_or(f64::NEG_INFINITY, |b| 3.0 * b));
    if let Some(b) = bound {
        lo_cap = lo_cap.min(b);
        hi_cap = hi_cap.max(b);
    }
    let (min, max) = (v[0], v[v.len() - 1]);
    let (lo, hi) = span([min.max(lo_cap), max.min(hi_cap)].into_iter(), bound);
    let outside = v.iter().filter(|&&x| x < lo || x > hi).count();
    ((lo, hi), outside)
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
) -> Result<Chart<'a, DB>, DrawError> {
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

/// Colour of a noise level `f ∈ [0, 1]`: viridis, dark violet (low) to
/// yellow (high), ordered in lightness (a rainbow is not).
fn noise_colour(f: f64) -> RGBColor {
    viridis(f)
}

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

/// The runs of `idx` whose force loop engaged (or that diverged), and how
/// many did not: a run that never touched the wall, or only grazed it, has
/// the error `F_d` itself and would flood the figures.
fn engaging(runs: &Runs, idx: &[usize]) -> (Vec<usize>, usize) {
    let engage = runs.metric(Metric::EngageTime);
    let shown: Vec<usize> = idx.iter().copied().filter(|&i| engage[i].is_some() || runs.diverged[i]).collect();
    let left_out = idx.len() - shown.len();
    (shown, left_out)
}

/// `; 4364 that engaged shown, 4436 that never did left out`, or nothing.
fn unengaged_note(left_out: usize, shown: usize) -> String {
    if left_out == 0 {
        String::new()
    } else {
        format!("; {shown} that engaged the force loop shown, {left_out} that never did left out")
    }
}

#[cfg(test)]
mod tests {
    use super::robust_span;

    #[test]
    fn an_axis_shows_the_data_not_its_outliers_and_counts_what_it_leaves_out() {
        // Rise times: nearly all under 0.2 s, three runs at 3 s.
        let mut v: Vec<f64> = (0..1000).map(|i| 0.01 + 0.19 * i as f64 / 999.0).collect();
        v.extend([3.0, 3.0, 3.0]);
        let ((lo, hi), out) = robust_span(&v, None);
        assert!(lo < 0.01 && hi < 0.35, "({lo}, {hi})");
        assert_eq!(out, 3);
        // A bound is always on the axis, and up to three times it is kept.
        let ((_, hi), out) = robust_span(&v, Some(0.5));
        assert!((1.5..3.0).contains(&hi) && out == 3, "{hi} {out}");
        let ((_, hi), out) = robust_span(&v[..1000], Some(0.5));
        assert!(hi >= 0.5 && out == 0, "{hi}");
        // Few values: their whole span.
        let ((lo, hi), out) = robust_span(&[1.0, 100.0], None);
        assert!(lo < 1.0 && hi > 100.0 && out == 0);
    }
}
