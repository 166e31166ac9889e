//! Studies: a study file validated into a [`Study`] (read into raw tables,
//! then checked step by step: see [`config`]; its `[vary]` distributions in
//! [`dist`], its `[tolerance]` in [`tolerance`], its `[[requirement]]`s in
//! [`requirements`], its `[sensitivity]` and
//! `[search]` in [`settings`], its `[tune]` table in [`tune`]), its sampling
//! plan, per-run seeds, and the parallel runner (rayon lives here, and in
//! `analysis` where a bootstrap needs it).

pub mod config;
pub mod dist;
mod gains;
mod header;
mod identity;
mod raw;
mod reach;
pub mod requirements;
pub mod runner;
pub mod sampling;
mod scenario;
pub mod settings;
pub mod shard;
pub mod tolerance;
pub mod tune;

pub use config::{Dist, Sampler, SearchSettings, SensitivitySettings, Study, StudyError, Tolerance};
pub use runner::{
    Job, NoProgress, Progress, Rerun, RowSink, RunRow, SinkError, ThreadsError, Violation, chunk_ranges, rerun_checked,
    run_into, run_one, run_one_robust, run_range, simulate_jobs,
};
pub use sampling::{Plan, SaltelliRole};
pub use shard::{SCHEDULER_VARS, Shard, ShardError, ShardWhy};
