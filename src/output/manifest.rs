//! `manifest.json` (or `manifest-I-of-N.json` for a shard): written last,
//! it is what makes a results folder complete. It records the study hash,
//! the run range its table holds, and a BLAKE3 content hash of every table
//! it vouches for, so that a missing, truncated, duplicated or edited table
//! is detected by every reader (see [`super::results::verify_complete`]).

use std::collections::BTreeMap;
use std::time::SystemTime;

use serde::{Deserialize, Serialize};

use crate::study::Shard;

/// A UTC timestamp in RFC 3339 form with milliseconds
/// (`2026-06-09T10:13:20.123Z`).
pub fn utc_iso(t: SystemTime) -> String {
    humantime::format_rfc3339_millis(t).to_string()
}

/// What one finished table (a whole study or one shard) holds and how it was made.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Manifest {
    /// Always "forcesweep".
    pub tool: String,
    /// Tool version.
    pub version: String,
    /// Study name.
    pub study: String,
    /// BLAKE3 of the resolved study (the bytes of the folder's `study.toml`).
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
    /// The SIMD path the runs ran on (`avx512`, `avx2`, `portable`; a merge
    /// lists its shards' paths joined by `+`). The tables do not depend on it.
    #[serde(default)]
    pub simd: String,
    /// Runs that diverged.
    pub diverged: u64,
    /// Runs that passed.
    pub passed: u64,
    /// Host that wrote the table.
    #[serde(default)]
    pub host: String,
    /// Process id that wrote the table.
    #[serde(default)]
    pub pid: u32,
    /// BLAKE3 content hash (hex) of every file this manifest vouches for, by
    /// file name within the folder.
    #[serde(default)]
    pub tables: BTreeMap<String, String>,
}

impl Manifest {
    /// The manifest of a table of `runs` runs of the study `study` (hash
    /// `study_hash`) written by this process, now, on the active SIMD path:
    /// a whole study of one thread and no timing until the builders below
    /// say otherwise. `commit` fills in the host, the pid and the hashes.
    pub fn new(study: &str, study_hash: &str, runs: u64) -> Manifest {
        let now = utc_iso(SystemTime::now());
        Manifest {
            tool: "forcesweep".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            study: study.to_string(),
            study_hash: study_hash.to_string(),
            runs,
            first_run: 0,
            total_runs: runs,
            shard: None,
            started: now.clone(),
            finished: now,
            elapsed_s: 0.0,
            threads: 1,
            runs_per_s: 0.0,
            simd: crate::sim::SimdPath::active().name().into(),
            diverged: 0,
            passed: 0,
            host: String::new(),
            pid: 0,
            tables: BTreeMap::new(),
        }
    }

    /// Started at `started` (UTC), `elapsed` seconds of wall time, in which
    /// `ran` runs were simulated (the rate is over those), finished now.
    pub fn timed(mut self, started: SystemTime, elapsed: f64, ran: u64) -> Manifest {
        self.started = utc_iso(started);
        self.finished = utc_iso(SystemTime::now());
        self.elapsed_s = elapsed;
        self.runs_per_s = ran as f64 / elapsed.max(1e-9);
        self
    }

    /// On `threads` worker threads.
    pub fn threads(mut self, threads: usize) -> Manifest {
        self.threads = threads;
        self
    }

    /// `passed` and `diverged` runs, counted from the table's rows.
    pub fn counts(mut self, passed: u64, diverged: u64) -> Manifest {
        self.passed = passed;
        self.diverged = diverged;
        self
    }

    /// One part of a study of `total_runs` runs: `shard`, from run `first_run`.
    pub fn part(mut self, shard: Option<Shard>, first_run: u64, total_runs: u64) -> Manifest {
        self.shard = shard;
        self.first_run = first_run;
        self.total_runs = total_runs;
        self
    }

    /// The run indices this table holds.
    pub fn run_range(&self) -> std::ops::Range<u64> {
        self.first_run..self.first_run + self.runs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, UNIX_EPOCH};

    #[test]
    fn iso_dates() {
        assert_eq!(utc_iso(UNIX_EPOCH), "1970-01-01T00:00:00.000Z");
        assert_eq!(utc_iso(UNIX_EPOCH + Duration::from_millis(1_781_000_000_123)), "2026-06-09T10:13:20.123Z");
    }
}
