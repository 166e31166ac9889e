//! The `impedance` design (MODEL.md, "Controller designs"): task-space
//! inverse dynamics that give the end effector the target impedance
//! `M_i ë + B_i ė + K_i e = f_n − F_d·[engaged]` along x (`e = x_r − x`) and
//! the position loop's stiffness along y and φ. Always on; the latch only
//! switches the desired-force term on. With `ẽ = p_r − p̂`, `ė = v_r − v̂`:
//!
//! ```text
//! y_x = a_r,x + (K_i ẽ_x + B_i ė_x + f̄_x + F_d·[engaged]) / M_i
//! y_y = a_r,y + K_p ẽ_y + K_d ė_y,     y_φ = a_r,φ + K_p ẽ_φ + K_d ė_φ
//! U   = D̂ Ĵ⁻¹ (y − Ĵ̇ q̇) + Ĉ + Ĝ − Ĵᵀ (f̄_x, f̄_y, 0)
//! ```
//!
//! At equilibrium `f_n = F_d + K_i (x_r − x)`: the force error grows with the
//! wall's distance from `k_model`, the price of impedance control for its
//! tolerance of contact.

use super::{Gains, ModelTerms, PositionGains};
use crate::model::Vec3;
use crate::model::dynamics::{dot, mat_vec};
use crate::model::kinematics::Pose;
use crate::model::real::{Real, array, lanes};

/// The target impedance of each lane.
#[derive(Clone, Copy, Debug)]
pub struct Impedance<T> {
    /// `M_i` (kg).
    pub mass: T,
    /// `K_i` (N/m).
    pub stiffness: T,
    /// `B_i` (N·s/m).
    pub damping: T,
}

/// The task reference of one sample, per lane.
#[derive(Clone, Copy, Debug)]
pub struct TaskLanes<T> {
    /// `p_r`.
    pub p: Vec3<T>,
    /// `v_r`.
    pub v: Vec3<T>,
    /// `a_r`.
    pub a: Vec3<T>,
}

impl<T: Real> Impedance<T> {
    /// The target impedances of `runs` (all `impedance`).
    #[inline(always)]
    pub fn new(runs: &[&Gains]) -> Self {
        let g = |k: &str| lanes::<T>(runs.iter().map(|g| g.get(k).expect("an impedance gain set")));
        Impedance { mass: g("impedance_mass"), stiffness: g("impedance_stiffness"), damping: g("impedance_damping") }
    }

    /// The torque of this sample (before the clamp): `terms` and the
    /// Jacobian rows `jx`, `jy` are the controller's model's at `pose`;
    /// `push` is `F_d` in the engaged lanes and 0 elsewhere.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn torque(
        &self,
        terms: &ModelTerms<T>,
        pose: &Pose<T>,
        a3: T,
        (jx, jy): (&Vec3<T>, &Vec3<T>),
        q: &Vec3<T>,
        qd: &Vec3<T>,
        r: &TaskLanes<T>,
        fbar: [T; 2],
        push: T,
        pg: &PositionGains<T>,
    ) -> Vec3<T> {
        let p = pose.fk(a3, q[0] + q[2]);
        let v = [dot(jx, qd), dot(jy, qd), qd[0] + qd[2]];
        let e: Vec3<T> = array(|i| r.p[i] - p[i]);
        let ed: Vec3<T> = array(|i| r.v[i] - v[i]);
        let yx = r.a[0] + (self.stiffness * e[0] + self.damping * ed[0] + fbar[0] + push) / self.mass;
        let yy = r.a[1] + pg.kp * e[1] + pg.kd * ed[1];
        let yphi = r.a[2] + pg.kp * e[2] + pg.kd * ed[2];
        let jdq = mat_vec(&pose.jacobian_dot(a3, qd), qd);
        let qdd = pose.jacobian_solve(a3, &[yx - jdq[0], yy - jdq[1], yphi - jdq[2]]);
        let dq = mat_vec(&terms.d, &qdd);
        array(|i| dq[i] + terms.c[i] + terms.g[i] - (jx[i] * fbar[0] + jy[i] * fbar[1]))
    }
}
