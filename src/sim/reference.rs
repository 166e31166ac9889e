//! The seed's reference trajectory (MODEL.md, "Reference trajectory") and its
//! joint-space image, tabulated once on the run's time grid.
//!
//! The reference depends only on the trajectory and timing parameters, not on
//! a run's random wall or sensor, so a study computes it once per distinct
//! trajectory and shares it between runs.

use crate::control::JointRef;
pub use crate::control::approach::task_reference;
use crate::model::dynamics::mat_vec;
use crate::model::kinematics::{Pose, ik};
use crate::model::{Scenario, Vec3};

/// The controller's joint reference at time `t`, computed with its model of
/// the arm (`Ĵ = J(q; model_a3)`, MODEL.md "What the controller does not
/// know"): `q = IK_model(p)` (θ1, θ3 unwrapped to stay within π of `near`),
/// `q̇ = Ĵ⁻¹ v`, `q̈ = Ĵ⁻¹ (a − Ĵ̇ q̇)`.
pub fn joint_reference(s: &Scenario, t: f64, near: Option<&Vec3<f64>>) -> JointRef {
    joint_reference_of(s, &task_reference(s, t), near)
}

/// [`joint_reference`] of the task reference `(p, v, a)` already computed.
fn joint_reference_of(s: &Scenario, task: &[Vec3<f64>; 3], near: Option<&Vec3<f64>>) -> JointRef {
    let [p, v, a] = *task;
    let a3 = s.model_a3;
    let mut q = ik(&p, a3);
    if let Some(prev) = near {
        let tau = std::f64::consts::TAU;
        let th1 = q[0] + tau * ((prev[0] - q[0]) / tau).round();
        q = [th1, q[1], p[2] - th1];
    }
    let pose = Pose::new(&q);
    let qd = pose.jacobian_solve(a3, &v);
    let jd = pose.jacobian_dot(a3, &qd);
    let jdq = mat_vec(&jd, &qd);
    let rhs: Vec3<f64> = std::array::from_fn(|r| a[r] - jdq[r]);
    JointRef { q, qd, qdd: pose.jacobian_solve(a3, &rhs) }
}

/// The reference on the grid of one run.
#[derive(Clone, Debug)]
pub struct Reference {
    /// Joint reference at each control sample `k T_c`, `k = 0..samples`.
    pub control: Vec<JointRef>,
    /// The task reference `(p, v, a)` at each control sample.
    pub task: Vec<[Vec3<f64>; 3]>,
    /// `q_ref` at each grid point `n h`, `n = 0..=samples·substeps`.
    pub grid: Vec<Vec3<f64>>,
    /// The task reference's `(x, y)` at each grid point.
    pub grid_xy: Vec<[f64; 2]>,
    /// Integrator steps per control period.
    pub substeps: usize,
    /// Integrator step `h` (s).
    pub step: f64,
}

/// Why a scenario has no reference trajectory the arm can follow.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// The prismatic joint would have to leave `[D2_MIN, D2_MAX]`.
    #[error("the reference trajectory leaves the workspace at t = {t} s (d2 = {d2} m, allowed {D2_MIN}–{D2_MAX} m)")]
    LeavesWorkspace {
        /// Time (s).
        t: f64,
        /// The extension asked for (m).
        d2: f64,
    },
    /// The reference is not a finite number (e.g. `δ_ref = F_d / k_model`
    /// overflows for a model stiffness near zero).
    #[error(
        "the reference trajectory is not finite at t = {t} s: it aims x_start + L + F_d / k_model = {reach} m \
         (δ_ref = F_d / k_model = {delta} m)"
    )]
    NotFinite {
        /// Time (s).
        t: f64,
        /// Where the approach ends (m).
        reach: String,
        /// `F_d / k_model` (m).
        delta: String,
    },
}

/// Shortest prismatic extension the reference may ask for (m); MODEL.md's
/// divergence bound on `d2`.
pub const D2_MIN: f64 = 0.05;
/// Longest prismatic extension (m).
pub const D2_MAX: f64 = 5.0;

