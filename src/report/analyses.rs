//! The report's "Where it breaks and why" section: Sobol' indices per gain
//! set (a sentence per output and a bar chart) and the failure boxes as
//! sentences for a design note, drawn from the report model's
//! `sensitivity.parquet` and `regions.parquet`.

use std::path::Path;

use plotters::prelude::*;
use polars::prelude::DataFrame;

use super::{Doc, Model, Result, Runs, figures, floats, slug};
use crate::output::columns;
use crate::output::columns::{regions as reg, sensitivity as sens};
use crate::study::Study;

fn strings(df: &DataFrame, name: &str) -> Result<Vec<String>> {
    Ok(df.column(name)?.str()?.iter().map(|s| s.unwrap_or("").to_string()).collect())
}

fn ints(df: &DataFrame, name: &str) -> Result<Vec<u64>> {
    Ok(floats(df, name)?.into_iter().map(|v| v.unwrap_or(0.0) as u64).collect())
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |x| format!("{:.0}", 100.0 * x))
}

/// A box bound of parameter `p` of `study`, with the digits that tell it from
/// its neighbours: a thousandth of the parameter's varied range is visible
/// (`a3 ≤ 0.99945 m` in a range of ±5 mm, not `1.000`), whole numbers stay
/// whole and large ones get thousands separators.
pub(super) fn bound(study: &Study, p: &str, x: f64) -> String {
    let width = study.vary.iter().find(|(n, _)| n == p).map(|(_, d)| {
        let (lo, hi) = d.support();
        hi - lo
    });
    match width {
        Some(w) if w.is_finite() && w > 0.0 && x.fract() != 0.0 => {
            let decimals = (-(w / 1000.0).log10() - 1e-9).ceil().clamp(0.0, 12.0) as usize;
            if decimals == 0 { num(x) } else { format!("{x:.decimals$}") }
        }
        _ => num(x),
    }
}

/// A bound for prose: 11,900 rather than 11900.123, 2 rather than 2.000.
fn num(x: f64) -> String {
    let a = x.abs();
    if a >= 1000.0 {
        let r = x.round() as i64;
        let digits = r.unsigned_abs().to_string();
        let mut out = String::new();
        for (i, ch) in digits.chars().enumerate() {
            if i > 0 && (digits.len() - i).is_multiple_of(3) {
                out.push(',');
            }
            out.push(ch);
        }
        if r < 0 { format!("-{out}") } else { out }
    } else if x.fract() == 0.0 {
        format!("{x:.0}")
    } else if a >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.3}")
    }
}

/// Appends the section to `doc`, its figures drawn into `tmp`.
pub(super) fn section(m: &Model, tmp: &Path, doc: &mut Doc) -> Result<()> {
    let why_no_sobol = no_sobol(&m.study).filter(|_| m.sensitivity.is_none());
    if m.sensitivity.is_none() && m.regions.is_none() && why_no_sobol.is_none() {
        return Ok(());
    }
    doc.heading(2, "Where it breaks and why");
    if let Some(df) = &m.sensitivity {
        sensitivity(df, &m.study, &failing_runs(m)?, tmp, doc)?;
    }
    if let Some(why) = why_no_sobol {
        doc.paragraph(why);
    }
    if let Some(df) = &m.regions {
        boxes(df, m.sensitivity.as_ref(), m, tmp, doc)?;
    }
    Ok(())
}

/// Why a study that varies parameters has no Sobol' indices: they need
/// Saltelli's design (`None` for a saltelli study, or one varying nothing).
fn no_sobol(study: &Study) -> Option<String> {
    use crate::study::Sampler;
    let sampler = match study.sampler {
        Sampler::Saltelli => return None,
        _ if study.vary.is_empty() => return None,
        Sampler::Random => "random",
        Sampler::Lhs => "lhs",
        Sampler::Grid => "grid",
        Sampler::Sobol => "sobol",
    };
    Some(format!(
        "No Sobol' indices: they need Saltelli's design, and this study samples `{sampler}`. Set \
         `sampler = \"saltelli\"` (with `runs` a power of two, at least 16 base points) to rank the varied \
         parameters by how much each decides passing."
    ))
}

