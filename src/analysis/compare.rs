//! Comparing two gain sets (or two studies): pass rates with their
//! intervals, the exact McNemar test on the discordant pairs when runs are
//! paired by sample point, Fisher's exact test when they are not, per
//! metric the median paired difference with a bootstrap interval, and per
//! requirement the same pass-rate test on its own (`ρ ≥ 0`) with the median
//! difference of its robustness.
//!
//! Pure: columns in, a [`Comparison`] out. Reading the tables and deciding
//! whether two folders may be paired (same plan hash) is the caller's job.

use std::collections::HashMap;

use serde::Serialize;

use super::stats::{
    bootstrap_interval, fisher_exact, mcnemar_exact, mcnemar_exact_worse, newcombe_paired, newcombe_unpaired,
    quantile_sorted, wilson,
};

/// One side of a comparison: the runs of one gain set.
#[derive(Clone, Debug, Default)]
pub struct Arm {
    /// Sample point of each run (run index / number of gain sets).
    pub point: Vec<u64>,
    /// Whether each run passes the tolerance the comparison is judged by.
    pub pass: Vec<bool>,
    /// Metric columns (name, one value per run; null when the metric does
    /// not exist for that run), in the same order on both sides.
    pub metrics: Vec<(&'static str, Vec<Option<f64>>)>,
    /// Requirement columns (name, the robustness `ρ` of each run; null for a
    /// run that did not complete), in the same order on both sides.
    pub requirements: Vec<(String, Vec<Option<f64>>)>,
}

/// Settings of a comparison.
#[derive(Clone, Copy, Debug)]
pub struct CompareSettings {
    /// Significance level of the verdict (two-sided) and of the gate (one-sided).
    pub alpha: f64,
    /// Confidence level of the intervals.
    pub confidence: f64,
    /// Bootstrap resamples per metric.
    pub resamples: usize,
    /// Bootstrap seed (the intervals are a pure function of it and the data).
    pub seed: u64,
}

impl Default for CompareSettings {
    fn default() -> Self {
        CompareSettings { alpha: 0.05, confidence: 0.95, resamples: 1000, seed: 0x5eed }
    }
}

/// The one-line answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The candidate passes significantly more often.
    Better,
    /// The candidate passes significantly less often.
    Worse,
    /// No significant difference at α.
    NoSignificantDifference,
}

impl Verdict {
    /// Human form: "better", "worse", "no significant difference".
    pub fn text(self) -> &'static str {
        match self {
            Verdict::Better => "better",
            Verdict::Worse => "worse",
            Verdict::NoSignificantDifference => "no significant difference",
        }
    }
}

/// How one metric moved (compared by magnitude, as tolerance bounds are:
/// smaller |value| is better).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricChange {
    /// Metric name.
    pub metric: &'static str,
    /// Pairs (paired) or runs on both sides (unpaired) with a value.
    pub pairs: u64,
    /// Median of |value| over the base's runs with a value.
    pub base_median: Option<f64>,
    /// Median of |value| over the candidate's runs with a value.
    pub candidate_median: Option<f64>,
    /// Paired: median over points of `|candidate| − |base|`; unpaired: the
    /// difference of the two medians.
    pub median_difference: Option<f64>,
    /// Percentile bootstrap interval of the paired median difference
    /// (unpaired: none).
    pub interval: Option<[f64; 2]>,
    /// Points where the candidate's |value| is smaller (paired only).
    pub better: Option<u64>,
    /// Points where the candidate's |value| is larger (paired only).
    pub worse: Option<u64>,
}

