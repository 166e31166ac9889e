//! One run, or a batch of runs advanced in lock-step as SIMD lanes.
//!
//! The control loop is digital: at each sample `t_k = k T_c` the sensor is
//! read (two standard normals `z_k`, `z_f` drawn from the run's RNG, in or
//! out of contact, and after a lane has diverged too, so a run's noise
//! sequence never depends on its trajectory; see [`super::normal`]), the
//! [`Controller`] turns the reading into the torque `U`, which is held while
//! `substeps` RK4 steps integrate the plant. Metrics are observed at every
//! grid point `n h`.
//!
//! The loop keeps no controller state: the plant here always uses the true
//! `m2`, `m3`, `a3`; the controller holds its own model, latch, integral,
//! delay line and filter. When its model is the plant, the plant's `D`, `C`,
//! `G` at the sample are computed once and serve both the law and the first
//! RK4 stage.
//!
//! A run is diverged when a state is non-finite, `d2` leaves [0.05, 5] m, a
//! joint rate exceeds 1e3, or the penetration exceeds 5 cm; it stops there and
//! its metrics are null.
//!
//! The kernel is generic over [`Real`]: [`simulate`] runs it on `f64`,
//! [`simulate_batch`] on sixteen lanes at once (AVX-512F) or four (AVX2 and
//! the portable path; see [`super::simd`]). Lanes never interact and use the
//! same operations, so a run's result does not depend on which lane, batch,
//! thread or SIMD path it ran in.

use std::sync::{Arc, RwLock};

use rand_chacha::ChaCha8Rng;

use super::normal::standard_normal;
use super::reference::{D2_MAX, D2_MIN, Reference, ReferenceError};
use super::rk4;
use super::simd::SimdPath;
use crate::control::{BuiltIn, ControlLaw, Controller, Gains, ModelTerms, PlantAt, Sample};
use crate::metrics::{Metric, Metrics, Tracker, TrackerSettings};
use crate::model::counted::{Counted, Counts, Part};
use crate::model::dynamics::{Body, dot, solve_symmetric};
use crate::model::kinematics::Pose;
use crate::model::real::{F64x4, MAX_LANES, Real, Twice, abs, array, lanes};
use crate::model::wall::{Contact, Sensor, Wall};
use crate::model::{Scenario, Vec3};
use crate::requirement::{N_SIGNALS, Program, Recorder, RequirementSet, Robustness, Signal};

mod laws;

use laws::{Kernel, own_kernel};
pub use laws::{LawError, UnknownLaw, known_law, register_law, registered_laws};

/// Most runs per [`simulate_batch`] call: the widest path's lane count. The
/// runner groups runs by this on every path, so the grouping does not depend
/// on the path (and no table depends on the grouping).
pub const BATCH: usize = 16;
/// Largest joint rate before a run counts as diverged (rad/s or m/s).
pub const RATE_LIMIT: f64 = 1e3;
/// Largest penetration before a run counts as diverged (m).
pub const PENETRATION_LIMIT: f64 = 0.05;

/// What one run needs: its scenario, gains and its own noise RNG.
#[derive(Clone, Debug)]
pub struct RunInput<'a> {
    /// The run's scenario.
    pub scenario: &'a Scenario,
    /// The run's gains.
    pub gains: &'a Gains,
    /// The run's sensor-noise stream, consumed as `z_k, z_f` per sample.
    pub rng: ChaCha8Rng,
}

/// Why a run diverged (MODEL.md's divergence rule), the first test its state
/// failed.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum Divergence {
    /// A joint angle, rate or the penetration is not a finite number.
    #[error("a state is not finite")]
    NotFinite,
    /// `d2` left `[D2_MIN, D2_MAX]`.
    #[error("d2 = {0} m left [{D2_MIN}, {D2_MAX}] m")]
    Extension(f64),
    /// A joint rate exceeded [`RATE_LIMIT`].
    #[error("joint {joint} rate {rate} exceeded {RATE_LIMIT}")]
    Rate {
        /// The joint (1, 2 or 3).
        joint: usize,
        /// Its rate (rad/s or m/s).
        rate: f64,
    },
    /// The penetration exceeded [`PENETRATION_LIMIT`].
    #[error("penetration {0} m exceeded {PENETRATION_LIMIT} m")]
    Penetration(f64),
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum RunStatus {
    /// It ran to the end; its metrics are measured.
    Completed,
    /// Its state diverged at time `t` (s), for `cause`. Both are `None` for a
    /// run read back from a table, which keeps only that it diverged.
    Diverged {
        /// Time of the grid point where the state first failed the rule (s).
        t: Option<f64>,
        /// The test it failed.
        cause: Option<Divergence>,
    },
    /// Its reference trajectory cannot be followed (it leaves the workspace
    /// or is not finite), so it never ran. A table records it as diverged.
    Infeasible(ReferenceError),
}

/// The result of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunOutcome {
    /// Metrics (all `None` unless the run completed).
    pub metrics: Metrics,
    /// How it ended.
    pub status: RunStatus,
    /// The robustness `ρ` of each of the study's requirements, in order
    /// (empty for a run that did not complete, or without requirements).
    pub requirements: Vec<f64>,
}

impl RunOutcome {
    /// A completed run with `metrics`.
    pub fn completed(metrics: Metrics) -> Self {
        RunOutcome { metrics, status: RunStatus::Completed, requirements: Vec::new() }
    }

    /// A completed run with `metrics` and the robustness of each
    /// requirement.
    pub fn completed_with(metrics: Metrics, requirements: Vec<f64>) -> Self {
        RunOutcome { metrics, status: RunStatus::Completed, requirements }
    }

    /// A run that did not complete: every metric null.
    pub fn failed(status: RunStatus) -> Self {
        RunOutcome { metrics: Metrics::default(), status, requirements: Vec::new() }
    }

