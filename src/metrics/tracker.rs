//! The on-the-fly tracker of a run's metrics (MODEL.md, "Metrics of one
//! run"), accumulated on the integrator grid so no trace is needed.
//!
//! Forces are the true normal force `f_n = max(0, k δ)`, never the sensor's.
//! Crossing times (first contact, 90 % of `F_d`, settling-band entry, joint-3
//! band entry) are linearly interpolated between grid points. Errors are
//! signed as `f_n − F_d` (positive: pushing too hard) and `q − q_ref`.

use super::Metrics;
use crate::model::real::{MAX_LANES, Real, lanes, max};

/// Joint-3 band for `joint3_settle_time` (MODEL.md: 0.1°), in radians.
pub const JOINT3_SETTLE_TOL: f64 = 0.1 * std::f64::consts::PI / 180.0;

/// Fixed settings of the accumulation.
#[derive(Clone, Copy, Debug)]
pub struct TrackerSettings {
    /// Integrator step `h` (s).
    pub step: f64,
    /// Desired force `F_d` (N).
    pub desired_force: f64,
    /// Half-width of the settling band (N).
    pub band: f64,
    /// First grid index of the steady-state window.
    pub ss_start: usize,
    /// First grid index counted in the joint-error maxima.
    pub joint_start: usize,
}

/// The per-lane part of a [`Tracker`]: the events of one run (first contact,
/// losses, rise, settling-band and joint-3 band entries), which are rare and
/// branchy, so each lane handles its own in scalar code.
#[derive(Clone, Debug)]
struct Events {
    contact_time: Option<f64>,
    in_contact: bool,
    losses: u32,
    rise_at: Option<f64>,
    in_band: bool,
    band_entry: f64,
    j3_in: bool,
    j3_entry: f64,
    engage_time: Option<f64>,
}

impl Events {
    fn new() -> Self {
        Events {
            contact_time: None,
            in_contact: false,
            losses: 0,
            rise_at: None,
            in_band: false,
            band_entry: 0.0,
            j3_in: false,
            j3_entry: 0.0,
            engage_time: None,
        }
    }

    /// Grid point `n` at time `t` with penetration `d`, normal force `f` and
    /// `|e3|`, after the previous point `(t0, d0, f0, e30)`.
    #[allow(clippy::too_many_arguments)]
    fn observe(&mut self, cfg: &TrackerSettings, n: usize, prev: (f64, f64, f64, f64), now: (f64, f64, f64, f64)) {
        let ((t0, d0, f0, e30), (t, penetration, f, e3)) = (prev, now);
        let touching = penetration > 0.0;
        if touching && !self.in_contact {
            if self.contact_time.is_none() {
                self.contact_time = Some(if d0 <= 0.0 { cross(t0, d0, t, penetration, 0.0) } else { t });
            }
            self.in_contact = true;
        } else if !touching && self.in_contact {
            self.losses += 1;
            self.in_contact = false;
        }

        if let Some(tc) = self.contact_time {
            let target = 0.9 * cfg.desired_force;
            if self.rise_at.is_none() && f >= target {
                self.rise_at = Some(cross(t0, f0, t, f, target).max(tc));
            }
            let inside = (f - cfg.desired_force).abs() <= cfg.band;
            if inside && !self.in_band {
                let level =
                    if f0 < cfg.desired_force { cfg.desired_force - cfg.band } else { cfg.desired_force + cfg.band };
                self.band_entry = cross(t0, f0, t, f, level).max(tc);
            }
            self.in_band = inside;
        }
        let j3_inside = e3 <= JOINT3_SETTLE_TOL;
        if j3_inside && !self.j3_in {
            self.j3_entry = if n == 0 { 0.0 } else { cross(t0, e30, t, e3, JOINT3_SETTLE_TOL) };
        }
        self.j3_in = j3_inside;
    }
}

/// Running state of the metrics of `T::LANES` runs advanced in lock-step.
///
/// The sums and maxima (peak force, steady-state error, joint errors) are
/// accumulated in SIMD lanes at every grid point. The events are found with
/// lane masks, and only when some lane has one (a few grid points per run)
/// does scalar code handle it, lane by lane. Each lane computes the bits of a
/// one-lane (`f64`) tracker fed the same run, and `Tracker<f64>` is the
/// reference implementation the tests check.
#[derive(Clone, Debug)]
pub struct Tracker<T: Real> {
    cfg: Vec<TrackerSettings>,
    step: f64,
    stiffness: T,
    desired_force: T,
    band: T,
    ss_start: T,
    joint_start: T,
    /// `(t, δ, f_n, |e3|)` at the previous grid point (`None` before the first).
    prev: Option<(f64, T, T, T)>,
    peak: T,
    ss: (T, T, T, T), // sum, sum of squares, max |e|, count
    joint_max: [T; 3],
    events: Vec<Events>,
    /// Lane masks of the events' state: in contact, touched, rise pending,
    /// in the band, joint 3 in its band.
    state: [T::Mask; 5],
}

