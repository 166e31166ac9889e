//! Subset simulation (Au & Beck, 2001): the probability that a margin is
//! positive, down to 1e-6 and below, in about ten thousand evaluations.
//!
//! The space is `d` independent standard normals `u` (the study's
//! distributions map onto it in [`super::estimate`]); each sample also
//! carries a noise seed, one more component of the state. A sample fails
//! when its margin is positive (`g = −margin < 0`).
//!
//! - **Level 0**: `per_level` samples of `u ~ N(0, I)`.
//! - **Levels `j ≥ 1`**: while fewer than `nc = level_probability ·
//!   per_level` samples fail, the threshold `c_j` is the `nc`-th largest
//!   margin of the current level; its `nc` samples of largest margin seed
//!   `nc` Markov chains that refill the level to `per_level`. Each step of
//!   every chain is the component-wise modified Metropolis move: per
//!   component a candidate `ξ = u + λ s_i ε`, kept with probability
//!   `min(1, φ(ξ)/φ(u))`, the noise seed a fresh one with probability 1/2
//!   (its prior as the proposal) and the state's own otherwise, and the
//!   whole candidate accepted when its margin is at least `c_j`; `s_i` is component `i`'s
//!   standard deviation among the seeds (at most 1, as in Papaioannou et
//!   al.'s adaptive conditional sampling), so a component the region pins
//!   down moves on its own scale. Each chain first takes [`BURN_IN`] steps
//!   that are run but not kept: started from the previous level's most
//!   extreme samples, a chain that kept them would tie the levels together,
//!   which Au & Beck's coefficient of variation leaves out (in one or two
//!   effective dimensions it then understated the spread of the estimate
//!   threefold). All chains take a step together (one batch of proposals);
//!   after each step the spread `λ` (1 at first) is moved toward an
//!   acceptance rate of 0.4 (the fraction of chains that moved to a point
//!   of another margin, so steps along components the margin does not
//!   depend on do not count): `λ ← λ · exp(a − 0.4)`, within `[0.05, 3]`.
//! - **Estimate**: `p̂ = Π P_j · N_fail / per_level` with `P_j` the fraction
//!   of level `j`'s samples at or above the next threshold. Its coefficient
//!   of variation is Au & Beck's: `δ² = Σ_j (1 − P_j) / (N P_j) · (1 + γ_j)`,
//!   `γ_j = 2 Σ_k (1 − k/N_s) ρ_j(k)` from the chains' indicator
//!   autocorrelation `ρ_j(k)` (level 0: `γ = 0`); its 95 % interval is
//!   lognormal, `p̂ · exp(±1.96 √ln(1 + δ²))`.
//! - **Edges**: failures at level 0 in at least `nc` samples make it plain
//!   Monte Carlo (Wilson interval). No failure within `max_levels` or the
//!   budget gives an upper bound at 95 %: `Π P_j · (1 − 0.05^(1/n_eff))`,
//!   `n_eff = N / (1 + γ)` with the last level's chain correlation.
//! - **Target**: while the coefficient of variation is above `target_cov`
//!   and the budget holds it, an independent repetition is run with as
//!   many samples per level as the target needs (the variance falls as
//!   `1 / Σ N_r`; at least 100, at most `per_level`), and the repetitions
//!   are averaged with weights `w_r = N_r / Σ N`; their squared CoV is
//!   `Σ_r w_r N_r δ_r² / Σ N` (`N δ²` is the same for every pass to first
//!   order, and the larger passes estimate it better).
//! - **Determinism**: every sample's `u`, proposal draws and noise seed come
//!   from a counter-based seed of (seed, repetition, level, chain, step);
//!   the spread follows from the margins alone; so the estimate is a pure
//!   function of (objective, settings, seed).

use rand::Rng;
use rand_distr::StandardNormal;

use super::objective::{Objective, ObjectiveError};
use crate::analysis::wilson;
use crate::study::sampling::{splitmix64, stream};

/// The estimator's settings (the `[estimate]` table).
#[derive(Clone, Debug, PartialEq)]
pub struct SubsetSettings {
    /// The conditional probability of each intermediate level, in (0, 0.5].
    pub level_probability: f64,
    /// Samples per level (at least 100).
    pub per_level: usize,
    /// Most levels, level 0 included.
    pub max_levels: usize,
    /// The coefficient of variation to stop at.
    pub target_cov: f64,
    /// Most evaluations.
    pub budget: u64,
}

