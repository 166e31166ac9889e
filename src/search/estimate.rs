//! `forcesweep estimate`'s side of the study: its input space, its limit
//! state over the simulator, and the strata put together.
//!
//! **Space.** Each continuous varied parameter is one standard normal `u`,
//! mapped through its distribution's quantile: `x = F⁻¹(Φ(u))` (an
//! unbounded normal directly, `x = mean + std · u`). Parameters varied over
//! `values` are strata: every combination of their values is estimated on
//! its own, weighted by its probability (equal shares of each list, a value
//! listed twice counts twice), and `p_f = Σ_s P(s) p_f|s`.
//!
//! **Limit state.** A sample's margin is the study's
//! [`margin`](crate::study::tolerance::margin) of its run (bounds and
//! requirements): positive fails. Its noise is stream 1 of its seed, as a
//! study's run's, so `forcesweep simulate --seed` repeats it.

use super::objective::{Objective, ObjectiveError};
use super::subset::{self, Estimate, Sample, Stop, SubsetSettings};
use crate::control::Gains;
use crate::model::Scenario;
use crate::study::sampling::splitmix64;
use crate::study::{Dist, Job, Study, StudyError, simulate_jobs};

/// Mixed into the study seed for the estimate's own seeds.
const ESTIMATE_TAG: u64 = 0xE571_3A7E_0000_0003;

/// One combination of the `values` parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct Stratum {
    /// Each `values` parameter with its value here, in the study's order.
    pub values: Vec<(String, f64)>,
    /// Its probability.
    pub weight: f64,
}

impl Stratum {
    /// `name = value, …` (`all` without strata).
    pub fn label(&self) -> String {
        if self.values.is_empty() {
            return "all".into();
        }
        self.values.iter().map(|(n, v)| format!("{n} = {v}")).collect::<Vec<_>>().join(", ")
    }
}

/// The input space of a study's estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct EstimateSpace {
    /// The continuous varied parameters, one standard normal each.
    pub dims: Vec<(String, Dist)>,
    /// The strata (one, of weight 1, without `values` parameters).
    pub strata: Vec<Stratum>,
}

/// Most strata of an estimate.
pub const MAX_STRATA: usize = 4096;

impl EstimateSpace {
    /// The space of `study`: refuses a study with nothing varied, without
    /// tolerance bounds or requirements, or with more than [`MAX_STRATA`]
    /// strata.
    pub fn of(study: &Study) -> Result<EstimateSpace, StudyError> {
        let err = |key: &str, reason: String| StudyError { file: study.source.clone(), key: key.into(), reason };
        if study.vary.is_empty() {
            return Err(err(
                "vary",
                "an estimate needs at least one [vary.<param>] whose distribution it samples; the study has none"
                    .into(),
            ));
        }
        if !study.tolerance.has_criteria() {
            return Err(err(
                "tolerance",
                "a failure is a run outside the [tolerance] bounds or requirements; the study has none".into(),
            ));
        }
        let mut dims = Vec::new();
        let mut strata = vec![Stratum { values: Vec::new(), weight: 1.0 }];
        for (name, dist) in &study.vary {
            let Dist::Values(v) = dist else {
                dims.push((name.clone(), dist.clone()));
                continue;
            };
            let mut distinct: Vec<(f64, f64)> = Vec::new();
            for x in v {
                match distinct.iter_mut().find(|(y, _)| y.to_bits() == x.to_bits()) {
                    Some(e) => e.1 += 1.0,
                    None => distinct.push((*x, 1.0)),
                }
            }
            distinct.sort_by(|a, b| a.0.total_cmp(&b.0));
            if strata.len() * distinct.len() > MAX_STRATA {
                return Err(err(
                    &format!("vary.{name}"),
                    format!("the `values` lists make more than {MAX_STRATA} strata, each estimated on its own"),
                ));
            }
            strata = strata
                .iter()
                .flat_map(|s| {
                    distinct.iter().map(move |(x, c)| {
                        let mut values = s.values.clone();
                        values.push((name.clone(), *x));
                        Stratum { values, weight: s.weight * c / v.len() as f64 }
                    })
                })
                .collect();
        }
        Ok(EstimateSpace { dims, strata })
    }

    /// The continuous parameters' names.
    pub fn names(&self) -> Vec<String> {
        self.dims.iter().map(|(n, _)| n.clone()).collect()
    }

    /// Every varied parameter's value at `u` in stratum `s`, in the study's
    /// order of [`EstimateSpace::columns`].
    pub fn values(&self, s: usize, u: &[f64]) -> Vec<f64> {
        self.dims
            .iter()
            .zip(u)
            .map(|((_, d), x)| value(d, *x))
            .chain(self.strata[s].values.iter().map(|v| v.1))
            .collect()
    }

