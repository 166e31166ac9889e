//! What each subcommand does: reading studies, running them, writing the
//! result folder, checking tolerances, re-running and merging. The command
//! line (`cli`) only parses arguments and calls these.
//!
//! This is the application edge: like `cli`, it adds context to errors with
//! anyhow, while the modules below it return typed errors ([`StudyError`],
//! polars errors, [`crate::report::ReportError`]). Bad input is an
//! [`InputError`] (exit code 2).

mod check;
mod compare;
mod merge;
mod progress;
mod rerun;
mod run;
mod simulate;

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use polars::prelude::{DataFrame, DataType};

pub use check::{CheckOptions, CheckReport, Failure, check};
pub use compare::{Baseline, CompareOptions, CompareReport, Pairing, compare};
pub use merge::merge;
pub use progress::Reporter;
pub use rerun::rerun;
pub use run::{RunOptions, RunSummary, run};
pub use simulate::simulate;

pub use crate::output::manifest::{Manifest, utc_iso};
pub use crate::study::shard::{SCHEDULER_VARS, Shard};

use crate::metrics::{METRIC_NAMES, Metrics};
use crate::output;
use crate::sim::RunOutcome;
use crate::study::{Study, StudyError};

/// Bad input (exit code 2): the message says the file, key and reason.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

impl From<StudyError> for InputError {
    fn from(e: StudyError) -> Self {
        InputError(e.to_string())
    }
}

fn input_err(msg: impl Into<String>) -> anyhow::Error {
    InputError(msg.into()).into()
}

/// Loads a study file, mapping every problem to an [`InputError`].
pub fn load_study(path: &Path) -> Result<Study> {
    Study::load(path).map_err(|e| InputError::from(e).into())
}

/// Writes `text` to `path` atomically.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    let tmp = output::temp_path(path);
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// Formats a metric for printing: shortest round-trip form, `null` if absent.
pub fn fmt_value(v: Option<f64>) -> String {
    v.map_or_else(|| "null".to_string(), |x| format!("{x}"))
}

/// The metrics of one outcome, one `name value` line each.
pub fn metrics_table(o: &RunOutcome) -> String {
    let mut s = String::new();
    for name in METRIC_NAMES {
        let _ = writeln!(s, "{name:<22} {}", fmt_value(o.metrics.get(name)));
    }
    let _ = writeln!(s, "{:<22} {}", "diverged", o.diverged);
    s
}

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

/// Every row of a runs table (each column read once).
pub fn table_rows(df: &DataFrame) -> Result<Vec<TableRow>> {
    let mut metric_cols = std::collections::HashMap::new();
    for name in METRIC_NAMES {
        metric_cols.insert(name, df.column(name)?.cast(&DataType::Float64)?.f64()?.clone());
    }
    let (runs, seeds) = (df.column("run")?.u64()?, df.column("seed")?.u64()?);
    let names = df.column("gain_set")?.str()?;
    let (diverged, pass) = (df.column("diverged")?.bool()?, df.column("pass")?.bool()?);
    Ok((0..df.height())
        .map(|i| TableRow {
            run: runs.get(i).unwrap_or(0),
            seed: seeds.get(i).unwrap_or(0),
            gain_set: names.get(i).unwrap_or("").to_string(),
            outcome: RunOutcome {
                metrics: Metrics::from_values(|name| metric_cols[name].get(i)),
                diverged: diverged.get(i).unwrap_or(false),
            },
            pass: pass.get(i).unwrap_or(false),
        })
        .collect())
}

/// Loads the resolved study of a result folder.
pub fn load_results_study(dir: &Path) -> Result<Study> {
    let path = dir.join("study.toml");
    if !path.exists() {
        return Err(input_err(format!(
            "{}: no study.toml here; is this a result folder written by `forcesweep run`?",
            dir.display()
        )));
    }
    load_study(&path)
}

/// A comparable bit pattern of an outcome.
pub fn bits(o: &RunOutcome) -> Vec<Option<u64>> {
    let mut v: Vec<Option<u64>> = METRIC_NAMES.iter().map(|m| o.metrics.get(m).map(f64::to_bits)).collect();
    v.push(Some(u64::from(o.diverged)));
    v
}

/// Removes temporary files a killed earlier run left in `dir`.
pub(crate) fn remove_stale_temps(dir: &Path) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') && name.ends_with(".tmp") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}
