//! The plant: scenario parameters, kinematics, dynamics, the wall and the
//! force sensor (MODEL.md). Pure functions, no I/O, no RNG creation.

pub mod counted;
pub mod dynamics;
pub mod kinematics;
pub mod libm;
pub mod params;
pub mod real;
pub mod wall;
#[cfg(target_arch = "x86_64")]
pub(crate) mod x86;

pub use params::{PARAMS, ParamKind, ParamSpec, Scenario, ScenarioError, param_unit, value_column};

/// `n` with thousands separators (`96,000`).
pub fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// `v` for a message: shortest round-trip form, in exponent form when very
/// large or small (1e308, not 309 digits).
pub fn short(v: f64) -> String {
    if v != 0.0 && v.is_finite() && (v.abs() >= 1e9 || v.abs() < 1e-6) { format!("{v:e}") } else { format!("{v}") }
}

/// A 3-vector (joint or task space).
pub type Vec3<T> = [T; 3];
/// A row-major 3×3 matrix.
pub type Mat3<T> = [[T; 3]; 3];