/// How one requirement moved: its pass rate (a run meets it when its
/// robustness is `≥ 0`; a run that did not complete does not) tested as the
/// overall pass rate is, and its robustness `ρ` (larger is better).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RequirementChange {
    /// Requirement name.
    pub requirement: String,
    /// Base runs that meet it.
    pub base_passes: u64,
    /// Candidate runs that meet it.
    pub candidate_passes: u64,
    /// Base rate of meeting it.
    pub base_pass_rate: f64,
    /// Its Wilson interval.
    pub base_interval: [f64; 2],
    /// Candidate rate of meeting it.
    pub candidate_pass_rate: f64,
    /// Its Wilson interval.
    pub candidate_interval: [f64; 2],
    /// Paired: points where the base meets it and the candidate does not.
    pub base_only_pass: Option<u64>,
    /// Paired: points where the candidate meets it and the base does not.
    pub candidate_only_pass: Option<u64>,
    /// Candidate rate minus base rate.
    pub difference: f64,
    /// Two-sided p-value (exact McNemar paired, Fisher unpaired).
    pub p_value: f64,
    /// One-sided p-value for "the candidate meets it less often".
    pub p_value_worse: f64,
    /// Better, worse or no significant difference at α.
    pub verdict: Verdict,
    /// Runs (unpaired) or pairs (paired) with a finite robustness on both sides.
    pub pairs: u64,
    /// Median robustness of the base's completed runs (finite values).
    pub base_median: Option<f64>,
    /// Median robustness of the candidate's completed runs (finite values).
    pub candidate_median: Option<f64>,
    /// Paired: median over points of `ρ candidate − ρ base` (positive: the
    /// candidate meets it by more); unpaired: the difference of the medians.
    pub median_difference: Option<f64>,
    /// Percentile bootstrap interval of the paired median difference.
    pub interval: Option<[f64; 2]>,
    /// Paired points where the candidate's robustness is larger.
    pub better: Option<u64>,
    /// Paired points where the candidate's robustness is smaller.
    pub worse: Option<u64>,
}

/// The result of comparing a candidate with a base.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// Whether runs were paired by sample point.
    pub paired: bool,
    /// Paired sample points (unpaired: none).
    pub points: Option<u64>,
    /// Runs of the base compared.
    pub base_runs: u64,
    /// Runs of the candidate compared.
    pub candidate_runs: u64,
    /// Passing base runs.
    pub base_passes: u64,
    /// Passing candidate runs.
    pub candidate_passes: u64,
    /// Base pass rate.
    pub base_pass_rate: f64,
    /// Its Wilson interval.
    pub base_interval: [f64; 2],
    /// Candidate pass rate.
    pub candidate_pass_rate: f64,
    /// Its Wilson interval.
    pub candidate_interval: [f64; 2],
    /// Paired: points where the base passes and the candidate fails.
    pub base_only_pass: Option<u64>,
    /// Paired: points where the candidate passes and the base fails.
    pub candidate_only_pass: Option<u64>,
    /// Candidate pass rate minus base pass rate.
    pub difference: f64,
    /// Newcombe interval of the difference (paired or independent form).
    pub difference_interval: [f64; 2],
    /// The test: `mcnemar_exact` (paired) or `fisher_exact` (unpaired).
    pub test: &'static str,
    /// Two-sided p-value of the test.
    pub p_value: f64,
    /// One-sided p-value for "the candidate is worse".
    pub p_value_worse: f64,
    /// Significance level.
    pub alpha: f64,
    /// Confidence level of the intervals.
    pub confidence: f64,
    /// Better, worse or no significant difference.
    pub verdict: Verdict,
    /// Per metric.
    pub metrics: Vec<MetricChange>,
    /// Per requirement.
    pub requirements: Vec<RequirementChange>,
    /// Paired: the points the base passes and the candidate fails, ascending.
    pub newly_failing: Vec<u64>,
}

/// Why two arms cannot be compared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CompareError {
    /// One side has no runs.
    #[error("the {0} has no runs")]
    Empty(&'static str),
    /// Paired, but no sample point is on both sides.
    #[error("no sample point is on both sides")]
    NoCommonPoints,
    /// A point appears twice on one side.
    #[error("sample point {point} appears twice in the {side}")]
    DuplicatePoint {
        /// The side.
        side: &'static str,
        /// The point.
        point: u64,
    },
    /// The two sides do not have the same metric columns.
    #[error("the two sides have different metric columns")]
    Columns,
    /// The two sides do not have the same requirement columns.
    #[error("the two sides have different requirements")]
    Requirements,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    quantile_sorted(&v, 0.5)
}

