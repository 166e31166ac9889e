//! The task reference, and the guarded approach that looks for the wall
//! (MODEL.md, "Reference trajectory" and "A reference that looks for the
//! wall").
//!
//! The seed's reference `x_e(t)` is the same for every run of a batch (runs
//! share a batch only when their reference parameters are equal), so it is
//! computed once, in `f64`, and tabulated in joint space by
//! `sim::Reference`. A gain set with `seek_speed > 0` moves the x reference
//! of its own lane once `t > seek_start`:
//!
//! ```text
//! not engaged:            x_r = x_e(t) + v_s (t − t_s)
//! engaged at t_e > t_s:   x_r = x_e(t) + v_s (t_e − t_s) + δ_ref (1 − e^(−λ (t − t_e)))
//! otherwise:              x_r = x_e(t)             (the table's bits)
//! ```
//!
//! A lane whose reference moved gets its joint reference from [`ik_near`]
//! (generic over [`Real`], so every lane computes the scalar bits); the other
//! lanes keep the table's values bit for bit, so a seeking run that engages
//! before `t_s` is the run without seeking.

use super::LaneRef;
use crate::model::dynamics::mat_vec;
use crate::model::kinematics::Pose;
use crate::model::real::{Real, array, atan2, lanes, mask};
use crate::model::{Scenario, Vec3};

/// Task-space reference `(p, v, a)` at time `t`:
/// `x = x0 + (L + δ_ref)(1 − e^(−λt))`, `y = y0 + A sin ωt`, `φ = 0`.
pub fn task_reference(s: &Scenario, t: f64) -> [Vec3<f64>; 3] {
    let reach = s.approach_distance + s.desired_force / s.model_stiffness;
    let e = (-s.approach_rate * t).exp();
    let (sn, cs) = (s.y_frequency * t).sin_cos();
    let (a, w) = (s.y_amplitude, s.y_frequency);
    [
        [s.x_start + reach * (1.0 - e), s.y_center + a * sn, 0.0],
        [reach * s.approach_rate * e, a * w * cs, 0.0],
        [-reach * s.approach_rate * s.approach_rate * e, -a * w * w * sn, 0.0],
    ]
}

/// The joints of task point `(x, y, φ = 0)` by the controller's model
/// (`a3`), on the branch of `near`: the joints of `(x_ref, y, 0)` (the
/// table's, already unwrapped). `θ1` is `near`'s plus the angle between the
/// two wrist points, so it is continuous wherever the table is. Also the
/// pose at those joints, from the wrist point itself (`sin θ1 = w_x / d2`,
/// `cos θ1 = −w_y / d2`, `θ3 = −θ1`), without a sine or cosine.
#[inline(always)]
pub fn ik_near<T: Real>(x: T, y: T, a3: T, x_ref: T, near_theta1: T) -> (Vec3<T>, Pose<T>) {
    // θ1 = atan2(w_x, −w_y) is the angle of u = (−w_y, w_x); the wrist point
    // is w = (x − a3, y) at φ = 0.
    let (wx, wrx) = (x - a3, x_ref - a3);
    let (ux, uy, rx, ry) = (-y, wx, -y, wrx);
    let turn = atan2(rx * uy - ry * ux, rx * ux + ry * uy);
    let th1 = near_theta1 + turn;
    let d2 = (wx * wx + y * y).sqrt();
    let inv = T::splat(1.0) / d2;
    let (s1, c1) = (wx * inv, -y * inv);
    let (s3, c3) = (-s1, c1);
    let pose = Pose { d2, s1, c1, s3, c3, s13: s1 * c3 + c1 * s3, c13: c1 * c3 - s1 * s3 };
    ([th1, d2, -th1], pose)
}

