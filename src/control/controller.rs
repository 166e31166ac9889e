//! The controller as one stateful object per batch: its own model of the
//! arm, the gains of its design, the shared signal chain (delay, filter,
//! latch, clamp), the guarded approach, and the design's state, updated once
//! per control sample (MODEL.md, "Controller", "What the controller does not
//! know", "Controller designs" and "A reference that looks for the wall").
//!
//! Like the plant, it runs on [`Real`] lanes: a batch of runs of one design
//! shares one controller value whose lanes never interact, and each lane
//! computes the bits the scalar path computes.

use super::approach::{Approach, Offset, ik_near, joint_rates};
use super::impedance::TaskLanes;
use super::law::{BuiltIn, ControlLaw, LawInput, Reading};
use super::signal::{DelayLine, Latch, LowPass, clamp};
use super::{Gains, JointRef, LaneRef, ModelTerms, PositionGains};
use crate::model::dynamics::Body;
use crate::model::kinematics::Pose;
use crate::model::real::{Real, array, lanes};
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

/// Control sample `k` of the reference table: its index and the table's
/// joint and task references there.
#[derive(Clone, Copy, Debug)]
pub struct Sample<'a> {
    /// Sample index (`t = k T_c`).
    pub k: usize,
    /// The table's joint reference at `t`.
    pub r: &'a JointRef,
    /// The task reference `(p, v, a)` at `t`.
    pub task: &'a [Vec3<f64>; 3],
}

/// The digital controller of `T::LANES` runs sharing one law: the shell
/// every design shares around the law `L` (the three designs by default).
pub struct Controller<'l, T: Real, L: ControlLaw = BuiltIn> {
    model: Body<T>,
    model_is_plant: bool,
    position: PositionGains<T>,
    law: &'l L,
    state: L::State<T>,
    desired_force: T,
    period: f64,
    substeps: usize,
    limit: Option<Vec3<T>>,
    latch: Latch<T>,
    delay: DelayLine<T>,
    filter: LowPass<T>,
    approach: Option<Approach<T>>,
    /// Integrator step `h` (s): grid point `n` is at `n h`.
    step: f64,
    /// The joint reference of the last sample's grid point, when some lane's
    /// is its own and it is the task reference's (the joint-error metrics
    /// measure against it there).
    last: Option<(usize, Vec3<T>)>,
    /// The filtered reading `f̄_x` of the last sample (N).
    reading: T,
}

#[inline(always)]
fn gather<T: Real>(runs: &[(&Scenario, &Gains)], f: impl Fn(&Scenario, &Gains) -> f64) -> T {
    lanes(runs.iter().map(|(s, g)| f(s, g)))
}

impl<T: Real> Controller<'static, T> {
    /// The controller of each run `(scenario, gains)` by its built-in
    /// design, one per lane (see [`Controller::with_law`]).
    #[inline(always)]
    pub fn new(runs: &[(&Scenario, &Gains)]) -> Self {
        Controller::with_law(&BuiltIn, runs)
    }
}

