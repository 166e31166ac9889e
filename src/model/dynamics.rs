//! Rigid-body dynamics of the RPR arm (MODEL.md, "Dynamics", re-derived by
//! Lagrange's equations for point masses `m2` at the elbow and `m3` at the end
//! effector):
//!
//! `D(q) q̈ + C(q, q̇) + G(q) = U + B(q̇) + J(q)ᵀ F`.
//!
//! The seed report's printed `D` holds only for `a3 = 1 m` and its `C1`, `C3`
//! are wrong; the forms here conserve `½ q̇ᵀ D q̇ + V` (tested).

use super::kinematics::Pose;
use super::real::Real;
use super::{Mat3, Vec3};

/// Mass and geometry of the arm, per lane.
#[derive(Clone, Copy, Debug)]
pub struct Body<T> {
    /// Link length from the elbow to the end effector (m).
    pub a3: T,
    /// Point mass at the elbow (kg).
    pub m2: T,
    /// Point mass at the end effector (kg).
    pub m3: T,
    /// Gravitational acceleration along −y (m/s²).
    pub g: T,
    /// Viscous joint damping `(b1 [N·m·s/rad], b2 [N·s/m], b3 [N·m·s/rad])`.
    pub b: Vec3<T>,
}

impl<T: Real> Body<T> {
    /// Inertia matrix `D(q)` (symmetric positive definite for `d2 > 0`).
    #[inline(always)]
    pub fn mass_matrix(&self, p: &Pose<T>) -> Mat3<T> {
        let (a3, m3) = (self.a3, self.m3);
        let m = self.m2 + m3;
        let m3a3 = m3 * a3;
        let m3a3a3 = m3a3 * a3;
        let cross = m3a3 * p.d2 * p.s3;
        let d11 = m * p.d2 * p.d2 + m3a3a3 - T::splat(2.0) * cross;
        let d12 = -(m3a3 * p.c3);
        let d13 = m3a3a3 - cross;
        [[d11, d12, d13], [d12, m, d12], [d13, d12, m3a3a3]]
    }

    /// Coriolis and centripetal vector `C(q, q̇)`.
    #[inline(always)]
    pub fn coriolis(&self, p: &Pose<T>, qd: &Vec3<T>) -> Vec3<T> {
        let two = T::splat(2.0);
        let m = self.m2 + self.m3;
        let m3a3 = self.m3 * self.a3;
        let (w1, v2, w3) = (qd[0], qd[1], qd[2]);
        let c1 = two * m * p.d2 * v2 * w1 - two * m3a3 * p.s3 * v2 * w1 - m3a3 * p.d2 * p.c3 * w3 * (two * w1 + w3);
        let w13 = w1 + w3;
        let c2 = m3a3 * p.s3 * w13 * w13 - m * p.d2 * w1 * w1;
        let c3 = m3a3 * w1 * (p.d2 * p.c3 * w1 - two * p.s3 * v2);
        [c1, c2, c3]
    }

    /// Gravity vector `G(q)`.
    #[inline(always)]
    pub fn gravity(&self, p: &Pose<T>) -> Vec3<T> {
        let m = self.m2 + self.m3;
        let g3 = self.g * self.m3 * self.a3 * p.c13;
        [self.g * m * p.d2 * p.s1 + g3, -(self.g * m * p.c1), g3]
    }

    /// Joint friction `B(q̇) = −(b1 θ̇1, b2 ḋ2, b3 θ̇3)`.
    #[inline(always)]
    pub fn damping(&self, qd: &Vec3<T>) -> Vec3<T> {
        [-(self.b[0] * qd[0]), -(self.b[1] * qd[1]), -(self.b[2] * qd[2])]
    }

    /// Mechanical energy `½ q̇ᵀ D q̇ + g (m2 y_elbow + m3 y_ee)` (J).
    pub fn energy(&self, p: &Pose<T>, qd: &Vec3<T>) -> T {
        let d = self.mass_matrix(p);
        let dq = mat_vec(&d, qd);
        let kinetic = T::splat(0.5) * (qd[0] * dq[0] + qd[1] * dq[1] + qd[2] * dq[2]);
        let y_elbow = -(p.d2 * p.c1);
        let y_ee = self.a3 * p.s13 + y_elbow;
        kinetic + self.g * (self.m2 * y_elbow + self.m3 * y_ee)
    }
}

/// `a · b`.
#[inline(always)]
pub fn dot<T: Real>(a: &Vec3<T>, b: &Vec3<T>) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `M v`.
#[inline(always)]
pub fn mat_vec<T: Real>(m: &Mat3<T>, v: &Vec3<T>) -> Vec3<T> {
    [dot(&m[0], v), dot(&m[1], v), dot(&m[2], v)]
}