/// The joint reference `(q, q̇, q̈)` of task reference `(p, v, a)` by the
/// model `a3`, given its joints `q` and the pose there: `q̇ = Ĵ⁻¹ v`,
/// `q̈ = Ĵ⁻¹ (a − Ĵ̇ q̇)`.
#[inline(always)]
pub fn joint_rates<T: Real>(q: Vec3<T>, pose: &Pose<T>, v: &Vec3<T>, a: &Vec3<T>, a3: T) -> LaneRef<T> {
    let qd = pose.jacobian_solve(a3, v);
    let jdq = mat_vec(&pose.jacobian_dot(a3, &qd), &qd);
    let rhs: Vec3<T> = array(|r| a[r] - jdq[r]);
    LaneRef { q, qd, qdd: pose.jacobian_solve(a3, &rhs) }
}

/// The per-lane state of the guarded approach of a batch in which some lane
/// seeks.
#[derive(Clone, Debug)]
pub struct Approach<T: Real> {
    speed: T,
    start: T,
    /// Lanes that seek at all (`seek_speed > 0`).
    on: T::Mask,
    delta_ref: T,
    rate: T,
    /// Time of engagement per lane (0 before).
    engaged_at: T,
    /// Grid index of engagement per lane (for [`Approach::decay`]).
    engaged_n: [usize; crate::model::real::MAX_LANES],
    /// `e^(−λ m h)` for grid offsets `m` (the same λ and h in every lane).
    decay: Vec<f64>,
}

/// The x offset of the moved lanes' reference, and its rate and acceleration.
#[derive(Clone, Copy, Debug)]
pub struct Offset<T: Real> {
    /// Lanes whose reference differs from the table.
    pub moved: T::Mask,
    /// Whether any lane moved.
    pub any: bool,
    /// `x_r − x_e` (m), zero where not moved.
    pub dx: T,
    /// Its rate (m/s).
    pub dv: T,
    /// Its acceleration (m/s²).
    pub da: T,
}

impl<T: Real> Offset<T> {
    /// No lane moved.
    #[inline(always)]
    pub fn none() -> Self {
        let z = T::splat(0.0);
        Offset { moved: z.gt(z), any: false, dx: z, dv: z, da: z }
    }
}

impl<T: Real> Approach<T> {
    /// The approach of lanes `(scenario, seek_speed, seek_start)`, or `None`
    /// when no lane seeks. `grid` is the number of grid points and `step`
    /// the integrator step `h` (s).
    #[inline(always)]
    pub fn new(runs: &[(&Scenario, f64, f64)], grid: usize, step: f64) -> Option<Self> {
        if runs.iter().all(|(_, v, _)| *v <= 0.0) {
            return None;
        }
        let rate = runs[0].0.approach_rate;
        Some(Approach {
            speed: lanes(runs.iter().map(|r| r.1.max(0.0))),
            start: lanes(runs.iter().map(|r| r.2)),
            on: mask::<T>(runs.iter().map(|r| r.1 > 0.0)),
            delta_ref: lanes(runs.iter().map(|r| r.0.desired_force / r.0.model_stiffness)),
            rate: T::splat(rate),
            engaged_at: T::splat(0.0),
            engaged_n: [0; crate::model::real::MAX_LANES],
            decay: (0..=grid).map(|m| (-rate * (m as f64 * step)).exp()).collect(),
        })
    }

    /// Records that the lanes `bits` engaged at time `t`, grid index `n`.
    #[inline(always)]
    pub fn engaged(&mut self, bits: u32, t: f64, n: usize) {
        self.engaged_at =
            T::select(mask::<T>((0..T::LANES).map(|l| (bits >> l) & 1 != 0)), T::splat(t), self.engaged_at);
        for l in (0..T::LANES).filter(|l| (bits >> l) & 1 != 0) {
            self.engaged_n[l] = n;
        }
    }

