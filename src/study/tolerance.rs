//! The study's tolerance: its `[tolerance]` table, the bounds on metrics,
//! whether a run passes, the bounds it breaks, and the violation margin that
//! `search` maximizes.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use toml::Value;

use super::config::StudyError;
use super::raw::{Ctx, join};
use crate::metrics::{METRIC_NAMES, Metrics};
use crate::sim::RunOutcome;

/// Upper bounds on metrics, and the statistical gate.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Tolerance {
    /// Metric name → bound on its absolute value.
    pub bounds: BTreeMap<String, f64>,
    /// The lower Wilson bound of the pass rate must exceed this.
    pub min_pass_rate: Option<f64>,
    /// Confidence level of the Wilson interval (default 0.95).
    pub confidence: f64,
}

/// Reads `[tolerance]`: a bound (>= 0) on the absolute value of each named
/// metric, the `min_pass_rate` gate (below 1) and its `confidence` (default
/// 0.95). Each key is checked in the table's order.
pub(super) fn parse_tolerance(cx: &Ctx, v: Option<&Value>) -> Result<Tolerance, StudyError> {
    let mut tolerance = Tolerance { confidence: 0.95, ..Tolerance::default() };
    let Some(v) = v else { return Ok(tolerance) };
    for (key, val) in cx.table("tolerance", v)? {
        let path = join("tolerance", key);
        match key.as_str() {
            "min_pass_rate" => {
                let r = cx.number(&path, val)?;
                if !(0.0..1.0).contains(&r) {
                    return cx.err(
                        path,
                        if r == 1.0 {
                            "1 can never be passed: the gate needs the lower Wilson bound to exceed it, \
                             and that bound is below 1 for any finite number of runs; use a value below 1, \
                             or drop min_pass_rate to require every run to pass"
                        } else {
                            "must be within 0–1 (below 1)"
                        },
                    );
                }
                tolerance.min_pass_rate = Some(r);
            }
            "confidence" => {
                let c = cx.number(&path, val)?;
                if !(c > 0.0 && c < 1.0) {
                    return cx.err(path, "must be strictly between 0 and 1");
                }
                tolerance.confidence = c;
            }
            m if METRIC_NAMES.contains(&m) => {
                let b = cx.number(&path, val)?;
                if b < 0.0 {
                    return cx.err(path, "a bound on an absolute value must be >= 0");
                }
                tolerance.bounds.insert(m.to_string(), b);
            }
            other => {
                return cx.unknown(
                    "tolerance",
                    other,
                    METRIC_NAMES.iter().copied().chain(["min_pass_rate", "confidence"]),
                    "metric",
                );
            }
        }
    }
    Ok(tolerance)
}

/// A bound a run does not meet.
#[derive(Clone, Debug, PartialEq)]
pub struct Violation {
    /// The metric (or `diverged`).
    pub metric: String,
    /// Its value (`None`: the metric does not exist for the run).
    pub value: Option<f64>,
    /// The bound on its absolute value.
    pub bound: f64,
}

impl Violation {
    /// How far out of tolerance: `|value| / bound` (infinite for a missing
    /// value, a divergence or a zero bound).
    pub fn severity(&self) -> f64 {
        match self.value {
            Some(v) if self.bound > 0.0 => v.abs() / self.bound,
            _ => f64::INFINITY,
        }
    }
}

impl Tolerance {
    /// The bounds `outcome` breaks (a diverged run breaks `diverged`).
    pub fn violations(&self, outcome: &RunOutcome) -> Vec<Violation> {
        if outcome.diverged {
            return vec![Violation { metric: "diverged".into(), value: None, bound: 0.0 }];
        }
        self.violations_of(&outcome.metrics)
    }

    /// The bounds `m` breaks; a missing metric breaks its bound.
    pub fn violations_of(&self, m: &Metrics) -> Vec<Violation> {
        self.bounds
            .iter()
            .filter_map(|(name, &bound)| {
                let value = m.get(name);
                match value {
                    Some(v) if v.abs() <= bound => None,
                    _ => Some(Violation { metric: name.clone(), value, bound }),
                }
            })
            .collect()
    }

    /// Whether `outcome` passes: not diverged and every bound holds.
    pub fn passes(&self, outcome: &RunOutcome) -> bool {
        self.violations(outcome).is_empty()
    }
}

/// Why the failing runs of a gain set fail, each failing run counted once in
/// the first category that applies: diverged, never touched the wall, lost
/// contact, else the bound it breaks worst. Also how many runs (passing or
/// not) engaged the force loop before touching the wall.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FailureCounts {
    /// Runs counted.
    pub runs: u64,
    /// Runs that fail.
    pub failing: u64,
    /// Failing runs that diverged.
    pub diverged: u64,
    /// Failing runs that never touched the wall.
    pub never_touched: u64,
    /// Failing runs that lost contact after touching.
    pub lost_contact: u64,
    /// The other failing runs, by the bound each breaks worst.
    pub broke: BTreeMap<String, u64>,
    /// Runs whose force loop engaged before they touched the wall (a bias or
    /// noise above the contact threshold).
    pub engaged_before_contact: u64,
}

