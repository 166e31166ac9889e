//! The digital hybrid force controller (MODEL.md, "Controller"): a
//! feedback-linearizing joint-space PD position loop plus a latched force PID
//! acting through `Jᵀ`, evaluated once per control period and held (ZOH).
//!
//! The controller owns what it knows and remembers ([`Controller`]): its own
//! model of the arm (`model_m2`, `model_m3`, `model_a3`, which may differ
//! from the plant), its gains, its torque limits, and its state (latch,
//! integral, the sensor's delay line and filter, [`signal`]).

mod controller;
pub mod signal;

pub use controller::{Controller, PlantAt};

use serde::{Deserialize, Serialize};

use crate::model::dynamics::{Body, mat_vec};
use crate::model::kinematics::Pose;
use crate::model::real::{Real, array};
use crate::model::{Mat3, Vec3};

/// A named gain set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Name, used as the `gain_set` column.
    pub name: String,
    /// Position-loop natural frequency ω_n (rad/s); `K_p = ω_n²`.
    pub position_omega_n: f64,
    /// Position-loop damping ratio ζ; `K_d = 2 ζ ω_n`.
    pub position_zeta: f64,
    /// Force proportional gain `K_fp` (1).
    pub force_kp: f64,
    /// Force integral gain `K_fi` (1/s).
    pub force_ki: f64,
    /// Force damping gain `K_fd` on the end-effector x velocity (N·s/m).
    pub force_kd: f64,
}

impl Default for Gains {
    /// The seed report's gains: ω_n = 50 rad/s, ζ = 1, K_fp = K_fi = 0.5, K_fd = 50.
    fn default() -> Self {
        Gains {
            name: "seed".into(),
            position_omega_n: 50.0,
            position_zeta: 1.0,
            force_kp: 0.5,
            force_ki: 0.5,
            force_kd: 50.0,
        }
    }
}

/// Gain names in the study file (besides `name`).
pub const GAIN_KEYS: [&str; 5] = ["position_omega_n", "position_zeta", "force_kp", "force_ki", "force_kd"];

impl Gains {
    /// Checks that every gain is finite, ω_n > 0 and the rest ≥ 0; returns the
    /// offending key and reason.
    pub fn validate(&self) -> Result<(), (&'static str, &'static str)> {
        if self.name.trim().is_empty() {
            return Err(("name", "must not be empty"));
        }
        let values = [self.position_omega_n, self.position_zeta, self.force_kp, self.force_ki, self.force_kd];
        for (key, v) in GAIN_KEYS.iter().zip(values) {
            if !v.is_finite() {
                return Err((key, "must be a finite number"));
            }
            if v < 0.0 {
                return Err((key, "must be >= 0"));
            }
        }
        if self.position_omega_n == 0.0 {
            return Err(("position_omega_n", "must be > 0"));
        }
        Ok(())
    }
}

/// Gains in the form the control law uses, per lane.
#[derive(Clone, Copy, Debug)]
pub struct LawGains<T> {
    /// `K_p = ω_n²` (1/s²).
    pub kp: T,
    /// `K_d = 2 ζ ω_n` (1/s).
    pub kd: T,
    /// `K_fp`.
    pub fkp: T,
    /// `K_fi`.
    pub fki: T,
    /// `K_fd`.
    pub fkd: T,
}

impl LawGains<f64> {
    /// From a gain set.
    pub fn from_gains(g: &Gains) -> Self {
        LawGains {
            kp: g.position_omega_n * g.position_omega_n,
            kd: 2.0 * g.position_zeta * g.position_omega_n,
            fkp: g.force_kp,
            fki: g.force_ki,
            fkd: g.force_kd,
        }
    }
}

/// Joint reference at one control sample.
#[derive(Clone, Copy, Debug, Default)]
pub struct JointRef {
    /// `q_ref`.
    pub q: Vec3<f64>,
    /// `q̇_ref`.
    pub qd: Vec3<f64>,
    /// `q̈_ref`.
    pub qdd: Vec3<f64>,
}