/// Solves `D x = b` for a symmetric 3×3 `D` by its adjugate (closed form,
/// one division; `D` is well conditioned away from `d2 = 0`).
#[inline(always)]
pub fn solve_symmetric<T: Real>(d: &Mat3<T>, b: &Vec3<T>) -> Vec3<T> {
    let (d11, d12, d13, d22, d23, d33) = (d[0][0], d[0][1], d[0][2], d[1][1], d[1][2], d[2][2]);
    let a11 = d22 * d33 - d23 * d23;
    let a12 = d13 * d23 - d12 * d33;
    let a13 = d12 * d23 - d13 * d22;
    let a22 = d11 * d33 - d13 * d13;
    let a23 = d12 * d13 - d11 * d23;
    let a33 = d11 * d22 - d12 * d12;
    let inv_det = T::splat(1.0) / (d11 * a11 + d12 * a12 + d13 * a13);
    [
        (a11 * b[0] + a12 * b[1] + a13 * b[2]) * inv_det,
        (a12 * b[0] + a22 * b[1] + a23 * b[2]) * inv_det,
        (a13 * b[0] + a23 * b[1] + a33 * b[2]) * inv_det,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    fn body(a3: f64, m2: f64, m3: f64) -> Body<f64> {
        Body { a3, m2, m3, g: 9.81, b: [0.1; 3] }
    }

    fn to_na(m: &Mat3<f64>) -> Matrix3<f64> {
        Matrix3::from_fn(|r, c| m[r][c])
    }

    /// Christoffel symbols of the first kind from central differences of D:
    /// `C_i = Σ_jk ½ (∂D_ij/∂q_k + ∂D_ik/∂q_j − ∂D_jk/∂q_i) q̇_j q̇_k`.
    fn christoffel(b: &Body<f64>, q: Vec3<f64>, qd: Vec3<f64>) -> Vec3<f64> {
        let h = 1e-6;
        let dd: Vec<Matrix3<f64>> = (0..3)
            .map(|k| {
                let (mut qp, mut qm) = (q, q);
                qp[k] += h;
                qm[k] -= h;
                (to_na(&b.mass_matrix(&Pose::new(&qp))) - to_na(&b.mass_matrix(&Pose::new(&qm)))) / (2.0 * h)
            })
            .collect();
        let mut c = [0.0; 3];
        for (i, ci) in c.iter_mut().enumerate() {
            for j in 0..3 {
                for k in 0..3 {
                    *ci += 0.5 * (dd[k][(i, j)] + dd[j][(i, k)] - dd[i][(j, k)]) * qd[j] * qd[k];
                }
            }
        }
        c
    }

    #[test]
    fn mass_matrix_is_symmetric_positive_definite() {
        for (a3, m2, m3) in [(1.0, 1.0, 1.0), (0.7, 1.3, 0.8), (2.0, 0.1, 5.0)] {
            let b = body(a3, m2, m3);
            for i in 0..500 {
                let t = i as f64;
                let q = [(t * 0.37).sin() * 3.1, 0.05 + 2.0 * (1.0 + (t * 0.71).cos()), (t * 1.13).sin() * 3.1];
                let d = to_na(&b.mass_matrix(&Pose::new(&q)));
                assert_eq!(d, d.transpose());
                let eig = d.symmetric_eigenvalues();
                assert!(eig.min() > 0.0, "D not PD at {q:?}: {eig}");
                assert!(d.cholesky().is_some());
            }
        }
    }

    #[test]
    fn coriolis_equals_the_christoffel_form_of_d() {
        for (a3, m2, m3) in [(1.0, 1.0, 1.0), (0.7, 1.3, 0.8)] {
            let b = body(a3, m2, m3);
            for q in [[0.3, 0.8, -1.1], [-2.4, 0.45, 2.9], [1.0, 1.4, 0.2]] {
                for qd in [[0.7, -0.3, 1.9], [-1.5, 0.8, 0.1]] {
                    let c = b.coriolis(&Pose::new(&q), &qd);
                    let cc = christoffel(&b, q, qd);
                    for i in 0..3 {
                        assert!((c[i] - cc[i]).abs() < 1e-7, "C{i}: {} vs {}", c[i], cc[i]);
                    }
                }
            }
        }
    }

    #[test]
    fn gravity_is_the_gradient_of_the_potential() {
        let b = body(0.7, 1.3, 0.8);
        let v = |q: Vec3<f64>| b.energy(&Pose::new(&q), &[0.0; 3]);
        let q = [0.4, 0.9, -2.0];
        let g = b.gravity(&Pose::new(&q));
        for k in 0..3 {
            let h = 1e-6;
            let (mut qp, mut qm) = (q, q);
            qp[k] += h;
            qm[k] -= h;
            assert!(((v(qp) - v(qm)) / (2.0 * h) - g[k]).abs() < 1e-7);
        }
    }

    #[test]
    fn closed_form_solve_matches_lu() {
        let b = body(0.7, 1.3, 0.8);
        let d = b.mass_matrix(&Pose::new(&[0.3, 0.6, 1.2]));
        let rhs = [1.0, -2.0, 0.5];
        let x = solve_symmetric(&d, &rhs);
        let xn = to_na(&d).lu().solve(&Vector3::from(rhs)).unwrap();
        for i in 0..3 {
            assert!((x[i] - xn[i]).abs() < 1e-12);
        }
    }
}
