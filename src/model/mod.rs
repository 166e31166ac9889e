//! The plant: scenario parameters, kinematics, dynamics, the wall and the
//! force sensor (MODEL.md). Pure functions, no I/O, no RNG creation.

pub mod dynamics;
pub mod kinematics;
pub mod libm;
pub mod params;
pub mod real;
pub mod wall;
#[cfg(target_arch = "x86_64")]
pub(crate) mod x86;

pub use params::{PARAMS, ParamKind, ParamSpec, Scenario, ScenarioError, value_column};

/// A 3-vector (joint or task space).
pub type Vec3<T> = [T; 3];
/// A row-major 3×3 matrix.
pub type Mat3<T> = [[T; 3]; 3];