/// Failing runs per gain set, from the summary's per-gain-set rows.
fn failing_runs(m: &Model) -> Result<Vec<(String, u64)>> {
    let df = &m.summary;
    let (gain, runs, passed) = (strings(df, columns::GAIN_SET)?, ints(df, columns::RUNS)?, ints(df, columns::PASSED)?);
    Ok(m.study
        .gains
        .iter()
        .filter_map(|g| gain.iter().position(|n| *n == g.name).map(|i| (g.name.clone(), runs[i] - passed[i])))
        .collect())
}

/// Fewest failing runs for the Sobol' indices of the 0/1 `pass` output to
/// rank factors: below it the variance is a handful of runs.
const MIN_FAILURES_TO_RANK: u64 = 20;

/// Why an index `[estimate, lo, hi]` cannot be trusted, if it cannot: an
/// interval wider than the estimate, a negative estimate, or one above 100 %.
fn untrusted(name: &str, v: [Option<f64>; 3]) -> Option<String> {
    let [Some(x), lo, hi] = v else { return None };
    let mut why = Vec::new();
    if let (Some(lo), Some(hi)) = (lo, hi)
        && hi - lo > x.abs()
    {
        why.push(format!(
            "its {name} interval [{}, {}] is wider than the estimate {} %",
            pct(Some(lo)),
            pct(Some(hi)),
            pct(Some(x))
        ));
    }
    if x < -0.02 {
        why.push(format!("its {name} is negative ({} %)", pct(Some(x))));
    }
    if x > 1.02 {
        why.push(format!("its {name} is above 100 % ({} %)", pct(Some(x))));
    }
    (!why.is_empty()).then(|| why.join(", "))
}

