//! The controller as a stateful object: its own model of the arm, its gains,
//! and its state (engagement latch, force integral, sensor delay line and
//! filter), updated once per control sample (MODEL.md, "Controller" and "What
//! the controller does not know").
//!
//! Like the plant, it runs on [`Real`] lanes: a batch of runs shares one
//! controller value whose lanes never interact: the latch, the delay line and
//! the filter are lane values too, each lane with its own threshold, delay
//! and time constant, and each lane computes the bits the scalar path
//! computes.

use super::signal::{DelayLine, LowPass};
use super::{Gains, JointRef, LawGains, ModelTerms, force_command, position_torque};
use crate::model::dynamics::{Body, dot};
use crate::model::kinematics::Pose;
use crate::model::real::{Real, abs, array, lanes};
use crate::model::{Scenario, Vec3};

/// The plant's terms at the current state, which the controller may use in
/// place of its own when its model is the plant (they are then the same
/// bits, computed once).
#[derive(Clone, Copy, Debug)]
pub struct PlantAt<'a, T> {
    /// The plant's `D`, `C`, `G`.
    pub terms: &'a ModelTerms<T>,
    /// The plant's Jacobian x row.
    pub jx: &'a Vec3<T>,
    /// The plant's Jacobian y row.
    pub jy: &'a Vec3<T>,
}

/// The digital hybrid force controller of `T::LANES` runs.
#[derive(Clone, Debug)]
pub struct Controller<T: Real> {
    model: Body<T>,
    model_is_plant: bool,
    law: LawGains<T>,
    desired_force: T,
    period: f64,
    limit: Option<Vec3<T>>,
    integral: T,
    /// Engagement: `|f̂_x|` must exceed `threshold` for `engage_samples`
    /// samples in a row (`above` counts them, in `f64`, exact to 2^53).
    threshold: T,
    engage_samples: T,
    above: T,
    engaged: T::Mask,
    delay: DelayLine<T>,
    filter: LowPass<T>,
}

fn gather<T: Real>(runs: &[(&Scenario, &Gains)], f: impl Fn(&Scenario, &Gains) -> f64) -> T {
    lanes(runs.iter().map(|(s, g)| f(s, g)))
}

impl<T: Real> Controller<T> {
    /// The controller of each run `(scenario, gains)`, one per lane
    /// (`runs.len() == T::LANES`; the runs share one `control_period`).
    #[inline(always)]
    pub fn new(runs: &[(&Scenario, &Gains)]) -> Self {
        assert_eq!(runs.len(), T::LANES, "one run per lane");
        let period = runs[0].0.control_period;
        let law_of = |g: &Gains| LawGains::from_gains(g);
        let limited = runs.iter().any(|(s, _)| s.torque_limited());
        Controller {
            model: Body {
                a3: gather(runs, |s, _| s.model_a3),
                m2: gather(runs, |s, _| s.model_m2),
                m3: gather(runs, |s, _| s.model_m3),
                g: gather(runs, |s, _| s.gravity),
                // The controller does not compensate joint friction.
                b: [T::splat(0.0); 3],
            },
            model_is_plant: runs.iter().all(|(s, _)| s.model_is_plant()),
            law: LawGains {
                kp: gather(runs, |_, g| law_of(g).kp),
                kd: gather(runs, |_, g| law_of(g).kd),
                fkp: gather(runs, |_, g| law_of(g).fkp),
                fki: gather(runs, |_, g| law_of(g).fki),
                fkd: gather(runs, |_, g| law_of(g).fkd),
            },
            desired_force: gather(runs, |s, _| s.desired_force),
            period,
            limit: limited.then(|| array(|i| gather(runs, |s, _| s.torque_limit[i]))),
            integral: T::splat(0.0),
            threshold: gather(runs, |s, _| s.contact_threshold),
            engage_samples: gather(runs, |s, _| f64::from(s.engage_samples)),
            above: T::splat(0.0),
            engaged: T::splat(0.0).gt(T::splat(0.0)),
            delay: DelayLine::new(&runs.iter().map(|(s, _)| s.sensor_delay as usize).collect::<Vec<_>>()),
            filter: LowPass::new(&runs.iter().map(|(s, _)| s.force_filter_time_constant).collect::<Vec<_>>(), period),
        }
    }

    /// Whether the controller's model is the plant in every lane (the law
    /// then uses the plant's terms as given).
    pub fn model_is_plant(&self) -> bool {
        self.model_is_plant
    }

    /// Whether lane `l`'s force loop has latched.
    pub fn engaged(&self, l: usize) -> bool {
        T::mask_lane(self.engaged, l)
    }

    /// The lanes whose force loop has latched, bit `l` for lane `l`.
    #[inline(always)]
    pub fn engaged_bits(&self) -> u32 {
        T::mask_bits(self.engaged)
    }

