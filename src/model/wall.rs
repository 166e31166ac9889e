//! The unilateral spring wall with drag, and the force sensor that reads it
//! (MODEL.md, "Wall" and "Force/torque sensor").
//!
//! The wall is the plane `x = x_w` with its normal along x. With penetration
//! `δ = x − x_w > 0` it pushes back with `f_x = −k δ` and drags with
//! `f_y = −c v_y`; it never pulls.

use super::Vec3;
use super::dynamics::dot;
use super::kinematics::Pose;
use super::real::Real;

/// Wall parameters, per lane.
#[derive(Clone, Copy, Debug)]
pub struct Wall<T> {
    /// Plane position `x_w` (m).
    pub position: T,
    /// True stiffness `k` (N/m).
    pub stiffness: T,
    /// Drag coefficient `c` (N·s/m).
    pub friction: T,
}

/// The wall's force on the end effector and the penetration it comes from.
#[derive(Clone, Copy, Debug)]
pub struct Contact<T: Real> {
    /// Penetration `δ = x − x_w` (m); contact when `δ > 0`.
    pub penetration: T,
    /// Whether the end effector is in the wall.
    pub touching: T::Mask,
    /// `f_x` (N), zero out of contact.
    pub fx: T,
    /// `f_y` (N), zero out of contact.
    pub fy: T,
}

impl<T: Real> Wall<T> {
    /// The contact force at pose `p` moving with joint rates `qd`, given the
    /// Jacobian's x and y rows `jx`, `jy`.
    #[inline(always)]
    pub fn contact(&self, p: &Pose<T>, a3: T, jy: &Vec3<T>, qd: &Vec3<T>) -> Contact<T> {
        let zero = T::splat(0.0);
        let penetration = p.x(a3) - self.position;
        let touching = penetration.gt(zero);
        let vy = dot(jy, qd);
        Contact {
            penetration,
            touching,
            fx: T::select(touching, -(self.stiffness * penetration), zero),
            fy: T::select(touching, -(self.friction * vy), zero),
        }
    }
}

/// The force sensor's parameters, for one run or one run per lane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensor<T = f64> {
    /// Stiffness noise σ_k (N/m) per sample.
    pub sigma_k: T,
    /// Additive force noise σ_f (N) per sample.
    pub sigma_f: T,
    /// Bias `b_f` (N), read in and out of contact (an untared sensor).
    pub bias: T,
}

impl<T: Real> Sensor<T> {
    /// One raw reading of the normal force (MODEL.md, "What the controller
    /// does not know", step 1):
    /// `f̂_x = −(k + σ_k z_k) δ [δ > 0] + σ_f z_f + b_f`.
    ///
    /// `z_k`, `z_f` are the two standard normals drawn for this control
    /// sample. With `b_f = 0` the reading is bit for bit the unbiased one.
    #[inline(always)]
    pub fn normal_force(&self, stiffness: T, penetration: T, z_k: T, z_f: T) -> T {
        let zero = T::splat(0.0);
        let spring = T::select(penetration.gt(zero), -((stiffness + self.sigma_k * z_k) * penetration), zero);
        spring + self.sigma_f * z_f + self.bias
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wall_only_pushes() {
        let wall = Wall { position: 0.6, stiffness: 50_000.0, friction: 1.0 };
        // θ1 = π/2, d2 = 0.61, θ3 = −π/2: end effector at x = 0.61 + 0 (a3 c13 = a3 cos 0).
        let q = [std::f64::consts::FRAC_PI_2, 0.61, -std::f64::consts::FRAC_PI_2];
        let p = Pose::new(&q);
        let a3 = 0.0;
        let jy = p.jacobian_y(a3);
        let c = wall.contact(&p, a3, &jy, &[0.0, 0.0, 0.0]);
        assert!((c.penetration - 0.01).abs() < 1e-12);
        assert!((c.fx + 500.0).abs() < 1e-9);
        let away = Wall { position: 0.7, ..wall };
        let c = away.contact(&p, a3, &jy, &[1.0, 1.0, 1.0]);
        assert!(!c.touching && c.fx == 0.0 && c.fy == 0.0);
    }

    #[test]
    fn drag_opposes_sliding() {
        let wall = Wall { position: 0.0, stiffness: 1.0, friction: 2.0 };
        let q = [std::f64::consts::FRAC_PI_2, 0.5, 0.0];
        let p = Pose::new(&q);
        let jy = p.jacobian_y(1.0);
        let qd = [0.0, 0.0, 0.3];
        let vy = jy[2] * 0.3;
        let c = wall.contact(&p, 1.0, &jy, &qd);
        assert!(c.touching);
        assert!((c.fy + 2.0 * vy).abs() < 1e-15);
    }

    #[test]
    fn sensor_adds_stiffness_and_force_noise() {
        let quiet = Sensor { sigma_k: 100.0, sigma_f: 0.0, bias: 0.0 };
        assert_eq!(quiet.normal_force(1000.0, 0.01, 1.0, 5.0), -11.0);
        let noisy = Sensor { sigma_k: 100.0, sigma_f: 0.5, bias: 0.0 };
        assert_eq!(noisy.normal_force(1000.0, -0.01, 1.0, 2.0), 1.0);
    }

    #[test]
    fn an_untared_sensor_reads_its_bias_in_free_air() {
        let biased = Sensor { sigma_k: 0.0, sigma_f: 0.0, bias: 0.3 };
        assert_eq!(biased.normal_force(1000.0, -0.01, 0.7, -1.2), 0.3);
        assert_eq!(biased.normal_force(1000.0, 0.01, 0.7, -1.2), -10.0 + 0.3);
        // A zero bias changes no bit of any reading.
        let plain = Sensor { sigma_k: 300.0, sigma_f: 0.05, bias: 0.0 };
        for (pen, zk, zf) in [(0.001, 0.3, -0.2), (-0.02, 1.0, 0.0), (0.0, -1.0, -0.0)] {
            let spring = if pen > 0.0 { -((1000.0 + 300.0 * zk) * pen) } else { 0.0 };
            assert_eq!(plain.normal_force(1000.0, pen, zk, zf).to_bits(), (spring + 0.05 * zf).to_bits());
        }
    }
}
