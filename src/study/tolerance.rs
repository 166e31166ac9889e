//! The study's tolerance: its `[tolerance]` table, the bounds on metrics,
//! whether a run passes, the bounds it breaks, why runs fail, the violation margin that `search` and
//! `tune` optimise, and the gate verdict that `check`, the summary line and
//! the report share.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use toml::Value;

use super::config::StudyError;
use super::raw::{Ctx, join};
use crate::metrics::{METRIC_NAMES, Metric, Metrics};
use crate::model::thousands;
use crate::requirement::RequirementSet;
use crate::sim::RunOutcome;

/// Upper bounds on metrics, and the statistical gate.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Tolerance {
    /// Metric → bound on its absolute value (in name order).
    pub bounds: BTreeMap<Metric, f64>,
    /// The lower Wilson bound of the pass rate must exceed this.
    pub min_pass_rate: Option<f64>,
    /// Confidence level of the Wilson interval (default 0.95).
    pub confidence: f64,
    /// The `[[requirement]]`s every run must also meet (`ρ ≥ 0`).
    #[serde(skip)]
    pub requirements: RequirementSet,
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
            m if Metric::from_name(m).is_some() => {
                let b = cx.number(&path, val)?;
                if b < 0.0 {
                    return cx.err(path, "a bound on an absolute value must be >= 0");
                }
                tolerance.bounds.insert(Metric::from_name(m).expect("matched"), b);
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

/// A way a run fails the tolerance.
#[derive(Clone, Debug, PartialEq)]
pub enum Violation {
    /// The run did not complete (it diverged, or its reference is
    /// infeasible), so no bound can be checked.
    Diverged,
    /// A bound the run's metric does not meet.
    Bound {
        /// The metric.
        metric: Metric,
        /// Its value (`None`: the metric does not exist for the run).
        value: Option<f64>,
        /// The bound on its absolute value.
        bound: f64,
    },
    /// A requirement the run breaks (`ρ < 0`).
    Requirement {
        /// Its name.
        name: String,
        /// Its robustness, in `unit` (`None`: not recorded for the run).
        rho: Option<f64>,
        /// The unit of `rho`.
        unit: &'static str,
        /// Its scale: the normalised robustness is `ρ / scale`.
        scale: f64,
    },
}

impl Violation {
    /// How far out of tolerance: `|value| / bound` (infinite for a missing
    /// value, a divergence or a zero bound); for a requirement `1 − ρ /
    /// scale`.
    pub fn severity(&self) -> f64 {
        match self {
            Violation::Bound { value: Some(v), bound, .. } if *bound > 0.0 => v.abs() / bound,
            Violation::Requirement { rho: Some(r), scale, .. } if !r.is_nan() => 1.0 - r / scale,
            _ => f64::INFINITY,
        }
    }

    /// The broken bound's metric (`None` for a divergence or a requirement).
    pub fn metric(&self) -> Option<Metric> {
        match self {
            Violation::Diverged | Violation::Requirement { .. } => None,
            Violation::Bound { metric, .. } => Some(*metric),
        }
    }

    /// What was broken: `diverged`, the metric's name, or `req_<name>`.
    pub fn what(&self) -> String {
        match self {
            Violation::Diverged => "diverged".into(),
            Violation::Bound { metric, .. } => metric.name().to_string(),
            Violation::Requirement { name, .. } => format!("req_{name}"),
        }
    }
}

/// `diverged`, `ss_error_max_abs = 0.71 > 0.5`, `rise_time missing`.
impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Violation::Diverged => f.write_str("diverged"),
            Violation::Bound { metric, value: Some(v), bound } => write!(f, "{metric} = {v:.4} > {bound}"),
            Violation::Bound { metric, value: None, .. } => write!(f, "{metric} missing"),
            Violation::Requirement { name, rho: Some(r), unit, .. } => {
                write!(f, "requirement {name}: ρ = {} {unit} < 0", crate::model::short(*r))
            }
            Violation::Requirement { name, rho: None, .. } => write!(f, "requirement {name}: ρ missing"),
        }
    }
}

impl Tolerance {
    /// The bounds `outcome` breaks (a run that did not complete breaks
    /// [`Violation::Diverged`] alone).
    pub fn violations(&self, outcome: &RunOutcome) -> Vec<Violation> {
        if outcome.diverged() {
            return vec![Violation::Diverged];
        }
        self.violations_of_run(&outcome.metrics, &outcome.requirements)
    }

