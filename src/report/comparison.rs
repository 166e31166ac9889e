//! The comparison of a study's gain sets, which opens the report: one line
//! per gain set (pass rate with its Wilson interval and how it compares with
//! the best, paired by sample point) and one figure: pass rate per gain set
//! with intervals, a paired scatter of a metric (base against best, the
//! diagonal drawn) and pass rate per wall-stiffness bin for every gain set.

use std::collections::HashMap;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::Runs;
use super::figures::{FONT, axis, e, frame, legend, span};
use crate::analysis::compare::{Arm, CompareSettings, Comparison, Verdict, compare};
use crate::analysis::{p_text, sig3, wilson};
use crate::metrics::Metric;
use crate::study::Study;

/// One gain set's line in the opening.
pub(crate) struct Line {
    /// Gain-set name.
    pub name: String,
    /// Passing runs and runs.
    pub passes: u64,
    /// Runs.
    pub runs: u64,
    /// Wilson interval.
    pub interval: (f64, f64),
    /// Against the best (none for the best itself).
    pub vs_best: Option<Comparison>,
}

/// Everything the opening and its figure show.
pub(crate) struct Overview {
    /// Lines in descending pass rate (the best first).
    pub lines: Vec<Line>,
    /// Metric of the paired scatter, its label and bound.
    pub metric: (Metric, &'static str, Option<f64>),
    /// The scatter's base (the study's first gain set, or the runner-up when
    /// that is the best) and candidate (the best).
    pub pair: (String, String),
    /// Paired (base, candidate) values of the metric, of the points where
    /// both engaged the force loop.
    pub points: Vec<(f64, f64)>,
    /// Paired points left out because one of the two never engaged.
    pub untouched: usize,
    /// Stiffness bin edges (N/m).
    pub edges: Vec<f64>,
    /// Per gain set in study order: pass rate per stiffness bin (none when empty).
    pub binned: Vec<(String, Vec<Option<f64>>)>,
    /// Confidence level of the intervals.
    pub confidence: f64,
}

impl Line {
    /// Pass rate.
    pub fn rate(&self) -> f64 {
        self.passes as f64 / self.runs.max(1) as f64
    }
}

/// Summarises every gain set of `study` against the best.
pub(crate) fn overview(study: &Study, runs: &Runs) -> Option<Overview> {
    let g = study.gains.len() as u64;
    let conf = study.tolerance.confidence;
    let arms: Vec<(String, Vec<usize>, Arm)> = study
        .gains
        .iter()
        .map(|gs| {
            let idx = runs.of(&gs.name);
            let arm = Arm {
                point: idx.iter().map(|&i| runs.run[i] / g).collect(),
                pass: idx.iter().map(|&i| runs.pass[i]).collect(),
                metrics: Vec::new(),
                requirements: Vec::new(),
            };
            (gs.name.clone(), idx, arm)
        })
        .filter(|(_, idx, _)| !idx.is_empty())
        .collect();
    if arms.is_empty() {
        return None;
    }
    let rate = |a: &Arm| a.pass.iter().filter(|p| **p).count() as f64 / a.pass.len() as f64;
    // The best: highest pass rate, the earlier gain set on ties.
    let best = (0..arms.len()).fold(0, |b, i| if rate(&arms[i].2) > rate(&arms[b].2) { i } else { b });
    let settings = CompareSettings { confidence: conf, ..CompareSettings::default() };
    let mut lines: Vec<Line> = arms
        .iter()
        .enumerate()
        .map(|(i, (name, _, arm))| {
            let passes = arm.pass.iter().filter(|p| **p).count() as u64;
            let runs_n = arm.pass.len() as u64;
            Line {
                name: name.clone(),
                passes,
                runs: runs_n,
                interval: wilson(passes, runs_n, conf),
                vs_best: (i != best).then(|| compare(&arms[best].2, arm, true, &settings).ok()).flatten(),
            }
        })
        .collect();
    lines.sort_by(|a, b| b.rate().total_cmp(&a.rate()));

    let metric = study
        .tolerance
        .bounds
        .keys()
        .find_map(|k| super::PLOTTED.iter().find(|(m, _)| m == k))
        .copied()
        .unwrap_or(super::PLOTTED[3]);
    let bound = study.tolerance.bounds.get(&metric.0).copied();
    let base = if best == 0 { arms.len().min(2) - 1 } else { 0 };
    let col = runs.metric(metric.0);
    let by_point: HashMap<u64, usize> = arms[best].1.iter().map(|&i| (runs.run[i] / g, i)).collect();
    // A run that never engaged (never touched, or grazed) has the error F_d
    // itself: such pairs would flood the scatter, so they are counted instead.
    let contact = runs.metric(Metric::EngageTime);
    let mut untouched = 0;
    let points: Vec<(f64, f64)> = arms[base]
        .1
        .iter()
        .filter_map(|&i| {
            let j = *by_point.get(&(runs.run[i] / g))?;
            if contact[i].is_none() || contact[j].is_none() {
                untouched += 1;
                return None;
            }
            Some((col[i]?, col[j]?))
        })
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();

    let (klo, khi) = arms
        .iter()
        .flat_map(|a| a.1.iter().map(|&i| runs.stiffness[i]))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    let edges = crate::analysis::bins::data_edges([klo, khi], 6);
    let bin = |v: f64| crate::analysis::bins::bin_of(&edges, v);
    let binned = arms
        .iter()
        .map(|(name, idx, _)| {
            let mut counts = vec![(0u64, 0u64); edges.len() - 1];
            for &i in idx {
                let c = &mut counts[bin(runs.stiffness[i])];
                c.0 += u64::from(runs.pass[i]);
                c.1 += 1;
            }
            (name.clone(), counts.iter().map(|&(k, n)| (n > 0).then(|| k as f64 / n as f64)).collect())
        })
        .collect();
    Some(Overview {
        lines,
        metric: (metric.0, metric.1, bound),
        pair: (arms[base].0.clone(), arms[best].0.clone()),
        points,
        untouched,
        edges,
        binned,
        confidence: conf,
    })
}

/// How a gain set compares with the best (plain text; the caller escapes
/// it and opens the line with the gain set's verdict).
pub(crate) fn line_text(l: &Line, best: &str, is_only: bool) -> String {
    match &l.vs_best {
        None if is_only => "the only gain set".to_string(),
        None if l.name == best => "the best".to_string(),
        None => "not compared".to_string(),
        Some(c) => {
            let p = p_text(c.p_value);
            let how = match c.verdict {
                Verdict::Worse => "significantly worse",
                Verdict::Better => "significantly better",
                Verdict::NoSignificantDifference => "no significant difference",
            };
            format!(
                "{how} than {best}: {} [{}, {}] in pass rate; {best} passes {} points this one fails and fails {} it passes (exact McNemar {p})",
                sig3(c.difference),
                sig3(c.difference_interval[0]),
                sig3(c.difference_interval[1]),
                c.base_only_pass.unwrap_or(0),
                c.candidate_only_pass.unwrap_or(0),
            )
        }
    }
}

/// Colour of gain set `i`.
fn colour(i: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    C[i % C.len()]
}

/// The comparison figure: three panels side by side.
pub(crate) fn figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    o: &Overview,
) -> Result<(), super::figures::DrawError> {
    root.fill(&WHITE).map_err(e)?;
    let area =
        root.titled("gain sets compared (every gain set meets the same sample points)", (FONT, 26)).map_err(e)?;
    let panels = area.split_evenly((1, 3));
    // Study order of the gain sets (for colours), from the binned list.
    let order: Vec<&str> = o.binned.iter().map(|(n, _)| n.as_str()).collect();
    let col_of = |name: &str| colour(order.iter().position(|n| *n == name).unwrap_or(0));

    // 1. Pass rate per gain set with its interval, best at the left.
    let n = o.lines.len();
    let ylo = o.lines.iter().map(|l| l.interval.0).fold(1.0, f64::min);
    let ylo = ((ylo - 0.05) * 10.0).floor().max(0.0) / 10.0;
    let names: Vec<String> = o.lines.iter().map(|l| l.name.clone()).collect();
    let label = move |x: &f64| {
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 {
            names.get(i as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    let mut c = ChartBuilder::on(&panels[0])
        .margin(14)
        .caption(format!("pass rate, {:.0} % Wilson interval", o.confidence * 100.0), (FONT, 19))
        .x_label_area_size(48)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), ylo..1.0)
        .map_err(e)?;
    c.configure_mesh()
        .disable_x_mesh()
        .x_labels(n.max(2) * 2 + 1)
        .x_label_formatter(&label)
        .y_labels(6)
        .y_label_formatter(&|v| format!("{v:.2}"))
        .y_desc("pass rate")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(e)?;
    for (i, l) in o.lines.iter().enumerate() {
        let x = i as f64;
        let col = col_of(&l.name);
        c.draw_series([PathElement::new([(x, l.interval.0), (x, l.interval.1)], col.stroke_width(3))]).map_err(e)?;
        for y in [l.interval.0, l.interval.1] {
            c.draw_series([PathElement::new([(x - 0.12, y), (x + 0.12, y)], col.stroke_width(3))]).map_err(e)?;
        }
        c.draw_series([Circle::new((x, l.rate()), 6, col.filled())]).map_err(e)?;
        let style = TextStyle::from((FONT, 15).into_font()).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Left,
            plotters::style::text_anchor::VPos::Center,
        ));
        c.draw_series([Text::new(sig3(l.rate()), (x + 0.15, l.rate()), style)]).map_err(e)?;
    }

    // 2. Paired scatter of the metric, base against the best.
    let (m, mlabel, bound) = o.metric;
    let (base, cand) = &o.pair;
    if o.points.is_empty() || base == cand {
        super::figures::message(&panels[1], mlabel, "one gain set only: nothing to pair")?;
    } else {
        let (lo, hi) = span(o.points.iter().flat_map(|p| [p.0, p.1]), bound);
        let lo = lo.max(0.0);
        let mut c = frame(
            &panels[1],
            &if o.untouched > 0 {
                format!("{m}, paired by sample point ({} where one never engaged left out)", o.untouched)
            } else {
                format!("{m}, paired by sample point")
            },
            false,
            true,
            axis(lo, hi, &format!("{base}: {mlabel}")),
            axis(lo, hi, &format!("{cand}: {mlabel}")),
        )?;
        c.draw_series(o.points.iter().map(|&(a, b)| Circle::new((a, b), 2, col_of(cand).mix(0.5).filled())))
            .map_err(e)?;
        c.draw_series(LineSeries::new([(lo, lo), (hi, hi)], BLACK.stroke_width(1)))
            .map_err(e)?
            .label("diagonal: no change")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1)));
        if let Some(b) = bound {
            c.draw_series(LineSeries::new([(b, lo), (b, hi)], RED.stroke_width(1)))
                .map_err(e)?
                .label(format!("tolerance {b}"))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(1)));
            c.draw_series(LineSeries::new([(lo, b), (hi, b)], RED.stroke_width(1))).map_err(e)?;
        }
        legend(&mut c, SeriesLabelPosition::UpperLeft, 13)?;
    }

    // 3. Pass rate per stiffness bin, every gain set.
    let edges = &o.edges;
    let mut c = frame(
        &panels[2],
        "pass rate per wall-stiffness bin",
        false,
        true,
        axis(edges[0], edges[edges.len() - 1], "wall stiffness (N/m)"),
        axis(0.0, 1.02, "pass rate"),
    )?;
    for (i, (name, rates)) in o.binned.iter().enumerate() {
        let col = colour(i);
        // Later gain sets drawn thinner, so one that lies on an earlier one leaves it visible.
        let (width, radius) = (5 - i.min(3) as u32, 7 - i.min(3) as i32);
        let pts: Vec<(f64, f64)> =
            rates.iter().enumerate().filter_map(|(b, r)| r.map(|r| ((edges[b] + edges[b + 1]) / 2.0, r))).collect();
        c.draw_series(LineSeries::new(pts.clone(), col.stroke_width(width)))
            .map_err(e)?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], col.stroke_width(width)));
        c.draw_series(pts.iter().map(|&p| Circle::new(p, radius, col.filled()))).map_err(e)?;
    }
    legend(&mut c, SeriesLabelPosition::LowerRight, 13)?;
    Ok(())
}

