//! One run's metrics (MODEL.md, "Metrics of one run"), accumulated on the fly
//! on the integrator grid so no trace is needed.
//!
//! Forces are the true normal force `f_n = max(0, k δ)`, never the sensor's.
//! Crossing times (first contact, 90 % of `F_d`, settling-band entry, joint-3
//! band entry) are linearly interpolated between grid points. Errors are
//! signed as `f_n − F_d` (positive: pushing too hard) and `q − q_ref`.

use serde::Serialize;

/// Joint-3 band for `joint3_settle_time` (MODEL.md: 0.1°), in radians.
pub const JOINT3_SETTLE_TOL: f64 = 0.1 * std::f64::consts::PI / 180.0;

/// The metrics of one run. `None` where a metric does not exist for the run
/// (never touched, never settled, never engaged) and for every metric of a
/// diverged run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Metrics {
    /// First time the true normal force is positive (s).
    pub contact_time: Option<f64>,
    /// Control sample at which the force loop latched (s).
    pub engage_time: Option<f64>,
    /// From first contact until `f_n` first reaches 90 % of `F_d` (s).
    pub rise_time: Option<f64>,
    /// Largest true normal force (N); 0 for a run that never touches the
    /// wall (its overshoot is then −100 %).
    pub peak_force: Option<f64>,
    /// `(peak_force − F_d) / F_d` (%).
    pub overshoot_pct: Option<f64>,
    /// From first contact to the last entry into the settling band, if the
    /// force stays in the band to the end (s).
    pub settling_time: Option<f64>,
    /// Mean of `f_n − F_d` over the final window (N).
    pub ss_error_mean: Option<f64>,
    /// RMS of `f_n − F_d` over the final window (N).
    pub ss_error_rms: Option<f64>,
    /// Largest `|f_n − F_d|` over the final window (N).
    pub ss_error_max_abs: Option<f64>,
    /// Largest `|θ1 − θ1_ref|` after `joint_error_skip` (°).
    pub joint1_error_max_deg: Option<f64>,
    /// Largest `|d2 − d2_ref|` after `joint_error_skip` (mm).
    pub joint2_error_max_mm: Option<f64>,
    /// Largest `|θ3 − θ3_ref|` after `joint_error_skip` (°).
    pub joint3_error_max_deg: Option<f64>,
    /// Time from which `|θ3 − θ3_ref|` stays within 0.1° to the end (s).
    pub joint3_settle_time: Option<f64>,
    /// Times contact was lost after first contact.
    pub contact_losses: Option<u32>,
}

/// Names of the metrics, in table-column order.
pub const METRIC_NAMES: [&str; 14] = [
    "contact_time",
    "engage_time",
    "rise_time",
    "peak_force",
    "overshoot_pct",
    "settling_time",
    "ss_error_mean",
    "ss_error_rms",
    "ss_error_max_abs",
    "joint1_error_max_deg",
    "joint2_error_max_mm",
    "joint3_error_max_deg",
    "joint3_settle_time",
    "contact_losses",
];

impl Metrics {
    /// Metrics from their values by name (`contact_losses` rounded to a count),
    /// e.g. read back from a table.
    pub fn from_values(mut value: impl FnMut(&str) -> Option<f64>) -> Metrics {
        Metrics {
            contact_time: value("contact_time"),
            engage_time: value("engage_time"),
            rise_time: value("rise_time"),
            peak_force: value("peak_force"),
            overshoot_pct: value("overshoot_pct"),
            settling_time: value("settling_time"),
            ss_error_mean: value("ss_error_mean"),
            ss_error_rms: value("ss_error_rms"),
            ss_error_max_abs: value("ss_error_max_abs"),
            joint1_error_max_deg: value("joint1_error_max_deg"),
            joint2_error_max_mm: value("joint2_error_max_mm"),
            joint3_error_max_deg: value("joint3_error_max_deg"),
            joint3_settle_time: value("joint3_settle_time"),
            contact_losses: value("contact_losses").map(|v| v.round() as u32),
        }
    }

    /// The metric called `name` as `f64` (`contact_losses` converted).
    pub fn get(&self, name: &str) -> Option<f64> {
        match name {
            "contact_time" => self.contact_time,
            "engage_time" => self.engage_time,
            "rise_time" => self.rise_time,
            "peak_force" => self.peak_force,
            "overshoot_pct" => self.overshoot_pct,
            "settling_time" => self.settling_time,
            "ss_error_mean" => self.ss_error_mean,
            "ss_error_rms" => self.ss_error_rms,
            "ss_error_max_abs" => self.ss_error_max_abs,
            "joint1_error_max_deg" => self.joint1_error_max_deg,
            "joint2_error_max_mm" => self.joint2_error_max_mm,
            "joint3_error_max_deg" => self.joint3_error_max_deg,
            "joint3_settle_time" => self.joint3_settle_time,
            "contact_losses" => self.contact_losses.map(f64::from),
            _ => None,
        }
    }
}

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

/// Running state of the metrics of one run.
#[derive(Clone, Debug)]
pub struct Tracker {
    cfg: TrackerSettings,
    prev: Option<(f64, f64, f64, f64)>, // t, δ, f_n, |e3|
    contact_time: Option<f64>,
    in_contact: bool,
    losses: u32,
    rise_at: Option<f64>,
    peak: f64,
    in_band: bool,
    band_entry: f64,
    ss: (f64, f64, f64, usize), // sum, sum of squares, max |e|, count
    joint_max: [f64; 3],
    j3_in: bool,
    j3_entry: f64,
    engage_time: Option<f64>,
}