fn sensitivity(df: &DataFrame, study: &Study, failing: &[(String, u64)], tmp: &Path, doc: &mut Doc) -> Result<()> {
    let (gain, metric, param) =
        (strings(df, columns::GAIN_SET)?, strings(df, sens::METRIC)?, strings(df, sens::PARAMETER)?);
    let col = |n: &str| floats(df, n);
    let (s1, s1_lo, s1_hi, st, st_lo, st_hi) = (
        col(sens::S1[0])?,
        col(sens::S1[1])?,
        col(sens::S1[2])?,
        col(sens::ST[0])?,
        col(sens::ST[1])?,
        col(sens::ST[2])?,
    );
    let used = ints(df, sens::BASE_POINTS_USED)?;
    let n = study.base_points().unwrap_or(0);
    let conf = 100.0 * study.sensitivity.confidence;
    doc.heading(3, "Sensitivity (Sobol' indices)");
    doc.paragraph(format!(
        "Share of each output's variance that a factor explains alone (S1) and with its interactions (ST), from {n} \
         base points per gain set, {conf:.0} % bootstrap intervals in brackets. `noise` is the sensor-noise \
         realization. An index whose interval is wider than itself, a negative S1 or an ST above 100 % is \
         estimation noise, and the text says so instead of ranking."
    ));
    for g in &study.gains {
        let mut panels = Vec::new();
        let mut lines = Vec::new();
        let mut tables: Vec<(String, String, String, String)> = Vec::new();
        for m in &study.sensitivity.metrics {
            let rows: Vec<usize> = (0..gain.len()).filter(|&i| gain[i] == g.name && metric[i] == *m).collect();
            if rows.is_empty() {
                continue;
            }
            let dropped = n.saturating_sub(used[rows[0]]);
            let warn = if n > 0 && dropped as f64 > 0.05 * n as f64 {
                format!(" ⚠ {dropped} of {n} base points dropped (the output is missing in one of their runs)")
            } else if dropped > 0 {
                format!(" ({dropped} of {n} base points dropped: output missing)")
            } else {
                String::new()
            };
            let best = rows
                .iter()
                .copied()
                .filter(|&i| st[i].is_some())
                .max_by(|&a, &b| st[a].unwrap_or(0.0).total_cmp(&st[b].unwrap_or(0.0)));
            let fails = failing.iter().find(|(name, _)| *name == g.name).map_or(0, |(_, f)| *f);
            lines.push(match best {
                None => format!("{m}: does not vary for this gain set, so no factor explains anything{warn}."),
                Some(_) if m == "pass" && fails < MIN_FAILURES_TO_RANK => format!(
                    "pass: too few failures to rank ({fails} failing runs; the indices of a 0/1 output need at least \
                     {MIN_FAILURES_TO_RANK}){warn}."
                ),
                Some(i) => {
                    let (s1v, stv) = ([s1[i], s1_lo[i], s1_hi[i]], [st[i], st_lo[i], st_hi[i]]);
                    match (untrusted("ST", stv), untrusted("S1", s1v)) {
                        (Some(why), _) => format!(
                            "{m}: not ranked: the largest index, {}'s, cannot be trusted ({why}){warn}; more base \
                             points would narrow it.",
                            param[i]
                        ),
                        (None, Some(why)) => format!(
                            "{m}: {} explains {} % [{}, {}] of the variance with its interactions; its share alone \
                             cannot be told ({why}){warn}.",
                            param[i],
                            pct(st[i]),
                            pct(st_lo[i]),
                            pct(st_hi[i])
                        ),
                        (None, None) => format!(
                            "{m}: {} explains {} % [{}, {}] of the variance alone, {} % [{}, {}] with \
                             interactions{warn}.",
                            param[i],
                            pct(s1[i]),
                            pct(s1_lo[i]),
                            pct(s1_hi[i]),
                            pct(st[i]),
                            pct(st_lo[i]),
                            pct(st_hi[i])
                        ),
                    }
                }
            });
            let ci = |v: [Option<f64>; 3]| format!("{} [{}, {}]", pct(v[0]), pct(v[1]), pct(v[2]));
            for &i in &rows {
                tables.push((
                    m.clone(),
                    param[i].clone(),
                    ci([s1[i], s1_lo[i], s1_hi[i]]),
                    ci([st[i], st_lo[i], st_hi[i]]),
                ));
            }
            let bars = rows
                .iter()
                .map(|&i| (param[i].clone(), [s1[i], s1_lo[i], s1_hi[i]], [st[i], st_lo[i], st_hi[i]]))
                .collect();
            panels.push((m.clone(), bars));
        }
        doc.heading(4, format!("Gain set `{}`", g.name));
        doc.list(lines, false);
        // Every factor's indices, for the numbers behind the sentences.
        if !tables.is_empty() {
            let head = ["output", "factor", "S1 [interval] (%)", "ST [interval] (%)"].map(String::from).to_vec();
            doc.table(head, tables.into_iter().map(|(m, f, a, b)| vec![m, f, a, b]).collect());
        }
        if !panels.is_empty() {
            let height = 60 + 280 * panels.len() as u32;
            let file =
                both!(tmp, format!("{}-sobol", slug(&g.name)), (1200, height), figures::sobol_bars, &panels, &g.name);
            doc.figure(file, "Sobol' indices");
        }
    }
    Ok(())
}

/// Most runs one box figure draws (every k-th run above that), so a
/// 100,000-run study still draws quickly and its SVG stays small.
const MAX_BOX_POINTS: usize = 12_000;

/// A deterministic jitter in `[-0.5, 0.5)` for row `i` (the golden-ratio
/// sequence), to spread a discrete parameter's stacked points.
fn jitter(i: usize) -> f64 {
    (i as f64 * 0.618_033_988_749_895).fract() - 0.5
}

/// One side set of a failure box: a varied parameter's index and its
/// inclusive bounds (`None` where open).
type Sides = (usize, Option<f64>, Option<f64>);

/// One PRIM box of a gain set as `regions.parquet` gives it.
struct FoundBox {
    /// Its number (1 first).
    number: u64,
    /// Its sides, in the table's order.
    sides: Vec<Sides>,
    /// Each side as prose (`a3 ≤ 0.99940 m`) and its quasi-p-value.
    conds: Vec<(String, Option<f64>)>,
    coverage: Option<f64>,
    density: Option<f64>,
    lift: Option<f64>,
    runs_in: u64,
    fails_in: u64,
}