    /// The bounds `m` breaks (a missing metric breaks its bound), then the
    /// requirements whose robustness in `rho` is below 0 or missing, in file
    /// order.
    pub fn violations_of_run(&self, m: &Metrics, rho: &[f64]) -> Vec<Violation> {
        let mut v = self.violations_of(m);
        for (i, r) in self.requirements.list().iter().enumerate() {
            let value = rho.get(i).copied();
            if !value.is_some_and(|x| x >= 0.0) {
                v.push(Violation::Requirement { name: r.name.clone(), rho: value, unit: r.unit(), scale: r.scale });
            }
        }
        v
    }

    /// The bounds `m` breaks; a missing metric breaks its bound.
    pub fn violations_of(&self, m: &Metrics) -> Vec<Violation> {
        self.bounds
            .iter()
            .filter_map(|(&metric, &bound)| {
                let value = m.get(metric);
                match value {
                    Some(v) if v.abs() <= bound => None,
                    _ => Some(Violation::Bound { metric, value, bound }),
                }
            })
            .collect()
    }

    /// Whether `outcome` passes: it completed, every bound holds and every
    /// requirement's robustness is `≥ 0`.
    pub fn passes(&self, outcome: &RunOutcome) -> bool {
        self.violations(outcome).is_empty()
    }

    /// Whether a run can fail other than by diverging: some bound or
    /// requirement.
    pub fn has_criteria(&self) -> bool {
        !self.bounds.is_empty() || !self.requirements.is_empty()
    }

    /// The bounds as `|ss_error_max_abs| ≤ 0.5`, then the requirements as
    /// `holds (always[8, 10] abs(e) <= 0.5)` (`sep` between them).
    pub fn describe(&self, le: &str, sep: &str) -> String {
        let mut b: Vec<String> = self.bounds.iter().map(|(m, b)| format!("|{m}| {le} {b}")).collect();
        b.extend(self.requirements.list().iter().map(|r| format!("{} ({})", r.name, r.text)));
        b.join(sep)
    }
}

/// The gate verdict on a gain set's runs: `passed` of `runs` pass, and the
/// lower Wilson bound of the pass rate at the tolerance's confidence must
/// exceed `min_pass_rate` (or, without one, every run must pass).
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    /// Runs counted.
    pub runs: u64,
    /// Runs that pass.
    pub passed: u64,
    /// The Wilson interval of the pass rate.
    pub interval: (f64, f64),
    /// Its confidence level.
    pub confidence: f64,
    /// The rule: the lower bound must exceed this (`None`: every run must pass).
    pub min_pass_rate: Option<f64>,
    /// Whether the gate holds.
    pub holds: bool,
}

impl Tolerance {
    /// The gate verdict on `passed` of `runs`, whose pass rate has the
    /// Wilson `interval` at [`Tolerance::confidence`] (computed by the
    /// caller: statistics live in `analysis`).
    pub fn verdict(&self, passed: u64, runs: u64, interval: (f64, f64)) -> Verdict {
        let holds = match self.min_pass_rate {
            Some(p) => interval.0 > p,
            None => passed == runs,
        };
        Verdict { runs, passed, interval, confidence: self.confidence, min_pass_rate: self.min_pass_rate, holds }
    }
}

impl Verdict {
    /// `lower 95 % Wilson bound 0.9921 > min_pass_rate 0.99 → PASS`, or
    /// `every run must pass → FAIL`.
    pub fn line(&self) -> String {
        let word = if self.holds { "PASS" } else { "FAIL" };
        match self.min_pass_rate {
            Some(min) => format!(
                "lower {:.0} % Wilson bound {:.4} {} min_pass_rate {min} → {word}",
                self.confidence * 100.0,
                self.interval.0,
                if self.holds { ">" } else { "≤" },
            ),
            None => format!("every run must pass → {word}"),
        }
    }
}

/// Why the failing runs of a gain set fail, each failing run counted once in
/// the first category that applies: diverged, never touched the wall,
/// touched but never engaged the force loop (a graze), lost contact, else the
/// bound it breaks worst, else the first requirement it breaks. Also how many runs (passing or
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
    /// Failing runs that touched the wall but whose force loop never latched
    /// (a graze: the contact never reached the threshold for long enough).
    pub never_engaged: u64,
    /// Failing runs that lost contact after touching.
    pub lost_contact: u64,
    /// The other failing runs, by the bound each breaks worst.
    pub broke: BTreeMap<Metric, u64>,
    /// The failing runs that break no bound, by the first requirement (in
    /// file order) each breaks.
    pub broke_requirement: BTreeMap<String, u64>,
    /// Runs whose force loop engaged before they touched the wall (a bias or
    /// noise above the contact threshold).
    pub engaged_before_contact: u64,
}