    /// A run read back from a table: its metrics and `diverged` flag (the
    /// table keeps no time or cause of a divergence).
    pub fn read_back(metrics: Metrics, diverged: bool) -> Self {
        RunOutcome::read_back_with(metrics, diverged, Vec::new())
    }

    /// [`RunOutcome::read_back`] with the requirements' robustness.
    pub fn read_back_with(metrics: Metrics, diverged: bool, requirements: Vec<f64>) -> Self {
        if diverged { RunOutcome::divergent() } else { RunOutcome::completed_with(metrics, requirements) }
    }

    /// A diverged run read back from a table (no time or cause recorded).
    pub fn divergent() -> Self {
        RunOutcome::failed(RunStatus::Diverged { t: None, cause: None })
    }

    /// Whether the run did not complete: diverged or infeasible (the table's
    /// `diverged` column).
    pub fn diverged(&self) -> bool {
        self.status != RunStatus::Completed
    }

    /// Whether a re-simulation `self` reproduces `stored` (a table's row, a
    /// search record): `Err` names the first metric whose bits differ (`None`
    /// when only the divergence flag does), with both values. The one check
    /// that `rerun`, the report and the search report make.
    pub fn rerun_matches(&self, stored: &RunOutcome) -> Result<(), Difference> {
        for &m in Metric::ALL {
            let (a, b) = (self.metrics.get(m), stored.metrics.get(m));
            if a.map(f64::to_bits) != b.map(f64::to_bits) {
                return Err(Difference { metric: Some(m), got: a, stored: b });
            }
        }
        if self.diverged() != stored.diverged() {
            return Err(Difference { metric: None, got: None, stored: None });
        }
        let (a, b) = (&self.requirements, &stored.requirements);
        let differs = |i: &usize| a.get(*i).map(|x| x.to_bits()) != b.get(*i).map(|x| x.to_bits());
        if let Some(at) = (0..a.len().max(b.len())).find(differs) {
            return Err(Difference {
                metric: None,
                got: self.requirements.get(at).copied(),
                stored: stored.requirements.get(at).copied(),
            });
        }
        Ok(())
    }

    /// `diverged at t = 0.532 s: d2 = 5.01 m left [0.05, 5] m`, or why the
    /// reference is infeasible; `None` for a completed run.
    pub fn failure(&self) -> Option<String> {
        match &self.status {
            RunStatus::Completed => None,
            RunStatus::Diverged { t: Some(t), cause: Some(c) } => Some(format!("diverged at t = {t:.4} s: {c}")),
            RunStatus::Diverged { .. } => Some("diverged".into()),
            RunStatus::Infeasible(e) => Some(format!("infeasible: {e}")),
        }
    }
}

/// Why the state `(q, qd, pen)` of one lane fails the divergence rule.
#[inline(always)]
fn divergence(q: [f64; 3], qd: [f64; 3], pen: f64) -> Divergence {
    if !(q.iter().chain(&qd).all(|x| x.is_finite()) && pen.is_finite()) {
        Divergence::NotFinite
    } else if !(D2_MIN..=D2_MAX).contains(&q[1]) {
        Divergence::Extension(q[1])
    } else if let Some(j) = (0..3).find(|&j| qd[j].abs() > RATE_LIMIT) {
        Divergence::Rate { joint: j + 1, rate: qd[j] }
    } else {
        Divergence::Penetration(pen)
    }
}

/// Where a re-simulated run differs from its stored outcome (see
/// [`RunOutcome::rerun_matches`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Difference {
    /// The first metric whose bits differ (`None`: only the divergence flag).
    pub metric: Option<Metric>,
    /// Its re-simulated value.
    pub got: Option<f64>,
    /// Its stored value.
    pub stored: Option<f64>,
}

/// One row of a recorded time series, at a control sample.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceRow {
    /// Time (s).
    pub t: f64,
    /// Joints `(θ1 [rad], d2 [m], θ3 [rad])`.
    pub q: Vec3<f64>,
    /// Joint rates.
    pub qd: Vec3<f64>,
    /// Joint reference.
    pub q_ref: Vec3<f64>,
    /// True normal force `max(0, k δ)` (N).
    pub f_n: f64,
    /// Raw sensor reading `f̂_x` at this sample, before delay and filter
    /// (N, negative while pushing).
    pub fhat_x: f64,
    /// Whether the force loop is engaged.
    pub engaged: bool,
    /// The controller's filtered reading of the normal force, `−f̄_x` (N).
    pub fhat: f64,
    /// Penetration `δ` (m; negative: distance to the wall).
    pub pen: f64,
    /// End-effector velocity along the wall normal, `(J q̇)_x` (m/s).
    pub v: f64,
    /// Commanded joint torques after the limits (N·m, N, N·m).
    pub u: Vec3<f64>,
}

/// Builds a lane value from a per-run quantity.
#[inline]
fn gather<T: Real>(inputs: &[RunInput], f: impl Fn(&RunInput) -> f64) -> T {
    lanes(inputs.iter().map(f))
}

/// The plant's state derivative with the model terms, Jacobian rows and
/// contact at the state already known.
#[inline(always)]
fn accel<T: Real>(
    body: &Body<T>,
    m: &ModelTerms<T>,
    jx: &Vec3<T>,
    jy: &Vec3<T>,
    c: &Contact<T>,
    qd: &Vec3<T>,
    u: &Vec3<T>,
) -> [T; 6] {
    let b = body.damping(qd);
    #[inline(always)]
    fn row<T: Real>(u: T, b: T, jx: T, jy: T, c: &Contact<T>, mc: T, mg: T) -> T {
        u + b + jx * c.fx + jy * c.fy - mc - mg
    }
    let rhs: Vec3<T> = [
        row(u[0], b[0], jx[0], jy[0], c, m.c[0], m.g[0]),
        row(u[1], b[1], jx[1], jy[1], c, m.c[1], m.g[1]),
        row(u[2], b[2], jx[2], jy[2], c, m.c[2], m.g[2]),
    ];
    let qdd = solve_symmetric(&m.d, &rhs);
    [qd[0], qd[1], qd[2], qdd[0], qdd[1], qdd[2]]
}