impl<'l, T: Real, L: ControlLaw> Controller<'l, T, L> {
    /// The controller of each run `(scenario, gains)` under `law`, one per
    /// lane (`runs.len() == T::LANES`; the runs share one reference, so one
    /// `control_period` and `substeps`).
    #[inline(always)]
    pub fn with_law(law: &'l L, runs: &[(&Scenario, &Gains)]) -> Self {
        assert_eq!(runs.len(), T::LANES, "one run per lane");
        let s0 = runs[0].0;
        let period = s0.control_period;
        let substeps = s0.substeps as usize;
        let gains: Vec<&Gains> = runs.iter().map(|(_, g)| *g).collect();
        let limited = runs.iter().any(|(s, _)| s.torque_limited());
        let seek: Vec<(&Scenario, f64, f64)> = runs.iter().map(|(s, g)| (*s, g.seek_speed, g.seek_start)).collect();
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
            position: PositionGains::lanes(&gains),
            law,
            state: law.start(runs),
            desired_force: gather(runs, |s, _| s.desired_force),
            period,
            substeps,
            limit: limited.then(|| array(|i| gather(runs, |s, _| s.torque_limit[i]))),
            latch: Latch::new(&runs.iter().map(|(s, _)| (s.contact_threshold, s.engage_samples)).collect::<Vec<_>>()),
            delay: DelayLine::new(&runs.iter().map(|(s, _)| s.sensor_delay as usize).collect::<Vec<_>>()),
            filter: LowPass::new(&runs.iter().map(|(s, _)| s.force_filter_time_constant).collect::<Vec<_>>(), period),
            approach: Approach::new(&seek, s0.samples() * substeps, s0.step()),
            step: s0.step(),
            last: None,
            reading: T::splat(0.0),
        }
    }

    /// Whether the controller's model is the plant in every lane (the law
    /// then uses the plant's terms as given).
    pub fn model_is_plant(&self) -> bool {
        self.model_is_plant
    }

    /// Whether lane `l`'s force loop has latched.
    pub fn engaged(&self, l: usize) -> bool {
        T::mask_lane(self.latch.engaged(), l)
    }

    /// The controller's reading of the normal force at the last sample,
    /// `−f̄_x` (N): biased, delayed, filtered and noisy.
    #[inline(always)]
    pub fn force_reading(&self) -> T {
        -self.reading
    }

    /// The lanes whose force loop has latched, 1 or 0 per lane.
    #[inline(always)]
    pub fn engaged_lanes(&self) -> T {
        T::select(self.latch.engaged(), T::splat(1.0), T::splat(0.0))
    }

    /// The lanes whose force loop has latched, bit `l` for lane `l`.
    #[inline(always)]
    pub fn engaged_bits(&self) -> u32 {
        T::mask_bits(self.latch.engaged())
    }

    /// The lanes whose commanded reference is their own (a seeking
    /// approach that moved, or the law's displacement in the engaged lanes)
    /// and its x offset from the table's task reference, with rate and
    /// acceleration, at time `t` (grid index `n`), by the latch as it is now.
    #[inline(always)]
    fn own_reference(&self, t: f64, n: usize, displaced: Option<[T; 3]>) -> Offset<T> {
        let mut o = match &self.approach {
            Some(a) => a.offset(t, n, self.latch.engaged()),
            None => Offset::none(),
        };
        if let Some([dx, dv, da]) = displaced {
            let on = self.latch.engaged();
            o = Offset { moved: o.moved | on, any: true, dx: o.dx + dx, dv: o.dv + dv, da: o.da + da };
        }
        o
    }

    /// The joint reference the joint-error metrics are measured against at
    /// grid point `n` (MODEL.md: `IK(p_r; model_a3)`, the task reference's
    /// joints, moved only by a seeking approach, never by a law's
    /// displacement such as an admittance's compliant motion), by the latch
    /// as of the last sample; `None` when every lane's is the table's
    /// `grid_q`.
    #[inline(always)]
    pub fn joint_target(&self, n: usize, grid_q: &Vec3<f64>, grid_xy: [f64; 2]) -> Option<Vec3<T>> {
        let approach = self.approach.as_ref()?;
        if let Some((at, q)) = self.last
            && at == n
        {
            return Some(q);
        }
        let o = approach.offset(n as f64 * self.step, n, self.latch.engaged());
        if !o.any {
            return None;
        }
        let s = T::splat;
        let (q, _) = ik_near(s(grid_xy[0]) + o.dx, s(grid_xy[1]), self.model.a3, s(grid_xy[0]), s(grid_q[0]));
        Some(array(|i| T::select(o.moved, q[i], s(grid_q[i]))))
    }

    /// The torque `U` to hold over the next control period, from the state
    /// `q`, `q̇` (at `pose`), the table's reference at sample `at` and the
    /// raw sensor reading `raw = (f̂_x, f̂_y)` taken at this sample.
    ///
    /// The reading is delayed, then filtered; the latch is updated on the
    /// result (once latched, a lane stays engaged), then the law's
    /// displacement and the reference of this sample are evaluated, then the
    /// law's torque; the torques are clamped to the limits last.
    #[inline(always)]
    pub fn update(
        &mut self,
        at: &Sample,
        pose: &Pose<T>,
        q: &Vec3<T>,
        qd: &Vec3<T>,
        raw: [T; 2],
        plant: &PlantAt<'_, T>,
    ) -> Vec3<T> {
        let fbar = self.filter.push(self.delay.push(raw));
        self.reading = fbar[0];
        let latched = self.latch.update(fbar[0]);
        // The reference's own time of this sample: grid point n at n h.
        let n = at.k * self.substeps;
        let t = n as f64 * self.step;
        if latched != 0
            && let Some(a) = &mut self.approach
        {
            a.engaged(latched, t, n);
        }
        let reading = Reading {
            engaged: self.latch.engaged(),
            force: fbar,
            force_error: self.desired_force + fbar[0],
            desired_force: self.desired_force,
            period: T::splat(self.period),
        };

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
        let displaced = self.law.displace(&mut self.state, &reading);
        let o = self.own_reference(t, n, displaced);
        let joint = if self.law.joint_reference(&self.state) {
            let r = Self::joint_reference_of(self.model.a3, at, &o);
            // The metrics' reference is this one where the law moved nothing.
            self.last = (o.any && displaced.is_none()).then_some((n, r.q));
            r
        } else {
            LaneRef::splat(at.r)
        };
        let s = T::splat;
        let [p, v, a] = at.task;
        let task = TaskLanes {
            p: [s(p[0]) + o.dx, s(p[1]), s(p[2])],
            v: [s(v[0]) + o.dv, s(v[1]), s(v[2])],
            a: [s(a[0]) + o.da, s(a[1]), s(a[2])],
        };
        let input = LawInput {
            reading: &reading,
            pose,
            q,
            qd,
            terms,
            jx,
            jy,
            model_a3: self.model.a3,
            position: &self.position,
            joint: &joint,
            task: &task,
        };
        let u = self.law.torque(&mut self.state, &input);
        match &self.limit {
            None => u,
            Some(max) => clamp(u, max),
        }
    }

    /// The joint reference of every lane at sample `at`: the table's, or
    /// where a lane's reference is its own (`o.moved`), the joints of its task
    /// reference by the controller's model (`a3`).
    #[inline(always)]
    fn joint_reference_of(a3: T, at: &Sample, o: &Offset<T>) -> LaneRef<T> {
        let table = LaneRef::splat(at.r);
        if !o.any {
            return table;
        }
        let s = T::splat;
        let [p, v, a] = at.task;
        let (q, pose) = ik_near(s(p[0]) + o.dx, s(p[1]), a3, s(p[0]), s(at.r.q[0]));
        let own = joint_rates(q, &pose, &[s(v[0]) + o.dv, s(v[1]), s(v[2])], &[s(a[0]) + o.da, s(a[1]), s(a[2])], a3);
        LaneRef::select(o.moved, &own, &table)
    }
}