/// Time where a linear segment from `(t0, v0)` to `(t1, v1)` reaches `level`.
#[inline]
fn cross(t0: f64, v0: f64, t1: f64, v1: f64, level: f64) -> f64 {
    if v1 == v0 { t1 } else { (t0 + (t1 - t0) * (level - v0) / (v1 - v0)).clamp(t0, t1) }
}

impl<T: Real> Tracker<T> {
    /// A tracker before the first grid point, for runs with settings `cfg`
    /// (one per lane, all with the same `step`) on walls of `stiffness`.
    pub fn new(cfg: &[TrackerSettings], stiffness: T) -> Self {
        assert_eq!(cfg.len(), T::LANES, "one setting per lane");
        assert!(cfg.iter().all(|c| c.step == cfg[0].step), "the lanes share one grid");
        let z = T::splat(0.0);
        let mut t = Tracker {
            cfg: cfg.to_vec(),
            step: cfg[0].step,
            stiffness,
            desired_force: lanes(cfg.iter().map(|c| c.desired_force)),
            band: lanes(cfg.iter().map(|c| c.band)),
            ss_start: lanes(cfg.iter().map(|c| c.ss_start as f64)),
            joint_start: lanes(cfg.iter().map(|c| c.joint_start as f64)),
            prev: None,
            peak: z,
            ss: (z, z, z, z),
            joint_max: [z; 3],
            events: vec![Events::new(); T::LANES],
            state: [z.gt(z); 5],
        };
        t.sync_state();
        t
    }

    /// Records that the force loop of `lane` engaged at time `t` (s).
    pub fn engaged(&mut self, lane: usize, t: f64) {
        self.events[lane].engage_time.get_or_insert(t);
    }

    /// Observes grid point `n` (time `n h`) in the lanes whose bit is set in
    /// `live`: penetration `δ` (m) and joint errors `q − q_ref`. Other lanes
    /// (stopped runs) may be updated with meaningless values; their results
    /// are never read.
    #[inline(always)]
    pub fn observe(&mut self, n: usize, live: u32, penetration: T, joint_err: [T; 3]) {
        let s = T::splat;
        let t = n as f64 * self.step;
        let nf = s(n as f64);
        let f = crate::model::real::pos(self.stiffness * penetration);
        let e3 = crate::model::real::abs(joint_err[2]);

        // The events, as lane masks (exactly the scalar tests, NaN included).
        let [in_contact, touched, rise_pending, in_band, j3_in] = self.state;
        #[inline(always)]
        fn differ<M: Copy + std::ops::BitAnd<Output = M> + std::ops::BitOr<Output = M> + std::ops::Not<Output = M>>(
            a: M,
            b: M,
        ) -> M {
            (a & !b) | (!a & b)
        }
        let touching = penetration.gt(s(0.0));
        let inside = crate::model::real::abs(f - self.desired_force).le(self.band);
        let j3_inside = e3.le(s(JOINT3_SETTLE_TOL));
        let rises = rise_pending & f.ge(s(0.9) * self.desired_force);
        let event =
            differ(touching, in_contact) | rises | (touched & differ(inside, in_band)) | differ(j3_inside, j3_in);
        let mut todo = T::mask_bits(event) & live;
        if self.prev.is_none() {
            todo = live;
        }
        if todo != 0 {
            let (t0, d0, f0, e30) = self.prev.unwrap_or((t, penetration, f, e3));
            let mut v = [[0.0; MAX_LANES]; 6];
            for (col, x) in v.iter_mut().zip([d0, f0, e30, penetration, f, e3]) {
                x.write_lanes(col);
            }
            self.lane_events(n, todo, t0, t, &v);
            self.sync_state();
        }

        self.peak = max(f, self.peak);
        let in_ss = nf.ge(self.ss_start);
        let e = f - self.desired_force;
        self.ss.0 = T::select(in_ss, self.ss.0 + e, self.ss.0);
        self.ss.1 = T::select(in_ss, self.ss.1 + e * e, self.ss.1);
        self.ss.2 = T::select(in_ss, max(crate::model::real::abs(e), self.ss.2), self.ss.2);
        self.ss.3 = T::select(in_ss, self.ss.3 + s(1.0), self.ss.3);
        let in_joint = nf.ge(self.joint_start);
        for (m, e) in self.joint_max.iter_mut().zip(joint_err) {
            *m = T::select(in_joint, max(crate::model::real::abs(e), *m), *m);
        }
        self.prev = Some((t, penetration, f, e3));
    }

