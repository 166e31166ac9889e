//! A gain set's verdict, said one way: the line `run` prints from the
//! summary, `check` from the rows it judged, and the report opens each gain
//! set with.

use crate::study::tolerance::{FailureCounts, Tolerance, Verdict};

use super::wilson;

/// A gain set's runs judged: why the failing ones fail, and the gate.
#[derive(Clone, Debug, PartialEq)]
pub struct GainSetVerdict {
    /// Gain set name.
    pub name: String,
    /// Why its failing runs fail (and how many runs it has).
    pub counts: FailureCounts,
    /// The gate on its pass rate (Wilson interval at the tolerance's confidence).
    pub verdict: Verdict,
}

impl GainSetVerdict {
    /// The verdict on a gain set whose runs `counts` counted, by `tol`.
    pub fn new(name: &str, counts: FailureCounts, tol: &Tolerance) -> Self {
        let passed = counts.runs - counts.failing;
        let verdict = tol.verdict(passed, counts.runs, wilson(passed, counts.runs, tol.confidence));
        GainSetVerdict { name: name.to_string(), counts, verdict }
    }

    /// `293 of 400 pass (73.2 % [68.7, 77.4], 95 % Wilson), 0 diverged;
    /// fails: 107 broke ss_error_max_abs` (counts with thousands separators).
    pub fn text(&self) -> String {
        let v = &self.verdict;
        let rate = v.passed as f64 / v.runs.max(1) as f64;
        let causes = self.counts.causes();
        format!(
            "{} of {} pass ({} % [{}, {}], {:.0} % Wilson), {} diverged{}",
            thousands(v.passed),
            thousands(v.runs),
            percent(rate),
            percent(v.interval.0),
            percent(v.interval.1),
            v.confidence * 100.0,
            thousands(self.counts.diverged),
            if causes.is_empty() { String::new() } else { format!("; fails: {causes}") }
        )
    }

    /// The line of a list of gain sets: the name padded to `width`, then
    /// [`GainSetVerdict::text`], and the warning (if any) on a line of its own.
    pub fn lines(&self, width: usize) -> String {
        let mut out = format!("  {:<width$}  {}\n", self.name, self.text());
        if let Some(w) = self.counts.warning() {
            out += &format!("  {:<width$}  warning: {w}\n", "");
        }
        out
    }
}

/// `x` (a proportion) in percent with one decimal, or as many more as it
/// takes not to round a rate short of 1 up to `100.0` or a rate above 0
/// down to `0.0` (`99.98`, `0.003`).
pub fn percent(x: f64) -> String {
    // Within rounding error of 0 or 1 (a Wilson bound of 0 or n of n) is 0 or 1.
    let x = if (x - 1.0).abs() < 1e-9 {
        1.0
    } else if x.abs() < 1e-12 {
        0.0
    } else {
        x
    };
    let p = 100.0 * x;
    for decimals in 1..=6 {
        let s = format!("{p:.decimals$}");
        let shown: f64 = s.parse().unwrap_or(p);
        if (x < 1.0 && shown >= 100.0) || (x > 0.0 && shown <= 0.0) {
            continue;
        }
        return s;
    }
    format!("{p:.3e}")
}

pub use crate::model::thousands;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_short_of_one_or_above_zero_are_never_rounded_to_it() {
        assert_eq!(percent(0.7325), "73.2");
        assert_eq!(percent(0.9997), "99.97");
        assert_eq!(percent(1.0), "100.0");
        assert_eq!(percent(0.0), "0.0");
        assert_eq!(percent(3e-5), "0.003");
        // A Wilson bound of n of n computed a rounding error short of 1.
        assert_eq!(percent(1.0 - 1e-15), "100.0");
        assert_eq!(percent(0.999_999), "99.9999");
        assert_eq!(thousands(96_000), "96,000");
        assert_eq!(thousands(999), "999");
    }

    #[test]
    fn the_line_says_the_rate_the_interval_the_divergences_and_why_runs_fail() {
        let tol = Tolerance { confidence: 0.95, ..Tolerance::default() };
        let counts = FailureCounts {
            runs: 400,
            failing: 110,
            diverged: 3,
            broke: [(crate::metrics::Metric::SsErrorMaxAbs, 107)].into(),
            ..FailureCounts::default()
        };
        let v = GainSetVerdict::new("seed", counts, &tol);
        assert_eq!(v.verdict.passed, 290);
        assert!(!v.verdict.holds);
        let (lo, hi) = wilson(290, 400, 0.95);
        assert_eq!(
            v.lines(6),
            format!(
                "  seed    290 of 400 pass (72.5 % [{}, {}], 95 % Wilson), 3 diverged; fails: 107 broke ss_error_max_abs\n",
                percent(lo),
                percent(hi)
            )
        );
    }
}
