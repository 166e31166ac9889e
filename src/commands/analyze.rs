//! `forcesweep analyze`: recomputes the analyses of a result folder from its
//! tables (no simulation) and redraws its report.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};

use super::{input_err, load_results_study};
use crate::output::analyses::write_analyses;
use crate::report;
use crate::study::Study;

/// Writes `sensitivity.parquet` and `regions.parquet` of the result folder
/// `dir` of `study` (what `run` and `merge` call once the runs table is
/// complete).
pub fn analyze_tables(dir: &Path, study: &Study) -> Result<()> {
    write_analyses(dir, study).with_context(|| format!("analysing {}", dir.join("runs.parquet").display()))
}

/// `forcesweep analyze DIR`: the analysis tables from `DIR/runs.parquet`,
/// then (unless `no_report`) the report. Returns the report folder, if drawn,
/// and the seconds the analyses took.
pub fn analyze(dir: &Path, no_report: bool, report_dir: Option<&Path>) -> Result<(Option<PathBuf>, f64)> {
    let study = load_results_study(dir)?;
    if !dir.join("runs.parquet").exists() {
        return Err(input_err(format!(
            "{}: no runs.parquet here (a sharded study needs `forcesweep merge` first)",
            dir.display()
        )));
    }
    let t = Instant::now();
    analyze_tables(dir, &study)?;
    let secs = t.elapsed().as_secs_f64();
    if no_report {
        return Ok((None, secs));
    }
    let rdir = report_dir.map(Path::to_path_buf).unwrap_or_else(|| Path::new("report").join(&study.name));
    report::write_report(dir, &rdir)?;
    Ok((Some(rdir), secs))
}