impl Default for SubsetSettings {
    fn default() -> Self {
        SubsetSettings { level_probability: 0.1, per_level: 2000, max_levels: 10, target_cov: 0.3, budget: 50_000 }
    }
}

impl SubsetSettings {
    /// The chains (seeds) per level: `level_probability · per_level`, at least 1.
    pub fn chains(&self) -> usize {
        ((self.level_probability * self.per_level as f64).round() as usize).clamp(1, self.per_level)
    }

    /// Evaluations of a level after level 0: its new states and each
    /// chain's burn-in.
    pub fn level_runs(&self) -> usize {
        self.per_level - self.chains() + BURN_IN * self.chains()
    }

    /// Evaluations of level 0 and one further level: the least budget.
    pub fn two_levels(&self) -> u64 {
        (self.per_level + self.level_runs()) as u64
    }
}

/// Where a sample sits: repetition, level, chain (level 0: the sample's
/// index) and step along its chain (level 0: 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SampleKey {
    /// The repetition (from 0).
    pub repetition: u32,
    /// The level (0: plain Monte Carlo).
    pub level: u32,
    /// The chain.
    pub chain: u32,
    /// The step along the chain (from 1; level 0: 0).
    pub step: u32,
}

/// One point of the space: where it sits, its noise seed, its standard
/// normals.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Where it sits.
    pub key: SampleKey,
    /// Its noise seed.
    pub seed: u64,
    /// Its standard normals.
    pub u: Vec<f64>,
}

/// An evaluated sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Scored {
    /// The sample.
    pub sample: Sample,
    /// Its margin (positive: fails).
    pub margin: f64,
    /// Whether it became a state of its level (level 0: always; later: its
    /// chain accepted it).
    pub state: bool,
}

/// What one level did.
#[derive(Clone, Debug, PartialEq)]
pub struct Level {
    /// The repetition.
    pub repetition: u32,
    /// The level.
    pub level: u32,
    /// The margin its samples were conditioned on (`None` at level 0).
    pub condition: Option<f64>,
    /// The margin threshold of the next region (`margin ≥ threshold`); at
    /// the last level, failure (`margin > 0`) and `threshold = 0`.
    pub threshold: f64,
    /// The fraction of its samples in the next region (the last level: failing).
    pub probability: f64,
    /// The fraction of its chains' candidates accepted (`None` at level 0).
    pub acceptance: Option<f64>,
    /// The proposal spread at the end of the level (`None` at level 0).
    pub spread: Option<f64>,
    /// The chains' correlation factor `γ`.
    pub gamma: f64,
    /// Its coefficient of variation `δ_j`.
    pub cov: f64,
    /// Evaluations it took.
    pub runs: u64,
}

/// Why the estimate stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// The coefficient of variation reached the target.
    TargetCov,
    /// The budget could not hold another level or repetition.
    Budget,
    /// No failure region reached within the most levels.
    MaxLevels,
}

impl Stop {
    /// The name in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Stop::TargetCov => "target_cov",
            Stop::Budget => "budget",
            Stop::MaxLevels => "max_levels",
        }
    }
}

/// The estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// The failure probability (0 when only a bound is known).
    pub p_f: f64,
    /// Its coefficient of variation (`None` when only a bound is known).
    pub cov: Option<f64>,
    /// Its 95 % interval (`[0, bound]` when only a bound is known).
    pub interval: (f64, f64),
    /// The 95 % upper bound when no sample failed.
    pub bound: Option<f64>,
    /// Whether level 0 alone decided it (plain Monte Carlo).
    pub monte_carlo: bool,
    /// Why it stopped.
    pub stop: Stop,
    /// Evaluations made.
    pub runs: u64,
    /// Repetitions averaged.
    pub repetitions: u32,
    /// Repetitions cut short by the budget and left out of the average.
    pub dropped: u32,
    /// Every level of every repetition.
    pub levels: Vec<Level>,
    /// Every evaluated sample, in evaluation order.
    pub samples: Vec<Scored>,
}