/// `(ẋ, δ)` at state `x = (q, q̇)` under held torque `u`.
#[inline(always)]
fn deriv<T: Real>(body: &Body<T>, wall: &Wall<T>, u: &Vec3<T>, x: &[T; 6]) -> ([T; 6], T) {
    let q = [x[0], x[1], x[2]];
    let qd = [x[3], x[4], x[5]];
    let pose = Pose::new(&q);
    let jx = pose.jacobian_x(body.a3);
    let jy = pose.jacobian_y(body.a3);
    let c = wall.contact(&pose, body.a3, &jy, &qd);
    (accel(body, &ModelTerms::new(body, &pose, &qd), &jx, &jy, &c, &qd, u), c.penetration)
}

/// The plant under a held torque, as an RK4 right-hand side (a struct, not a
/// closure, so that it is always inlined into the per-target kernel).
struct Plant<'a, T: Real> {
    body: &'a Body<T>,
    wall: &'a Wall<T>,
    u: &'a Vec3<T>,
}

impl<T: Real> rk4::System<T, 6> for &Plant<'_, T> {
    type Aux = T;
    #[inline(always)]
    fn deriv(&mut self, x: &[T; 6]) -> ([T; 6], T) {
        T::enter(Part::Dynamics);
        let d = deriv(self.body, self.wall, self.u, x);
        T::enter(Part::Integrator);
        d
    }
}

/// Lanes whose state has diverged: a non-finite value, `d2` outside
/// [0.05, 5] m, a joint rate above 1e3 or a penetration above 5 cm.
/// (Each test is an ordered comparison, false on NaN, so a NaN anywhere
/// flags the lane; `d2` and the rates are finite when within their bounds.)
#[inline(always)]
fn diverged<T: Real>(q: &Vec3<T>, qd: &Vec3<T>, pen: T) -> T::Mask {
    let s = T::splat;
    let finite = |x: T| abs(x).lt(s(f64::INFINITY));
    let rate_ok = |x: T| abs(x).le(s(RATE_LIMIT));
    let ok = finite(q[0])
        & finite(q[2])
        & q[1].ge(s(D2_MIN))
        & q[1].le(s(D2_MAX))
        & rate_ok(qd[0])
        & rate_ok(qd[1])
        & rate_ok(qd[2])
        & pen.le(s(PENETRATION_LIMIT))
        & finite(pen);
    !ok
}

/// The metric settings of run `s` on the grid of `reference`.
fn tracker_settings(s: &Scenario, reference: &Reference) -> TrackerSettings {
    let h = reference.step;
    let n_last = s.samples() * s.substeps as usize;
    let index_at = |t: f64| ((t / h) - 1e-9).ceil().max(0.0) as usize;
    TrackerSettings {
        step: h,
        desired_force: s.desired_force,
        band: s.settle_band_pct / 100.0 * s.desired_force,
        ss_start: index_at(n_last as f64 * h - s.ss_window).min(n_last),
        joint_start: index_at(s.joint_error_skip),
    }
}

/// The controller's quantities at the last sample, held until the next: what
/// the requirements' `u1 … u3`, `fhat` and `engaged` read.
#[derive(Clone, Copy)]
struct Held<T: Real> {
    u: Vec3<T>,
    fhat: T,
    engaged: T,
}

/// Radians to degrees, as `f64::to_degrees` multiplies.
const DEGREES: f64 = 180.0 / std::f64::consts::PI;

/// The lanes still running (bit `l` for lane `l`; a lane stops only when it
/// diverges), when and why each stopped, their metrics and their
/// requirements' atom values.
struct Observer<'p, T: Real> {
    live: u32,
    stopped: [Option<(f64, Divergence)>; MAX_LANES],
    tracker: Tracker<T>,
    recorder: Option<Recorder<'p, T>>,
    /// Whether `v` is among them (it alone needs the pose).
    reads_v: bool,
    /// Whether the controller's signals (`u1 … u3`, `fhat`, `engaged`) are
    /// kept, by the recorder or in the grid.
    reads_held: bool,
    /// Every signal of lane 0 at every grid point, when asked for.
    grid: Option<Vec<[f64; N_SIGNALS]>>,
    /// The grid step and the lanes' constants the signals are made of.
    signals: Signals<T>,
    a3: T,
}

