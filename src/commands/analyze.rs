//! `forcesweep analyze`: recomputes the analyses of a result folder from its
//! tables (no simulation) and redraws its report.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};

use super::{open_results_except, refusal};
use crate::output::analyses::{REGIONS_TABLE, SENSITIVITY_TABLE, analysis_tables};
use crate::output::kind::FolderKind;
use crate::output::results::{self, Transaction};
use crate::output::write_parquet_file;
use crate::study::Study;

/// Computes the analysis tables (`sensitivity.parquet`, `regions.parquet`)
/// of the runs table at `runs_path` and stages them in `tx`; those that do
/// not apply are marked obsolete (an earlier study's are removed).
pub(crate) fn stage_analyses(tx: &mut Transaction, runs_path: &Path, study: &Study) -> Result<()> {
    let tables = analysis_tables(runs_path, study).with_context(|| format!("analysing {}", runs_path.display()))?;
    for (name, frame) in tables {
        match frame {
            Some(mut f) => tx.stage(name, |p| write_parquet_file(&mut f, p))?,
            None => tx.obsolete(name),
        }
    }
    Ok(())
}

/// `forcesweep analyze DIR`: recomputes the analysis tables of the complete
/// results folder `DIR` from its runs table (no simulation), commits them
/// with an updated manifest under the folder's exclusive lock, then (unless
/// `no_report`) redraws the report. Returns the report folder, if drawn, and
/// the seconds the analyses took.
pub fn analyze(dir: &Path, no_report: bool, report_dir: Option<&Path>) -> Result<(Option<PathBuf>, f64)> {
    let derived = [SENSITIVITY_TABLE, REGIONS_TABLE];
    let (study, _) = open_results_except(dir, &derived)?;
    let rdir = (!no_report).then(|| super::report_dir_for(report_dir, &study.name, FolderKind::Run));
    if let Some(r) = &rdir {
        results::check_report_target(r).map_err(refusal)?;
    }
    let mut tx = Transaction::reopen(dir, "analyze").map_err(refusal)?;
    // Verified again under the lock: no writer can have changed it since.
    let (study, manifest) = open_results_except(dir, &derived)?;
    tx.clear_stale(None);
    let t = Instant::now();
    stage_analyses(&mut tx, &dir.join(results::RUNS_TABLE), &study)?;
    let secs = t.elapsed().as_secs_f64();
    drop(tx.commit(manifest).map_err(refusal)?);
    match rdir {
        Some(r) => {
            super::report(dir, &r)?;
            Ok((Some(r), secs))
        }
        None => Ok((None, secs)),
    }
}
