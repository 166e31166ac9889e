//! Planar kinematics of the RPR arm (MODEL.md, "Kinematics").
//!
//! Joints `q = (θ1, d2, θ3)`; task coordinates `p = (x, y, φ)` with
//! `φ = θ1 + θ3`. The Jacobian is the 3×3 planar one (rows x, y, φ; columns
//! θ1, d2, θ3), singular only at `d2 = 0`, where `det J = −d2`.

use super::real::{Real, sin_cos};
use super::{Mat3, Vec3};

/// A joint configuration with its sines and cosines, computed once per state
/// (`sin/cos(θ1+θ3)` from the angle-sum identities).
#[derive(Clone, Copy, Debug)]
pub struct Pose<T> {
    /// Prismatic extension `d2` (m).
    pub d2: T,
    /// `sin θ1`.
    pub s1: T,
    /// `cos θ1`.
    pub c1: T,
    /// `sin θ3`.
    pub s3: T,
    /// `cos θ3`.
    pub c3: T,
    /// `sin(θ1+θ3)`.
    pub s13: T,
    /// `cos(θ1+θ3)`.
    pub c13: T,
}

impl<T: Real> Pose<T> {
    /// The pose of joint vector `q = (θ1 [rad], d2 [m], θ3 [rad])`.
    #[inline(always)]
    pub fn new(q: &Vec3<T>) -> Self {
        let (s1, c1) = sin_cos(q[0]);
        let (s3, c3) = sin_cos(q[2]);
        Pose { d2: q[1], s1, c1, s3, c3, s13: s1 * c3 + c1 * s3, c13: c1 * c3 - s1 * s3 }
    }

    /// End-effector x (m), the only coordinate the wall needs.
    #[inline(always)]
    pub fn x(&self, a3: T) -> T {
        a3 * self.c13 + self.d2 * self.s1
    }

    /// Forward kinematics: `(x [m], y [m], φ [rad])`; `φ = θ1 + θ3` is passed in
    /// because the pose keeps only its sine and cosine.
    #[inline(always)]
    pub fn fk(&self, a3: T, phi: T) -> Vec3<T> {
        [self.x(a3), a3 * self.s13 - self.d2 * self.c1, phi]
    }

    /// Elbow (joint 3) position `(d2 s1, −d2 c1)` (m).
    #[inline(always)]
    pub fn elbow(&self) -> [T; 2] {
        [self.d2 * self.s1, -(self.d2 * self.c1)]
    }

    /// The x row of the Jacobian.
    #[inline(always)]
    pub fn jacobian_x(&self, a3: T) -> Vec3<T> {
        let a = a3 * self.s13;
        [self.d2 * self.c1 - a, self.s1, -a]
    }

    /// The y row of the Jacobian.
    #[inline(always)]
    pub fn jacobian_y(&self, a3: T) -> Vec3<T> {
        let a = a3 * self.c13;
        [a + self.d2 * self.s1, -self.c1, a]
    }

    /// The planar Jacobian `J(q)`, rows (x, y, φ), columns (θ1, d2, θ3).
    #[inline(always)]
    pub fn jacobian(&self, a3: T) -> Mat3<T> {
        let (one, zero) = (T::splat(1.0), T::splat(0.0));
        [self.jacobian_x(a3), self.jacobian_y(a3), [one, zero, one]]
    }

    /// The element-wise time derivative `J̇(q, q̇)`.
    #[inline(always)]
    pub fn jacobian_dot(&self, a3: T, qd: &Vec3<T>) -> Mat3<T> {
        let zero = T::splat(0.0);
        let w13 = qd[0] + qd[2];
        let ac = a3 * self.c13 * w13;
        let as_ = a3 * self.s13 * w13;
        [
            [-ac + qd[1] * self.c1 - self.d2 * self.s1 * qd[0], self.c1 * qd[0], -ac],
            [-as_ + qd[1] * self.s1 + self.d2 * self.c1 * qd[0], self.s1 * qd[0], -as_],
            [zero, zero, zero],
        ]
    }

    /// Solves `J(q) q̇ = v` in closed form (`det J = −d2`).
    #[inline(always)]
    pub fn jacobian_solve(&self, a3: T, v: &Vec3<T>) -> Vec3<T> {
        let r1 = v[0] + a3 * self.s13 * v[2];
        let r2 = v[1] - a3 * self.c13 * v[2];
        let w1 = (self.c1 * r1 + self.s1 * r2) / self.d2;
        let w2 = self.s1 * r1 - self.c1 * r2;
        [w1, w2, v[2] - w1]
    }
}