#[cfg(test)]
mod tests {
    use super::super::{PositionGains, position_torque};
    use super::*;
    use crate::model::dynamics::dot;
    use crate::model::real::F64x4;

    fn at(q: &Vec3<f64>, qd: &Vec3<f64>, s: &Scenario) -> (Pose<f64>, ModelTerms<f64>, Vec3<f64>, Vec3<f64>) {
        let body = Body { a3: s.a3, m2: s.m2, m3: s.m3, g: s.gravity, b: s.joint_damping };
        let pose = Pose::new(q);
        let terms = ModelTerms::new(&body, &pose, qd);
        (pose, terms, pose.jacobian_x(s.a3), pose.jacobian_y(s.a3))
    }

    const Q: Vec3<f64> = [1.2, 0.55, -1.1];
    const QD: Vec3<f64> = [0.1, -0.05, 0.2];
    const TASK: [Vec3<f64>; 3] = [[0.6, 0.6, 0.0], [0.0; 3], [0.0; 3]];

    fn reference() -> JointRef {
        JointRef { q: [1.21, 0.549, -1.11], qd: [0.09, -0.04, 0.21], qdd: [0.5, -0.2, 0.1] }
    }

    /// Runs `readings` through a controller of `s` at a fixed state.
    fn torques(s: &Scenario, readings: &[[f64; 2]]) -> Vec<Vec3<f64>> {
        let g = Gains::default();
        let mut c = Controller::<f64>::new(&[(s, &g)]);
        let (pose, terms, jx, jy) = at(&Q, &QD, s);
        let plant = PlantAt { terms: &terms, jx: &jx, jy: &jy };
        let r = reference();
        readings
            .iter()
            .enumerate()
            .map(|(k, raw)| c.update(&Sample { k, r: &r, task: &TASK }, &pose, &Q, &QD, *raw, &plant))
            .collect()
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
        let law = PositionGains::from_gains(&Gains::default());
        let u_pos = position_torque(&terms, &Q, &QD, &LaneRef::splat(&reference()), &law);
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
        let r = reference();
        let mut k = 0;
        let mut step = |f: f64| {
            c.update(&Sample { k, r: &r, task: &TASK }, &pose, &Q, &QD, [f, 0.0], &plant);
            k += 1;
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
        let want = position_torque(
            &terms,
            &Q,
            &QD,
            &LaneRef::splat(&reference()),
            &PositionGains::from_gains(&Gains::default()),
        );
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
        let r = reference();
        for (k, raw) in readings.iter().enumerate() {
            out4.push(batch.update(
                &Sample { k, r: &r, task: &TASK },
                &pose4,
                &q4,
                &qd4,
                raw.map(F64x4::splat),
                &plant4,
            ));
        }
        for (l, sc) in scen.iter().enumerate() {
            for (n, u) in torques(sc, &readings).iter().enumerate() {
                assert_eq!(u.map(f64::to_bits), out4[n].map(|x| x.lane(l).to_bits()), "lane {l}, sample {n}");
            }
        }
    }
}
