//! The digital controllers (MODEL.md, "Controller" and "Controller
//! designs"), evaluated once per control period and held (ZOH).
//!
//! One interface, [`Controller`], built from the runs' scenarios and gain
//! sets and updated once per sample, returns the torque `U` and the latch.
//! It is the shell every design shares (the signal chain of [`signal`]:
//! delay line, low-pass, engagement latch, torque clamp; the guarded
//! approach of [`approach`]) around a [`ControlLaw`] ([`law`]): the three
//! designs, one file each ([`hybrid`], [`admittance`], [`impedance`]), or a
//! law of your own. The gain sets and their fields are declared once, in
//! [`gains`].
//!
//! The controller owns what it knows and remembers: its own model of the
//! arm (`model_m2`, `model_m3`, `model_a3`, which may differ from the
//! plant), its gains, its torque limits, and its state.

pub mod admittance;
pub mod approach;
mod controller;
pub mod gains;
pub mod hybrid;
pub mod impedance;
pub mod law;
pub mod signal;

pub use controller::{Controller, PlantAt, Sample};
pub use gains::{Design, GAIN_FIELDS, GainError, GainField, GainRule, Gains, Law, gain_field};
pub use law::{BuiltIn, BuiltInState, ControlLaw, LawInput, Reading};

use crate::model::dynamics::{Body, mat_vec};
use crate::model::kinematics::Pose;
use crate::model::real::{Real, array};
use crate::model::{Mat3, Vec3};

/// The position loop's gains per lane: `K_p = ω_n²`, `K_d = 2 ζ ω_n`.
#[derive(Clone, Copy, Debug)]
pub struct PositionGains<T> {
    /// `K_p = ω_n²` (1/s²).
    pub kp: T,
    /// `K_d = 2 ζ ω_n` (1/s).
    pub kd: T,
}

impl PositionGains<f64> {
    /// From a gain set (every design has `position_omega_n` and `position_zeta`).
    pub fn from_gains(g: &Gains) -> Self {
        let w = g.get("position_omega_n").expect("every design has position_omega_n");
        let z = g.get("position_zeta").expect("every design has position_zeta");
        PositionGains { kp: w * w, kd: 2.0 * z * w }
    }
}

impl<T: Real> PositionGains<T> {
    /// The position gains of each run, one per lane.
    #[inline(always)]
    pub fn lanes(runs: &[&Gains]) -> Self {
        let g: Vec<PositionGains<f64>> = runs.iter().map(|g| PositionGains::from_gains(g)).collect();
        PositionGains {
            kp: crate::model::real::lanes(g.iter().map(|g| g.kp)),
            kd: crate::model::real::lanes(g.iter().map(|g| g.kd)),
        }
    }
}

/// Joint reference at one control sample (the table's, `f64`).
#[derive(Clone, Copy, Debug, Default)]
pub struct JointRef {
    /// `q_ref`.
    pub q: Vec3<f64>,
    /// `q̇_ref`.
    pub qd: Vec3<f64>,
    /// `q̈_ref`.
    pub qdd: Vec3<f64>,
}

/// A joint reference per lane: the table's in every lane, or each lane's own
/// (a seeking approach, an admittance's compliant motion).
#[derive(Clone, Copy, Debug)]
pub struct LaneRef<T> {
    /// `q_ref`.
    pub q: Vec3<T>,
    /// `q̇_ref`.
    pub qd: Vec3<T>,
    /// `q̈_ref`.
    pub qdd: Vec3<T>,
}

impl<T: Real> LaneRef<T> {
    /// The table's reference in every lane.
    #[inline(always)]
    pub fn splat(r: &JointRef) -> Self {
        let s = T::splat;
        LaneRef { q: array(|i| s(r.q[i])), qd: array(|i| s(r.qd[i])), qdd: array(|i| s(r.qdd[i])) }
    }

    /// `a` where `m` is set, else `b`, per lane.
    #[inline(always)]
    pub fn select(m: T::Mask, a: &Self, b: &Self) -> Self {
        LaneRef {
            q: array(|i| T::select(m, a.q[i], b.q[i])),
            qd: array(|i| T::select(m, a.qd[i], b.qd[i])),
            qdd: array(|i| T::select(m, a.qdd[i], b.qdd[i])),
        }
    }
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
    r: &LaneRef<T>,
    g: &PositionGains<T>,
) -> Vec3<T> {
    // Written out, not through `array`: a closure the compiler leaves out of
    // line would be compiled without the kernel's instruction set.
    let v: Vec3<T> = [
        r.qdd[0] + g.kd * (r.qd[0] - qd[0]) + g.kp * (r.q[0] - q[0]),
        r.qdd[1] + g.kd * (r.qd[1] - qd[1]) + g.kp * (r.q[1] - q[1]),
        r.qdd[2] + g.kd * (r.qd[2] - qd[2]) + g.kp * (r.q[2] - q[2]),
    ];
    let dv = mat_vec(&m.d, &v);
    [dv[0] + m.c[0] + m.g[0], dv[1] + m.c[1] + m.g[1], dv[2] + m.c[2] + m.g[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn position_loop_cancels_the_dynamics_on_the_reference() {
        // On the reference with zero reference acceleration, U_pos = C + G.
        let body = Body { a3: 1.0, m2: 1.0, m3: 1.0, g: 9.81, b: [0.1; 3] };
        let q = [0.3, 0.7, -0.2];
        let qd = [0.1, 0.2, -0.3];
        let pose = Pose::new(&q);
        let r = LaneRef::splat(&JointRef { q, qd, qdd: [0.0; 3] });
        let terms = ModelTerms::new(&body, &pose, &qd);
        let u = position_torque(&terms, &q, &qd, &r, &PositionGains::from_gains(&Gains::default()));
        let c = body.coriolis(&pose, &qd);
        let g = body.gravity(&pose);
        for i in 0..3 {
            assert!((u[i] - c[i] - g[i]).abs() < 1e-12);
        }
        let pg = PositionGains::from_gains(&Gains::default());
        assert_eq!((pg.kp, pg.kd), (2500.0, 100.0));
    }
}