/// The pass rate of every gain set against one varied factor.
pub(crate) struct FactorRates {
    /// The factor and its unit.
    pub name: String,
    pub unit: &'static str,
    /// Bin edges (continuous factor) or `None` with `centres` the values
    /// it takes (a factor given as at most [`MAX_LEVELS`] `values`).
    pub edges: Option<Vec<f64>>,
    /// Where each bin's rate is drawn: its centre, or the value.
    pub centres: Vec<f64>,
    /// Per gain set in study order, per bin: passes and runs.
    pub counts: Vec<(String, Vec<(u64, u64)>)>,
}

/// A factor given as at most this many `values` is drawn at each value.
const MAX_LEVELS: usize = 12;

/// Bins of a continuous factor.
const FACTOR_BINS: u32 = 8;

/// Each varied factor's pass rates (study order), binned over its values
/// (or at each of its values when the study gives it as a few `values`).
pub(crate) fn factor_rates(study: &Study, runs: &Runs) -> Vec<FactorRates> {
    let names: Vec<&str> = study.gains.iter().map(|g| g.name.as_str()).collect();
    let idx: Vec<Vec<usize>> = names.iter().map(|n| runs.of(n)).collect();
    study
        .vary
        .iter()
        .zip(&runs.varied)
        .map(|((name, dist), values)| {
            let mut levels: Vec<f64> = values.clone();
            levels.sort_by(f64::total_cmp);
            levels.dedup();
            let discrete = matches!(dist, crate::study::Dist::Values(v) if v.len() <= MAX_LEVELS);
            let (edges, centres) = if discrete {
                (None, levels)
            } else {
                let edges = crate::analysis::bins::data_edges(values.iter().copied(), FACTOR_BINS);
                let centres = edges.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
                (Some(edges), centres)
            };
            let bin = |v: f64| match &edges {
                Some(e) => crate::analysis::bins::bin_of(e, v),
                None => centres.partition_point(|c| *c < v),
            };
            let counts = names
                .iter()
                .zip(&idx)
                .map(|(n, idx)| {
                    let mut c = vec![(0u64, 0u64); centres.len()];
                    for &i in idx {
                        let b = &mut c[bin(values[i])];
                        b.0 += u64::from(runs.pass[i]);
                        b.1 += 1;
                    }
                    (n.to_string(), c)
                })
                .collect();
            let unit = crate::model::param_unit(name);
            FactorRates { name: name.clone(), unit, edges, centres, counts }
        })
        .collect()
}