fn index(arm: &Arm, side: &'static str) -> Result<HashMap<u64, usize>, CompareError> {
    let mut m = HashMap::with_capacity(arm.point.len());
    for (i, &p) in arm.point.iter().enumerate() {
        if m.insert(p, i).is_some() {
            return Err(CompareError::DuplicatePoint { side, point: p });
        }
    }
    Ok(m)
}

/// Compares `candidate` with `base`. Paired: runs meet by sample point (only
/// points on both sides count), the test is the exact McNemar test on the
/// discordant pairs and the difference interval Newcombe's paired one.
/// Unpaired: every run counts, Fisher's exact test and Newcombe's interval
/// for independent samples. The verdict is "better" or "worse" when the
/// two-sided p-value is below α, by the sign of the difference.
pub fn compare(base: &Arm, candidate: &Arm, paired: bool, s: &CompareSettings) -> Result<Comparison, CompareError> {
    if base.point.is_empty() {
        return Err(CompareError::Empty("base"));
    }
    if candidate.point.is_empty() {
        return Err(CompareError::Empty("candidate"));
    }
    if base.metrics.iter().map(|m| m.0).ne(candidate.metrics.iter().map(|m| m.0)) {
        return Err(CompareError::Columns);
    }
    if base.requirements.iter().map(|r| &r.0).ne(candidate.requirements.iter().map(|r| &r.0)) {
        return Err(CompareError::Requirements);
    }
    // Row indices compared on each side (paired: aligned).
    let (bi, ci): (Vec<usize>, Vec<usize>) = if paired {
        let b = index(base, "base")?;
        index(candidate, "candidate")?;
        let mut pairs: Vec<(u64, usize, usize)> =
            candidate.point.iter().enumerate().filter_map(|(c, p)| b.get(p).map(|&bi| (*p, bi, c))).collect();
        if pairs.is_empty() {
            return Err(CompareError::NoCommonPoints);
        }
        pairs.sort_unstable();
        pairs.into_iter().map(|(_, b, c)| (b, c)).unzip()
    } else {
        ((0..base.point.len()).collect(), (0..candidate.point.len()).collect())
    };
    let pb: Vec<bool> = bi.iter().map(|&i| base.pass[i]).collect();
    let pc: Vec<bool> = ci.iter().map(|&i| candidate.pass[i]).collect();
    let overall = Rates::of(&pb, &pc, paired, s);
    let newly_failing = if paired {
        bi.iter()
            .zip(&ci)
            .filter(|&(&b, &c)| base.pass[b] && !candidate.pass[c])
            .map(|(_, &c)| candidate.point[c])
            .collect()
    } else {
        Vec::new()
    };
    let metrics = base
        .metrics
        .iter()
        .zip(&candidate.metrics)
        .enumerate()
        .map(|(j, ((name, bv), (_, cv)))| {
            // Compared by magnitude, smaller better (as tolerance bounds are).
            let c = median_change((bv, &bi), (cv, &ci), paired, s, s.seed ^ j as u64, f64::abs, false);
            MetricChange {
                metric: name,
                pairs: c.pairs,
                base_median: c.base_median,
                candidate_median: c.candidate_median,
                median_difference: c.median_difference,
                interval: c.interval,
                better: c.better,
                worse: c.worse,
            }
        })
        .collect();
    let requirements = base
        .requirements
        .iter()
        .zip(&candidate.requirements)
        .enumerate()
        .map(|(j, ((name, bv), (_, cv)))| {
            requirement_change(name, (bv, &bi), (cv, &ci), paired, s, s.seed ^ (0x7265 + j as u64))
        })
        .collect();

    let r = overall;
    Ok(Comparison {
        paired,
        points: paired.then_some(r.n.0),
        base_runs: r.n.0,
        candidate_runs: r.n.1,
        base_passes: r.k.0,
        candidate_passes: r.k.1,
        base_pass_rate: r.rate.0,
        base_interval: r.interval.0,
        candidate_pass_rate: r.rate.1,
        candidate_interval: r.interval.1,
        base_only_pass: r.discordant.map(|d| d.0),
        candidate_only_pass: r.discordant.map(|d| d.1),
        difference: r.rate.1 - r.rate.0,
        difference_interval: r.difference_interval,
        test: r.test,
        p_value: r.p,
        p_value_worse: r.p_worse,
        alpha: s.alpha,
        confidence: s.confidence,
        verdict: r.verdict,
        metrics,
        requirements,
        newly_failing,
    })
}