    /// The offset at time `t` (grid index `n`), with the latch `engaged`.
    #[inline(always)]
    pub fn offset(&self, t: f64, n: usize, engaged: T::Mask) -> Offset<T> {
        let tt = T::splat(t);
        let waiting = self.on & !engaged & tt.gt(self.start);
        let pressing = self.on & engaged & self.engaged_at.gt(self.start);
        let moved = waiting | pressing;
        let bits = T::mask_bits(moved);
        if bits == 0 {
            return Offset::none();
        }
        let zero = T::splat(0.0);
        // e^(−λ (t − t_e)) of the pressing lanes, from the table.
        let press_bits = T::mask_bits(pressing);
        let e = if press_bits == 0 {
            zero
        } else {
            lanes((0..T::LANES).map(|l| {
                if (press_bits >> l) & 1 != 0 { self.decay[n.saturating_sub(self.engaged_n[l])] } else { 0.0 }
            }))
        };
        let (v, d, lam) = (self.speed, self.delta_ref, self.rate);
        let creep = v * (tt - self.start);
        let pressed = v * (self.engaged_at - self.start) + d * (T::splat(1.0) - e);
        let dx = T::select(waiting, creep, T::select(pressing, pressed, zero));
        let dv = T::select(waiting, v, T::select(pressing, d * lam * e, zero));
        let da = T::select(pressing, -(d * lam * lam * e), zero);
        Offset { moved, any: true, dx, dv, da }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::ik;
    use crate::model::real::F64x4;

    #[test]
    fn ik_near_is_the_inverse_kinematics_on_the_tables_branch() {
        let a3 = 0.97;
        for (x, y, d) in [(0.6, 0.6, 0.002), (0.55, 0.25, -0.03), (0.62, 0.99, 0.0), (0.2, 0.4, 0.1)] {
            let r = ik(&[x, y, 0.0], a3);
            let near = r[0] + std::f64::consts::TAU; // another branch, kept
            let (q, pose) = ik_near(x + d, y, a3, x, near);
            let exact = Pose::new(&q);
            for (a, b) in [(pose.s1, exact.s1), (pose.c1, exact.c1), (pose.s13, exact.s13), (pose.c13, exact.c13)] {
                assert!((a - b).abs() < 1e-15, "{a} vs {b}");
            }
            let want = ik(&[x + d, y, 0.0], a3);
            assert!((q[0] - std::f64::consts::TAU - want[0]).abs() < 1e-14, "{q:?} {want:?}");
            assert!((q[1] - want[1]).abs() < 1e-14 && (q[2] + q[0]).abs() == 0.0);
            if d == 0.0 {
                assert_eq!(q[0], near);
            }
            let (l, _) =
                ik_near(F64x4::splat(x + d), F64x4::splat(y), F64x4::splat(a3), F64x4::splat(x), F64x4::splat(near));
            for i in 0..3 {
                assert_eq!(l[i].lane(2).to_bits(), q[i].to_bits());
            }
        }
    }

    #[test]
    fn the_offset_creeps_then_presses_delta_ref_past_contact() {
        let s = Scenario::default();
        let (v, ts, h) = (0.005, 1.0, 0.0005);
        let mut a = Approach::<f64>::new(&[(&s, v, ts)], 40_000, h).unwrap();
        assert!(!a.offset(0.9, 1800, false).any);
        assert!(!a.offset(1.0, 2000, false).any, "at t_s exactly the table holds");
        let o = a.offset(1.2, 2400, false);
        assert!((o.dx - v * 0.2).abs() < 1e-15 && o.dv == v && o.da == 0.0);
        a.engaged(1, 1.3, 2600);
        let o = a.offset(1.3, 2600, true);
        assert!((o.dx - v * 0.3).abs() < 1e-15, "continuous at t_e: {}", o.dx);
        let d = s.desired_force / s.model_stiffness;
        let o = a.offset(9.0, 18_000, true);
        assert!((o.dx - (v * 0.3 + d)).abs() < 1e-12 && o.dv.abs() < 1e-20);
        // Engaged before t_s: nothing ever changes.
        let mut early = Approach::<f64>::new(&[(&s, v, ts)], 40_000, h).unwrap();
        early.engaged(1, 0.57, 1140);
        assert!(!early.offset(5.0, 10_000, true).any);
        assert!(Approach::<f64>::new(&[(&s, 0.0, ts)], 10, h).is_none());
    }
}
