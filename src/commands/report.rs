//! `forcesweep report`.

use std::path::{Path, PathBuf};

use anyhow::Result;

use super::refusal;
use crate::report::{self, ReportError};

/// `forcesweep report`: draws the report of the complete results folder
/// `results` into `out`, refusing (exit 2) an incomplete or changed folder
/// and an `out` that is not a report folder of this tool's.
pub fn report(results: &Path, out: &Path) -> Result<PathBuf> {
    // A tune folder's report opens with its certificate: only one its
    // manifest vouches for (the manifest's hashes are checked as the report
    // reads the folder).
    let vouched = crate::output::results::read_manifest(&results.join(crate::output::results::MANIFEST))
        .is_ok_and(|m| m.tables.contains_key(super::TUNE_SUMMARY));
    let kind = crate::output::kind::FolderKind::of(results);
    let drawn = if kind == Some(crate::output::kind::FolderKind::Estimate) {
        report::write_estimate_report(results, out)
    } else if vouched {
        report::write_tune_report(results, out)
    } else {
        report::write_report(results, out)
    };
    drawn.map_err(|e| match e {
        ReportError::Results(r) => refusal(r),
        other => other.into(),
    })
}