/// Two aligned pass/fail columns (paired: entry `i` of both is one point)
/// tested: counts, Wilson intervals, the discordant pairs, the exact test
/// and its verdict.
struct Rates {
    n: (u64, u64),
    k: (u64, u64),
    rate: (f64, f64),
    interval: ([f64; 2], [f64; 2]),
    /// Paired: (base only, candidate only).
    discordant: Option<(u64, u64)>,
    difference_interval: [f64; 2],
    test: &'static str,
    p: f64,
    p_worse: f64,
    verdict: Verdict,
}

impl Rates {
    fn of(base: &[bool], cand: &[bool], paired: bool, s: &CompareSettings) -> Rates {
        let count = |v: &[bool]| v.iter().filter(|&&p| p).count() as u64;
        let (nb, nc) = (base.len() as u64, cand.len() as u64);
        let (kb, kc) = (count(base), count(cand));
        let (rb, rc) = (kb as f64 / nb as f64, kc as f64 / nc as f64);
        let (bl, bh) = wilson(kb, nb, s.confidence);
        let (cl, ch) = wilson(kc, nc, s.confidence);
        let (discordant, diff_iv, test, p, p_worse);
        if paired {
            let (mut both, mut b_only, mut c_only, mut neither) = (0u64, 0u64, 0u64, 0u64);
            for (&b, &c) in base.iter().zip(cand) {
                match (b, c) {
                    (true, true) => both += 1,
                    (true, false) => b_only += 1,
                    (false, true) => c_only += 1,
                    (false, false) => neither += 1,
                }
            }
            diff_iv = newcombe_paired(both, c_only, b_only, neither, s.confidence);
            p = mcnemar_exact(b_only, c_only);
            p_worse = mcnemar_exact_worse(b_only, c_only);
            (discordant, test) = (Some((b_only, c_only)), "mcnemar_exact");
        } else {
            diff_iv = newcombe_unpaired(kc, nc, kb, nb, s.confidence);
            (p, p_worse) = fisher_exact(kc, nc, kb, nb);
            (discordant, test) = (None, "fisher_exact");
        }
        let difference = rc - rb;
        let verdict = if p < s.alpha && difference > 0.0 {
            Verdict::Better
        } else if p < s.alpha && difference < 0.0 {
            Verdict::Worse
        } else {
            Verdict::NoSignificantDifference
        };
        Rates {
            n: (nb, nc),
            k: (kb, kc),
            rate: (rb, rc),
            interval: ([bl, bh], [cl, ch]),
            discordant,
            difference_interval: [diff_iv.0, diff_iv.1],
            test,
            p,
            p_worse,
            verdict,
        }
    }
}