/// The stream of a sample's standard normals (level 0).
const U_STREAM: u64 = 0;
/// The stream of a proposal's draws.
const PROPOSAL_STREAM: u64 = 3;
/// The acceptance rate the spread is moved toward.
const TARGET_ACCEPTANCE: f64 = 0.4;
/// The probability that a proposal draws a fresh noise seed.
const NOISE_REFRESH: f64 = 0.5;
/// Fewest samples per level of a repetition.
const MIN_REPETITION: usize = 100;
/// Steps each chain takes before its level's states are kept.
pub const BURN_IN: usize = 5;
/// The least spread of a component relative to `λ`.
const MIN_SCALE: f64 = 0.05;
/// The least and the largest proposal spread.
const MIN_SPREAD: f64 = 0.05;
const MAX_SPREAD: f64 = 3.0;
/// z of a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// The seed of the sample at `key` of an estimate seeded `seed`.
pub fn sample_seed(seed: u64, key: SampleKey) -> u64 {
    let a = splitmix64(seed ^ u64::from(key.repetition));
    let b = splitmix64(a ^ u64::from(key.level));
    let c = splitmix64(b ^ u64::from(key.chain));
    splitmix64(c ^ u64::from(key.step) ^ 0x5B5E_7000_0000_0000)
}

/// A level's states: each sample with its margin.
type States = Vec<(Sample, f64)>;

/// A level's chains: index ranges into its states.
type Chains = Vec<std::ops::Range<usize>>;

/// One repetition's result.
struct Repetition {
    /// Its estimate (0 with a bound).
    p: f64,
    /// Its squared coefficient of variation.
    delta2: f64,
    bound: Option<f64>,
    monte_carlo: bool,
    /// Level 0's failures and size (for pooling plain Monte Carlo).
    level0: (u64, u64),
    /// Stopped before the failure region for want of budget or levels.
    short: Option<Stop>,
    runs: u64,
    /// Its samples per level.
    size: usize,
}

/// The indicator autocorrelation factor `γ` of chains `chains` (index
/// ranges into the level's states) for `inside` with mean `p`.
fn gamma(chains: &[std::ops::Range<usize>], inside: &[bool], p: f64) -> f64 {
    let n: usize = chains.iter().map(|c| c.len()).sum();
    let longest = chains.iter().map(|c| c.len()).max().unwrap_or(0);
    let r0 = p * (1.0 - p);
    if longest < 2 || r0 <= 0.0 {
        return 0.0;
    }
    let ns = n as f64 / chains.len() as f64;
    let mut g = 0.0;
    for k in 1..longest {
        let (mut sum, mut pairs) = (0u64, 0u64);
        for c in chains {
            if c.len() > k {
                for i in c.start..c.end - k {
                    sum += u64::from(inside[i] && inside[i + k]);
                    pairs += 1;
                }
            }
        }
        if pairs == 0 {
            break;
        }
        let rho = (sum as f64 / pairs as f64 - p * p) / r0;
        g += 2.0 * (1.0 - k as f64 / ns).max(0.0) * rho;
    }
    g.max(0.0)
}

/// `(1 − p) / (n p) · (1 + γ)`.
fn delta2(p: f64, n: usize, gamma: f64) -> f64 {
    if p <= 0.0 { f64::INFINITY } else { (1.0 - p) / (n as f64 * p) * (1.0 + gamma) }
}

/// The 95 % upper bound on a probability after `n` correlated samples
/// with none inside (`n_eff = n / (1 + γ)`).
fn zero_bound(n: usize, gamma: f64) -> f64 {
    let n_eff = (n as f64 / (1.0 + gamma)).max(1.0);
    1.0 - 0.05f64.powf(1.0 / n_eff)
}