    /// The torque `U` to hold over the next control period, from the state
    /// `q`, `q̇` (at `pose`), the joint reference `r` and the raw sensor
    /// reading `raw = (f̂_x, f̂_y)` taken at this sample.
    ///
    /// The reading is delayed, then filtered; the engagement test and the
    /// force law use the result. Once latched, a lane stays engaged. The
    /// force integral is updated before `F_u` is formed; the torques are
    /// clamped to the limits last.
    #[inline(always)]
    pub fn update(
        &mut self,
        pose: &Pose<T>,
        q: &Vec3<T>,
        qd: &Vec3<T>,
        r: &JointRef,
        raw: [T; 2],
        plant: &PlantAt<'_, T>,
    ) -> Vec3<T> {
        let [fhat_x, fhat_y] = self.filter.push(self.delay.push(raw));
        let zero = T::splat(0.0);
        let waiting = !self.engaged;
        let above = T::select(abs(fhat_x).gt(self.threshold), self.above + T::splat(1.0), zero);
        self.above = T::select(waiting, above, self.above);
        self.engaged = self.engaged | (waiting & self.above.ge(self.engage_samples));
        let on = self.engaged;
        let e_f = self.desired_force + fhat_x;
        self.integral = T::select(on, self.integral + e_f * T::splat(self.period), self.integral);

        let own;
        let (terms, jx, jy) = if self.model_is_plant {
            (plant.terms, plant.jx, plant.jy)
        } else {
            own = (
                ModelTerms::new(&self.model, pose, qd),
                pose.jacobian_x(self.model.a3),
                pose.jacobian_y(self.model.a3),
            );
            (&own.0, &own.1, &own.2)
        };
        let vx = dot(jx, qd);
        let (fux, fuy) = force_command(fhat_x, fhat_y, e_f, self.integral, vx, &self.law);
        let (fux, fuy) = (T::select(on, fux, zero), T::select(on, fuy, zero));
        let u_pos = position_torque(terms, q, qd, r, &self.law);
        let u: Vec3<T> = array(|i| u_pos[i] + jx[i] * fux + jy[i] * fuy);
        match &self.limit {
            None => u,
            Some(max) => array(|i| {
                let (hi, lo) = (max[i], -max[i]);
                T::select(u[i].gt(hi), hi, T::select(u[i].lt(lo), lo, u[i]))
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::real::F64x4;

    fn at(q: &Vec3<f64>, qd: &Vec3<f64>, s: &Scenario) -> (Pose<f64>, ModelTerms<f64>, Vec3<f64>, Vec3<f64>) {
        let body = Body { a3: s.a3, m2: s.m2, m3: s.m3, g: s.gravity, b: s.joint_damping };
        let pose = Pose::new(q);
        let terms = ModelTerms::new(&body, &pose, qd);
        (pose, terms, pose.jacobian_x(s.a3), pose.jacobian_y(s.a3))
    }

    const Q: Vec3<f64> = [1.2, 0.55, -1.1];
    const QD: Vec3<f64> = [0.1, -0.05, 0.2];

    fn reference() -> JointRef {
        JointRef { q: [1.21, 0.549, -1.11], qd: [0.09, -0.04, 0.21], qdd: [0.5, -0.2, 0.1] }
    }

    /// Runs `readings` through a controller of `s` at a fixed state.
    fn torques(s: &Scenario, readings: &[[f64; 2]]) -> Vec<Vec3<f64>> {
        let g = Gains::default();
        let mut c = Controller::<f64>::new(&[(s, &g)]);
        let (pose, terms, jx, jy) = at(&Q, &QD, s);
        let plant = PlantAt { terms: &terms, jx: &jx, jy: &jy };
        readings.iter().map(|raw| c.update(&pose, &Q, &QD, &reference(), *raw, &plant)).collect()
    }

    #[test]
    fn one_sample_of_delay_is_the_previous_reading_fed_by_hand() {
        let readings: Vec<[f64; 2]> =
            (0..40).map(|n| [-(n as f64) * 1.7 + 0.3 * (n % 3) as f64, 0.01 * n as f64]).collect();
        let delayed = torques(&Scenario { sensor_delay: 1, ..Scenario::default() }, &readings);
        let mut by_hand = vec![[0.0, 0.0]];
        by_hand.extend_from_slice(&readings[..readings.len() - 1]);
        let plain = torques(&Scenario::default(), &by_hand);
        for (a, b) in delayed.iter().zip(&plain) {
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
        }
        // And it is not the undelayed answer.
        assert_ne!(delayed, torques(&Scenario::default(), &readings));
    }

    #[test]
    fn the_force_law_by_hand() {
        // Engaged at the first sample (|−10| > 0.5): ∫e_f = (40 − 10) T_c, then
        // F_u = (10 + K_fp e_f + K_fi ∫e_f − K_fd v_x, −f̂_y), U = U_pos + Jᵀ F_u.
        let s = Scenario::default();
        let u = torques(&s, &[[-10.0, 0.25]])[0];
        let (pose, terms, jx, jy) = at(&Q, &QD, &s);
        let law = LawGains::from_gains(&Gains::default());
        let u_pos = position_torque(&terms, &Q, &QD, &reference(), &law);
        let vx = dot(&jx, &QD);
        let e = 30.0;
        let fux = 10.0 + 0.5 * e + 0.5 * e * 0.001 - 50.0 * vx;
        for i in 0..3 {
            let want = u_pos[i] + jx[i] * fux + jy[i] * -0.25;
            assert!((u[i] - want).abs() < 1e-12, "joint {i}: {} vs {want}", u[i]);
        }
        let _ = pose;
    }

    #[test]
    fn the_latch_needs_n_engage_samples_and_holds() {
        let s = Scenario { engage_samples: 2, ..Scenario::default() };
        let g = Gains::default();
        let mut c = Controller::<f64>::new(&[(&s, &g)]);
        let (pose, terms, jx, jy) = at(&Q, &QD, &s);
        let plant = PlantAt { terms: &terms, jx: &jx, jy: &jy };
        let mut step = |f: f64| {
            c.update(&pose, &Q, &QD, &reference(), [f, 0.0], &plant);
            c.engaged(0)
        };
        assert_eq!([step(-1.0), step(0.0), step(-1.0), step(-1.0), step(0.0)], [false, false, false, true, true]);
    }

    #[test]
    fn a_torque_limit_clamps_and_a_loose_one_changes_no_bit() {
        let readings = [[-10.0, 0.3], [-30.0, 0.1], [-42.0, 0.0]];
        let free = torques(&Scenario::default(), &readings);
        let need = free.iter().fold([0.0f64; 3], |m, u| std::array::from_fn(|i| m[i].max(u[i].abs())));
        let loose = torques(&Scenario { torque_limit: need.map(|x| x * 1.01), ..Scenario::default() }, &readings);
        assert_eq!(free, loose);
        let tight_limit = need.map(|x| x * 0.5);
        let tight = torques(&Scenario { torque_limit: tight_limit, ..Scenario::default() }, &readings);
        for (t, f) in tight.iter().zip(&free) {
            for i in 0..3 {
                assert_eq!(t[i], f[i].clamp(-tight_limit[i], tight_limit[i]));
            }
        }
        assert!(tight.iter().zip(&free).any(|(t, f)| t != f));
    }

    #[test]
    fn its_own_model_is_used_when_it_differs_from_the_plant() {
        // The controller given the plant's terms but a heavier model m̂3
        // forms the law from D̂, Ĉ, Ĝ, not from the plant's.
        let s = Scenario { model_m3: 1.5, ..Scenario::default() };
        let u = torques(&s, &[[0.0, 0.0]])[0];
        let model = Scenario { m3: 1.5, ..Scenario::default() };
        let (_, terms, _, _) = at(&Q, &QD, &model);
        let want = position_torque(&terms, &Q, &QD, &reference(), &LawGains::from_gains(&Gains::default()));
        assert_eq!(u, want);
        let plant = torques(&Scenario::default(), &[[0.0, 0.0]])[0];
        assert_ne!(u, plant);
    }

    #[test]
    fn lanes_equal_the_scalar_controller() {
        let g = Gains::default();
        let scen = [
            Scenario { model_m3: 1.3, sensor_delay: 2, ..Scenario::default() },
            Scenario { force_filter_time_constant: 0.01, torque_limit: [20.0, 30.0, 5.0], ..Scenario::default() },
            Scenario { model_a3: 1.005, ..Scenario::default() },
            Scenario::default(),
        ];
        let runs: Vec<(&Scenario, &Gains)> = scen.iter().map(|s| (s, &g)).collect();
        let mut batch = Controller::<F64x4>::new(&runs);
        let s = Scenario::default();
        let (_, terms, jx, jy) = at(&Q, &QD, &s);
        let lanes = |v: &Vec3<f64>| v.map(F64x4::splat);
        let terms4 = ModelTerms { d: terms.d.map(|row| row.map(F64x4::splat)), c: lanes(&terms.c), g: lanes(&terms.g) };
        let (q4, qd4, jx4, jy4) = (lanes(&Q), lanes(&QD), lanes(&jx), lanes(&jy));
        let pose4 = Pose::new(&q4);
        let plant4 = PlantAt { terms: &terms4, jx: &jx4, jy: &jy4 };
        let readings: Vec<[f64; 2]> = (0..30).map(|n| [-1.5 * n as f64, 0.02 * n as f64]).collect();
        let mut out4 = Vec::new();
        for r in &readings {
            out4.push(batch.update(&pose4, &q4, &qd4, &reference(), r.map(F64x4::splat), &plant4));
        }
        for (l, sc) in scen.iter().enumerate() {
            for (n, u) in torques(sc, &readings).iter().enumerate() {
                assert_eq!(u.map(f64::to_bits), out4[n].map(|x| x.lane(l).to_bits()), "lane {l}, sample {n}");
            }
        }
    }
}
