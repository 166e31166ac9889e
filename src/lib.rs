//! # forcesweep
//!
//! Monte Carlo robustness studies of an RPR manipulator pushing on a spring
//! wall under hybrid force control. The physics is specified in MODEL.md and
//! implemented here as:
//!
//! - [`model`]: parameters, kinematics, dynamics, wall and sensor;
//! - [`control`]: the position loop and the latched force PID;
//! - [`sim`]: the reference, RK4, the digital control loop, one run;
//! - [`metrics`]: a run's metrics, accumulated on the fly;
//! - [`study`]: study files, sampling, seeds and the parallel runner;
//! - [`analysis`]: statistics that read finished tables (Wilson, bootstrap);
//! - [`output`]: the Parquet tables; [`search`]: the worst case of a study's
//!   box (CMA-ES and a random baseline); [`report`]: the figures and page;
//! - [`commands`]: one file per subcommand; [`cli`]: the command line.
//!
//! Dependencies point one way: `model → control → sim → metrics → study →
//! analysis → output → report → commands → cli`. The simulation layers do no I/O and never create
//! an RNG: a run's RNG is handed in.

#![warn(missing_docs)]

pub mod analysis;
pub mod cli;
pub mod commands;
pub mod control;
pub mod metrics;
pub mod model;
pub mod output;
pub mod report;
pub mod search;
pub mod sim;
pub mod study;