/// Runs one repetition with at most `budget` evaluations.
fn repetition(
    obj: &mut dyn Objective<Point = Sample>,
    s: &SubsetSettings,
    seed: u64,
    r: u32,
    budget: u64,
    levels: &mut Vec<Level>,
    samples: &mut Vec<Scored>,
) -> Result<Repetition, ObjectiveError> {
    let (n, nc, d) = (s.per_level, s.chains(), obj.dims());
    let batch: Vec<Sample> = (0..n)
        .map(|i| {
            let key = SampleKey { repetition: r, level: 0, chain: i as u32, step: 0 };
            let sd = sample_seed(seed, key);
            let mut rng = stream(sd, U_STREAM);
            Sample { key, seed: sd, u: (0..d).map(|_| rng.sample(StandardNormal)).collect() }
        })
        .collect();
    let margins = obj.evaluate(&batch)?;
    let mut states: Vec<(Sample, f64)> = batch.into_iter().zip(margins).collect();
    samples.extend(states.iter().map(|(x, m)| Scored { sample: x.clone(), margin: *m, state: true }));
    let mut chains: Vec<std::ops::Range<usize>> = (0..n).map(|i| i..i + 1).collect();
    let (mut runs, mut prob, mut d2) = (n as u64, 1.0f64, 0.0f64);
    let mut lambda = 1.0f64;
    let mut condition: Option<f64> = None;
    let mut made: (Option<f64>, u64) = (None, n as u64);
    let mut level = 0u32;
    let mut prev_gamma = 0.0;
    let level0_fail = states.iter().filter(|x| x.1 > 0.0).count() as u64;
    loop {
        let fails: Vec<bool> = states.iter().map(|x| x.1 > 0.0).collect();
        let n_fail = fails.iter().filter(|f| **f).count();
        let spread = (level > 0).then_some(lambda);
        let record = |threshold: f64, p: f64, g: f64, dj: f64| Level {
            repetition: r,
            level,
            condition,
            threshold,
            probability: p,
            acceptance: made.0,
            spread,
            gamma: g,
            cov: dj.sqrt(),
            runs: made.1,
        };
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| states[b].1.total_cmp(&states[a].1).then(a.cmp(&b)));
        let threshold = states[order[nc - 1]].1;
        let next_level = s.level_runs() as u64;
        let short = if n_fail >= nc {
            None
        } else if level as usize + 1 >= s.max_levels {
            Some(Stop::MaxLevels)
        } else if runs + next_level > budget {
            Some(Stop::Budget)
        } else {
            // An intermediate level: the next region, its probability, on.
            let inside: Vec<bool> = states.iter().map(|x| x.1 >= threshold).collect();
            let pj = inside.iter().filter(|f| **f).count() as f64 / n as f64;
            let g = gamma(&chains, &inside, pj);
            let dj = delta2(pj, n, g);
            levels.push(record(threshold, pj, g, dj));
            d2 += dj;
            prob *= pj;
            prev_gamma = g;
            let (next, next_chains, acceptance) =
                mcmc(obj, s, seed, r, level + 1, threshold, &order[..nc], &states, &mut lambda, samples)?;
            states = next;
            chains = next_chains;
            runs += next_level;
            made = (Some(acceptance), next_level);
            condition = Some(threshold);
            level += 1;
            continue;
        };
        // The last level of this repetition.
        let pj = n_fail as f64 / n as f64;
        if n_fail == 0 {
            let g = prev_gamma;
            levels.push(record(0.0, 0.0, g, f64::INFINITY));
            let bound = prob * zero_bound(n, g);
            return Ok(Repetition {
                p: 0.0,
                delta2: f64::INFINITY,
                bound: Some(bound),
                monte_carlo: false,
                level0: (level0_fail, n as u64),
                short,
                runs,
                size: n,
            });
        }
        let g = gamma(&chains, &fails, pj);
        let dj = delta2(pj, n, g);
        levels.push(record(0.0, pj, g, dj));
        return Ok(Repetition {
            p: prob * pj,
            delta2: d2 + dj,
            bound: None,
            monte_carlo: level == 0,
            level0: (level0_fail, n as u64),
            short,
            runs,
            size: n,
        });
    }
}

