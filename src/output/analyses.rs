//! The analysis tables, computed from `runs.parquet` alone (no simulation):
//!
//! - `sensitivity.parquet` (saltelli studies): one row per gain set, output
//!   and factor (each varied parameter, then `noise`): `gain_set, metric,
//!   parameter, s1, s1_lo, s1_hi, st, st_lo, st_hi, base_points_used`;
//!   indices are null where the output does not vary;
//! - `regions.parquet` (studies with a tolerance): one row per gain set,
//!   failure box and restricted parameter: `gain_set, box, parameter, lo,
//!   hi, coverage, density, runs_in_box, failures_in_box`; `lo`/`hi` null
//!   where the box is open on that side, `parameter` null for a box that
//!   restricts nothing (failures everywhere).

use crate::output::columns;
use crate::output::columns::{regions as reg, sensitivity as sens};
use std::path::Path;

use polars::prelude::*;

use crate::analysis::regions::{PrimOptions, prim};
use crate::analysis::sensitivity::{Bootstrap, Design};
use crate::study::Study;
use crate::study::sampling::splitmix64;

/// Name of the sensitivity table.
pub const SENSITIVITY_TABLE: &str = "sensitivity.parquet";
/// Name of the regions table.
pub const REGIONS_TABLE: &str = "regions.parquet";

/// A numeric column as `f64` (booleans as 0/1).
fn numbers(df: &DataFrame, name: &str) -> PolarsResult<Vec<Option<f64>>> {
    let c = df.column(name)?.as_materialized_series().cast(&DataType::Float64)?;
    Ok(c.f64()?.iter().collect())
}

fn runs_of(df: &DataFrame) -> PolarsResult<Vec<u64>> {
    Ok(df.column(columns::RUN)?.u64()?.iter().map(|r| r.unwrap_or(u64::MAX)).collect())
}

/// The Sobol' indices of a saltelli study's runs table `df` (at least its
/// `run` column and the metrics of `[sensitivity]`), or `None` for another
/// sampler.
pub fn sensitivity_frame(df: &DataFrame, study: &Study) -> PolarsResult<Option<DataFrame>> {
    let Some(n) = study.base_points() else { return Ok(None) };
    let (n, stride, g) = (n as usize, study.saltelli_stride() as usize, study.gains.len() as u64);
    let runs = runs_of(df)?;
    let factors: Vec<&str> = study.vary.iter().map(|(p, _)| p.as_str()).chain(["noise"]).collect();
    let settings = &study.sensitivity;
    let mut out: [Vec<Option<f64>>; 6] = Default::default();
    let (mut gain_col, mut metric_col, mut param_col, mut used_col) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (mi, metric) in settings.metrics.iter().enumerate() {
        let values = numbers(df, metric)?;
        for (gi, gains) in study.gains.iter().enumerate() {
            // value[point] of this gain set (None where the table has no row).
            let mut v = vec![None; n * stride];
            for (row, &run) in runs.iter().enumerate() {
                if run % g == gi as u64 && ((run / g) as usize) < v.len() {
                    v[(run / g) as usize] = values[row];
                }
            }
            let at = |r: usize| (0..n).map(|j| v[j * stride + r]).collect::<Vec<_>>();
            let ab: Vec<Vec<Option<f64>>> = (0..factors.len()).map(|i| at(2 + i)).collect();
            let (design, _dropped) = Design::complete(&at(0), &at(1), &ab);
            let boot = Bootstrap {
                resamples: settings.bootstrap as usize,
                confidence: settings.confidence,
                seed: splitmix64(study.seed ^ splitmix64((mi as u64) << 32 | gi as u64)),
            };
            for (f, ix) in factors.iter().zip(design.indices(boot)) {
                gain_col.push(gains.name.clone());
                metric_col.push(metric.clone());
                param_col.push(f.to_string());
                used_col.push(design.len() as u64);
                for (slot, x) in out.iter_mut().zip([ix.s1, ix.s1_lo, ix.s1_hi, ix.st, ix.st_lo, ix.st_hi]) {
                    slot.push(x.is_finite().then_some(x));
                }
            }
        }
    }
    let h = gain_col.len();
    let mut cols = vec![
        Column::new(columns::GAIN_SET.into(), gain_col),
        Column::new(sens::METRIC.into(), metric_col),
        Column::new(sens::PARAMETER.into(), param_col),
    ];
    for (name, v) in sens::S1.into_iter().chain(sens::ST).zip(out) {
        cols.push(Column::new(name.into(), v));
    }
    cols.push(Column::new(sens::BASE_POINTS_USED.into(), used_col));
    DataFrame::new(h, cols).map(Some)
}