    /// The names of [`EstimateSpace::values`]: the continuous parameters,
    /// then the strata's.
    pub fn columns(&self) -> Vec<String> {
        self.names().into_iter().chain(self.strata[0].values.iter().map(|v| v.0.clone())).collect()
    }

    /// `base` with every varied parameter set from `u` in stratum `s`.
    pub fn scenario(&self, base: &Scenario, s: usize, u: &[f64]) -> Scenario {
        let mut sc = base.clone();
        for ((name, d), x) in self.dims.iter().zip(u) {
            sc.set(name, value(d, *x));
        }
        for (name, v) in &self.strata[s].values {
            sc.set(name, *v);
        }
        sc
    }
}

/// The value of `dist` at standard normal `u`: `F⁻¹(Φ(u))`.
pub fn value(dist: &Dist, u: f64) -> f64 {
    match dist {
        Dist::Normal { mean, std, min: None, max: None } => mean + std * u,
        // Φ(u) rounds to 1 above about 8.3: the open interval keeps the quantile finite.
        _ => dist.quantile(subset::phi(u).clamp(f64::MIN_POSITIVE, 1.0 - f64::EPSILON / 2.0)),
    }
}

/// The limit state of one gain set of a study in one stratum: each sample
/// simulated once, its margin returned.
pub struct StudyLimitState<'a> {
    /// The study.
    pub study: &'a Study,
    /// Its space.
    pub space: &'a EstimateSpace,
    /// The gain set.
    pub gains: &'a Gains,
    /// The stratum.
    pub stratum: usize,
    /// Worker threads (0: all cores).
    pub threads: usize,
}

impl Objective for StudyLimitState<'_> {
    type Point = Sample;

    fn dims(&self) -> usize {
        self.space.dims.len()
    }

    fn evaluate(&mut self, batch: &[Sample]) -> Result<Vec<f64>, ObjectiveError> {
        let jobs: Vec<Job> = batch
            .iter()
            .map(|x| Job {
                scenario: self.space.scenario(&self.study.scenario, self.stratum, &x.u),
                gains: self.gains,
                seed: x.seed,
            })
            .collect();
        let outcomes = simulate_jobs(&jobs, self.threads, &self.study.tolerance.requirements)?;
        Ok(outcomes.iter().map(|o| crate::study::tolerance::margin(&self.study.tolerance, o)).collect())
    }
}

/// The seed of stratum `s`'s estimate (the same for every gain set, so gain
/// sets meet the same level-0 samples).
pub fn stratum_seed(study: &Study, s: usize) -> u64 {
    splitmix64(splitmix64(study.seed ^ ESTIMATE_TAG) ^ s as u64)
}

/// The subset settings of `study` with `budget` and `target_cov` (the
/// options, else the study's), the budget split evenly over `strata`.
pub fn settings(study: &Study, strata: usize, budget: Option<u64>, target_cov: Option<f64>) -> SubsetSettings {
    let e = &study.estimate;
    SubsetSettings {
        level_probability: e.level_probability,
        per_level: e.per_level as usize,
        max_levels: e.max_levels as usize,
        target_cov: target_cov.unwrap_or(e.target_cov),
        budget: budget.unwrap_or(e.budget) / strata.max(1) as u64,
    }
}

/// A gain set's estimate: each stratum's and their sum.
#[derive(Clone, Debug, PartialEq)]
pub struct GainEstimate {
    /// The gain set's name.
    pub gain_set: String,
    /// Each stratum's estimate, in the space's order.
    pub strata: Vec<Estimate>,
    /// `Σ P(s) p_f|s` (strata with only a bound count 0).
    pub p_f: f64,
    /// Its coefficient of variation (`None` when no stratum failed).
    pub cov: Option<f64>,
    /// Its 95 % interval; the bounds of strata without a failure are added
    /// to its upper end.
    pub interval: (f64, f64),
    /// `Σ P(s) · bound_s` over the strata without a failure (`None`: every
    /// stratum failed).
    pub bound: Option<f64>,
    /// Whether every stratum was decided at level 0 (plain Monte Carlo).
    pub monte_carlo: bool,
    /// Why it stopped: the budget if any stratum ran out of it, else the
    /// most levels if any reached them, else the target CoV.
    pub stop: Stop,
    /// Runs made.
    pub runs: u64,
}

