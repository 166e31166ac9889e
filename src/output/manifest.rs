//! `manifest.json`: what a finished results table holds and how it was made.

use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::study::Shard;

/// A UTC timestamp in RFC 3339 form.
pub fn utc_iso(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Howard Hinnant's civil-from-days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// `manifest.json` (or `manifest-I-of-N.json` for a shard).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Manifest {
    /// Always "forcesweep".
    pub tool: String,
    /// Tool version.
    pub version: String,
    /// Study name.
    pub study: String,
    /// BLAKE3 of the resolved study.
    pub study_hash: String,
    /// Runs in this table.
    pub runs: u64,
    /// First run index of this table.
    pub first_run: u64,
    /// Runs in the whole study.
    pub total_runs: u64,
    /// The shard, if this is one.
    pub shard: Option<Shard>,
    /// Start time (UTC).
    pub started: String,
    /// End time (UTC).
    pub finished: String,
    /// Wall time (s).
    pub elapsed_s: f64,
    /// Worker threads.
    pub threads: usize,
    /// Runs per second of wall time.
    pub runs_per_s: f64,
    /// Runs that diverged.
    pub diverged: u64,
    /// Runs that passed.
    pub passed: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn iso_dates() {
        assert_eq!(utc_iso(UNIX_EPOCH), "1970-01-01T00:00:00Z");
        assert_eq!(utc_iso(UNIX_EPOCH + Duration::from_secs(1_781_000_000)), "2026-06-09T10:13:20Z");
    }
}