impl Reference {
    /// Tabulates the reference of scenario `s`. Fails, naming the time, when
    /// the trajectory leaves the arm's workspace (`d2` outside [0.05, 5] m).
    pub fn new(s: &Scenario) -> Result<Self, ReferenceError> {
        let samples = s.samples();
        let substeps = s.substeps as usize;
        let h = s.step();
        let n_grid = samples * substeps + 1;
        let mut grid = Vec::with_capacity(n_grid);
        let mut grid_xy = Vec::with_capacity(n_grid);
        let mut control = Vec::with_capacity(samples);
        let mut task = Vec::with_capacity(samples);
        let mut prev: Option<Vec3<f64>> = None;
        for n in 0..n_grid {
            let t = n as f64 * h;
            let pva = task_reference(s, t);
            let r = joint_reference_of(s, &pva, prev.as_ref());
            let finite = r.q.iter().chain(&r.qd).chain(&r.qdd).all(|v| v.is_finite());
            if !finite {
                let delta = s.desired_force / s.model_stiffness;
                let short = crate::model::short;
                return Err(ReferenceError::NotFinite {
                    t,
                    reach: short(s.x_start + s.approach_distance + delta),
                    delta: short(delta),
                });
            }
            if !(D2_MIN..=D2_MAX).contains(&r.q[1]) {
                return Err(ReferenceError::LeavesWorkspace { t, d2: r.q[1] });
            }
            if n % substeps == 0 && control.len() < samples {
                control.push(r);
                task.push(pva);
            }
            grid.push(r.q);
            grid_xy.push([pva[0][0], pva[0][1]]);
            prev = Some(r.q);
        }
        Ok(Reference { control, task, grid, grid_xy, substeps, step: h })
    }

    /// The parameters a reference depends on, as bits (runs whose keys are
    /// equal share one reference).
    pub fn key(s: &Scenario) -> [u64; 12] {
        REFERENCE_PARAMS.map(|p| s.get(p).expect("a scenario parameter").to_bits())
    }
}

/// The scenario parameters the reference trajectory (and the time grid)
/// depends on. The reference is the controller's, so it depends on its model
/// `model_a3`, not on the true `a3`.
pub const REFERENCE_PARAMS: [&str; 12] = [
    "duration",
    "control_period",
    "substeps",
    "model_a3",
    "desired_force",
    "model_stiffness",
    "x_start",
    "approach_distance",
    "approach_rate",
    "y_center",
    "y_amplitude",
    "y_frequency",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_reference_derivatives_match_differences() {
        let s = Scenario::default();
        let h = 1e-6;
        for t in [0.0, 0.05, 0.7, 3.0] {
            let t = t + 2.0 * h;
            let [_, v, a] = task_reference(&s, t);
            let [pp, vp, _] = task_reference(&s, t + h);
            let [pm, vm, _] = task_reference(&s, t - h);
            for i in 0..2 {
                assert!(((pp[i] - pm[i]) / (2.0 * h) - v[i]).abs() < 1e-7);
                assert!(((vp[i] - vm[i]) / (2.0 * h) - a[i]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn joint_reference_is_the_derivative_of_joint_positions() {
        let s = Scenario::default();
        let h = 1e-5;
        for t in [0.01, 0.3, 2.0, 7.5] {
            let r = joint_reference(&s, t, None);
            let rp = joint_reference(&s, t + h, None);
            let rm = joint_reference(&s, t - h, None);
            for i in 0..3 {
                assert!(((rp.q[i] - rm.q[i]) / (2.0 * h) - r.qd[i]).abs() < 1e-6, "qd[{i}] at {t}");
                assert!(((rp.qd[i] - rm.qd[i]) / (2.0 * h) - r.qdd[i]).abs() < 1e-4, "qdd[{i}] at {t}");
            }
        }
    }

    #[test]
    fn reference_ends_at_the_model_penetration() {
        let s = Scenario { duration: 5.0, ..Scenario::default() };
        let [p, _, _] = task_reference(&s, 5.0);
        let expected = s.wall_position - 0.0 + s.desired_force / s.model_stiffness;
        assert!((p[0] - expected).abs() < 1e-10, "x_ref(5) = {}", p[0]);
        let r = Reference::new(&s).unwrap();
        assert_eq!(r.control.len(), 5000);
        assert_eq!(r.grid.len(), 10_001);
    }

    #[test]
    fn unwraps_across_the_branch_cut() {
        // With a3 = 0.4 the wrist point crosses w_x = 0 above the base:
        // θ1 passes through π and must stay continuous.
        let s = Scenario { a3: 0.4, model_a3: 0.4, x_start: 0.2, ..Scenario::default() };
        let r = Reference::new(&s).unwrap();
        for w in r.grid.windows(2) {
            assert!((w[1][0] - w[0][0]).abs() < 0.01);
        }
    }
}