/// Small multiples: the pass rate of every gain set against each varied
/// factor, with its Wilson interval per bin, three panels a row.
pub(crate) fn factors_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    factors: &[FactorRates],
    confidence: f64,
) -> Result<(), super::figures::DrawError> {
    root.fill(&WHITE).map_err(e)?;
    let title = format!("pass rate against each varied factor ({:.0} % Wilson intervals)", confidence * 100.0);
    let area = root.titled(&title, (FONT, 26)).map_err(e)?;
    // One key for every panel, in a strip under the title: no panel's data
    // is hidden under a legend.
    let (key, area) = area.split_vertically(28);
    let mut x = 20;
    for (i, (name, _)) in factors.first().map_or(&[][..], |f| &f.counts[..]).iter().enumerate() {
        let col = colour(i);
        key.draw(&PathElement::new([(x, 12), (x + 28, 12)], col.stroke_width(3))).map_err(e)?;
        key.draw(&Circle::new((x + 14, 12), 4, col.filled())).map_err(e)?;
        key.draw(&Text::new(name.clone(), (x + 36, 4), (FONT, 16).into_font())).map_err(e)?;
        x += 60 + 9 * name.chars().count() as i32;
    }
    let cols = factors.len().clamp(1, 3);
    let panels = area.split_evenly((factors.len().div_ceil(cols), cols));
    for (f, panel) in factors.iter().zip(&panels) {
        let (lo, hi) = match &f.edges {
            Some(e) => (e[0], e[e.len() - 1]),
            None => span(f.centres.iter().copied(), None),
        };
        // A factor drawn at its values gets half a step of room each side.
        let pad = match (&f.edges, f.centres.len()) {
            (None, n) if n > 1 => 0.5 * (hi - lo) / (n - 1) as f64,
            _ => 0.0,
        };
        let what = if f.edges.is_some() { "bins of equal width" } else { "at each value" };
        let mut c = frame(
            panel,
            &format!("{}, {what}", f.name),
            true,
            true,
            axis(lo - pad, hi + pad, &super::with_unit(&f.name, f.unit)),
            axis(0.0, 1.02, "pass rate"),
        )?;
        // Gain sets side by side within a bin, so intervals do not overlap.
        let step = match &f.edges {
            Some(e) => (e[1] - e[0]) * 0.6,
            None if f.centres.len() > 1 => (hi - lo) / (f.centres.len() - 1) as f64 * 0.6,
            None => 0.6,
        };
        let g = f.counts.len();
        for (i, (_, counts)) in f.counts.iter().enumerate() {
            let col = colour(i);
            let dx = if g > 1 { step * (i as f64 / (g - 1) as f64 - 0.5) } else { 0.0 };
            let pts: Vec<(f64, f64, (f64, f64))> = counts
                .iter()
                .zip(&f.centres)
                .filter(|((_, n), _)| *n > 0)
                .map(|(&(p, n), &x)| (x + dx, p as f64 / n as f64, wilson(p, n, confidence)))
                .collect();
            c.draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), col.stroke_width(2))).map_err(e)?;
            c.draw_series(pts.iter().map(|p| PathElement::new([(p.0, p.2.0), (p.0, p.2.1)], col.stroke_width(1))))
                .map_err(e)?;
            c.draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 3, col.filled()))).map_err(e)?;
        }
    }
    Ok(())
}

