//! The rows of a runs table read back: each run's index, seed, gain set,
//! outcome and stored `pass`, and the row judged against a study.

use polars::prelude::*;

use crate::metrics::{Metric, Metrics};
use crate::sim::RunOutcome;
use crate::study::{RunRow, Study};

/// One row of a runs table, read back.
pub struct TableRow {
    /// Run index.
    pub run: u64,
    /// The run's seed.
    pub seed: u64,
    /// Gain-set name.
    pub gain_set: String,
    /// Metrics and divergence.
    pub outcome: RunOutcome,
    /// The stored `pass`.
    pub pass: bool,
}

impl TableRow {
    /// The row as a run of `study`: its gain set by index, and `pass` judged
    /// against the study's tolerance (not the stored flag).
    pub fn judged(self, study: &Study) -> RunRow {
        let gain = (self.run % study.gains.len() as u64) as usize;
        let pass = study.tolerance.passes(&self.outcome);
        RunRow { run: self.run, seed: self.seed, gain, outcome: self.outcome, pass }
    }
}

/// Every row of a runs table (each column read once).
pub fn table_rows(df: &DataFrame) -> PolarsResult<Vec<TableRow>> {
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
    let (runs, seeds) = (df.column("run")?.u64()?, df.column("seed")?.u64()?);
    let names = df.column("gain_set")?.str()?;
    let (diverged, pass) = (df.column("diverged")?.bool()?, df.column("pass")?.bool()?);
    Ok((0..df.height())
        .map(|i| TableRow {
            run: runs.get(i).unwrap_or(0),
            seed: seeds.get(i).unwrap_or(0),
            gain_set: names.get(i).unwrap_or("").to_string(),
            outcome: RunOutcome::read_back_with(
                Metrics::from_values(|m| metric_cols[m.index()].get(i)),
                diverged.get(i).unwrap_or(false),
                req_cols.iter().map(|c| c.get(i).unwrap_or(f64::NAN)).collect(),
            ),
            pass: pass.get(i).unwrap_or(false),
        })
        .collect())
}