/// One requirement's change: its pass-rate test over the compared rows
/// (`bi`, `ci`: aligned when paired) and its robustness, larger better.
fn requirement_change(
    name: &str,
    (bv, bi): (&[Option<f64>], &[usize]),
    (cv, ci): (&[Option<f64>], &[usize]),
    paired: bool,
    s: &CompareSettings,
    seed: u64,
) -> RequirementChange {
    let meets = |v: &[Option<f64>], idx: &[usize]| -> Vec<bool> {
        idx.iter().map(|&i| v[i].is_some_and(|r| r >= 0.0)).collect()
    };
    let r = Rates::of(&meets(bv, bi), &meets(cv, ci), paired, s);
    // Robustness compared as it is, larger better.
    let c = median_change((bv, bi), (cv, ci), paired, s, seed, |x| x, true);
    RequirementChange {
        requirement: name.to_string(),
        base_passes: r.k.0,
        candidate_passes: r.k.1,
        base_pass_rate: r.rate.0,
        base_interval: r.interval.0,
        candidate_pass_rate: r.rate.1,
        candidate_interval: r.interval.1,
        base_only_pass: r.discordant.map(|d| d.0),
        candidate_only_pass: r.discordant.map(|d| d.1),
        difference: r.rate.1 - r.rate.0,
        p_value: r.p,
        p_value_worse: r.p_worse,
        verdict: r.verdict,
        pairs: c.pairs,
        base_median: c.base_median,
        candidate_median: c.candidate_median,
        median_difference: c.median_difference,
        interval: c.interval,
        better: c.better,
        worse: c.worse,
    }
}

/// How one column moved, compared as `key(value)` over its finite values.
struct MedianChange {
    pairs: u64,
    base_median: Option<f64>,
    candidate_median: Option<f64>,
    median_difference: Option<f64>,
    interval: Option<[f64; 2]>,
    better: Option<u64>,
    worse: Option<u64>,
}

/// The change of one column between the compared rows (`bi`, `ci`:
/// aligned when paired), compared as `key(value)`: the medians of each
/// side; paired, the median over points of `key(candidate) − key(base)`
/// with its bootstrap interval (seeded by `seed`) and the points where it
/// got better (larger when `larger_better`, else smaller) and worse;
/// unpaired, the difference of the medians.
fn median_change(
    (bv, bi): (&[Option<f64>], &[usize]),
    (cv, ci): (&[Option<f64>], &[usize]),
    paired: bool,
    s: &CompareSettings,
    seed: u64,
    key: fn(f64) -> f64,
    larger_better: bool,
) -> MedianChange {
    let finite = |v: &[Option<f64>], idx: &[usize]| -> Vec<f64> {
        idx.iter().filter_map(|&i| v[i].map(key)).filter(|x| x.is_finite()).collect()
    };
    let (base_median, candidate_median) = (median(finite(bv, bi)), median(finite(cv, ci)));
    if !paired {
        return MedianChange {
            pairs: finite(bv, bi).len().min(finite(cv, ci).len()) as u64,
            base_median,
            candidate_median,
            median_difference: base_median.zip(candidate_median).map(|(b, c)| c - b),
            interval: None,
            better: None,
            worse: None,
        };
    }
    let d: Vec<f64> =
        bi.iter().zip(ci).filter_map(|(&b, &c)| Some(key(cv[c]?) - key(bv[b]?))).filter(|x| x.is_finite()).collect();
    let stat = |idx: &[usize]| median(idx.iter().map(|&i| d[i]).collect()).unwrap_or(f64::NAN);
    let interval = bootstrap_interval(d.len(), s.resamples, s.confidence, seed, stat).map(|(lo, hi)| [lo, hi]);
    let (up, down) = (d.iter().filter(|x| **x > 0.0).count() as u64, d.iter().filter(|x| **x < 0.0).count() as u64);
    let (better, worse) = if larger_better { (up, down) } else { (down, up) };
    MedianChange {
        pairs: d.len() as u64,
        base_median,
        candidate_median,
        median_difference: median(d),
        interval,
        better: Some(better),
        worse: Some(worse),
    }
}

/// Why a regression gate failed, if it did.
#[derive(Clone, Debug, PartialEq)]
pub struct GateOutcome {
    /// The candidate is significantly worse (one-sided test at α).
    pub significantly_worse: bool,
    /// The pass rate dropped by more than the allowed amount.
    pub dropped_too_far: bool,
    /// The requirements the candidate meets significantly less often, or
    /// less often by more than the allowed amount, in the study's order.
    pub requirements_worse: Vec<String>,
}