impl FoundBox {
    /// Its sides joined by "and", each with its quasi-p-value when `with_p`.
    fn where_text(&self, with_p: bool) -> String {
        let sides: Vec<String> = self
            .conds
            .iter()
            .map(|(side, q)| match q {
                Some(q) if with_p => format!("{side} (p {})", p_value(*q)),
                _ => side.clone(),
            })
            .collect();
        sides.join(" and ")
    }
}

/// The boxes of every gain set of the regions table `df`, in box order.
fn found_boxes(df: &DataFrame, study: &Study) -> Result<Vec<(String, Vec<FoundBox>)>> {
    let (gain, param) = (
        strings(df, columns::GAIN_SET)?,
        df.column(reg::PARAMETER)?.str()?.iter().map(|s| s.map(str::to_string)).collect::<Vec<_>>(),
    );
    let bx = ints(df, reg::BOX)?;
    let (lo, hi, cov, dens) =
        (floats(df, reg::LO)?, floats(df, reg::HI)?, floats(df, reg::COVERAGE)?, floats(df, reg::DENSITY)?);
    let (runs_in, fails_in) = (ints(df, reg::RUNS_IN_BOX)?, ints(df, reg::FAILURES_IN_BOX)?);
    // Tables written before the lift and quasi-p-values existed lack them.
    let optional = |name: &str| -> Result<Vec<Option<f64>>> {
        if df.column(name).is_ok() { Ok(floats(df, name)?) } else { Ok(vec![None; df.height()]) }
    };
    let (lift, quasi_p) = (optional(reg::LIFT)?, optional(reg::QUASI_P)?);
    let mut out = Vec::new();
    for g in &study.gains {
        let rows: Vec<usize> = (0..gain.len()).filter(|&i| gain[i] == g.name).collect();
        let mut found = Vec::new();
        let mut b = 0;
        while let Some(&first) = rows.iter().find(|&&i| bx[i] > b) {
            b = bx[first];
            let of: Vec<usize> = rows.iter().copied().filter(|&i| bx[i] == b).collect();
            let (mut sides, mut conds) = (Vec::new(), Vec::new());
            for &i in &of {
                let Some(p) = param[i].as_deref() else { continue };
                let u = super::unit_suffix(crate::model::param_unit(p));
                let side = match (lo[i], hi[i]) {
                    (Some(l), Some(h)) => format!("{} ≤ {p} ≤ {}{u}", bound(study, p, l), bound(study, p, h)),
                    (Some(l), None) => format!("{p} ≥ {}{u}", bound(study, p, l)),
                    (None, Some(h)) => format!("{p} ≤ {}{u}", bound(study, p, h)),
                    (None, None) => p.to_string(),
                };
                conds.push((side, quasi_p[i]));
                if let Some(j) = study.vary.iter().position(|(q, _)| q == p) {
                    sides.push((j, lo[i], hi[i]));
                }
            }
            found.push(FoundBox {
                number: b,
                sides,
                conds,
                coverage: cov[first],
                density: dens[first],
                lift: lift[first],
                runs_in: runs_in[first],
                fails_in: fails_in[first],
            });
        }
        out.push((g.name.clone(), found));
    }
    Ok(out)
}

/// Where gain set `g` fails, for its verdict line: its first failure box
/// (`where a3 ≤ 0.99942 m: 98 % of its failures, 99.7 % of runs there
/// fail`), or `None` when it has no box that restricts anything.
pub(super) fn where_line(m: &Model, g: &str) -> Result<Option<String>> {
    let Some(df) = &m.regions else { return Ok(None) };
    let boxes = found_boxes(df, &m.study)?;
    let Some((_, found)) = boxes.iter().find(|(n, _)| n == g) else { return Ok(None) };
    Ok(found.iter().find(|b| !b.conds.is_empty()).map(|b| {
        let share = |v: Option<f64>| v.map_or_else(|| "–".into(), crate::analysis::percent);
        format!(
            "where {}: {} % of its failures, {} % of runs there fail",
            b.where_text(false),
            share(b.coverage),
            share(b.density)
        )
    }))
}