impl<T: Real> Observer<'_, T> {
    /// Records grid point `n` of every running lane, stopping the lanes that
    /// diverged; whether all have stopped. The joint errors are measured
    /// against `target` (each lane's own reference) or, when `None`, the
    /// table's `grid_q`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn observe(
        &mut self,
        target: Option<Vec3<T>>,
        grid_q: &Vec3<f64>,
        n: usize,
        q: &Vec3<T>,
        qd: &Vec3<T>,
        pen: T,
        held: &Held<T>,
    ) -> bool {
        let stop = self.live & T::mask_bits(diverged(q, qd, pen));
        if stop != 0 {
            // Rare: lane by lane, in scalar code inlined here (a generic
            // function called out of line would lose the kernel's target).
            for l in (0..T::LANES).filter(|l| (stop >> l) & 1 == 1) {
                let (q, qd) =
                    ([q[0].lane(l), q[1].lane(l), q[2].lane(l)], [qd[0].lane(l), qd[1].lane(l), qd[2].lane(l)]);
                let cause = divergence(q, qd, pen.lane(l));
                self.stopped[l] = Some((n as f64 * self.signals.step, cause));
            }
            self.live &= !stop;
        }
        let err = match target {
            Some(q_ref) => array(|i| q[i] - q_ref[i]),
            None => array(|i| q[i] - T::splat(grid_q[i])),
        };
        if self.recorder.is_some() || self.grid.is_some() {
            T::enter(Part::Requirements);
            if self.grid.is_none() {
                // Only the signals the atoms read, each into its place in
                // the recorder's tile (no array of every signal). The pose
                // `v` needs is computed here, outside the loop, only when
                // read: inside it, the compiler hoists the sines and cosines
                // (pure arithmetic, loop-invariant) out of the signal's
                // branch, and every grid point paid for them.
                //
                // One test per signal, each the same at every point (so
                // predicted), and a signal's value computed only when it is
                // read, straight into its place: a loop over the list with
                // a `match` per signal cost a jump through a table, and the
                // compiler computed every signal's value ahead of it.
                let vx = if self.reads_v { self.velocity(q, qd) } else { T::splat(0.0) };
                let at = &self.signals;
                if let Some(r) = self.recorder.as_mut() {
                    let read = r.reads();
                    macro_rules! put {
                        ($([$($sig:ident),*]),*) => {
                            // Every signal, or one would silently go
                            // unrecorded.
                            const _: () = assert!([$($(Signal::$sig),*),*].len() == N_SIGNALS);
                            $(
                                // A group none of whose signals is read
                                // costs one test.
                                if read & (0 $(| 1 << Signal::$sig.index())*) != 0 {
                                    $(
                                        if read & (1 << Signal::$sig.index()) != 0 {
                                            r.put_signal(
                                                Signal::$sig.index(),
                                                at.value(Signal::$sig, n, vx, pen, &err, held),
                                            );
                                        }
                                    )*
                                }
                            )*
                        };
                    }
                    put!([T, F, E, Fd], [Pen, V, Fhat, Engaged], [Q1Err, Q3Err, D2Err], [U1, U2, U3]);
                    r.next_point();
                }
            } else {
                let sig = self.signals(n, q, qd, pen, &err, held);
                if let Some(r) = self.recorder.as_mut() {
                    r.record(&sig);
                }
                if let Some(g) = self.grid.as_mut() {
                    // A loop, not `map`, which may be left out of line.
                    let mut row = [0.0; N_SIGNALS];
                    for (r, v) in row.iter_mut().zip(&sig) {
                        *r = v.lane(0);
                    }
                    g.push(row);
                }
            }
            T::enter(Part::Metrics);
        }
        self.tracker.observe(n, self.live, pen, err);
        self.live == 0
    }

    /// Every requirement signal at grid point `n` (REQUIREMENTS.md's
    /// table), for a trace.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn signals(&self, n: usize, q: &Vec3<T>, qd: &Vec3<T>, pen: T, err: &Vec3<T>, held: &Held<T>) -> [T; N_SIGNALS] {
        let mut sig = [T::splat(0.0); N_SIGNALS];
        let vx = self.velocity(q, qd);
        // A loop, not `array`'s closure, which may be left out of line.
        for (i, v) in sig.iter_mut().enumerate() {
            *v = self.signal(i, n, vx, pen, err, held);
        }
        sig
    }

    /// The end effector's x velocity `(J q̇)_x` (m/s) at `(q, q̇)`.
    #[inline(always)]
    fn velocity(&self, q: &Vec3<T>, qd: &Vec3<T>) -> T {
        dot(&Pose::new(q).jacobian_x(self.a3), qd)
    }

    /// Signal `i` (its index in [`Signal::ALL`]) at grid point `n`, with
    /// the end effector's x velocity `vx` (m/s).
    #[inline(always)]
    fn signal(&self, i: usize, n: usize, vx: T, pen: T, err: &Vec3<T>, held: &Held<T>) -> T {
        self.signals.value(Signal::ALL[i], n, vx, pen, err, held)
    }

    /// Each lane's outcome and its requirements' robustness with the time
    /// that decides it (empty for a lane that did not complete). Always
    /// inlined: the requirements are evaluated in the lanes, with the
    /// kernel's instruction set.
    #[inline(always)]
    fn outcomes(&mut self) -> Vec<(RunOutcome, Vec<Robustness>)> {
        // The lane work (the requirements' evaluation) in loops, not in an
        // iterator adapter's closure, which may be left out of line
        // (compiled without the kernel's instruction set).
        T::enter(Part::Requirements);
        let completed = self.stopped[..T::LANES].iter().any(Option::is_none);
        let mut robs = match self.recorder.as_mut() {
            Some(r) if completed => r.finish(),
            _ => Vec::new(),
        };
        robs.resize(T::LANES, Vec::new());
        T::enter(Part::Metrics);
        let mut out = Vec::with_capacity(T::LANES);
        for (l, rob) in robs.into_iter().enumerate() {
            out.push(match self.stopped[l] {
                Some((t, cause)) => {
                    (RunOutcome::failed(RunStatus::Diverged { t: Some(t), cause: Some(cause) }), Vec::new())
                }
                None => {
                    let rho = rob.iter().map(|x| x.rho).collect();
                    (RunOutcome::completed_with(self.tracker.finish(l), rho), rob)
                }
            });
        }
        out
    }
}

/// What a signal's value at a grid point needs besides the state (see
/// [`Signals::value`]): the grid step (s) and the lanes' wall stiffness
/// (N/m) and desired force (N).
#[derive(Clone, Copy)]
struct Signals<T> {
    step: f64,
    stiffness: T,
    desired_force: T,
}

impl<T: Real> Signals<T> {
    /// Signal `sig` at grid point `n`, with the end effector's x velocity
    /// `vx` (m/s).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn value(&self, sig: Signal, n: usize, vx: T, pen: T, err: &Vec3<T>, held: &Held<T>) -> T {
        let s = T::splat;
        // The force twice rather than in a closure, which may be compiled
        // out of line, without the kernel's instruction set.
        match sig {
            Signal::T => s(n as f64 * self.step),
            Signal::F => crate::model::real::pos(self.stiffness * pen),
            Signal::E => crate::model::real::pos(self.stiffness * pen) - self.desired_force,
            Signal::Fd => self.desired_force,
            Signal::Pen => pen * s(1e3),
            Signal::V => vx * s(1e3),
            Signal::Fhat => held.fhat,
            Signal::Engaged => held.engaged,
            Signal::Q1Err => err[0] * s(DEGREES),
            Signal::Q3Err => err[2] * s(DEGREES),
            Signal::D2Err => err[1] * s(1e3),
            Signal::U1 => held.u[0],
            Signal::U2 => held.u[1],
            Signal::U3 => held.u[2],
        }
    }
}