impl GateOutcome {
    /// Whether the gate passes.
    pub fn ok(&self) -> bool {
        !self.significantly_worse && !self.dropped_too_far && self.requirements_worse.is_empty()
    }
}

impl RequirementChange {
    /// Whether it regressed: met significantly less often (one-sided at
    /// `alpha`) or less often by more than `max_drop`.
    pub fn regressed(&self, alpha: f64, max_drop: f64) -> bool {
        self.p_value_worse < alpha || self.base_pass_rate - self.candidate_pass_rate > max_drop
    }
}

impl Comparison {
    /// The regression gate: fails when the one-sided p-value for "worse" is
    /// below α, or when the pass rate falls by more than `max_drop` (a
    /// fraction: 0.01 allows one point in a hundred); the same of each
    /// requirement's rate of being met (each tested at α on its own).
    pub fn gate(&self, max_drop: f64) -> GateOutcome {
        GateOutcome {
            significantly_worse: self.p_value_worse < self.alpha,
            dropped_too_far: self.base_pass_rate - self.candidate_pass_rate > max_drop,
            requirements_worse: self
                .requirements
                .iter()
                .filter(|r| r.regressed(self.alpha, max_drop))
                .map(|r| r.requirement.clone())
                .collect(),
        }
    }
}

/// `x` to three significant figures: plain notation for magnitudes in
/// [1e-3, 1e5), scientific outside; "–" for NaN and none.
pub fn sig3(x: f64) -> String {
    if x.is_nan() {
        return "–".into();
    }
    if x == 0.0 || x.is_infinite() {
        return format!("{x}");
    }
    let mag = x.abs().log10().floor() as i32;
    // Round first, so 9.996 becomes "10.0", not "9.996" at two decimals.
    let rounded: f64 = format!("{x:.2e}").parse().unwrap_or(x);
    let mag = mag.max(rounded.abs().log10().floor() as i32);
    if !(-3..5).contains(&mag) {
        return format!("{x:.2e}");
    }
    format!("{rounded:.*}", (2 - mag).max(0) as usize)
}

/// `p = 0.0123`, or `p < 1e-300` where the exact p-value underflows.
pub fn p_text(p: f64) -> String {
    if p == 0.0 { "p < 1e-300".into() } else { format!("p = {}", sig3(p)) }
}