/// Each gain set's pass rate as its runs accumulate in run order: what
/// [`convergence_figure`] draws.
pub(crate) struct Convergence {
    /// Per gain set in study order: (runs so far, passes so far) at each
    /// checkpoint (about twenty a decade, from the tenth run, and the last).
    pub lines: Vec<(String, Vec<(u64, u64)>)>,
    /// The intervals' level.
    pub confidence: f64,
}

/// Checkpoints a decade of runs gets in [`convergence`].
const CHECKS_PER_DECADE: f64 = 20.0;

/// The pass rate of every gain set of `study` after each checkpoint of its
/// runs, taken in run order (the order a longer study adds them in).
pub(crate) fn convergence(study: &Study, runs: &Runs) -> Convergence {
    let lines = study
        .gains
        .iter()
        .map(|g| {
            let mut idx = runs.of(&g.name);
            idx.sort_by_key(|&i| runs.run[i]);
            let n = idx.len() as u64;
            let mut checks: Vec<u64> = (0..)
                .map(|k| (10f64.powf(1.0 + k as f64 / CHECKS_PER_DECADE)).round() as u64)
                .take_while(|&c| c < n)
                .collect();
            checks.dedup();
            if n > 0 {
                checks.push(n);
            }
            let (mut passes, mut at, mut out) = (0u64, 0usize, Vec::new());
            for c in checks {
                while (at as u64) < c {
                    passes += u64::from(runs.pass[idx[at]]);
                    at += 1;
                }
                out.push((c, passes));
            }
            (g.name.clone(), out)
        })
        .collect();
    Convergence { lines, confidence: study.tolerance.confidence }
}