/// Puts the strata's estimates together.
pub fn combine(gain_set: &str, space: &EstimateSpace, strata: Vec<Estimate>) -> GainEstimate {
    let mut p = 0.0;
    let mut var = 0.0;
    let mut bound: Option<f64> = None;
    for (s, e) in space.strata.iter().zip(&strata) {
        match e.bound {
            Some(b) => *bound.get_or_insert(0.0) += s.weight * b,
            None => {
                p += s.weight * e.p_f;
                var += (s.weight * e.p_f * e.cov.unwrap_or(0.0)).powi(2);
            }
        }
    }
    let cov = (p > 0.0).then(|| var.sqrt() / p);
    let mut interval = match (strata.len(), cov) {
        (1, _) => strata[0].interval,
        (_, Some(c)) => subset::lognormal_interval(p, c),
        (_, None) => (0.0, 0.0),
    };
    if strata.len() > 1 {
        interval.1 += bound.unwrap_or(0.0);
    }
    let stop = if strata.iter().any(|e| e.stop == Stop::Budget) {
        Stop::Budget
    } else if strata.iter().any(|e| e.stop == Stop::MaxLevels) {
        Stop::MaxLevels
    } else {
        Stop::TargetCov
    };
    GainEstimate {
        gain_set: gain_set.to_string(),
        p_f: p,
        cov,
        interval,
        bound,
        monte_carlo: strata.iter().all(|e| e.monte_carlo),
        stop,
        runs: strata.iter().map(|e| e.runs).sum(),
        strata,
    }
}

/// The most probable failing sample of `est`: the largest `ln P(s) − |u|²/2`
/// among the samples whose margin is positive, as (stratum, sample index).
pub fn most_probable_failure(space: &EstimateSpace, est: &GainEstimate) -> Option<(usize, usize)> {
    let mut best: Option<(f64, usize, usize)> = None;
    for (s, e) in est.strata.iter().enumerate() {
        let lw = space.strata[s].weight.ln();
        for (i, x) in e.samples.iter().enumerate() {
            if x.margin > 0.0 {
                let score = lw - x.sample.u.iter().map(|v| v * v).sum::<f64>() / 2.0;
                if best.is_none_or(|b| score > b.0) {
                    best = Some((score, s, i));
                }
            }
        }
    }
    best.map(|b| (b.1, b.2))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn study(vary: &str) -> Study {
        let text = format!(
            "[study]\nname = \"e\"\nseed = 1\nruns = 10\n{vary}\n[[gains]]\nname = \"g\"\nposition_omega_n = 50.0\n\
             position_zeta = 1.0\nforce_kp = 0.5\nforce_ki = 0.5\nforce_kd = 50.0\n[tolerance]\nss_error_max_abs = 0.5\n"
        );
        Study::parse(&text, "e.toml").unwrap()
    }

    #[test]
    fn strata_weights_sum_to_one_and_count_repeated_values() {
        let s = study(
            "[vary.sensor_delay]\nvalues = [0, 1, 1, 2]\n[vary.wall_stiffness]\nuniform = [6000.0, 60000.0]\n\
             [vary.force_noise_std]\nvalues = [0.0, 0.1, 0.2]",
        );
        let space = EstimateSpace::of(&s).unwrap();
        assert_eq!(space.names(), ["wall_stiffness"]);
        assert_eq!(space.strata.len(), 9);
        let total: f64 = space.strata.iter().map(|s| s.weight).sum();
        assert!((total - 1.0).abs() < 1e-12, "{total}");
        let one = space.strata.iter().find(|s| s.values.iter().any(|v| v.0 == "sensor_delay" && v.1 == 1.0)).unwrap();
        assert!((one.weight - 0.5 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn the_normal_image_has_the_study_distribution() {
        let uni = Dist::Uniform([6000.0, 60000.0]);
        assert_eq!(value(&uni, 0.0), 33000.0);
        assert!((value(&uni, -1.0) - (6000.0 + 54000.0 * subset::phi(-1.0))).abs() < 1e-9);
        assert!(value(&uni, 40.0) <= 60000.0 && value(&uni, -40.0) >= 6000.0);
        let n = Dist::Normal { mean: 1.0, std: 0.1, min: None, max: None };
        assert_eq!(value(&n, 2.0), 1.2);
        let t = Dist::Normal { mean: 1.0, std: 0.1, min: Some(0.9), max: Some(1.3) };
        assert!((value(&t, 0.0) - t.quantile(0.5)).abs() < 1e-12);
        let lu = Dist::LogUniform([1.0, 100.0]);
        assert!((value(&lu, 0.0) - 10.0).abs() < 1e-9);
    }

    #[test]
    fn a_study_with_nothing_varied_is_refused() {
        let e = EstimateSpace::of(&study("")).unwrap_err();
        assert_eq!(e.key, "vary");
    }
}