/// One level of Markov chains at threshold `c` from the states `seeds`
/// (indices into `states`); returns the new states (chain after chain),
/// their chains and the acceptance rate.
#[allow(clippy::too_many_arguments)]
fn mcmc(
    obj: &mut dyn Objective<Point = Sample>,
    s: &SubsetSettings,
    seed: u64,
    r: u32,
    level: u32,
    c: f64,
    seeds: &[usize],
    states: &[(Sample, f64)],
    lambda: &mut f64,
    samples: &mut Vec<Scored>,
) -> Result<(States, Chains, f64), ObjectiveError> {
    let (n, nc) = (s.per_level, seeds.len());
    let len = |k: usize| n / nc + usize::from(k < n % nc);
    let mut current: Vec<(Sample, f64)> = seeds.iter().map(|&i| states[i].clone()).collect();
    // Each component's spread is λ times its spread among the seeds (at
    // most 1), so a component the region pins down moves in its own scale
    // while the free ones roam.
    let d = current.first().map_or(0, |x| x.0.u.len());
    let scale: Vec<f64> = (0..d)
        .map(|i| {
            let m = current.iter().map(|x| x.0.u[i]).sum::<f64>() / nc as f64;
            let v = current.iter().map(|x| (x.0.u[i] - m).powi(2)).sum::<f64>() / (nc as f64 - 1.0).max(1.0);
            v.sqrt().clamp(MIN_SCALE, 1.0)
        })
        .collect();
    let mut walks: Vec<Vec<(Sample, f64)>> = current.iter().map(|x| vec![x.clone()]).collect();
    let (mut accepted, mut proposed) = (0u64, 0u64);
    for step in 1..len(0) + BURN_IN {
        if step == BURN_IN + 1 {
            // The burn-in is over: each chain's level starts where it is.
            for (w, c) in walks.iter_mut().zip(&current) {
                *w = vec![c.clone()];
            }
        }
        let active: Vec<usize> = (0..nc).filter(|&k| len(k) + BURN_IN > step).collect();
        let batch: Vec<Sample> = active
            .iter()
            .map(|&k| {
                let key = SampleKey { repetition: r, level, chain: k as u32, step: step as u32 };
                let sd = sample_seed(seed, key);
                let mut rng = stream(sd, PROPOSAL_STREAM);
                let u = current[k]
                    .0
                    .u
                    .iter()
                    .zip(&scale)
                    .map(|(&x, &sc)| {
                        let e: f64 = rng.sample(StandardNormal);
                        let xi = x + *lambda * sc * e;
                        let keep: f64 = rng.random();
                        if keep < (-(xi * xi - x * x) / 2.0).exp() { xi } else { x }
                    })
                    .collect();
                // The noise seed: a fresh one (a draw from its prior) or the
                // state's own, so a chain can keep noise that put it in the
                // region while its parameters move.
                let fresh = rng.random::<f64>() < NOISE_REFRESH;
                Sample { key, seed: if fresh { sd } else { current[k].0.seed }, u }
            })
            .collect();
        let margins = obj.evaluate(&batch)?;
        let mut step_accepted = 0u64;
        for ((&k, x), m) in active.iter().zip(batch).zip(margins) {
            let ok = m >= c;
            samples.push(Scored { sample: x.clone(), margin: m, state: ok && step > BURN_IN });
            if ok {
                // A move counts when the point moved, not only its noise seed.
                // A move counts when the margin moved: a step of components
                // the margin does not depend on is not one.
                step_accepted += u64::from(m != current[k].1);
                current[k] = (x, m);
            }
            walks[k].push(current[k].clone());
        }
        accepted += step_accepted;
        proposed += active.len() as u64;
        let a = step_accepted as f64 / active.len().max(1) as f64;
        *lambda = (*lambda * (a - TARGET_ACCEPTANCE).exp()).clamp(MIN_SPREAD, MAX_SPREAD);
    }
    let mut out = Vec::with_capacity(n);
    let mut chains = Vec::with_capacity(nc);
    for w in walks {
        chains.push(out.len()..out.len() + w.len());
        out.extend(w);
    }
    Ok((out, chains, if proposed == 0 { 0.0 } else { accepted as f64 / proposed as f64 }))
}

/// The 95 % lognormal interval of an estimate `p` with coefficient of
/// variation `cov`.
pub fn lognormal_interval(p: f64, cov: f64) -> (f64, f64) {
    let s = (1.0 + cov * cov).ln().sqrt();
    (p * (-Z95 * s).exp(), p * (Z95 * s).exp())
}