/// The lanes' arm, wall and sensor: each scenario's values gathered into
/// one lane each.
#[inline(always)]
fn plant_lanes<T: Real>(inputs: &[RunInput]) -> (Body<T>, Wall<T>, Sensor<T>) {
    let body = Body {
        a3: gather(inputs, |r| r.scenario.a3),
        m2: gather(inputs, |r| r.scenario.m2),
        m3: gather(inputs, |r| r.scenario.m3),
        g: gather(inputs, |r| r.scenario.gravity),
        b: array(|i| gather(inputs, |r| r.scenario.joint_damping[i])),
    };
    let wall = Wall {
        position: gather(inputs, |r| r.scenario.wall_position),
        stiffness: gather(inputs, |r| r.scenario.wall_stiffness),
        friction: gather(inputs, |r| r.scenario.wall_friction),
    };
    let sensor = Sensor {
        sigma_k: gather(inputs, |r| r.scenario.stiffness_noise_std),
        sigma_f: gather(inputs, |r| r.scenario.force_noise_std),
        bias: gather(inputs, |r| r.scenario.force_bias),
    };
    (body, wall, sensor)
}

/// The kernel: `inputs.len() == T::LANES` runs sharing `reference`.
///
/// Always inlined, so that each per-target instantiation below compiles the
/// whole kernel for its target.
#[inline(always)]
fn run_lanes<T: Real, L: ControlLaw>(
    law: &L,
    inputs: &mut [RunInput],
    reference: &Reference,
    mut trace: Option<&mut Vec<TraceRow>>,
    program: &Program,
    grid: Option<&mut Vec<[f64; N_SIGNALS]>>,
) -> Vec<(RunOutcome, Vec<Robustness>)> {
    debug_assert_eq!(inputs.len(), T::LANES);
    let (body, wall, sensor) = plant_lanes::<T>(inputs);
    let runs: Vec<(&Scenario, &Gains)> = inputs.iter().map(|r| (r.scenario, r.gains)).collect();
    let mut controller = Controller::<T, L>::with_law(law, &runs);
    let s0 = inputs[0].scenario;
    let tc = s0.control_period;
    let substeps = reference.substeps;
    let h = T::splat(reference.step);
    // The lanes whose force loop has latched, as the tracker knows them.
    let mut engaged = 0u32;
    let settings: Vec<TrackerSettings> = inputs.iter().map(|r| tracker_settings(r.scenario, reference)).collect();
    let n_last = reference.control.len() * substeps;
    let recorder = Recorder::new(program, n_last + 1, reference.step);
    let reads = recorder.as_ref().map_or(0, |r| r.reads());
    let mut obs = Observer {
        live: (1u32 << T::LANES) - 1,
        stopped: [None; MAX_LANES],
        tracker: Tracker::new(&settings, wall.stiffness),
        reads_v: reads & (1 << Signal::V.index()) != 0,
        reads_held: grid.is_some()
            || [Signal::U1, Signal::U2, Signal::U3, Signal::Fhat, Signal::Engaged]
                .iter()
                .any(|s| reads & (1 << s.index()) != 0),
        recorder,
        grid: grid.as_ref().map(|_| Vec::with_capacity(n_last + 1)),
        signals: Signals {
            step: reference.step,
            stiffness: wall.stiffness,
            desired_force: gather(inputs, |r| r.scenario.desired_force),
        },
        a3: body.a3,
    };
    let mut held = Held { u: [T::splat(0.0); 3], fhat: T::splat(0.0), engaged: T::splat(0.0) };

    let r0 = &reference.control[0];
    let mut q: Vec3<T> = array(|i| T::splat(r0.q[i]));
    let mut qd: Vec3<T> = array(|i| T::splat(r0.qd[i]));
    // Each sample's two normals per lane are drawn one sample ahead, so the
    // scalar draws overlap the previous sample's vector work and the lane
    // values are long stored when they are loaded as vectors.
    let (mut draws_k, mut draws_f) = ([0.0; MAX_LANES], [0.0; MAX_LANES]);
    #[inline(always)]
    fn draw(inputs: &mut [RunInput], zk: &mut [f64; MAX_LANES], zf: &mut [f64; MAX_LANES]) {
        for (l, inp) in inputs.iter_mut().enumerate() {
            zk[l] = standard_normal(&mut inp.rng);
            zf[l] = standard_normal(&mut inp.rng);
        }
    }
    let samples = reference.control.len();
    draw(inputs, &mut draws_k, &mut draws_f);

    'run: for (k, r) in reference.control.iter().enumerate() {
        let t = k as f64 * tc;
        let (z_k, z_f) = (T::from_lanes(&draws_k[..T::LANES]), T::from_lanes(&draws_f[..T::LANES]));
        if k + 1 < samples {
            draw(inputs, &mut draws_k, &mut draws_f);
        }
        T::enter(Part::Dynamics);
        let pose = Pose::new(&q);
        let jx = pose.jacobian_x(body.a3);
        let jy = pose.jacobian_y(body.a3);
        let contact = wall.contact(&pose, body.a3, &jy, &qd);

        T::enter(Part::Sensor);
        let fhat_x = sensor.normal_force(wall.stiffness, contact.penetration, z_k, z_f);
        T::enter(Part::Dynamics);
        let terms = ModelTerms::new(&body, &pose, &qd);
        let plant = PlantAt { terms: &terms, jx: &jx, jy: &jy };
        T::enter(Part::Controller);
        let u =
            controller.update(&Sample { k, r, task: &reference.task[k] }, &pose, &q, &qd, [fhat_x, contact.fy], &plant);
        if obs.reads_held {
            T::enter(Part::Requirements);
            held = Held { u, fhat: controller.force_reading(), engaged: controller.engaged_lanes() };
        }
        let latched = controller.engaged_bits() & !engaged;
        if latched != 0 {
            engaged |= latched;
            for l in (0..T::LANES).filter(|l| (latched >> l) & 1 != 0) {
                obs.tracker.engaged(l, t);
            }
        }

        if let Some(rows) = trace.as_deref_mut() {
            let n = k * substeps;
            let q_ref = controller
                .joint_target(n, &reference.grid[n], reference.grid_xy[n])
                .map_or(r.q, |t| t.map(|v| v.lane(0)));
            rows.push(TraceRow {
                t,
                q: q.map(|v| v.lane(0)),
                qd: qd.map(|v| v.lane(0)),
                q_ref,
                f_n: (wall.stiffness.lane(0) * contact.penetration.lane(0)).max(0.0),
                fhat_x: fhat_x.lane(0),
                engaged: engaged & 1 != 0,
                fhat: controller.force_reading().lane(0),
                pen: contact.penetration.lane(0),
                v: dot(&jx, &qd).lane(0),
                u: [u[0].lane(0), u[1].lane(0), u[2].lane(0)],
            });
        }

        let plant = Plant { body: &body, wall: &wall, u: &u };
        T::enter(Part::Dynamics);
        let mut first = Some((accel(&body, &terms, &jx, &jy, &contact, &qd, &u), contact.penetration));
        for j in 0..substeps {
            let x = [q[0], q[1], q[2], qd[0], qd[1], qd[2]];
            T::enter(Part::Dynamics);
            let stage1 = match first.take() {
                Some(s) => s,
                None => deriv(&body, &wall, &u, &x),
            };
            let n = k * substeps + j;
            T::enter(Part::Reference);
            let target = controller.joint_target(n, &reference.grid[n], reference.grid_xy[n]);
            T::enter(Part::Metrics);
            if obs.observe(target, &reference.grid[n], n, &q, &qd, stage1.1, &held) {
                break 'run;
            }
            T::enter(Part::Integrator);
            let (xn, _) = rk4::step(&x, h, stage1, &plant);
            q = [xn[0], xn[1], xn[2]];
            qd = [xn[3], xn[4], xn[5]];
        }
    }
    if obs.live != 0 {
        T::enter(Part::Dynamics);
        let pen = Pose::new(&q).x(body.a3) - wall.position;
        T::enter(Part::Reference);
        let target = controller.joint_target(n_last, &reference.grid[n_last], reference.grid_xy[n_last]);
        T::enter(Part::Metrics);
        obs.observe(target, &reference.grid[n_last], n_last, &q, &qd, pen, &held);
    }
    if let (Some(out), Some(g)) = (grid, obs.grid.take()) {
        *out = g;
    }
    obs.outcomes()
}