impl FailureCounts {
    /// Counts one run.
    pub fn add(&mut self, tol: &Tolerance, outcome: &RunOutcome) {
        self.runs += 1;
        let m = &outcome.metrics;
        if !outcome.diverged && m.engage_time.is_some_and(|e| m.contact_time.is_none_or(|c| e < c)) {
            self.engaged_before_contact += 1;
        }
        if tol.passes(outcome) {
            return;
        }
        self.failing += 1;
        if outcome.diverged {
            self.diverged += 1;
        } else if m.contact_time.is_none() {
            self.never_touched += 1;
        } else if m.contact_losses.is_some_and(|n| n > 0) && tol.bounds.contains_key("contact_losses") {
            self.lost_contact += 1;
        } else {
            let worst = tol
                .violations_of(m)
                .into_iter()
                .max_by(|a, b| a.severity().total_cmp(&b.severity()))
                .map_or_else(|| "a bound".to_string(), |v| v.metric);
            *self.broke.entry(worst).or_insert(0) += 1;
        }
    }

    /// `4436 never touched the wall, 36 lost contact, 42 broke ss_error_max_abs`
    /// (empty when nothing fails).
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.diverged > 0 {
            parts.push(format!("{} diverged", self.diverged));
        }
        if self.never_touched > 0 {
            parts.push(format!("{} never touched the wall", self.never_touched));
        }
        if self.lost_contact > 0 {
            parts.push(format!("{} lost contact", self.lost_contact));
        }
        let mut broke: Vec<(&String, &u64)> = self.broke.iter().collect();
        broke.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
        for (metric, n) in broke {
            parts.push(format!("{n} broke {metric}"));
        }
        parts.join(", ")
    }

    /// A warning when more than 5 % of the runs engaged before contact.
    pub fn warning(&self) -> Option<String> {
        (self.engaged_before_contact * 20 > self.runs).then(|| {
            format!(
                "{} of {} runs engaged the force loop before touching the wall: the sensor's noise or bias is above \
                 the contact threshold (raise contact_threshold or engage_samples)",
                self.engaged_before_contact, self.runs
            )
        })
    }
}

/// The margin of a diverged run or of a run missing a bounded metric.
pub const MISSING_MARGIN: f64 = 1e3;

/// The violation margin of each bound of `tol` for `outcome`:
/// `(|metric| − bound) / bound` for a bound above zero (negative inside the
/// tolerance, down to −1), and for a zero bound (`contact_losses = 0`) −1
/// while it holds and `|metric|` when broken, so a held zero bound never
/// masks the continuous margins of the others; [`MISSING_MARGIN`] for a
/// missing metric or a diverged run.
pub fn margins(tol: &Tolerance, outcome: &RunOutcome) -> Vec<(String, f64)> {
    tol.bounds
        .iter()
        .map(|(name, &bound)| {
            let m = match outcome.metrics.get(name) {
                _ if outcome.diverged => MISSING_MARGIN,
                None => MISSING_MARGIN,
                Some(v) if bound > 0.0 => (v.abs() - bound) / bound,
                Some(0.0) => -1.0,
                Some(v) => v.abs(),
            };
            (name.clone(), m)
        })
        .collect()
}

/// The objective: the largest of [`margins`] (positive: the run fails).
pub fn margin(tol: &Tolerance, outcome: &RunOutcome) -> f64 {
    margins(tol, outcome).into_iter().map(|(_, m)| m).fold(f64::NEG_INFINITY, f64::max)
}

/// The bounds `outcome` breaks (margin > 0), by metric name.
pub fn violated(tol: &Tolerance, outcome: &RunOutcome) -> Vec<String> {
    margins(tol, outcome).into_iter().filter(|(_, m)| *m > 0.0).map(|(n, _)| n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tol(bounds: &[(&str, f64)]) -> Tolerance {
        Tolerance { bounds: bounds.iter().map(|(n, b)| (n.to_string(), *b)).collect(), ..Tolerance::default() }
    }

    #[test]
    fn margins_are_relative_a_held_zero_bound_says_nothing_and_missing_is_fixed() {
        let t = tol(&[("ss_error_max_abs", 0.5), ("contact_losses", 0.0)]);
        let mut o = RunOutcome {
            metrics: Metrics { ss_error_max_abs: Some(-0.75), contact_losses: Some(2), ..Metrics::default() },
            diverged: false,
        };
        assert_eq!(margins(&t, &o), vec![("contact_losses".into(), 2.0), ("ss_error_max_abs".into(), 0.5)]);
        assert_eq!(margin(&t, &o), 2.0);
        // Inside the tolerance the continuous margin decides, not the held count.
        o.metrics.contact_losses = Some(0);
        o.metrics.ss_error_max_abs = Some(0.25);
        assert_eq!(margin(&t, &o), -0.5);
        o.metrics.ss_error_max_abs = Some(0.4);
        assert!((margin(&t, &o) + 0.2).abs() < 1e-15, "a worse run has a larger margin");
        assert!(violated(&t, &o).is_empty() && t.passes(&o));
        o.metrics.ss_error_max_abs = Some(0.0);
        assert_eq!(margin(&t, &o), -1.0);
        o.metrics.ss_error_max_abs = None;
        assert_eq!(margin(&t, &o), MISSING_MARGIN);
        assert_eq!(violated(&t, &o), vec!["ss_error_max_abs".to_string()]);
        assert_eq!(margin(&t, &RunOutcome::divergent()), MISSING_MARGIN);
        // Pass and margin agree: a run passes exactly when its margin is <= 0.
        for (ss, losses) in [(0.5, 0), (0.5000001, 0), (0.1, 1), (0.0, 0)] {
            o.metrics.ss_error_max_abs = Some(ss);
            o.metrics.contact_losses = Some(losses);
            assert_eq!(t.passes(&o), margin(&t, &o) <= 0.0, "{ss} {losses}");
        }
    }
}
