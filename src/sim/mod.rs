//! Driving one run: the reference, the RK4 integrator, the digital control
//! loop and the on-the-fly metrics (MODEL.md, "Integration").

pub mod normal;
pub mod peak;
pub mod reference;
pub mod rk4;
pub mod run;
pub mod simd;

pub use reference::{Reference, ReferenceError};
pub use run::{
    BATCH, Difference, Divergence, LawError, RunInput, RunOutcome, RunStatus, TraceRow, count_operations, known_law,
    register_law, registered_laws, simulate, simulate_batch, simulate_batch_on, simulate_batch_on_with,
    simulate_batch_with, simulate_robustness, simulate_scenario, simulate_scenario_robust, simulate_scenario_with,
    simulate_signals, simulate_with,
};
pub use simd::{SIMD_ENV, SimError, SimdPath};