/// The figure of gain set `g`'s failure boxes: its runs over the two
/// parameters its boxes restrict most (whose sides keep the smallest share
/// of its runs, over all its boxes), the same axes for every box, each box
/// drawn and numbered; `None` when the study varies one parameter only or
/// no box restricts anything.
fn boxes_view(study: &Study, runs: &Runs, g: &str, found: &[FoundBox]) -> Option<figures::BoxView> {
    let drawn: Vec<&FoundBox> = found.iter().filter(|b| !b.sides.is_empty()).collect();
    if study.vary.len() < 2 || drawn.is_empty() {
        return None;
    }
    let within = |r: usize, sides: &[Sides]| {
        sides
            .iter()
            .all(|&(j, l, h)| l.is_none_or(|l| runs.varied[j][r] >= l) && h.is_none_or(|h| runs.varied[j][r] <= h))
    };
    let rows: Vec<usize> = (0..runs.gain_set.len()).filter(|&r| runs.gain_set[r] == g).collect();
    let range = |j: usize| {
        rows.iter()
            .map(|&r| runs.varied[j][r])
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, z), v| (a.min(v), z.max(v)))
    };
    // The share of the gain set's runs a parameter's sides keep, the
    // smallest over its boxes (on a discrete or non-uniform parameter that
    // is what "restricted" means).
    let mut share: Vec<(f64, usize)> = (0..study.vary.len())
        .map(|j| {
            let kept = drawn
                .iter()
                .filter_map(|b| b.sides.iter().find(|s| s.0 == j))
                .map(|&(_, l, h)| {
                    let n = rows
                        .iter()
                        .filter(|&&r| {
                            l.is_none_or(|l| runs.varied[j][r] >= l) && h.is_none_or(|h| runs.varied[j][r] <= h)
                        })
                        .count();
                    n as f64 / rows.len().max(1) as f64
                })
                .fold(1.0, f64::min);
            (kept, j)
        })
        .collect();
    share.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let (jx, jy) = (share[0].1, share[1].1);
    let label = |j: usize| {
        let p = &study.vary[j].0;
        super::with_unit(p, crate::model::param_unit(p))
    };
    // A discrete parameter's points spread over ±0.3 of its smallest step.
    let spread = |j: usize| match &study.vary[j].1 {
        crate::study::config::Dist::Values(v) if v.len() > 1 => {
            let mut s = v.clone();
            s.sort_by(f64::total_cmp);
            s.windows(2).map(|w| w[1] - w[0]).filter(|d| *d > 0.0).fold(f64::INFINITY, f64::min) * 0.6
        }
        _ => 0.0,
    };
    let (wx, wy) = (spread(jx), spread(jy));
    let values = |j: usize| match &study.vary[j].1 {
        crate::study::config::Dist::Values(v) => {
            let mut s = v.clone();
            s.sort_by(f64::total_cmp);
            s.dedup();
            Some(s)
        }
        _ => None,
    };
    let step = rows.len().div_ceil(MAX_BOX_POINTS).max(1);
    let points = rows
        .iter()
        .step_by(step)
        .enumerate()
        .map(|(k, &r)| {
            (
                runs.varied[jx][r] + wx * jitter(2 * k),
                runs.varied[jy][r] + wy * jitter(2 * k + 1),
                !runs.pass[r],
                drawn.iter().any(|b| within(r, &b.sides)),
            )
        })
        .collect();
    let side_of = |sides: &[Sides], j: usize, w: f64| {
        sides
            .iter()
            .find(|s| s.0 == j)
            .map_or((None, None), |&(_, l, h)| (l.map(|l| l - w / 2.0), h.map(|h| h + w / 2.0)))
    };
    let widen = |(lo, hi): (f64, f64), w: f64| (lo - w / 2.0, hi + w / 2.0);
    let shown = if step > 1 { format!(" (every {step}th run shown)") } else { String::new() };
    let mut notes = Vec::new();
    for b in &drawn {
        let others: Vec<String> = b
            .conds
            .iter()
            .zip(&b.sides)
            .filter(|(_, s)| s.0 != jx && s.0 != jy)
            .map(|((c, _), _)| format!("  {c}"))
            .collect();
        notes.push(format!("box {}: {}", b.number, if others.is_empty() { "no other side" } else { "also" }));
        notes.extend(others);
    }
    Some(figures::BoxView {
        title: format!("gain set {g}: its failure boxes{shown}"),
        labels: [label(jx), label(jy)],
        points,
        boxes: drawn
            .iter()
            .map(|b| figures::DrawnBox {
                number: b.number,
                sides: [side_of(&b.sides, jx, wx), side_of(&b.sides, jy, wy)],
            })
            .collect(),
        ranges: [widen(range(jx), wx), widen(range(jy), wy)],
        discrete: [values(jx), values(jy)],
        notes,
    })
}

