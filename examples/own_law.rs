//! A control law of your own, run through forcesweep's tables and report:
//! the seed's hybrid law with a deadband on the force error (an error
//! within ±`width` newtons is treated as none; outside, it is shrunk by
//! `width`, so the law stays continuous). Gain sets with `law = "deadband"`
//! run under it; the rest under their built-in design.
//!
//! `cargo run --release --example own_law -- examples/own-law.toml`
//! (any forcesweep command works: `check`, `rerun`, `report`, `search`, …).

use forcesweep::control::{ControlLaw, Gains, LawInput};
use forcesweep::model::real::{Real, lanes};
use forcesweep::model::{Scenario, Vec3};

/// The hybrid law with a deadband of `width` newtons on the force error.
pub struct Deadband {
    /// Half-width of the deadband (N).
    pub width: f64,
}

/// Per lane: the hybrid design's force gains and the force integrator.
pub struct State<T> {
    kp: T,
    ki: T,
    kd: T,
    integral: T,
}

impl ControlLaw for Deadband {
    type State<T: Real> = State<T>;

    #[inline(always)]
    fn start<T: Real>(&self, runs: &[(&Scenario, &Gains)]) -> State<T> {
        let gain = |k: &str| lanes::<T>(runs.iter().map(|(_, g)| g.get(k).expect("a hybrid gain set")));
        State { kp: gain("force_kp"), ki: gain("force_ki"), kd: gain("force_kd"), integral: T::splat(0.0) }
    }

    #[inline(always)]
    fn torque<T: Real>(&self, s: &mut State<T>, x: &LawInput<'_, T>) -> Vec3<T> {
        let (r, w, zero) = (x.reading, T::splat(self.width), T::splat(0.0));
        let e = r.force_error;
        let e = T::select(e.gt(w), e - w, T::select(e.lt(-w), e + w, zero));
        s.integral = T::select(r.engaged, s.integral + e * r.period, s.integral);
        let fx = -r.force[0] + s.kp * e + s.ki * s.integral - s.kd * x.velocity_x();
        let f = x.task_force(T::select(r.engaged, fx, zero), T::select(r.engaged, -r.force[1], zero));
        let u = x.position_torque();
        [u[0] + f[0], u[1] + f[1], u[2] + f[2]]
    }
}

/// Makes the law known to this process as `deadband`.
pub fn register() {
    forcesweep::sim::register_law("deadband", Deadband { width: 0.25 }).expect("`deadband` is registered once");
}

#[allow(dead_code)]
fn main() -> std::process::ExitCode {
    register();
    forcesweep::cli::main_with(std::env::args_os().collect())
}
