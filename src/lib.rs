//! # forcesweep
//!
//! Monte Carlo robustness studies of an RPR manipulator pushing on a spring
//! wall under force control (hybrid, admittance and impedance designs). The
//! physics is specified in MODEL.md and implemented here as:
//!
//! - [`model`]: parameters, the lane type, kinematics, dynamics, wall and sensor;
//! - [`control`]: one controller interface over the designs, the shared
//!   signal chain, the guarded approach, the gain fields declared once;
//! - [`metrics`]: a run's metrics, accumulated on the fly;
//! - [`requirement`]: requirements over time in signal temporal logic, their
//!   robustness evaluated inside the batch;
//! - [`sim`]: the reference table, RK4, the digital control loop, one run and
//!   its SIMD batch;
//! - [`study`]: study files, tolerance, sampling, seeds and the parallel runner;
//! - [`analysis`]: statistics that read finished tables (Wilson, McNemar,
//!   bootstrap, Sobol', PRIM, comparison);
//! - [`output`]: the Parquet tables and the results folder;
//! - [`search`]: the worst case of a study's box and robust tuning of its gains;
//! - [`report`]: the figures and pages;
//! - [`commands`]: one file per subcommand; [`cli`]: the command line.
//!
//! The dependency rule (a module may use only those to its left): `model →
//! control → metrics → requirement → sim → study → analysis → output → search → report →
//! commands → cli`. `model`, `control`, `sim` and `metrics` do no I/O and never
//! create an RNG: a run's RNG is handed in.

#![warn(missing_docs)]

pub mod analysis;
pub mod cli;
pub mod commands;
pub mod control;
pub mod metrics;
pub mod model;
pub mod output;
pub mod report;
pub mod requirement;
pub mod search;
pub mod sim;
pub mod study;