/// A quasi-p-value as the page prints it: `< 1e-12`, `= 3e-5`, `= 0.04`.
fn p_value(q: f64) -> String {
    if q < 1e-12 {
        "< 1e-12".into()
    } else if q < 0.001 {
        format!("= {q:.0e}")
    } else {
        format!("= {q:.2}")
    }
}

fn boxes(df: &DataFrame, indices: Option<&DataFrame>, m: &Model, tmp: &Path, doc: &mut Doc) -> Result<()> {
    let study = &m.study;
    let inert = inert_factors(indices)?;
    let runs = (study.vary.len() >= 2 && df.height() > 0).then_some(&m.runs);
    doc.heading(3, "Failure regions (PRIM)");
    doc.paragraph(
        "Boxes in the varied parameters that hold most failing runs (patient rule induction: peeling 5 % at a time; \
         of the boxes holding at most half of the runs, the one with the highest coverage × (density − base rate) \
         / (1 − base rate); pasting; sides that do not change the density dropped; up to three boxes, each among \
         the runs outside the earlier ones, each kept only when clearly denser than the rest). Coverage: share of \
         all failures inside; density: share of the runs inside that fail; lift: density over the base failure \
         rate; p: the chance that, without this side, a box as large would hold as many failures (quasi-p-value, \
         as the EMA Workbench gives).",
    );
    let mut drawn = Doc::default();
    for (g, found) in found_boxes(df, study)? {
        if found.is_empty() {
            doc.paragraph(format!("{g}: no run fails, so there is no failure region."));
        }
        let min = crate::analysis::regions::MIN_BOX_FAILURES;
        for b in &found {
            let d = pct(b.density);
            let text = if b.conds.is_empty() && b.fails_in < min as u64 {
                format!(
                    "{g}: only {} of {} runs fail, too few to isolate a region (a box needs {min} failures).",
                    b.fails_in, b.runs_in
                )
            } else if b.conds.is_empty() {
                format!(
                    "{g}: failures are spread over the whole varied range ({} of {} runs fail, {d} %); no region of \
                     at least {min} failures isolates them.",
                    b.fails_in, b.runs_in
                )
            } else {
                // A bound on a factor the indices call inert is likely incidental.
                let idle: Vec<&str> = b
                    .sides
                    .iter()
                    .map(|s| study.vary[s.0].0.as_str())
                    .filter(|p| inert.iter().any(|(gn, q, _)| *gn == g && q == p))
                    .collect();
                let caveat = if idle.is_empty() {
                    String::new()
                } else {
                    format!(
                        " The Sobol' indices say {} barely matter{} for passing (ST of pass under {} %), so the box's \
                         bound on {} is likely incidental, not a cause.",
                        idle.join(" and "),
                        if idle.len() == 1 { "s" } else { "" },
                        pct(Some(INERT_ST)),
                        if idle.len() == 1 { "it" } else { "them" }
                    )
                };
                let lifted = b.lift.map_or(String::new(), |l| format!("; {l:.1}× the base failure rate"));
                let which = if b.number > 1 {
                    format!(" (box {}, among the runs outside the earlier)", b.number)
                } else {
                    String::new()
                };
                format!(
                    "**{g}**{which}: {} % of failures lie where {}; {d} % of runs there fail ({} of {}{lifted}).{caveat}",
                    pct(b.coverage),
                    b.where_text(true),
                    b.fails_in,
                    b.runs_in
                )
            };
            doc.paragraph(text);
        }
        if let Some(view) = runs.and_then(|r| boxes_view(study, r, &g, &found)) {
            let file = both!(tmp, format!("{}-boxes", slug(&g)), (1000, 720), figures::failure_box, &view);
            drawn.figure(file, format!("the failure boxes of {g}: {} against {}", view.labels[1], view.labels[0]));
        }
    }
    doc.details("The failure boxes drawn: one figure per gain set", drawn);
    Ok(())
}

