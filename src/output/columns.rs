//! The names of the columns the tables share, declared once: the writers
//! name their columns with these and every reader (commands, analyses,
//! report) looks them up by them. Metric columns are named by
//! [`crate::metrics::Metric::name`], parameter columns by
//! [`crate::model::value_column`], requirement columns by
//! [`crate::requirement::Requirement::column`].

/// Run index (`runs.parquet`).
pub const RUN: &str = "run";
/// The run's seed (`runs.parquet`).
pub const SEED: &str = "seed";
/// Gain-set name (every table).
pub const GAIN_SET: &str = "gain_set";
/// Whether the run diverged (`runs.parquet`); divergences per row (`summary.parquet`).
pub const DIVERGED: &str = "diverged";
/// Whether the run passed the tolerance (`runs.parquet`).
pub const PASS: &str = "pass";
/// Runs per row (`summary.parquet`).
pub const RUNS: &str = "runs";
/// Passing runs per row (`summary.parquet`).
pub const PASSED: &str = "passed";
/// Pass rate per row (`summary.parquet`).
pub const PASS_RATE: &str = "pass_rate";
/// Lower end of its Wilson interval (`summary.parquet`).
pub const PASS_RATE_LO: &str = "pass_rate_lo";
/// Upper end of its Wilson interval (`summary.parquet`).
pub const PASS_RATE_HI: &str = "pass_rate_hi";
/// The prefix of a requirement's robustness column (`req_<name>`).
pub const REQUIREMENT_PREFIX: &str = crate::requirement::COLUMN_PREFIX;