/// Why a run fails: the first of these that applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Failure {
    /// It did not complete (diverged, or its reference is infeasible).
    Diverged,
    /// It never touched the wall.
    NeverTouched,
    /// It touched the wall, but its force loop never latched (a graze).
    NeverEngaged,
    /// It lost contact after touching (under a `contact_losses` bound).
    LostContact,
    /// It broke this bound worst (largest [`Violation::severity`]).
    Broke(Metric),
    /// It broke no bound, and this requirement first (its index in file
    /// order).
    BrokeRequirement(usize),
}

/// What a run's [`Failure`] depends on, gathered from its outcome
/// ([`RunFacts::of`]) or a table's columns one at a time (the summary), so
/// both classify a run by the one rule of [`RunFacts::failure`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunFacts {
    /// It completed.
    pub completed: bool,
    /// It touched the wall.
    pub touched: bool,
    /// Its force loop latched.
    pub engaged: bool,
    /// It lost contact after touching.
    pub lost_contact: bool,
    /// Its force loop engaged before it touched the wall.
    pub engaged_before_contact: bool,
    /// The worst bound it breaks so far: severity and metric.
    pub worst: Option<(f64, Metric)>,
    /// The first requirement (in file order) it breaks.
    pub first_requirement: Option<usize>,
}

impl RunFacts {
    /// The facts of `outcome` under `tol`.
    pub fn of(tol: &Tolerance, outcome: &RunOutcome) -> RunFacts {
        let m = &outcome.metrics;
        let mut f = RunFacts {
            completed: !outcome.diverged(),
            lost_contact: m.contact_losses.is_some_and(|n| n > 0),
            ..RunFacts::default()
        };
        f.times(m.engage_time, m.contact_time);
        for (&metric, &bound) in &tol.bounds {
            f.bound(metric, bound, m.get(metric));
        }
        for i in 0..tol.requirements.len() {
            f.requirement(i, outcome.requirements.get(i).copied());
        }
        f
    }

    /// Notes the run's robustness `rho` of requirement `i`; call in file
    /// order.
    pub fn requirement(&mut self, i: usize, rho: Option<f64>) {
        if self.first_requirement.is_none() && !rho.is_some_and(|r| r >= 0.0) {
            self.first_requirement = Some(i);
        }
    }

    /// Notes the run's engage and first-contact times.
    pub fn times(&mut self, engage: Option<f64>, contact: Option<f64>) {
        self.touched = contact.is_some();
        self.engaged = engage.is_some();
        self.engaged_before_contact = engage.is_some_and(|e| contact.is_none_or(|c| e < c));
    }

    /// Notes the run's `value` of `metric` under `bound`; call in the
    /// bounds' order (a tie goes to the later bound).
    pub fn bound(&mut self, metric: Metric, bound: f64, value: Option<f64>) {
        if value.is_some_and(|v| v.abs() <= bound) {
            return;
        }
        let severity = Violation::Bound { metric, value, bound }.severity();
        if self.worst.is_none_or(|(s, _)| severity >= s) {
            self.worst = Some((severity, metric));
        }
    }

    /// Why the run fails (`None`: it passes).
    pub fn failure(&self, tol: &Tolerance) -> Option<Failure> {
        if !self.completed {
            Some(Failure::Diverged)
        } else if self.worst.is_none() && self.first_requirement.is_none() {
            None
        } else if !self.touched {
            Some(Failure::NeverTouched)
        } else if !self.engaged {
            Some(Failure::NeverEngaged)
        } else if self.lost_contact && tol.bounds.contains_key(&Metric::ContactLosses) {
            Some(Failure::LostContact)
        } else if let Some((_, m)) = self.worst {
            Some(Failure::Broke(m))
        } else {
            self.first_requirement.map(Failure::BrokeRequirement)
        }
    }
}

impl FailureCounts {
    /// Counts one run.
    pub fn add(&mut self, tol: &Tolerance, outcome: &RunOutcome) {
        let facts = RunFacts::of(tol, outcome);
        self.add_facts(tol, &facts);
    }

    /// Counts one run by its facts.
    pub fn add_facts(&mut self, tol: &Tolerance, facts: &RunFacts) {
        self.runs += 1;
        if facts.completed && facts.engaged_before_contact {
            self.engaged_before_contact += 1;
        }
        let Some(failure) = facts.failure(tol) else { return };
        self.failing += 1;
        match failure {
            Failure::Diverged => self.diverged += 1,
            Failure::NeverTouched => self.never_touched += 1,
            Failure::NeverEngaged => self.never_engaged += 1,
            Failure::LostContact => self.lost_contact += 1,
            Failure::Broke(m) => *self.broke.entry(m).or_insert(0) += 1,
            Failure::BrokeRequirement(i) => {
                let name = tol.requirements.list()[i].name.clone();
                *self.broke_requirement.entry(name).or_insert(0) += 1;
            }
        }
    }

