//! `search.parquet`: one row per evaluation of a worst-case search.
//!
//! Columns: `gain_set` (string), `method` (`cmaes` or `random`),
//! `evaluation` (u64, the evaluation's index within its method and gain
//! set), one column per varied parameter (the value simulated), `objective`
//! (f64, the largest violation margin over the noise streams), `seed` (u64,
//! the noise seed of the worst stream: `forcesweep simulate --seed`
//! reproduces it), then the metrics of that worst stream (null where a
//! metric does not exist), its requirements' robustness `req_<name>` (null
//! where it did not complete) and `diverged` (bool).

use crate::output::columns;
use std::path::Path;

use polars::prelude::*;

use crate::metrics::Metric;
use crate::sim::RunOutcome;

/// The table of every evaluation.
pub const SEARCH_TABLE: &str = "search.parquet";
/// The worst points, as `forcesweep search --json` prints them.
pub const SEARCH_SUMMARY: &str = "search.json";
/// The manifest of a search folder (written last; it vouches for
/// `study.toml`, [`SEARCH_TABLE`] and [`SEARCH_SUMMARY`]).
pub const SEARCH_MANIFEST: &str = "search-manifest.json";

/// One evaluation of a search, as a table row.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchRecord {
    /// Gain-set name.
    pub gain_set: String,
    /// `cmaes` or `random`.
    pub method: String,
    /// Index of the evaluation within its method and gain set.
    pub evaluation: u64,
    /// Values of the varied parameters, in the study's order.
    pub params: Vec<f64>,
    /// The objective: the largest violation margin over the noise streams.
    pub objective: f64,
    /// The noise seed of the worst stream.
    pub seed: u64,
    /// What the worst stream's run gave.
    pub outcome: RunOutcome,
}

/// The search table of `records`, with `params` naming the parameter columns
/// and `requirements` the robustness columns (`req_<name>`, in file order).
pub fn search_frame(params: &[String], requirements: &[String], records: &[SearchRecord]) -> PolarsResult<DataFrame> {
    let mut cols: Vec<Column> = vec![
        Column::new(columns::GAIN_SET.into(), records.iter().map(|r| r.gain_set.as_str()).collect::<Vec<_>>()),
        Column::new("method".into(), records.iter().map(|r| r.method.as_str()).collect::<Vec<_>>()),
        Column::new("evaluation".into(), records.iter().map(|r| r.evaluation).collect::<Vec<u64>>()),
    ];
    for (j, p) in params.iter().enumerate() {
        cols.push(Column::new(p.as_str().into(), records.iter().map(|r| r.params[j]).collect::<Vec<f64>>()));
    }
    cols.push(Column::new("objective".into(), records.iter().map(|r| r.objective).collect::<Vec<f64>>()));
    cols.push(Column::new(columns::SEED.into(), records.iter().map(|r| r.seed).collect::<Vec<u64>>()));
    for &m in Metric::ALL {
        cols.push(super::metric_column(m, records.iter().map(|r| r.outcome.metrics.get(m))));
    }
    for (k, name) in requirements.iter().enumerate() {
        let v: Vec<Option<f64>> = records.iter().map(|r| r.outcome.requirements.get(k).copied()).collect();
        cols.push(Column::new(name.as_str().into(), v));
    }
    cols.push(Column::new(
        columns::DIVERGED.into(),
        records.iter().map(|r| r.outcome.diverged()).collect::<Vec<bool>>(),
    ));
    DataFrame::new(records.len(), cols)
}

/// Reads `search.parquet` back into records (`params` names the parameter
/// columns, in order).
pub fn read_search(path: &Path, params: &[String]) -> PolarsResult<Vec<SearchRecord>> {
    let df = super::read_parquet(path)?;
    let strs = |n: &str| -> PolarsResult<Vec<String>> {
        Ok(df.column(n)?.str()?.iter().map(|s| s.unwrap_or("").to_string()).collect())
    };
    let f64s = |n: &str| -> PolarsResult<Vec<Option<f64>>> {
        Ok(df.column(n)?.cast(&DataType::Float64)?.f64()?.iter().collect())
    };
    let (gain, method) = (strs("gain_set")?, strs("method")?);
    let evaluation: Vec<u64> = df.column("evaluation")?.u64()?.iter().map(|x| x.unwrap_or(0)).collect();
    let seed: Vec<u64> = df.column(columns::SEED)?.u64()?.iter().map(|x| x.unwrap_or(0)).collect();
    let objective = f64s("objective")?;
    let pcols: Vec<Vec<Option<f64>>> = params.iter().map(|p| f64s(p)).collect::<PolarsResult<_>>()?;
    let mcols: Vec<Vec<Option<f64>>> = Metric::ALL.iter().map(|m| f64s(m.name())).collect::<PolarsResult<_>>()?;
    let diverged: Vec<bool> = df.column(columns::DIVERGED)?.bool()?.iter().map(|x| x.unwrap_or(false)).collect();
    let mut rcols: Vec<Vec<Option<f64>>> = Vec::new();
    for c in df.columns() {
        if c.name().starts_with("req_") {
            rcols.push(f64s(c.name())?);
        }
    }
    Ok((0..df.height())
        .map(|i| SearchRecord {
            gain_set: gain[i].clone(),
            method: method[i].clone(),
            evaluation: evaluation[i],
            params: pcols.iter().map(|c| c[i].unwrap_or(f64::NAN)).collect(),
            objective: objective[i].unwrap_or(f64::NAN),
            seed: seed[i],
            outcome: RunOutcome::read_back_with(
                crate::metrics::Metrics::from_values(|m| mcols[m.index()][i]),
                diverged[i],
                rcols.iter().map(|c| c[i].unwrap_or(f64::NAN)).collect(),
            ),
        })
        .collect())
}
