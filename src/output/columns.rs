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

/// The columns of `sensitivity.parquet` (besides [`GAIN_SET`]).
pub mod sensitivity {
    /// The output the indices are of (a metric, a requirement's column or `pass`).
    pub const METRIC: &str = "metric";
    /// The varied parameter (or `noise`).
    pub const PARAMETER: &str = "parameter";
    /// First-order index and its bootstrap interval.
    pub const S1: [&str; 3] = ["s1", "s1_lo", "s1_hi"];
    /// Total-order index and its bootstrap interval.
    pub const ST: [&str; 3] = ["st", "st_lo", "st_hi"];
    /// Base points the estimate used.
    pub const BASE_POINTS_USED: &str = "base_points_used";
}

/// The columns of `regions.parquet` (besides [`GAIN_SET`]).
pub mod regions {
    /// The box's number within its gain set.
    pub const BOX: &str = "box";
    /// The parameter a side bounds.
    pub const PARAMETER: &str = "parameter";
    /// The side's lower bound (null: open).
    pub const LO: &str = "lo";
    /// The side's upper bound (null: open).
    pub const HI: &str = "hi";
    /// Share of the failures inside the box.
    pub const COVERAGE: &str = "coverage";
    /// Share of the box's runs that fail.
    pub const DENSITY: &str = "density";
    /// Runs inside the box.
    pub const RUNS_IN_BOX: &str = "runs_in_box";
    /// Failures inside the box.
    pub const FAILURES_IN_BOX: &str = "failures_in_box";
    /// Density over the base rate.
    pub const LIFT: &str = "lift";
    /// The box's quasi-p-value.
    pub const QUASI_P: &str = "quasi_p";
}