/// Simulates one run on `reference` (which must be `Reference::new` of the
/// same scenario), optionally recording its time series at each control
/// sample.
pub fn simulate(
    scenario: &Scenario,
    gains: &Gains,
    reference: &Reference,
    rng: ChaCha8Rng,
    trace: Option<&mut Vec<TraceRow>>,
) -> RunOutcome {
    simulate_with(scenario, gains, reference, rng, trace, &RequirementSet::default())
}

/// [`simulate`], evaluating `requirements` on the run.
pub fn simulate_with(
    scenario: &Scenario,
    gains: &Gains,
    reference: &Reference,
    rng: ChaCha8Rng,
    trace: Option<&mut Vec<TraceRow>>,
    requirements: &RequirementSet,
) -> RunOutcome {
    simulate_robustness(scenario, gains, reference, rng, trace, requirements).0
}

/// [`simulate_with`], also giving each requirement's robustness with the
/// grid time (s) of the sample that decides it (empty when the run did not
/// complete).
pub fn simulate_robustness(
    scenario: &Scenario,
    gains: &Gains,
    reference: &Reference,
    rng: ChaCha8Rng,
    trace: Option<&mut Vec<TraceRow>>,
    requirements: &RequirementSet,
) -> (RunOutcome, Vec<Robustness>) {
    let mut inputs = [RunInput { scenario, gains, rng }];
    let p = requirements.program();
    match own_kernel(gains) {
        Some(k) => k.scalar(&mut inputs, reference, trace, p, None),
        None => run_lanes::<f64, _>(&BuiltIn, &mut inputs, reference, trace, p, None),
    }
    .pop()
    .expect("one lane")
}

/// Every signal the requirements read (REQUIREMENTS.md's table, indexed by
/// [`Signal::index`]) at every grid point of one run, `[s][i]` for
/// `i = 0 … N` (up to where it diverged), with its outcome: the trace a
/// scalar evaluator checks the kernel's robustness on.
pub fn simulate_signals(
    scenario: &Scenario,
    gains: &Gains,
    reference: &Reference,
    rng: ChaCha8Rng,
) -> (RunOutcome, Vec<Vec<f64>>) {
    let mut inputs = [RunInput { scenario, gains, rng }];
    let mut grid = Vec::new();
    let p = Program::default();
    let (out, _) = match own_kernel(gains) {
        Some(k) => k.scalar(&mut inputs, reference, None, &p, Some(&mut grid)),
        None => run_lanes::<f64, _>(&BuiltIn, &mut inputs, reference, None, &p, Some(&mut grid)),
    }
    .pop()
    .expect("one lane");
    let signals = (0..N_SIGNALS).map(|s| grid.iter().map(|row| row[s]).collect()).collect();
    (out, signals)
}

/// [`simulate_with`] on [`Counted`] lanes: the run's outcome (the same bits
/// as every other path) and the floating-point operations each lane of a
/// batch does for it, by part of the kernel (`model::counted`).
pub fn count_operations(
    scenario: &Scenario,
    gains: &Gains,
    reference: &Reference,
    rng: ChaCha8Rng,
    requirements: &RequirementSet,
) -> (RunOutcome, Counts) {
    let mut inputs = [RunInput { scenario, gains, rng }];
    let p = requirements.program();
    match own_kernel(gains) {
        Some(k) => k.counted(&mut inputs, reference, p),
        None => BuiltIn.counted(&mut inputs, reference, p),
    }
}