/// [`sig3`] of an optional value.
pub fn sig3_opt(x: Option<f64>) -> String {
    x.map_or_else(|| "–".to_string(), sig3)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm(points: &[u64], pass: &[bool], metric: &[Option<f64>]) -> Arm {
        Arm {
            point: points.to_vec(),
            pass: pass.to_vec(),
            metrics: vec![("ss_error_max_abs", metric.to_vec())],
            requirements: Vec::new(),
        }
    }

    #[test]
    fn a_requirement_is_tested_on_its_own_and_its_robustness_larger_is_better() {
        // Every run passes overall on both sides (the requirement is judged
        // on its own column): the base meets `hold` at all 12 points, the
        // candidate misses it at 0..6 (ρ = -0.1), and meets the rest by more.
        let n = 12u64;
        let pts: Vec<u64> = (0..n).collect();
        let mut base = arm(&pts, &[true; 12], &[Some(0.1); 12]);
        let mut cand = base.clone();
        base.requirements = vec![("hold".into(), vec![Some(0.2); 12])];
        // The candidate's rows in reverse order; a run that did not complete
        // (null) does not meet it.
        let rho = |p: u64| match p {
            0 => None,
            1..6 => Some(-0.1),
            _ => Some(0.5),
        };
        cand.point.reverse();
        cand.requirements = vec![("hold".into(), cand.point.iter().map(|&p| rho(p)).collect())];
        let c = compare(&base, &cand, true, &CompareSettings::default()).unwrap();
        assert_eq!(c.verdict, Verdict::NoSignificantDifference);
        let r = &c.requirements[0];
        assert_eq!((r.base_passes, r.candidate_passes), (12, 6));
        assert_eq!((r.base_only_pass, r.candidate_only_pass), (Some(6), Some(0)));
        // One-sided exact McNemar, b = 6, c = 0: 2^-6; two-sided 2^-5.
        assert!((r.p_value_worse - 1.0 / 64.0).abs() < 1e-15 && (r.p_value - 1.0 / 32.0).abs() < 1e-15);
        assert_eq!(r.verdict, Verdict::Worse);
        // ρ differences over the 11 completed pairs: five of -0.3, six of +0.3.
        assert_eq!((r.pairs, r.better, r.worse), (11, Some(6), Some(5)));
        assert!((r.median_difference.unwrap() - 0.3).abs() < 1e-12);
        assert_eq!((r.base_median, r.candidate_median), (Some(0.2), Some(0.5)));
        // The gate names it, though the overall pass rate did not move.
        let g = c.gate(0.25);
        assert!(!g.significantly_worse && !g.dropped_too_far);
        assert_eq!(g.requirements_worse, vec!["hold".to_string()]);
        assert!(!g.ok());
        // The other way round it is better and the gate passes.
        let back = compare(&cand, &base, true, &CompareSettings::default()).unwrap();
        assert_eq!(back.requirements[0].verdict, Verdict::Better);
        assert!(back.gate(0.0).ok());
        // Unpaired: Fisher on 12/12 against 6/12, the difference of medians.
        let u = compare(&base, &cand, false, &CompareSettings::default()).unwrap();
        let ur = &u.requirements[0];
        assert!(ur.base_only_pass.is_none() && ur.interval.is_none());
        assert!((ur.median_difference.unwrap() - 0.3).abs() < 1e-12);
        // Hypergeometric: the only table as extreme, C(18, 6) / C(24, 12).
        assert!((ur.p_value_worse - 18564.0 / 2704156.0).abs() < 1e-12, "{}", ur.p_value_worse);
        // Different requirements on the two sides cannot be compared.
        let mut other = cand.clone();
        other.requirements[0].0 = "touch".into();
        assert_eq!(compare(&base, &other, true, &CompareSettings::default()), Err(CompareError::Requirements));
    }

    #[test]
    fn a_gain_set_against_itself_has_no_discordant_pairs() {
        let pass = [true, false, true, true, false, true];
        let m: Vec<Option<f64>> = (0..6).map(|i| Some(0.1 * i as f64)).collect();
        let a = arm(&[0, 1, 2, 3, 4, 5], &pass, &m);
        let c = compare(&a, &a, true, &CompareSettings::default()).unwrap();
        assert_eq!((c.base_only_pass, c.candidate_only_pass), (Some(0), Some(0)));
        assert_eq!((c.p_value, c.p_value_worse, c.difference), (1.0, 1.0, 0.0));
        assert_eq!(c.verdict, Verdict::NoSignificantDifference);
        assert_eq!(c.metrics[0].median_difference, Some(0.0));
        assert_eq!((c.metrics[0].better, c.metrics[0].worse), (Some(0), Some(0)));
        assert!(c.gate(0.0).ok());
    }

    #[test]
    fn paired_counts_follow_the_points_not_the_row_order() {
        // Base passes at points 0..10 except 9; candidate's rows are in reverse
        // order and fail at 0, 1, 2 and pass at 9: b = 3, c = 1.
        let base = arm(
            &(0..10).collect::<Vec<_>>(),
            &[true, true, true, true, true, true, true, true, true, false],
            &[Some(0.2); 10],
        );
        let pts: Vec<u64> = (0..10).rev().collect();
        let pass: Vec<bool> = pts.iter().map(|p| *p >= 3).collect();
        let metric: Vec<Option<f64>> = pts.iter().map(|p| Some(if *p < 5 { 0.1 } else { 0.3 })).collect();
        let cand = arm(&pts, &pass, &metric);
        let c = compare(&base, &cand, true, &CompareSettings::default()).unwrap();
        assert_eq!((c.base_only_pass, c.candidate_only_pass), (Some(3), Some(1)));
        assert_eq!(c.newly_failing, vec![0, 1, 2]);
        // Two-sided exact binomial, n = 4, k = 1: 2 (1 + 4) / 16 = 0.625.
        assert!((c.p_value - 0.625).abs() < 1e-12);
        // One-sided P(X >= 3 | n = 4) = (4 + 1) / 16.
        assert!((c.p_value_worse - 5.0 / 16.0).abs() < 1e-12);
        assert!((c.difference - (-0.2)).abs() < 1e-12);
        let m = &c.metrics[0];
        assert_eq!((m.better, m.worse, m.pairs), (Some(5), Some(5), 10));
        // The gate: not significant, but any drop fails at max_drop 0.
        let g = c.gate(0.0);
        assert!(!g.significantly_worse && g.dropped_too_far);
        assert!(c.gate(0.25).ok());
    }

    #[test]
    fn unpaired_uses_fisher_and_counts_every_run() {
        let base = arm(&[0, 1, 2, 3], &[true, true, true, false], &[Some(1.0); 4]);
        let cand = arm(&[10, 11, 12, 13], &[true, false, false, false], &[Some(2.0); 4]);
        let c = compare(&base, &cand, false, &CompareSettings::default()).unwrap();
        assert!(!c.paired && c.points.is_none() && c.base_only_pass.is_none());
        assert_eq!(c.test, "fisher_exact");
        // scipy.stats.fisher_exact([[1, 3], [3, 1]]).pvalue = 0.48571428571428565
        assert!((c.p_value - 0.48571428571428565).abs() < 1e-10);
        assert_eq!(c.metrics[0].median_difference, Some(1.0));
        assert_eq!(compare(&base, &cand, true, &CompareSettings::default()), Err(CompareError::NoCommonPoints));
    }

    #[test]
    fn a_clear_regression_is_worse_and_fails_the_gate() {
        let n = 40u64;
        let pts: Vec<u64> = (0..n).collect();
        let base = arm(&pts, &vec![true; n as usize], &vec![Some(0.1); n as usize]);
        let cand_pass: Vec<bool> = pts.iter().map(|p| p % 4 != 0).collect();
        let cand = arm(&pts, &cand_pass, &vec![Some(0.4); n as usize]);
        let c = compare(&base, &cand, true, &CompareSettings::default()).unwrap();
        // b = 10, c = 0: two-sided 2 / 2^10.
        assert_eq!((c.base_only_pass, c.candidate_only_pass), (Some(10), Some(0)));
        assert!((c.p_value - 2.0 / 1024.0).abs() < 1e-15);
        assert_eq!(c.verdict, Verdict::Worse);
        assert!(c.gate(0.5).significantly_worse);
        let m = &c.metrics[0];
        assert!((m.median_difference.unwrap() - 0.3).abs() < 1e-12 && m.worse == Some(40));
        let [lo, hi] = m.interval.unwrap();
        assert!((lo - 0.3).abs() < 1e-12 && (hi - 0.3).abs() < 1e-12);
        // And the other way round it is better.
        let r = compare(&cand, &base, true, &CompareSettings::default()).unwrap();
        assert_eq!(r.verdict, Verdict::Better);
        assert!(r.gate(0.0).ok());
    }

    #[test]
    fn three_significant_figures() {
        assert_eq!(sig3(0.037), "0.0370");
        assert_eq!(sig3(3.1848), "3.18");
        assert_eq!(sig3(9.996), "10.0");
        assert_eq!(sig3(123.456), "123");
        assert_eq!(sig3(1234.5), "1230");
        assert_eq!(sig3(-0.5), "-0.500");
        assert_eq!(sig3(1.5e-7), "1.50e-7");
        assert_eq!(sig3(0.0), "0");
        assert_eq!(sig3(f64::NAN), "–");
    }
}