/// Time where a linear segment from `(t0, v0)` to `(t1, v1)` reaches `level`.
#[inline]
fn cross(t0: f64, v0: f64, t1: f64, v1: f64, level: f64) -> f64 {
    if v1 == v0 { t1 } else { (t0 + (t1 - t0) * (level - v0) / (v1 - v0)).clamp(t0, t1) }
}

impl Tracker {
    /// A tracker before the first grid point.
    pub fn new(cfg: TrackerSettings) -> Self {
        Tracker {
            cfg,
            prev: None,
            contact_time: None,
            in_contact: false,
            losses: 0,
            rise_at: None,
            peak: 0.0,
            in_band: false,
            band_entry: 0.0,
            ss: (0.0, 0.0, 0.0, 0),
            joint_max: [0.0; 3],
            j3_in: false,
            j3_entry: 0.0,
            engage_time: None,
        }
    }

    /// Records that the force loop engaged at time `t` (s).
    pub fn engaged(&mut self, t: f64) {
        self.engage_time.get_or_insert(t);
    }

    /// Observes grid point `n` (time `n h`): penetration `δ` (m), true
    /// stiffness `k` (N/m) and joint errors `q − q_ref`.
    #[inline]
    pub fn observe(&mut self, n: usize, penetration: f64, stiffness: f64, joint_err: [f64; 3]) {
        let cfg = self.cfg;
        let t = n as f64 * cfg.step;
        let f = (stiffness * penetration).max(0.0);
        let e3 = joint_err[2].abs();
        let (t0, d0, f0, e30) = self.prev.unwrap_or((t, penetration, f, e3));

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
        self.peak = self.peak.max(f);

        if n >= cfg.ss_start {
            let e = f - cfg.desired_force;
            self.ss.0 += e;
            self.ss.1 += e * e;
            self.ss.2 = self.ss.2.max(e.abs());
            self.ss.3 += 1;
        }
        if n >= cfg.joint_start {
            let [a, b, c] = joint_err.map(f64::abs);
            let m = &mut self.joint_max;
            (m[0], m[1], m[2]) = (m[0].max(a), m[1].max(b), m[2].max(c));
        }
        let j3_inside = e3 <= JOINT3_SETTLE_TOL;
        if j3_inside && !self.j3_in {
            self.j3_entry = if n == 0 { 0.0 } else { cross(t0, e30, t, e3, JOINT3_SETTLE_TOL) };
        }
        self.j3_in = j3_inside;
        self.prev = Some((t, penetration, f, e3));
    }

    /// The metrics after the last grid point.
    pub fn finish(&self) -> Metrics {
        let fd = self.cfg.desired_force;
        let tc = self.contact_time;
        let n = self.ss.3.max(1) as f64;
        Metrics {
            contact_time: tc,
            engage_time: self.engage_time,
            rise_time: tc.and_then(|tc| self.rise_at.map(|t| t - tc)),
            peak_force: Some(self.peak),
            overshoot_pct: Some((self.peak - fd) / fd * 100.0),
            settling_time: tc.filter(|_| self.in_band).map(|tc| self.band_entry - tc),
            ss_error_mean: Some(self.ss.0 / n),
            ss_error_rms: Some((self.ss.1 / n).sqrt()),
            ss_error_max_abs: Some(self.ss.2),
            joint1_error_max_deg: Some(self.joint_max[0].to_degrees()),
            joint2_error_max_mm: Some(self.joint_max[1] * 1e3),
            joint3_error_max_deg: Some(self.joint_max[2].to_degrees()),
            joint3_settle_time: self.j3_in.then_some(self.j3_entry),
            contact_losses: Some(self.losses),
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
        let mut tr = Tracker::new(settings());
        tr.observe(0, -0.1, 100.0, [0.0; 3]);
        tr.observe(1, 0.1, 100.0, [0.0; 3]);
        let m = tr.finish();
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
        let mut tr = Tracker::new(settings());
        let pen = [-0.1, 0.1, 0.12, -0.01, 0.1, 0.1, 0.1, 0.1, 0.11, 0.09, 0.105];
        for (n, &d) in pen.iter().enumerate() {
            let e = if n == 1 { [1.0, 1.0, 1.0] } else { [0.0, 0.001, -0.01] };
            tr.observe(n, d, 100.0, e);
        }
        let m = tr.finish();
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
        let mut tr = Tracker::new(settings());
        for (n, d) in [-0.1, 0.1, 0.11, 0.1].into_iter().enumerate() {
            tr.observe(n, d, 100.0, [0.01, 0.0, 0.02]);
        }
        let m = tr.finish();
        assert_eq!(Metrics::from_values(|name| m.get(name)), m);
    }

    #[test]
    fn no_contact_leaves_contact_metrics_empty() {
        let mut tr = Tracker::new(settings());
        for n in 0..10 {
            tr.observe(n, -0.5, 100.0, [0.0; 3]);
        }
        let m = tr.finish();
        assert_eq!((m.contact_time, m.rise_time, m.settling_time), (None, None, None));
        assert_eq!(m.peak_force, Some(0.0));
        assert_eq!(m.joint3_settle_time, Some(0.0));
    }
}