/// Inverse kinematics: wrist point `w = (x − a3 cos φ, y − a3 sin φ)`,
/// `θ1 = atan2(w_x, −w_y) ∈ (−π, π]`, `d2 = |w|`, `θ3 = φ − θ1`.
pub fn ik(p: &Vec3<f64>, a3: f64) -> Vec3<f64> {
    let wx = p[0] - a3 * p[2].cos();
    let wy = p[1] - a3 * p[2].sin();
    let th1 = wx.atan2(-wy);
    [th1, wx.hypot(wy), p[2] - th1]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn fk(q: Vec3<f64>, a3: f64) -> Vec3<f64> {
        Pose::new(&q).fk(a3, q[0] + q[2])
    }

    #[test]
    fn jacobian_matches_central_differences_of_fk() {
        let a3 = 0.7;
        for q in [[0.3, 0.8, -1.1], [-2.4, 0.45, 2.9], [1.0, 1.4, 0.0]] {
            let j = Pose::new(&q).jacobian(a3);
            for c in 0..3 {
                let h = 1e-6;
                let (mut qp, mut qm) = (q, q);
                qp[c] += h;
                qm[c] -= h;
                let (fp, fm) = (fk(qp, a3), fk(qm, a3));
                for r in 0..3 {
                    let fd = (fp[r] - fm[r]) / (2.0 * h);
                    assert!((fd - j[r][c]).abs() < 1e-8, "J[{r}][{c}] {} vs {fd}", j[r][c]);
                }
            }
        }
    }

    #[test]
    fn jacobian_dot_matches_the_time_derivative_along_a_motion() {
        let a3 = 1.3;
        let q0 = [0.4, 0.9, -0.6];
        let qd = [0.7, -0.3, 1.9];
        let at = |t: f64| [q0[0] + qd[0] * t, q0[1] + qd[1] * t, q0[2] + qd[2] * t];
        let jd = Pose::new(&q0).jacobian_dot(a3, &qd);
        let h = 1e-6;
        let (jp, jm) = (Pose::new(&at(h)).jacobian(a3), Pose::new(&at(-h)).jacobian(a3));
        for r in 0..3 {
            for c in 0..3 {
                let fd = (jp[r][c] - jm[r][c]) / (2.0 * h);
                assert!((fd - jd[r][c]).abs() < 1e-8, "Jdot[{r}][{c}]");
            }
        }
    }

    #[test]
    fn determinant_is_minus_d2() {
        let q = [0.9, 0.63, -2.2];
        let j = nalgebra::Matrix3::from_fn(|r, c| Pose::new(&q).jacobian(1.0)[r][c]);
        assert!((j.determinant() + 0.63).abs() < 1e-14);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// IK∘FK returns the joints (θ1 in (−π, π], d2 > 0) over the workspace.
        #[test]
        fn ik_inverts_fk(th1 in -3.1f64..3.1, d2 in 0.05f64..5.0, th3 in -6.0f64..6.0, a3 in 0.1f64..2.0) {
            let q = ik(&fk([th1, d2, th3], a3), a3);
            prop_assert!((q[0] - th1).abs() < 1e-9);
            prop_assert!((q[1] - d2).abs() < 1e-9);
            prop_assert!((q[2] - th3).abs() < 1e-9);
        }

        /// FK∘IK returns the task point for every reachable point.
        #[test]
        fn fk_inverts_ik(x in -3.0f64..3.0, y in -3.0f64..3.0, phi in -3.0f64..3.0, a3 in 0.1f64..2.0) {
            let q = ik(&[x, y, phi], a3);
            prop_assume!(q[1] > 1e-3);
            let p = fk(q, a3);
            prop_assert!((p[0] - x).abs() < 1e-9 && (p[1] - y).abs() < 1e-9 && (p[2] - phi).abs() < 1e-12);
        }

        /// The closed-form solve inverts J.
        #[test]
        fn jacobian_solve_inverts_j(th1 in -3.1f64..3.1, d2 in 0.05f64..3.0, th3 in -3.1f64..3.1,
                                    v in proptest::array::uniform3(-2.0f64..2.0)) {
            let pose = Pose::new(&[th1, d2, th3]);
            let w = pose.jacobian_solve(0.8, &v);
            let j = pose.jacobian(0.8);
            for r in 0..3 {
                let jv = j[r][0] * w[0] + j[r][1] * w[1] + j[r][2] * w[2];
                prop_assert!((jv - v[r]).abs() < 1e-9 * (1.0 + 1.0 / d2));
            }
        }
    }
}