/// Eight lanes, compiled for AVX-512F (a partial batch of five to eight runs).
///
/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn kernel_avx512_8<L: ControlLaw>(
    law: &L,
    inputs: &mut [RunInput],
    reference: &Reference,
    program: &Program,
) -> Vec<(RunOutcome, Vec<Robustness>)> {
    run_lanes::<crate::model::x86::Avx512x8, L>(law, inputs, reference, None, program, None)
}

/// Sixteen lanes, compiled for AVX-512F: two registers per value, whose two
/// independent chains of the same work the CPU overlaps (one eight-lane
/// chain leaves it waiting on latencies; this is about 8 % faster per run).
///
/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn kernel_avx512<L: ControlLaw>(
    law: &L,
    inputs: &mut [RunInput],
    reference: &Reference,
    program: &Program,
) -> Vec<(RunOutcome, Vec<Robustness>)> {
    run_lanes::<Twice<crate::model::x86::Avx512x8>, L>(law, inputs, reference, None, program, None)
}

/// Four lanes, compiled for AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn kernel_avx2<L: ControlLaw>(
    law: &L,
    inputs: &mut [RunInput],
    reference: &Reference,
    program: &Program,
) -> Vec<(RunOutcome, Vec<Robustness>)> {
    run_lanes::<crate::model::x86::Avx2x4, L>(law, inputs, reference, None, program, None)
}

/// Eight lanes, compiled for AVX2: two `ymm` registers per value, as the
/// sixteen of AVX-512 (about 4 % faster per run than four lanes on a Zen 5;
/// on an older AVX2-only AMD CPU the doubling gained nothing, with no loss).
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn kernel_avx2_8<L: ControlLaw>(
    law: &L,
    inputs: &mut [RunInput],
    reference: &Reference,
    program: &Program,
) -> Vec<(RunOutcome, Vec<Robustness>)> {
    run_lanes::<Twice<crate::model::x86::Avx2x4>, L>(law, inputs, reference, None, program, None)
}

/// Four lanes at the baseline instruction set.
#[inline(never)]
fn kernel_portable<L: ControlLaw>(
    law: &L,
    inputs: &mut [RunInput],
    reference: &Reference,
    program: &Program,
) -> Vec<(RunOutcome, Vec<Robustness>)> {
    run_lanes::<F64x4, L>(law, inputs, reference, None, program, None)
}

/// Runs `inputs` (at most `lanes` of them) as one kernel call of `lanes`
/// lanes, padding with copies of the last run, and keeps the outcomes of
/// `inputs` (a batch's robustness times are not kept).
fn padded(
    inputs: &[RunInput],
    lanes: usize,
    kernel: impl FnOnce(&mut [RunInput]) -> Vec<(RunOutcome, Vec<Robustness>)>,
) -> Vec<RunOutcome> {
    let mut all: Vec<RunInput> = (0..lanes).map(|i| inputs[i.min(inputs.len() - 1)].clone()).collect();
    kernel(&mut all).into_iter().take(inputs.len()).map(|(o, _)| o).collect()
}

/// Simulates up to [`BATCH`] runs sharing one reference in lock-step on SIMD
/// lanes, on the path [`SimdPath::active`] chose; identical, bit for bit, to
/// calling [`simulate`] on each.
pub fn simulate_batch(inputs: &[RunInput], reference: &Reference) -> Vec<RunOutcome> {
    simulate_batch_on(SimdPath::active(), inputs, reference)
}

/// [`simulate_batch`], evaluating `requirements` on every run.
pub fn simulate_batch_with(
    inputs: &[RunInput],
    reference: &Reference,
    requirements: &RequirementSet,
) -> Vec<RunOutcome> {
    simulate_batch_on_with(SimdPath::active(), inputs, reference, requirements)
}

/// [`simulate_batch`] on a given path.
///
/// # Panics
/// When the CPU cannot run `path` (see [`SimdPath::available`]), or when
/// `inputs` is empty or longer than [`BATCH`].
pub fn simulate_batch_on(path: SimdPath, inputs: &[RunInput], reference: &Reference) -> Vec<RunOutcome> {
    simulate_batch_on_with(path, inputs, reference, &RequirementSet::default())
}

/// [`simulate_batch_on`], evaluating `requirements` on every run.
///
/// # Panics
/// As [`simulate_batch_on`].
pub fn simulate_batch_on_with(
    path: SimdPath,
    inputs: &[RunInput],
    reference: &Reference,
    requirements: &RequirementSet,
) -> Vec<RunOutcome> {
    assert!(!inputs.is_empty() && inputs.len() <= BATCH, "a batch holds 1 to {BATCH} runs");
    assert!(path.available(), "this CPU cannot run the {path} path");
    let p = requirements.program();
    match own_kernel(inputs[0].gains) {
        Some(k) => k.batch(path, inputs, reference, p),
        None => batch_of(&BuiltIn, path, inputs, reference, p),
    }
}

