//! Statistics that read finished tables: pass-rate intervals, bootstrap
//! intervals and the analyses built on them. Pure functions of their inputs
//! (columns in, numbers out): `output` reads and writes the files, `report`
//! draws the results.

pub mod stats;

pub use stats::{bootstrap_interval, quantile_sorted, wilson};
pub mod bins;
pub mod regions;
pub mod sensitivity;