/// Each gain set's pass rate (line) and its Wilson interval (band) against
/// the number of its runs so far, on a logarithmic axis: where the lines
/// flatten and the bands stop narrowing, more runs would not change the
/// answer.
pub(crate) fn convergence_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    c: &Convergence,
) -> Result<(), super::figures::DrawError> {
    root.fill(&WHITE).map_err(e)?;
    let title = format!(
        "pass rate as the runs accumulate, in run order ({:.0} % Wilson band): flat lines and narrow bands mean \
         enough runs",
        c.confidence * 100.0
    );
    let area = root.titled(&title, (FONT, 22)).map_err(e)?;
    let rate = |&(n, p): &(u64, u64)| p as f64 / n.max(1) as f64;
    let last = c.lines.iter().flat_map(|(_, v)| v.last()).map(|&(n, _)| n).max().unwrap_or(10).max(11);
    let first = c.lines.iter().flat_map(|(_, v)| v.first()).map(|&(n, _)| n).min().unwrap_or(1).max(1);
    // The y range of what the bands cover once past the first hundredth of the runs.
    let settled = (last / 100).max(first);
    let (lo, hi) = c
        .lines
        .iter()
        .flat_map(|(_, v)| v.iter().filter(|(n, _)| *n >= settled))
        .map(|&(n, p)| wilson(p, n, c.confidence))
        .fold((1.0f64, 0.0f64), |(a, b), (l, h)| (a.min(l), b.max(h)));
    let (lo, hi) = if lo > hi { (0.0, 1.0) } else { (lo, hi) };
    let pad = 0.05 * (hi - lo).max(0.01);
    let (ylo, yhi) = ((lo - pad).max(0.0), (hi + pad).min(1.0));
    let (x0, x1) = ((first as f64).log10(), (last as f64).log10());
    let mut ch = ChartBuilder::on(&area)
        .margin(14)
        .margin_right(40)
        .x_label_area_size(46)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, ylo..yhi)
        .map_err(e)?;
    let decades: Vec<f64> = (x0.floor() as i32..=x1.ceil() as i32).map(f64::from).collect();
    ch.configure_mesh()
        .x_desc("runs of the gain set so far (log scale)")
        .y_desc("pass rate")
        .x_labels(0)
        .y_labels(8)
        .light_line_style(WHITE)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(e)?;
    // Ticks at 10, 100, 1000 … (the mesh's own would fall between).
    for d in decades.iter().filter(|d| **d >= x0 - 1e-9 && **d <= x1 + 1e-9) {
        ch.draw_series(std::iter::once(PathElement::new([(*d, ylo), (*d, yhi)], RGBColor(200, 200, 200))))
            .map_err(e)?;
        let (px, py) = ch.backend_coord(&(*d, ylo));
        let label = crate::analysis::thousands(10f64.powf(*d).round() as u64);
        // Backend coordinates: drawn on the root, not the titled area.
        let w = 4 * label.chars().count() as i32;
        root.draw(&Text::new(label, (px - w, py + 6), (FONT, 14).into_font())).map_err(e)?;
    }
    for (i, (name, v)) in c.lines.iter().enumerate() {
        let col = colour(i);
        let band: Vec<(f64, (f64, f64))> =
            v.iter().map(|&(n, p)| ((n as f64).log10(), wilson(p, n, c.confidence))).collect();
        let clamp = |y: f64| y.clamp(ylo, yhi);
        let mut poly: Vec<(f64, f64)> = band.iter().map(|(x, (l, _))| (*x, clamp(*l))).collect();
        poly.extend(band.iter().rev().map(|(x, (_, h))| (*x, clamp(*h))));
        ch.draw_series(std::iter::once(Polygon::new(poly, col.mix(0.15).filled()))).map_err(e)?;
        let final_rate = v.last().map_or(0.0, rate);
        ch.draw_series(LineSeries::new(v.iter().map(|q| ((q.0 as f64).log10(), clamp(rate(q)))), col.stroke_width(2)))
            .map_err(e)?
            .label(format!("{name}: {}", crate::analysis::percent(final_rate) + " %"))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], col.stroke_width(3)));
    }
    legend(&mut ch, SeriesLabelPosition::LowerRight, 14)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two gain sets over a continuous and a discrete factor, their runs
    /// built by hand: `a` passes on stiff walls, `b` only at delay 0
    /// (the study, the runs, the stiffnesses, the delays, the verdicts).
    fn hand_built() -> (Study, Runs, Vec<f64>, Vec<f64>, Vec<bool>) {
        let text = "[study]\nname = \"f\"\nruns = 40\n[vary.wall_stiffness]\nuniform = [6000.0, 60000.0]\n\
                    [vary.sensor_delay]\nvalues = [0, 2, 5]\n[[gains]]\nname = \"a\"\nposition_omega_n = 50.0\n\
                    position_zeta = 1.0\nforce_kp = 1.0\nforce_ki = 5.0\nforce_kd = 200.0\n[[gains]]\nname = \"b\"\n\
                    position_omega_n = 50.0\nposition_zeta = 1.0\nforce_kp = 0.5\nforce_ki = 0.5\nforce_kd = 50.0\n";
        let study = Study::parse(text, "f.toml").unwrap();
        let n = 80;
        let k: Vec<f64> = (0..n).map(|i| 6000.0 + 54000.0 * ((i / 2) as f64 / 39.0)).collect();
        let d: Vec<f64> = (0..n).map(|i| [0.0, 2.0, 5.0][(i / 2) % 3]).collect();
        let pass: Vec<bool> = (0..n).map(|i| if i % 2 == 0 { k[i] > 33000.0 } else { d[i] == 0.0 }).collect();
        let runs = Runs {
            run: (0..n as u64).collect(),
            gain_set: (0..n).map(|i| ["a", "b"][i % 2].to_string()).collect(),
            stiffness: k.clone(),
            noise: vec![0.0; n],
            noise_label: "",
            metrics: vec![vec![None; n]; Metric::ALL.len()],
            pass: pass.clone(),
            diverged: vec![false; n],
            requirements: vec![],
            varied: vec![k.clone(), d.clone()],
        };
        (study, runs, k, d, pass)
    }

    /// The hand-built runs: the counts per bin are the runs counted here.
    #[test]
    fn factor_rates_count_every_run_once_in_its_bin_or_at_its_value() {
        let (study, runs, k, _, pass) = hand_built();
        let n = runs.run.len();
        let f = factor_rates(&study, &runs);
        assert_eq!(f.len(), 2);
        assert_eq!((f[0].name.as_str(), f[0].unit), ("wall_stiffness", "N/m"));
        let edges = f[0].edges.as_ref().expect("a continuous factor is binned");
        assert_eq!((edges.len(), edges[0], edges[8]), (9, 6000.0, 60000.0));
        for (g, (name, counts)) in f[0].counts.iter().enumerate() {
            assert_eq!(name, ["a", "b"][g]);
            for (b, &(p, m)) in counts.iter().enumerate() {
                let inside = |i: usize| i % 2 == g && crate::analysis::bins::bin_of(edges, k[i]) == b;
                assert_eq!(m, (0..n).filter(|&i| inside(i)).count() as u64);
                assert_eq!(p, (0..n).filter(|&i| inside(i) && pass[i]).count() as u64);
            }
            assert_eq!(counts.iter().map(|c| c.1).sum::<u64>(), 40);
        }
        // The discrete factor: at each of its values.
        assert!(f[1].edges.is_none());
        assert_eq!(f[1].centres, vec![0.0, 2.0, 5.0]);
        let b = &f[1].counts[1].1;
        assert_eq!(b.iter().map(|c| c.1).sum::<u64>(), 40);
        assert_eq!((b[0].0, b[1].0, b[2].0), (b[0].1, 0, 0), "b passes exactly at delay 0");
    }

    /// The same hand-built runs: each checkpoint counts the gain set's first
    /// runs in run order, the checkpoints grow geometrically from 10 and end
    /// at the last run.
    #[test]
    fn convergence_counts_each_gain_set_s_first_runs_at_each_checkpoint() {
        let (study, runs, _, _, pass) = hand_built();
        let n = runs.run.len();
        let c = convergence(&study, &runs);
        assert_eq!(c.lines.len(), 2);
        for (g, (name, checks)) in c.lines.iter().enumerate() {
            assert_eq!(name, ["a", "b"][g]);
            assert_eq!(checks.first().map(|c| c.0), Some(10));
            assert_eq!(checks.last().map(|c| c.0), Some(40), "the last checkpoint is every run");
            assert!(checks.windows(2).all(|w| w[1].0 > w[0].0), "{checks:?}");
            for &(m, p) in checks {
                // The first m runs of gain set g are rows g, g + 2, … (run order).
                let first: Vec<usize> = (0..n).filter(|i| i % 2 == g).take(m as usize).collect();
                assert_eq!(p, first.iter().filter(|&&i| pass[i]).count() as u64, "{name} at {m}");
            }
        }
        // About twenty checkpoints a decade: 10 … 40 is 0.6 of one.
        assert!((10..=14).contains(&c.lines[0].1.len()), "{:?}", c.lines[0].1);
    }
}