/// Estimates the probability that `obj`'s margin is positive over `d`
/// standard normals, seeded `seed` (see the module docs).
pub fn estimate(
    obj: &mut dyn Objective<Point = Sample>,
    s: &SubsetSettings,
    seed: u64,
) -> Result<Estimate, ObjectiveError> {
    let mut levels = Vec::new();
    let mut samples = Vec::new();
    let mut reps: Vec<Repetition> = Vec::new();
    let mut runs = 0u64;
    let mut dropped = 0u32;
    let mut size = s.per_level;
    let stop = loop {
        let r = (reps.len() as u32) + dropped;
        let this = SubsetSettings { per_level: size, ..s.clone() };
        let mut rep = repetition(obj, &this, seed, r, s.budget.saturating_sub(runs), &mut levels, &mut samples)?;
        rep.size = size;
        runs += rep.runs;
        let first = reps.is_empty();
        if rep.short.is_some() && !first {
            // A later repetition the budget cut short: left out of the average.
            dropped += 1;
            break Stop::Budget;
        }
        let bounded = rep.bound.is_some();
        let short = rep.short;
        reps.push(rep);
        if bounded {
            break short.unwrap_or(Stop::MaxLevels);
        }
        let (_, cov) = pooled(&reps);
        if cov <= s.target_cov {
            break Stop::TargetCov;
        }
        if let Some(st) = short {
            break st;
        }
        // The next repetition: as many samples per level as the target
        // needs (the pooled variance falls as 1 / Σ N), at most the first's,
        // and only if its runs (in proportion to the first's) fit.
        let total: usize = reps.iter().map(|x| x.size).sum();
        let needed = (total as f64 * (cov / s.target_cov).powi(2)).ceil() as usize - total;
        let per_sample = reps[0].runs as f64 / reps[0].size as f64;
        let fits = (s.budget.saturating_sub(runs) as f64 / (per_sample * 1.25)).floor() as usize;
        size = needed.max(MIN_REPETITION).min(s.per_level).min(fits);
        if size < MIN_REPETITION {
            break Stop::Budget;
        }
    };
    let mut est = Estimate {
        p_f: 0.0,
        cov: None,
        interval: (0.0, 0.0),
        bound: None,
        monte_carlo: false,
        stop,
        runs,
        repetitions: reps.len() as u32,
        dropped,
        levels,
        samples,
    };
    if let Some(b) = reps[0].bound {
        est.bound = Some(b);
        est.interval = (0.0, b);
        return Ok(est);
    }
    let (p, cov) = pooled(&reps);
    est.p_f = p;
    est.cov = Some(cov);
    est.monte_carlo = reps.iter().all(|r| r.monte_carlo);
    est.interval = if est.monte_carlo {
        let (k, n) = reps.iter().fold((0, 0), |(k, n), r| (k + r.level0.0, n + r.level0.1));
        wilson(k, n, 0.95)
    } else {
        lognormal_interval(p, cov)
    };
    Ok(est)
}

/// The average of the repetitions and its coefficient of variation.
fn pooled(reps: &[Repetition]) -> (f64, f64) {
    let total = reps.iter().map(|x| x.size as f64).sum::<f64>();
    let w = |x: &Repetition| x.size as f64 / total;
    let p = reps.iter().map(|x| w(x) * x.p).sum::<f64>();
    // A pass's squared CoV times its samples per level is the same for
    // every pass (to first order); pooled with the larger passes counting
    // more, since they estimate it better. The average's squared CoV is it
    // over the samples of all passes.
    let unit = reps.iter().map(|x| w(x) * x.delta2 * x.size as f64).sum::<f64>();
    (p, if p > 0.0 { (unit / total).sqrt() } else { f64::INFINITY })
}

