//! `forcesweep report`.

use std::path::{Path, PathBuf};

use anyhow::Result;

use super::refusal;
use crate::report::{self, ReportError};

/// `forcesweep report`: draws the report of the complete results folder
/// `results` into `out`, refusing (exit 2) an incomplete or changed folder
/// and an `out` that is not a report folder of this tool's.
pub fn report(results: &Path, out: &Path) -> Result<PathBuf> {
    report::write_report(results, out).map_err(|e| match e {
        ReportError::Results(r) => refusal(r),
        other => other.into(),
    })
}