/// A factor whose total index on `pass` has its interval's upper end below
/// this explains almost none of the failures.
const INERT_ST: f64 = 0.02;

/// (gain set, factor, ST) of the factors the `pass` indices call inert.
fn inert_factors(indices: Option<&DataFrame>) -> Result<Vec<(String, String, f64)>> {
    let Some(df) = indices else { return Ok(Vec::new()) };
    let (gain, metric, param) =
        (strings(df, columns::GAIN_SET)?, strings(df, sens::METRIC)?, strings(df, sens::PARAMETER)?);
    let (st, st_hi) = (floats(df, sens::ST[0])?, floats(df, sens::ST[2])?);
    Ok((0..gain.len())
        .filter(|&i| metric[i] == "pass" && st_hi[i].is_some_and(|h| h < INERT_ST))
        .map(|i| (gain[i].clone(), param[i].clone(), st[i].unwrap_or(0.0)))
        .collect())
}

/// Per gain set, the varied parameters ranked by how much they decide
/// passing: those bounding its PRIM boxes (box by box, in each box's order),
/// then the rest by their total Sobol' index on `pass` (largest first), and
/// a ranking of one factor gets the wall stiffness (if varied) as the
/// second; a gain set with neither table has no ranking.
pub(super) fn ranked_factors(m: &Model) -> Result<Vec<(String, Vec<String>)>> {
    let (study, sens, regions) = (&m.study, &m.sensitivity, &m.regions);
    let mut out = Vec::new();
    for g in &study.gains {
        let mut ranked: Vec<String> = Vec::new();
        if let Some(df) = &regions {
            let gain = strings(df, columns::GAIN_SET)?;
            let bx = ints(df, reg::BOX)?;
            let param = df.column(reg::PARAMETER)?.str()?.iter().map(|s| s.map(str::to_string)).collect::<Vec<_>>();
            let mut of: Vec<usize> = (0..gain.len()).filter(|&i| gain[i] == g.name).collect();
            of.sort_by_key(|&i| bx[i]);
            for i in of {
                if let Some(p) = &param[i]
                    && !ranked.contains(p)
                {
                    ranked.push(p.clone());
                }
            }
        }
        if let Some(df) = &sens {
            let (gain, metric, param) =
                (strings(df, columns::GAIN_SET)?, strings(df, sens::METRIC)?, strings(df, sens::PARAMETER)?);
            let st = floats(df, sens::ST[0])?;
            let mut by: Vec<(f64, String)> = (0..gain.len())
                .filter(|&i| gain[i] == g.name && metric[i] == "pass")
                .filter(|&i| study.vary.iter().any(|(p, _)| *p == param[i]))
                .filter_map(|i| st[i].map(|s| (s, param[i].clone())))
                .collect();
            by.sort_by(|a, b| b.0.total_cmp(&a.0));
            for (_, p) in by {
                if !ranked.contains(&p) {
                    ranked.push(p);
                }
            }
        }
        let k = "wall_stiffness".to_string();
        if ranked.len() == 1 && ranked[0] != k && study.vary.iter().any(|(p, _)| *p == k) {
            ranked.push(k);
        }
        out.push((g.name.clone(), ranked));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_index_is_untrusted_when_its_interval_outgrows_it_or_it_leaves_zero_to_one() {
        assert_eq!(untrusted("S1", [Some(0.38), Some(0.26), Some(0.51)]), None);
        let wide = untrusted("S1", [Some(0.06), Some(-0.73), Some(0.67)]).unwrap();
        assert!(wide.contains("S1 interval [-73, 67] is wider than the estimate 6 %"), "{wide}");
        assert!(untrusted("S1", [Some(-0.1), Some(-0.12), Some(-0.08)]).unwrap().contains("negative"));
        assert!(untrusted("ST", [Some(1.2), Some(1.1), Some(1.3)]).unwrap().contains("above 100 %"));
        assert_eq!(untrusted("ST", [None, None, None]), None);
    }
}