/// One batch of runs under `law` on `path` (checked by the caller).
#[inline(always)]
fn batch_of<L: ControlLaw>(
    law: &L,
    path: SimdPath,
    inputs: &[RunInput],
    reference: &Reference,
    p: &Program,
) -> Vec<RunOutcome> {
    match path {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `path.available()` checked that the CPU has AVX-512F.
        SimdPath::Avx512 if inputs.len() > 8 => padded(inputs, 16, |l| unsafe { kernel_avx512(law, l, reference, p) }),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above. Fewer runs go on fewer lanes rather than on
        // sixteen half-empty ones: the same bits, less work. Four or fewer
        // go on four AVX2 lanes (AVX-512F implies AVX2).
        SimdPath::Avx512 if inputs.len() > 4 => padded(inputs, 8, |l| unsafe { kernel_avx512_8(law, l, reference, p) }),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `path.available()` checked that the CPU has AVX2. Five to
        // eight runs on eight lanes, four or fewer on four.
        SimdPath::Avx2 => inputs
            .chunks(8)
            .flat_map(|c| {
                if c.len() > 4 {
                    padded(c, 8, |l| unsafe { kernel_avx2_8(law, l, reference, p) })
                } else {
                    padded(c, 4, |l| unsafe { kernel_avx2(law, l, reference, p) })
                }
            })
            .collect(),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX-512F (checked) implies AVX2.
        SimdPath::Avx512 => {
            inputs.chunks(4).flat_map(|c| padded(c, 4, |l| unsafe { kernel_avx2(law, l, reference, p) })).collect()
        }
        _ => inputs.chunks(4).flat_map(|c| padded(c, 4, |l| kernel_portable(law, l, reference, p))).collect(),
    }
}

/// Tabulates the reference and simulates one run. A trajectory that leaves
/// the workspace gives an infeasible run.
pub fn simulate_scenario(
    scenario: &Scenario,
    gains: &Gains,
    rng: ChaCha8Rng,
    trace: Option<&mut Vec<TraceRow>>,
) -> RunOutcome {
    simulate_scenario_with(scenario, gains, rng, trace, &RequirementSet::default())
}

/// [`simulate_scenario`], evaluating `requirements` on the run.
pub fn simulate_scenario_with(
    scenario: &Scenario,
    gains: &Gains,
    rng: ChaCha8Rng,
    trace: Option<&mut Vec<TraceRow>>,
    requirements: &RequirementSet,
) -> RunOutcome {
    simulate_scenario_robust(scenario, gains, rng, trace, requirements).0
}

/// [`simulate_scenario_with`], also giving each requirement's robustness
/// with the time of its deciding sample (see [`simulate_robustness`]).
pub fn simulate_scenario_robust(
    scenario: &Scenario,
    gains: &Gains,
    rng: ChaCha8Rng,
    trace: Option<&mut Vec<TraceRow>>,
    requirements: &RequirementSet,
) -> (RunOutcome, Vec<Robustness>) {
    match Reference::new(scenario) {
        Ok(reference) => simulate_robustness(scenario, gains, &reference, rng, trace, requirements),
        Err(e) => (RunOutcome::failed(RunStatus::Infeasible(e)), vec![]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::real::F64x8;

    /// The divergence rule as MODEL.md states it, on one run.
    fn rule(q: &Vec3<f64>, qd: &Vec3<f64>, pen: f64) -> bool {
        let finite = q.iter().chain(qd).all(|x| x.is_finite()) && pen.is_finite();
        !(finite
            && (D2_MIN..=D2_MAX).contains(&q[1])
            && qd.iter().all(|r| r.abs() <= RATE_LIMIT)
            && pen <= PENETRATION_LIMIT)
    }

    /// Every combination of ordinary and hostile values in each slot, on one
    /// lane and on eight and sixteen lanes, against the plain statement.
    #[test]
    fn divergence_is_the_rule_in_every_lane() {
        let hostile = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -0.0];
        let slots: [Vec<f64>; 7] = [
            [0.3, 1e300].iter().chain(&hostile).copied().collect(),
            [D2_MIN, D2_MAX, 0.049, 5.01, 1.0].iter().chain(&hostile).copied().collect(),
            [-2.0].iter().chain(&hostile).copied().collect(),
            [RATE_LIMIT, -RATE_LIMIT, 1000.5, 0.0].iter().chain(&hostile).copied().collect(),
            [-RATE_LIMIT - 1.0, 3.0, f64::NAN].to_vec(),
            [2.0, f64::INFINITY].to_vec(),
            [PENETRATION_LIMIT, 0.0501, -1e9, 0.01].iter().chain(&hostile).copied().collect(),
        ];
        let mut cases = vec![[0.0; 7]];
        for (i, slot) in slots.iter().enumerate() {
            cases = cases
                .iter()
                .flat_map(|c| {
                    slot.iter().map(move |&v| {
                        let mut c = *c;
                        c[i] = v;
                        c
                    })
                })
                .collect();
        }
        let (mut flagged, mut total) = (0, 0);
        for chunk in cases.chunks(16) {
            let want: Vec<bool> = chunk.iter().map(|c| rule(&[c[0], c[1], c[2]], &[c[3], c[4], c[5]], c[6])).collect();
            let col = |i: usize| -> Vec<f64> { (0..16).map(|l| chunk[l.min(chunk.len() - 1)][i]).collect() };
            let cols: Vec<Vec<f64>> = (0..7).map(col).collect();
            for (l, c) in chunk.iter().enumerate() {
                let one = diverged::<f64>(&[c[0], c[1], c[2]], &[c[3], c[4], c[5]], c[6]);
                assert_eq!(one, want[l], "{c:?}");
            }
            let eight = |h: usize| -> u32 {
                let v = |i: usize| F64x8::from_lanes(&cols[i][8 * h..8 * h + 8]);
                F64x8::mask_bits(diverged(&[v(0), v(1), v(2)], &[v(3), v(4), v(5)], v(6)))
            };
            let v = |i: usize| Twice::<F64x8>::from_lanes(&cols[i]);
            let wide = Twice::<F64x8>::mask_bits(diverged(&[v(0), v(1), v(2)], &[v(3), v(4), v(5)], v(6)));
            assert_eq!(wide, eight(0) | (eight(1) << 8), "sixteen lanes are two of eight");
            for (l, &w) in want.iter().enumerate() {
                assert_eq!((wide >> l) & 1 == 1, w, "lane {l}: {:?}", chunk[l]);
                flagged += usize::from(w);
                total += 1;
            }
        }
        assert!(flagged > 0 && flagged < total, "{flagged} of {total} flagged");
    }
}