/// The model terms at one state, computed once and shared by the control law
/// and the plant's first RK4 stage.
#[derive(Clone, Copy, Debug)]
pub struct ModelTerms<T> {
    /// `D(q)`.
    pub d: Mat3<T>,
    /// `C(q, q̇)`.
    pub c: Vec3<T>,
    /// `G(q)`.
    pub g: Vec3<T>,
}

impl<T: Real> ModelTerms<T> {
    /// `D`, `C`, `G` of `body` at `pose` moving with `qd`.
    #[inline(always)]
    pub fn new(body: &Body<T>, pose: &Pose<T>, qd: &Vec3<T>) -> Self {
        ModelTerms { d: body.mass_matrix(pose), c: body.coriolis(pose, qd), g: body.gravity(pose) }
    }
}

/// Position loop: `U_pos = D(q) (q̈_ref + K_d (q̇_ref − q̇) + K_p (q_ref − q)) + C + G`.
#[inline(always)]
pub fn position_torque<T: Real>(
    m: &ModelTerms<T>,
    q: &Vec3<T>,
    qd: &Vec3<T>,
    r: &JointRef,
    g: &LawGains<T>,
) -> Vec3<T> {
    let s = T::splat;
    let v: Vec3<T> = array(|i| s(r.qdd[i]) + g.kd * (s(r.qd[i]) - qd[i]) + g.kp * (s(r.q[i]) - q[i]));
    let dv = mat_vec(&m.d, &v);
    [dv[0] + m.c[0] + m.g[0], dv[1] + m.c[1] + m.g[1], dv[2] + m.c[2] + m.g[2]]
}

/// The task-space force command of the engaged force loop, after the integral
/// has been updated with this sample's error:
/// `F_u,x = −f̂_x + K_fp e_f + K_fi ∫e_f − K_fd v_x`, `F_u,y = −f̂_y`, with
/// `e_f = F_d + f̂_x`.
#[inline(always)]
pub fn force_command<T: Real>(fhat_x: T, fhat_y: T, e_f: T, integral: T, vx: T, g: &LawGains<T>) -> (T, T) {
    (-fhat_x + g.fkp * e_f + g.fki * integral - g.fkd * vx, -fhat_y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_gains_follow_the_seed_rule() {
        let g = LawGains::from_gains(&Gains::default());
        assert_eq!((g.kp, g.kd), (2500.0, 100.0));
        // K_fp = 2 ζ_f ω_f K_fd, K_fi = ω_f² K_fd with 2 ζ_f ω_f = ω_f², ω_f = 0.1.
        let (wf, kfd) = (0.1f64, 50.0);
        assert!((g.fkp - wf * wf * kfd).abs() < 1e-15 && (g.fki - wf * wf * kfd).abs() < 1e-15);
        Gains::default().validate().unwrap();
        let bad = Gains { force_ki: f64::INFINITY, ..Gains::default() };
        assert_eq!(bad.validate().unwrap_err().0, "force_ki");
    }

    #[test]
    fn position_loop_cancels_the_dynamics_on_the_reference() {
        // On the reference with zero reference acceleration, U_pos = C + G.
        let body = Body { a3: 1.0, m2: 1.0, m3: 1.0, g: 9.81, b: [0.1; 3] };
        let q = [0.3, 0.7, -0.2];
        let qd = [0.1, 0.2, -0.3];
        let pose = Pose::new(&q);
        let r = JointRef { q, qd, qdd: [0.0; 3] };
        let terms = ModelTerms::new(&body, &pose, &qd);
        let u = position_torque(&terms, &q, &qd, &r, &LawGains::from_gains(&Gains::default()));
        let c = body.coriolis(&pose, &qd);
        let g = body.gravity(&pose);
        for i in 0..3 {
            assert!((u[i] - c[i] - g[i]).abs() < 1e-12);
        }
    }
}
