//! The rows of a runs table read back, as the one row type the runner
//! makes ([`RunRow`]): each run's index, seed, gain set, outcome, and
//! `pass` judged against a study's tolerance (not the stored flag, so a
//! study file may judge a folder against its own bounds).

use crate::output::columns;
use polars::prelude::*;

use crate::metrics::{Metric, Metrics};
use crate::sim::RunOutcome;
use crate::study::{RunRow, Study};

/// Every row of a runs table of `study` (each column read once), judged
/// against its tolerance; the caller has checked the rows are the study's
/// (`commands::read_rows` does).
pub fn table_rows(df: &DataFrame, study: &Study) -> PolarsResult<Vec<RunRow>> {
    let mut metric_cols = Vec::new();
    for &m in Metric::ALL {
        metric_cols.push(df.column(m.name())?.cast(&DataType::Float64)?.f64()?.clone());
    }
    // The requirements' columns, in the table's (the study file's) order.
    let mut req_cols = Vec::new();
    for c in df.columns() {
        if c.name().starts_with("req_") {
            req_cols.push(c.cast(&DataType::Float64)?.f64()?.clone());
        }
    }
    let (runs, seeds) = (df.column(columns::RUN)?.u64()?, df.column(columns::SEED)?.u64()?);
    let diverged = df.column(columns::DIVERGED)?.bool()?;
    let g = study.gains.len() as u64;
    Ok((0..df.height())
        .map(|i| {
            let run = runs.get(i).unwrap_or(0);
            let outcome = RunOutcome::read_back_with(
                Metrics::from_values(|m| metric_cols[m.index()].get(i)),
                diverged.get(i).unwrap_or(false),
                req_cols.iter().map(|c| c.get(i).unwrap_or(f64::NAN)).collect(),
            );
            let pass = study.tolerance.passes(&outcome);
            RunRow { run, seed: seeds.get(i).unwrap_or(0), gain: (run % g) as usize, outcome, pass }
        })
        .collect())
}