    /// The scalar event handling of the lanes in `todo`; `v` holds, per lane,
    /// `δ, f_n, |e3|` at the previous point, then at this one.
    #[cold]
    #[inline(never)]
    fn lane_events(&mut self, n: usize, todo: u32, t0: f64, t: f64, v: &[[f64; MAX_LANES]; 6]) {
        for (l, (ev, cfg)) in self.events.iter_mut().zip(&self.cfg).enumerate() {
            if (todo >> l) & 1 != 0 {
                ev.observe(cfg, n, (t0, v[0][l], v[1][l], v[2][l]), (t, v[3][l], v[4][l], v[5][l]));
            }
        }
    }

    /// Rebuilds the lane masks of the events' state from the lanes.
    fn sync_state(&mut self) {
        let ev = &self.events;
        let mask = |f: fn(&Events) -> bool| crate::model::real::mask::<T>(ev.iter().map(f));
        self.state = [
            mask(|e| e.in_contact),
            mask(|e| e.contact_time.is_some()),
            mask(|e| e.contact_time.is_some() && e.rise_at.is_none()),
            mask(|e| e.in_band),
            mask(|e| e.j3_in),
        ];
    }

    /// The metrics of `lane` after the last grid point.
    pub fn finish(&self, lane: usize) -> Metrics {
        let ev = &self.events[lane];
        let fd = self.cfg[lane].desired_force;
        let tc = ev.contact_time;
        let peak = self.peak.lane(lane);
        let n = self.ss.3.lane(lane).max(1.0);
        let joint_max = self.joint_max.map(|m| m.lane(lane));
        Metrics {
            contact_time: tc,
            engage_time: ev.engage_time,
            rise_time: tc.and_then(|tc| ev.rise_at.map(|t| t - tc)),
            peak_force: Some(peak),
            overshoot_pct: Some((peak - fd) / fd * 100.0),
            settling_time: tc.filter(|_| ev.in_band).map(|tc| ev.band_entry - tc),
            ss_error_mean: Some(self.ss.0.lane(lane) / n),
            ss_error_rms: Some((self.ss.1.lane(lane) / n).sqrt()),
            ss_error_max_abs: Some(self.ss.2.lane(lane)),
            joint1_error_max_deg: Some(joint_max[0].to_degrees()),
            joint2_error_max_mm: Some(joint_max[1] * 1e3),
            joint3_error_max_deg: Some(joint_max[2].to_degrees()),
            joint3_settle_time: ev.j3_in.then_some(ev.j3_entry),
            contact_losses: Some(ev.losses),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> TrackerSettings {
        TrackerSettings { step: 0.1, desired_force: 10.0, band: 0.2, ss_start: 8, joint_start: 2 }
    }

    #[test]
    fn crossings_are_interpolated() {
        // δ: −0.1 at t=0, +0.1 at t=0.1 → contact at 0.05; k = 100 → f = 10 at 0.1.
        let mut tr = Tracker::<f64>::new(&[settings()], 100.0);
        tr.observe(0, 1, -0.1, [0.0; 3]);
        tr.observe(1, 1, 0.1, [0.0; 3]);
        let m = tr.finish(0);
        assert!((m.contact_time.unwrap() - 0.05).abs() < 1e-15);
        // f goes 0 → 10 over [0, 0.1] by the grid (f at t0 is 0): 9 N at t = 0.09.
        assert!((m.rise_time.unwrap() - 0.04).abs() < 1e-12);
        assert_eq!(m.peak_force, Some(10.0));
        assert_eq!(m.overshoot_pct, Some(0.0));
        // Band [9.8, 10.2] entered at the lower edge: t = 0.098.
        assert!((m.settling_time.unwrap() - 0.048).abs() < 1e-12);
    }

    #[test]
    fn losses_window_and_joint_maxima() {
        let mut tr = Tracker::<f64>::new(&[settings()], 100.0);
        let pen = [-0.1, 0.1, 0.12, -0.01, 0.1, 0.1, 0.1, 0.1, 0.11, 0.09, 0.105];
        for (n, &d) in pen.iter().enumerate() {
            let e = if n == 1 { [1.0, 1.0, 1.0] } else { [0.0, 0.001, -0.01] };
            tr.observe(n, 1, d, e);
        }
        let m = tr.finish(0);
        assert_eq!(m.contact_losses, Some(1));
        // Window n = 8, 9, 10: errors +1, −1, +0.5.
        assert!((m.ss_error_mean.unwrap() - 0.5 / 3.0).abs() < 1e-12);
        assert!((m.ss_error_rms.unwrap() - (2.25f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((m.ss_error_max_abs.unwrap() - 1.0).abs() < 1e-12);
        // The 1.0 error at n = 1 is before joint_start.
        assert!((m.joint2_error_max_mm.unwrap() - 1.0).abs() < 1e-12);
        assert!((m.joint3_error_max_deg.unwrap() - 0.01f64.to_degrees()).abs() < 1e-12);
        // Never settled: the force leaves the band at the end.
        assert_eq!(m.settling_time, None);
        assert_eq!(m.joint3_settle_time, None);
    }

    #[test]
    fn from_values_inverts_get() {
        let mut tr = Tracker::<f64>::new(&[settings()], 100.0);
        for (n, d) in [-0.1, 0.1, 0.11, 0.1].into_iter().enumerate() {
            tr.observe(n, 1, d, [0.01, 0.0, 0.02]);
        }
        let m = tr.finish(0);
        assert_eq!(Metrics::from_values(|metric| m.get(metric)), m);
    }

    #[test]
    fn no_contact_leaves_contact_metrics_empty() {
        let mut tr = Tracker::<f64>::new(&[settings()], 100.0);
        for n in 0..10 {
            tr.observe(n, 1, -0.5, [0.0; 3]);
        }
        let m = tr.finish(0);
        assert_eq!((m.contact_time, m.rise_time, m.settling_time), (None, None, None));
        assert_eq!(m.peak_force, Some(0.0));
        assert_eq!(m.joint3_settle_time, Some(0.0));
    }
}

#[cfg(test)]
mod lane_tests {
    use super::*;
    use crate::model::real::Lanes;

    /// A run's grid: penetration and joint errors at point `n`, with contact,
    /// losses, overshoot, band entries and exits, and joint-3 band crossings.
    fn signal(run: usize, n: usize) -> (f64, [f64; 3]) {
        // Five grid points per unit of `x`, so successive events fall on
        // different grid points.
        let (r, x) = (run as f64, n as f64 / 5.0);
        // A damped oscillation about the penetration of F_d: it touches, loses
        // contact once, overshoots, then settles into the band.
        let (k, fd) = (600.0 + 150.0 * r, 10.0 + r);
        let d = fd / k * (1.0 - 2.2 * (-x / 40.0).exp() * (0.25 * x + 0.1 * r).cos());
        let e = [
            0.01 * (0.1 * x + r).cos(),
            1e-4 * (0.2 * x).sin(),
            0.004 * (0.05 * x + 0.3 * r).cos() * (-0.01 * x).exp(),
        ];
        (d, e)
    }

    fn settings(run: usize) -> TrackerSettings {
        TrackerSettings {
            step: 0.01,
            desired_force: 10.0 + run as f64,
            band: 0.5,
            ss_start: 750 + run,
            joint_start: 15,
        }
    }

    fn bits(m: &Metrics) -> Vec<Option<u64>> {
        crate::metrics::Metric::ALL.iter().map(|&k| m.get(k).map(f64::to_bits)).collect()
    }

    /// The metrics of one run computed the plain way: every event test at
    /// every grid point, scalar sums and maxima.
    struct Oracle {
        cfg: TrackerSettings,
        k: f64,
        ev: Events,
        prev: Option<(f64, f64, f64, f64)>,
        peak: f64,
        ss: (f64, f64, f64, usize),
        joint_max: [f64; 3],
    }

    impl Oracle {
        fn new(cfg: TrackerSettings, k: f64) -> Self {
            Oracle { cfg, k, ev: Events::new(), prev: None, peak: 0.0, ss: (0.0, 0.0, 0.0, 0), joint_max: [0.0; 3] }
        }

        fn observe(&mut self, n: usize, d: f64, err: [f64; 3]) {
            let t = n as f64 * self.cfg.step;
            let f = if self.k * d > 0.0 { self.k * d } else { 0.0 };
            let now = (t, d, f, err[2].abs());
            self.ev.observe(&self.cfg, n, self.prev.unwrap_or(now), now);
            self.peak = self.peak.max(f);
            if n >= self.cfg.ss_start {
                let e = f - self.cfg.desired_force;
                self.ss = (self.ss.0 + e, self.ss.1 + e * e, self.ss.2.max(e.abs()), self.ss.3 + 1);
            }
            if n >= self.cfg.joint_start {
                self.joint_max = std::array::from_fn(|i| self.joint_max[i].max(err[i].abs()));
            }
            self.prev = Some(now);
        }

        fn finish(&self) -> Metrics {
            let (ev, fd, n) = (&self.ev, self.cfg.desired_force, self.ss.3.max(1) as f64);
            let tc = ev.contact_time;
            Metrics {
                contact_time: tc,
                engage_time: ev.engage_time,
                rise_time: tc.and_then(|tc| ev.rise_at.map(|t| t - tc)),
                peak_force: Some(self.peak),
                overshoot_pct: Some((self.peak - fd) / fd * 100.0),
                settling_time: tc.filter(|_| ev.in_band).map(|tc| ev.band_entry - tc),
                ss_error_mean: Some(self.ss.0 / n),
                ss_error_rms: Some((self.ss.1 / n).sqrt()),
                ss_error_max_abs: Some(self.ss.2),
                joint1_error_max_deg: Some(self.joint_max[0].to_degrees()),
                joint2_error_max_mm: Some(self.joint_max[1] * 1e3),
                joint3_error_max_deg: Some(self.joint_max[2].to_degrees()),
                joint3_settle_time: ev.j3_in.then_some(ev.j3_entry),
                contact_losses: Some(ev.losses),
            }
        }
    }

    /// Every lane of a `T` tracker against the plain computation of its run,
    /// bit for bit, with a lane that stops early (its bit leaves `live`).
    pub(crate) fn lanes_match_the_scalar_tracker<T: Real>() {
        let n_lanes = T::LANES;
        let k = |run: usize| 600.0 + 150.0 * run as f64;
        let cfg: Vec<TrackerSettings> = (0..n_lanes).map(settings).collect();
        let mut batch = Tracker::<T>::new(&cfg, lanes((0..n_lanes).map(k)));
        let mut single: Vec<Oracle> = (0..n_lanes).map(|r| Oracle::new(settings(r), k(r))).collect();
        let stop = |run: usize| if run == 1 { 600 } else { usize::MAX };
        for n in 0..1500 {
            let sig: Vec<(f64, [f64; 3])> = (0..n_lanes).map(|r| signal(r, n)).collect();
            let live = (0..n_lanes).filter(|&r| n < stop(r)).fold(0, |b, r| b | 1 << r);
            let e: [T; 3] = std::array::from_fn(|i| lanes(sig.iter().map(|s| s.1[i])));
            batch.observe(n, live, lanes(sig.iter().map(|s| s.0)), e);
            if n == 200 {
                batch.engaged(0, 0.4);
                single[0].ev.engage_time = Some(0.4);
            }
            for (r, tr) in single.iter_mut().enumerate() {
                if n < stop(r) {
                    tr.observe(n, sig[r].0, sig[r].1);
                }
            }
        }
        for (r, tr) in single.iter().enumerate() {
            let (one, many) = (tr.finish(), batch.finish(r));
            if r != 1 {
                assert_eq!(bits(&one), bits(&many), "lane {r} of {n_lanes}: {one:?} vs {many:?}");
            }
        }
        // The signals do exercise every event.
        let m = single[0].finish();
        assert!(m.contact_losses.unwrap() > 0 && m.settling_time.is_some() && m.rise_time.is_some(), "{m:?}");
        assert!(m.joint3_settle_time.is_some() && m.engage_time == Some(0.4), "{m:?}");
    }

    #[test]
    fn portable_lanes_match_the_scalar_tracker() {
        lanes_match_the_scalar_tracker::<f64>();
        lanes_match_the_scalar_tracker::<Lanes<4>>();
        lanes_match_the_scalar_tracker::<Lanes<8>>();
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_register_lanes_match_the_scalar_tracker() {
        if is_x86_feature_detected!("avx2") {
            lanes_match_the_scalar_tracker::<crate::model::x86::Avx2x4>();
        } else {
            eprintln!("vector_register_lanes_match_the_scalar_tracker: AVX2 part skipped, this CPU has no AVX2");
        }
        if is_x86_feature_detected!("avx512f") {
            lanes_match_the_scalar_tracker::<crate::model::x86::Avx512x8>();
        } else {
            eprintln!("vector_register_lanes_match_the_scalar_tracker: AVX-512 part skipped, this CPU has no AVX-512F");
        }
    }
}