/// Standard normal CDF Φ, accurate in both tails (libm's erfc).
pub fn phi(u: f64) -> f64 {
    0.5 * libm::erfc(-u / std::f64::consts::SQRT_2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::objective::Analytic;

    /// `margin = u·a − β` with `|a| = 1`: `p_f = Φ(−β)` in any dimension.
    fn linear(d: usize, beta: f64) -> Analytic<Sample, impl FnMut(&Sample) -> f64> {
        let a = 1.0 / (d as f64).sqrt();
        Analytic::new(d, move |x: &Sample| x.u.iter().sum::<f64>() * a - beta)
    }

    fn small(budget: u64) -> SubsetSettings {
        SubsetSettings { per_level: 500, budget, ..SubsetSettings::default() }
    }

    #[test]
    fn gamma_is_zero_for_independent_states_and_positive_for_stuck_chains() {
        let chains: Vec<_> = (0..4).map(|c| c * 5..c * 5 + 5).collect();
        // Each chain stuck in or out: perfectly correlated.
        let inside: Vec<bool> = (0..20).map(|i| i < 10).collect();
        assert!(gamma(&chains, &inside, 0.5) > 3.0);
        let single: Vec<_> = (0..20).map(|i| i..i + 1).collect();
        assert_eq!(gamma(&single, &inside, 0.5), 0.0);
    }

    #[test]
    fn a_linear_limit_state_is_estimated_within_its_interval() {
        for (d, beta) in [(2, 3.0), (10, 4.5)] {
            let truth = phi(-beta);
            let mut obj = linear(d, beta);
            let e = estimate(&mut obj, &SubsetSettings::default(), 7).unwrap();
            assert!(e.interval.0 <= truth && truth <= e.interval.1, "d {d} β {beta}: {truth} not in {:?}", e.interval);
            assert_eq!(e.runs, obj.calls);
            assert!(e.runs <= 50_000);
        }
    }

    #[test]
    fn a_common_failure_is_plain_monte_carlo() {
        let mut obj = linear(3, 0.5);
        let e = estimate(&mut obj, &small(50_000), 1).unwrap();
        assert!(e.monte_carlo);
        assert_eq!(e.levels.len() as u32, e.repetitions);
        let truth = phi(-0.5);
        assert!(e.interval.0 <= truth && truth <= e.interval.1, "{truth} {:?}", e.interval);
    }

    #[test]
    fn no_failure_gives_a_bound_not_a_zero() {
        let mut obj = Analytic::new(2, |_: &Sample| -1.0);
        let e = estimate(&mut obj, &small(50_000), 1).unwrap();
        assert_eq!(e.cov, None);
        let b = e.bound.expect("a bound");
        assert!(b > 0.0 && b < 1e-2, "{b}");
        // A constant margin never lifts the threshold: it stops at max_levels.
        assert_eq!(e.stop, Stop::MaxLevels);
        let e = estimate(&mut Analytic::new(2, |x: &Sample| x.u[0] - 20.0), &small(1500), 1).unwrap();
        assert_eq!(e.stop, Stop::Budget);
        assert!(e.bound.is_some() && e.runs <= 1500);
    }

    #[test]
    fn the_estimate_is_a_pure_function_of_its_seed() {
        let a = estimate(&mut linear(4, 3.5), &small(50_000), 11).unwrap();
        let b = estimate(&mut linear(4, 3.5), &small(50_000), 11).unwrap();
        assert_eq!(a, b);
        let c = estimate(&mut linear(4, 3.5), &small(50_000), 12).unwrap();
        assert_ne!(a.p_f, c.p_f);
    }

    /// Over 50 seeds: how often the 95 % interval holds `Φ(−β)`, the mean
    /// reported CoV and the CoV of the estimates measured over the seeds.
    fn calibrate(d: usize, beta: f64) -> (u32, f64, f64) {
        let truth = phi(-beta);
        let (mut hit, mut covs, mut ps) = (0, 0.0, Vec::new());
        for seed in 0..50u64 {
            let e = estimate(&mut linear(d, beta), &SubsetSettings::default(), 1000 + seed).unwrap();
            hit += u32::from(e.interval.0 <= truth && truth <= e.interval.1);
            covs += e.cov.unwrap() / 50.0;
            ps.push(e.p_f);
        }
        let mean = ps.iter().sum::<f64>() / 50.0;
        let sd = (ps.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / 49.0).sqrt();
        (hit, covs, sd / mean)
    }

    #[test]
    fn the_interval_and_the_cov_are_calibrated_on_linear_limit_states() {
        for (d, beta) in [(2, 3.0), (10, 3.0), (2, 4.5), (10, 4.5)] {
            let (hit, reported, measured) = calibrate(d, beta);
            eprintln!("d {d} β {beta}: {hit}/50 inside, reported CoV {reported:.3}, measured {measured:.3}");
            assert!(hit >= 45, "d {d} β {beta}: the interval held Φ(−β) in {hit} of 50");
            assert!((reported - measured).abs() <= 0.3 * measured, "d {d} β {beta}: CoV {reported} vs {measured}");
        }
    }

    #[test]
    fn the_chains_keep_the_conditional_distribution() {
        // Exact draws of u > 3 (by inversion) as seeds; after a level of
        // chains at that threshold the states still follow u | u > 3.
        let c = 3.0;
        let s = SubsetSettings { per_level: 20_000, ..SubsetSettings::default() };
        let mut rng = stream(5, 0);
        let pc = phi(-c);
        let states: Vec<(Sample, f64)> = (0..2000)
            .map(|i| {
                let u = -crate::study::sampling::normal_quantile(rng.random::<f64>() * pc);
                let key = SampleKey { repetition: 0, level: 0, chain: i, step: 0 };
                let free: f64 = rng.sample(StandardNormal);
                (Sample { key, seed: 0, u: vec![u, free] }, u - c)
            })
            .collect();
        let seeds: Vec<usize> = (0..2000).collect();
        let mean = (-c * c / 2.0).exp() / (2.0 * std::f64::consts::PI).sqrt() / pc;
        let tail = phi(-4.0) / pc;
        for start in [0.2, 1.0, 2.0] {
            let mut obj = Analytic::new(2, |x: &Sample| x.u[0] - c);
            let (mut lambda, mut samples) = (start, Vec::new());
            let (out, chains, _) =
                mcmc(&mut obj, &s, 9, 0, 1, 0.0, &seeds, &states, &mut lambda, &mut samples).unwrap();
            assert_eq!((out.len(), chains.len(), samples.len()), (20_000, 2000, s.level_runs()));
            assert!(out.iter().all(|x| x.1 >= 0.0));
            let m = out.iter().map(|x| x.0.u[0]).sum::<f64>() / out.len() as f64;
            let above = out.iter().filter(|x| x.0.u[0] > 4.0).count() as f64 / out.len() as f64;
            // The free component keeps its standard normal.
            let free = out.iter().map(|x| x.0.u[1] * x.0.u[1]).sum::<f64>() / out.len() as f64;
            assert!((m - mean).abs() < 0.01, "λ {start}: mean {m} vs {mean}");
            assert!((above - tail).abs() < 0.005, "λ {start}: P(u > 4) {above} vs {tail}");
            assert!((free - 1.0).abs() < 0.05, "λ {start}: E[u₂²] {free}");
        }
    }

    #[test]
    fn one_active_factor_at_one_in_a_million_reaches_the_target_cov() {
        // The failure depends on one of d standard normals: p_f = Φ(−4.753) = 1.0e-6.
        let beta = 4.753;
        let truth = phi(-beta);
        for d in [1usize, 4] {
            let (mut hit, mut ps, mut covs, mut most) = (0, Vec::new(), 0.0, 0u64);
            for seed in 0..50u64 {
                let mut obj = Analytic::new(d, move |x: &Sample| x.u[d - 1] - beta);
                let e = estimate(&mut obj, &SubsetSettings::default(), 1000 + seed).unwrap();
                let cov = e.cov.unwrap();
                assert!(cov <= 0.3, "d {d} seed {seed}: CoV {cov} in {} runs", e.runs);
                hit += u32::from(e.interval.0 <= truth && truth <= e.interval.1);
                ps.push(e.p_f);
                covs += cov / 50.0;
                most = most.max(e.runs);
            }
            let mean = ps.iter().sum::<f64>() / 50.0;
            let sd = (ps.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / 49.0).sqrt() / mean;
            eprintln!("one of {d}: {hit}/50 inside, reported CoV {covs:.3}, measured {sd:.3}, at most {most} runs");
            assert!(hit >= 43, "one of {d}: the interval held p_f in {hit} of 50");
            assert!((covs - sd).abs() <= 0.3 * sd, "one of {d}: CoV {covs} vs {sd}");
            assert!(most <= 25_000, "one of {d}: {most} runs");
        }
    }
}