/// The failure regions of the runs table at `runs_path` per gain set (PRIM
/// on the varied parameters, failing = not `pass`), or `None` for a study
/// without a tolerance or without varied parameters.
///
/// PRIM needs every run of a gain set at once, so the table is read one gain
/// set and one column at a time: run `r` is row `r` and belongs to gain set
/// `r % gains`, so a gain set's rows are taken from each varied parameter's
/// column (as plain `f64`) and `pass` by their index, without reading the
/// gain-set names. A pass holds one column of the table (8 bytes a run)
/// and the gain set's values (8 bytes a run per varied parameter, one for
/// `pass`). The rows are those of the whole table in the same order, so the
/// boxes are the same as from the whole table read at once.
pub fn regions_frame(runs_path: &Path, study: &Study) -> PolarsResult<Option<DataFrame>> {
    if !study.tolerance.has_criteria() || study.vary.is_empty() {
        return Ok(None);
    }
    // A per-joint parameter, varied, is one value on all three joints: its first column stands for it.
    let names: Vec<(String, String)> =
        study.vary.iter().map(|(p, _)| (p.clone(), crate::model::value_column(p))).collect();
    let (n, g) = (study.total_runs() as usize, study.gains.len());
    let mut o = Rows::default();
    for (gi, gs) in study.gains.iter().enumerate() {
        let x: Vec<Vec<f64>> = names
            .iter()
            .map(|(_, c)| rows_of(runs_path, c, (n, g, gi), |v| v.unwrap_or(f64::NAN)))
            .collect::<PolarsResult<_>>()?;
        let fail: Vec<bool> = rows_of(runs_path, "pass", (n, g, gi), |p| p != Some(1.0))?;
        if x.iter().any(|c| c.len() != fail.len()) {
            return Err(PolarsError::ComputeError(
                format!("{}: columns of different lengths", runs_path.display()).into(),
            ));
        }
        for (b, bx) in prim(&x, &fail, PrimOptions::default()).iter().enumerate() {
            let restricted: Vec<(usize, Bound)> =
                bx.bounds.iter().copied().enumerate().filter(|(_, (lo, hi))| lo.is_some() || hi.is_some()).collect();
            let mut push = |param: Option<String>, lo, hi, qp| {
                o.gain.push(gs.name.clone());
                o.bx.push(b as u32 + 1);
                o.param.push(param);
                o.lo.push(lo);
                o.hi.push(hi);
                o.coverage.push(bx.coverage);
                o.density.push(bx.density);
                o.runs.push(bx.runs as u64);
                o.failures.push(bx.failures as u64);
                o.lift.push(bx.lift);
                o.quasi_p.push(qp);
            };
            if restricted.is_empty() {
                push(None, None, None, None);
            }
            for (j, (lo, hi)) in restricted {
                push(Some(names[j].0.clone()), lo, hi, bx.quasi_p[j]);
            }
        }
    }
    let h = o.gain.len();
    DataFrame::new(
        h,
        vec![
            Column::new(columns::GAIN_SET.into(), o.gain),
            Column::new(reg::BOX.into(), o.bx),
            Column::new(reg::PARAMETER.into(), o.param),
            Column::new(reg::LO.into(), o.lo),
            Column::new(reg::HI.into(), o.hi),
            Column::new(reg::COVERAGE.into(), o.coverage),
            Column::new(reg::DENSITY.into(), o.density),
            Column::new(reg::RUNS_IN_BOX.into(), o.runs),
            Column::new(reg::FAILURES_IN_BOX.into(), o.failures),
            Column::new(reg::LIFT.into(), o.lift),
            Column::new(reg::QUASI_P.into(), o.quasi_p),
        ],
    )
    .map(Some)
}

/// The values of column `name` in the rows `r` with `r % every == at` (of
/// `rows` in all), mapped by `f`.
fn rows_of<T>(
    path: &Path,
    name: &str,
    (rows, every, at): (usize, usize, usize),
    f: impl Fn(Option<f64>) -> T,
) -> PolarsResult<Vec<T>> {
    // Room for exactly those rows: growing would briefly hold twice as much.
    let mut v = Vec::with_capacity(rows / every + 1);
    super::for_each_value(path, name, |r, x| {
        if r % every == at {
            v.push(f(x));
        }
    })?;
    Ok(v)
}

/// Inclusive bounds of one parameter of a box, `None` where open.
type Bound = (Option<f64>, Option<f64>);

#[derive(Default)]
struct Rows {
    gain: Vec<String>,
    bx: Vec<u32>,
    param: Vec<Option<String>>,
    lo: Vec<Option<f64>>,
    hi: Vec<Option<f64>>,
    coverage: Vec<f64>,
    density: Vec<f64>,
    runs: Vec<u64>,
    failures: Vec<u64>,
    lift: Vec<f64>,
    quasi_p: Vec<Option<f64>>,
}

/// Both analysis tables of the runs table at `runs_path`, by file name:
/// `None` where one does not apply to the study (its file, if an earlier
/// study left one, is then obsolete).
pub fn analysis_tables(runs_path: &Path, study: &Study) -> PolarsResult<[(&'static str, Option<DataFrame>); 2]> {
    if study.base_points().is_none() && (!study.tolerance.has_criteria() || study.vary.is_empty()) {
        return Ok([(SENSITIVITY_TABLE, None), (REGIONS_TABLE, None)]);
    }
    let sensitivity = match study.base_points() {
        None => None,
        Some(_) => {
            // Only the columns the indices read, not the whole table.
            let mut names: Vec<&str> = vec!["run"];
            names.extend(study.sensitivity.metrics.iter().map(String::as_str).filter(|m| *m != "run"));
            let mut seen = std::collections::HashSet::new();
            names.retain(|n| seen.insert(*n));
            sensitivity_frame(&super::read_columns(runs_path, &names)?, study)?
        }
    };
    Ok([(SENSITIVITY_TABLE, sensitivity), (REGIONS_TABLE, regions_frame(runs_path, study)?)])
}