    /// `4,316 never touched the wall, 120 touched but never engaged, 42 broke
    /// ss_error_max_abs`
    /// (empty when nothing fails).
    pub fn describe(&self) -> String {
        let causes = self.causes();
        match (self.diverged, causes.is_empty()) {
            (0, _) => causes,
            (d, true) => format!("{} diverged", thousands(d)),
            (d, false) => format!("{} diverged, {causes}", thousands(d)),
        }
    }

    /// [`FailureCounts::describe`] without the divergences (for a line that
    /// says them on their own).
    pub fn causes(&self) -> String {
        let mut parts = Vec::new();
        if self.never_touched > 0 {
            parts.push(format!("{} never touched the wall", thousands(self.never_touched)));
        }
        if self.never_engaged > 0 {
            parts.push(format!("{} touched but never engaged", thousands(self.never_engaged)));
        }
        if self.lost_contact > 0 {
            parts.push(format!("{} lost contact", thousands(self.lost_contact)));
        }
        let mut broke: Vec<(&Metric, &u64)> = self.broke.iter().collect();
        broke.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
        for (metric, n) in broke {
            parts.push(format!("{} broke {metric}", thousands(*n)));
        }
        let mut broke: Vec<(&String, &u64)> = self.broke_requirement.iter().collect();
        broke.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
        for (name, n) in broke {
            parts.push(format!("{} broke requirement {name}", thousands(*n)));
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
pub fn margins(tol: &Tolerance, outcome: &RunOutcome) -> Vec<(Metric, f64)> {
    tol.bounds
        .iter()
        .map(|(&metric, &bound)| {
            let m = match outcome.metrics.get(metric) {
                _ if outcome.diverged() => MISSING_MARGIN,
                None => MISSING_MARGIN,
                Some(v) if bound > 0.0 => (v.abs() - bound) / bound,
                Some(0.0) => -1.0,
                Some(v) => v.abs(),
            };
            (metric, m)
        })
        .collect()
}

/// The margin of each requirement of `tol` for `outcome`: `−ρ / scale`
/// (positive: broken; `ρ = 0` holds at margin 0), [`MISSING_MARGIN`] for a
/// run that did not complete or whose robustness is missing or NaN.
pub fn requirement_margins(tol: &Tolerance, outcome: &RunOutcome) -> Vec<f64> {
    tol.requirements
        .list()
        .iter()
        .enumerate()
        .map(|(i, r)| match outcome.requirements.get(i) {
            _ if outcome.diverged() => MISSING_MARGIN,
            Some(rho) if !rho.is_nan() => -rho / r.scale,
            _ => MISSING_MARGIN,
        })
        .collect()
}

/// The objective: the largest of [`margins`] and [`requirement_margins`]
/// (positive: the run fails; a diverged run: [`MISSING_MARGIN`]).
pub fn margin(tol: &Tolerance, outcome: &RunOutcome) -> f64 {
    if outcome.diverged() {
        return MISSING_MARGIN;
    }
    margins(tol, outcome)
        .into_iter()
        .map(|(_, m)| m)
        .chain(requirement_margins(tol, outcome))
        .fold(f64::NEG_INFINITY, f64::max)
}

/// What `outcome` breaks: the bounds whose margin is positive (by metric
/// name), then the requirements (`req_<name>`) whose robustness is below 0.
pub fn violated(tol: &Tolerance, outcome: &RunOutcome) -> Vec<String> {
    let mut v: Vec<String> =
        margins(tol, outcome).into_iter().filter(|(_, m)| *m > 0.0).map(|(n, _)| n.name().to_string()).collect();
    for (r, m) in tol.requirements.list().iter().zip(requirement_margins(tol, outcome)) {
        if m > 0.0 {
            v.push(r.column());
        }
    }
    v
}

/// `ss_error_max_abs, contact_losses`.
pub fn names(what: &[String]) -> String {
    what.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tol(bounds: &[(Metric, f64)]) -> Tolerance {
        Tolerance { bounds: bounds.iter().copied().collect(), ..Tolerance::default() }
    }

    #[test]
    fn margins_are_relative_a_held_zero_bound_says_nothing_and_missing_is_fixed() {
        let t = tol(&[(Metric::SsErrorMaxAbs, 0.5), (Metric::ContactLosses, 0.0)]);
        let mut o = RunOutcome::completed(Metrics {
            ss_error_max_abs: Some(-0.75),
            contact_losses: Some(2),
            ..Metrics::default()
        });
        assert_eq!(margins(&t, &o), vec![(Metric::ContactLosses, 2.0), (Metric::SsErrorMaxAbs, 0.5)]);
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
