//! Robust tuning: the gain set that passes everywhere, over the gain fields
//! of a study's `[tune]` table.
//!
//! **Space.** Each tuned field is one dimension of `[0, 1]^d` (a linear
//! range maps linearly, a log-uniform one logarithmically); the other fields
//! keep the start gain set's values.
//!
//! **Training sample (common random numbers).** Every candidate runs on the
//! same points: the study's own first `train` sample points, each with its
//! own noise seed, so two candidates differ only by their gains and the
//! optimizer compares like with like. A candidate's objective is computed
//! from its runs as they come back, and only the objective is kept.
//!
//! **Objective** (lower is better): `cvar`, the mean of the worst
//! `cvar_level` fraction of the training points' violation margins
//! ([`crate::study::tolerance::margin`], in which a held zero bound says
//! nothing), or `worst`, the largest margin.
//!
//! **Method.** CMA-ES ([`super::cmaes`]) from the start gains, each
//! generation one batch of candidates × training points on the SIMD lanes;
//! the same for any thread count.
//!
//! **Validation.** [`validation_study`] is the study with the tuned gain set
//! appended and a fresh sample: its seed is derived from the study seed, so
//! its points (and noise streams) are not the training ones, and it is
//! reproducible.

use rand_chacha::ChaCha8Rng;

use super::objective::{Objective, ObjectiveError};
use super::{DimMap, Dimension};
use crate::control::Gains;
use crate::model::Scenario;
use crate::sim::RunOutcome;
use crate::study::config::{Sampler, SensitivitySettings};
use crate::study::sampling::{Plan, splitmix64, stream};
use crate::study::tolerance::margin;
use crate::study::tune::{GainRange, TuneObjective, TuneSettings};
use crate::study::{Job, Study, ThreadsError, simulate_jobs};

/// Mixed into the study seed for the tuner's own seeds.
const TUNE_TAG: u64 = 0x7E4E_5EED_0000_0002;

/// One evaluated candidate.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// Index of the evaluation (from 0).
    pub evaluation: u64,
    /// CMA-ES generation it belongs to (from 0).
    pub generation: u64,
    /// Its point in `[0, 1]^d`.
    pub u: Vec<f64>,
    /// The tuned fields' values, in the space's order.
    pub values: Vec<f64>,
    /// Its objective on the training sample (lower is better).
    pub objective: f64,
    /// Training points it passes.
    pub passes: u64,
}

/// The tuned fields of a study's `[tune]` table around its start gain set.
#[derive(Clone, Debug)]
pub struct TuneSpace {
    /// One dimension per tuned field.
    pub dims: Vec<Dimension>,
    /// The gain set tuning starts from.
    pub start: Gains,
    /// The settings.
    pub settings: TuneSettings,
}

impl TuneSpace {
    /// The space of `study`'s `[tune]` table (`None` without one).
    pub fn of(study: &Study) -> Option<TuneSpace> {
        let t = study.tune.clone()?;
        let dims = t
            .gains
            .iter()
            .map(|(name, r)| Dimension {
                name: name.clone(),
                map: match r {
                    GainRange::Linear([a, b]) => DimMap::Linear(*a, *b),
                    GainRange::LogUniform([a, b]) => DimMap::Log(*a, *b),
                },
            })
            .collect();
        Some(TuneSpace { dims, start: study.gains[t.start].clone(), settings: t })
    }

    /// The gain set at unit point `u`, named `name`.
    pub fn gains(&self, u: &[f64], name: &str) -> Gains {
        let mut g = self.start.clone();
        g.name = name.to_string();
        for (d, x) in self.dims.iter().zip(u) {
            g.set(&d.name, d.value(*x));
        }
        g
    }

    /// The start gain set's point in `[0, 1]^d` (clamped onto the box).
    pub fn start_point(&self) -> Vec<f64> {
        self.dims
            .iter()
            .map(|d| {
                let v = self.start.get(&d.name).expect("a field of the start's design");
                let u = match d.map {
                    DimMap::Linear(a, b) => (v - a) / (b - a),
                    DimMap::Log(a, b) => (v.max(f64::MIN_POSITIVE).ln() - a.ln()) / (b.ln() - a.ln()),
                    DimMap::Choice(_) => 0.5,
                };
                u.clamp(0.0, 1.0)
            })
            .collect()
    }
}

/// The training sample: the study's first `train` points, each with its
/// scenario and noise seed.
pub fn training_sample(study: &Study, train: u64) -> Vec<(Scenario, u64)> {
    let plan = Plan::new(study);
    (0..train.min(study.points)).map(|p| (plan.scenario(p), plan.seed(p))).collect()
}

/// The objective (lower is better) and the passes of one candidate's
/// training runs.
pub fn score(study: &Study, objective: TuneObjective, level: f64, outcomes: &[RunOutcome]) -> (f64, u64) {
    let passes = outcomes.iter().filter(|o| study.tolerance.passes(o)).count() as u64;
    let mut m: Vec<f64> = outcomes.iter().map(|o| margin(&study.tolerance, o)).collect();
    let value = match objective {
        TuneObjective::Worst => m.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        TuneObjective::Cvar => {
            m.sort_by(|a, b| b.total_cmp(a));
            let k = ((level * m.len() as f64).ceil() as usize).clamp(1, m.len().max(1));
            m[..k.min(m.len())].iter().sum::<f64>() / k as f64
        }
    };
    (value, passes)
}

/// Scores each gain set of `candidates` on `sample` on `threads` threads:
/// one batch of candidates × points; every candidate meets the same points
/// and noise streams.
pub fn evaluate(
    study: &Study,
    sample: &[(Scenario, u64)],
    candidates: &[Gains],
    threads: usize,
) -> Result<Vec<(f64, u64)>, ThreadsError> {
    let t = study.tune.as_ref().expect("a study with [tune]");
    let jobs: Vec<Job> = candidates
        .iter()
        .flat_map(|g| sample.iter().map(move |(s, seed)| Job { scenario: s.clone(), gains: g, seed: *seed }))
        .collect();
    let outcomes = simulate_jobs(&jobs, threads, &study.tolerance.requirements)?;
    Ok(outcomes.chunks(sample.len().max(1)).map(|o| score(study, t.objective, t.cvar_level, o)).collect())
}

/// The RNG of the tuner's CMA-ES.
pub fn tune_rng(study: &Study) -> ChaCha8Rng {
    stream(splitmix64(study.seed ^ TUNE_TAG), 32)
}

/// The score `(objective, passes)` of a candidate already evaluated, if any,
/// by its unit point.
pub type KnownScore<'a> = dyn Fn(&[f64]) -> Option<(f64, u64)> + 'a;

/// What a generation's candidates are handed to once scored (to record
/// them); an error ends the tune.
pub type OnGeneration<'a> = dyn FnMut(&[Candidate]) -> Result<(), ObjectiveError> + 'a;

/// The training objective: each candidate gain set (a point of the tuned
/// box) scored on the training sample, negated for the maximizer; every
/// candidate kept in order.
struct Training<'a, 'b> {
    study: &'a Study,
    space: &'a TuneSpace,
    sample: &'a [(Scenario, u64)],
    threads: usize,
    known: &'a KnownScore<'b>,
    on_generation: &'a mut OnGeneration<'b>,
    out: Vec<Candidate>,
    generation: u64,
}

impl Objective for Training<'_, '_> {
    type Point = Vec<f64>;

    fn dims(&self) -> usize {
        self.space.dims.len()
    }

    fn evaluate(&mut self, us: &[Vec<f64>]) -> Result<Vec<f64>, ObjectiveError> {
        let mut scores: Vec<Option<(f64, u64)>> = us.iter().map(|u| (self.known)(u)).collect();
        let todo: Vec<usize> = (0..us.len()).filter(|&i| scores[i].is_none()).collect();
        if !todo.is_empty() {
            let gains: Vec<Gains> = todo.iter().map(|&i| self.space.gains(&us[i], "candidate")).collect();
            for (&i, v) in todo.iter().zip(evaluate(self.study, self.sample, &gains, self.threads)?) {
                scores[i] = Some(v);
            }
        }
        let first = self.out.len() as u64;
        let cands: Vec<Candidate> = us
            .iter()
            .zip(&scores)
            .enumerate()
            .map(|(i, (u, s))| {
                let (objective, passes) = s.expect("scored above");
                Candidate {
                    evaluation: first + i as u64,
                    generation: self.generation,
                    u: u.clone(),
                    values: self.space.dims.iter().zip(u).map(|(d, x)| d.value(*x)).collect(),
                    objective,
                    passes,
                }
            })
            .collect();
        (self.on_generation)(&cands)?;
        self.generation += 1;
        let values = cands.iter().map(|c| -c.objective).collect();
        self.out.extend(cands);
        Ok(values)
    }
}

/// Tunes `space` on `sample` with `budget` candidates. Evaluation 0 (its own
/// generation 0) is the start gain set itself, scored on the same training
/// points as every candidate, so [`best`] never crowns a candidate worse
/// than the start (a tie goes to the start); CMA-ES, started from the start's
/// point, asks the other `budget − 1`. `known` gives the score of a candidate
/// already evaluated (a resumed tune: keyed by the bits of its unit point),
/// and `on_generation` receives each generation's candidates once scored (to
/// record them). Returns every candidate in order.
pub fn tune(
    study: &Study,
    space: &TuneSpace,
    sample: &[(Scenario, u64)],
    budget: usize,
    threads: usize,
    known: &KnownScore,
    on_generation: &mut OnGeneration,
) -> Result<Vec<Candidate>, ObjectiveError> {
    // Evaluation 0: the start gain set as given (not its point mapped back,
    // which may differ in the last bit, nor clamped onto the box).
    let u0 = space.start_point();
    let (objective, passes) = match known(&u0) {
        Some(s) => s,
        None => evaluate(study, sample, std::slice::from_ref(&space.start), threads)?[0],
    };
    let values = space.dims.iter().map(|d| space.start.get(&d.name).unwrap_or(f64::NAN)).collect();
    let start = Candidate { evaluation: 0, generation: 0, u: u0.clone(), values, objective, passes };
    on_generation(std::slice::from_ref(&start))?;
    let mut training =
        Training { study, space, sample, threads, known, on_generation, out: vec![start], generation: 1 };
    let mut rng = tune_rng(study);
    if budget > 1 {
        super::cmaes::maximize_from(space.dims.len(), budget - 1, Some(&u0), &mut rng, &mut training)?;
    }
    Ok(training.out)
}

/// The best candidate: the lowest objective, more training passes on a tie,
/// the earliest on a tie of both (so the start, evaluation 0 of [`tune`],
/// unless a candidate beats it).
pub fn best(candidates: &[Candidate]) -> Option<&Candidate> {
    candidates.iter().fold(None, |b: Option<&Candidate>, c| match b {
        Some(b) if (b.objective, std::cmp::Reverse(b.passes)) <= (c.objective, std::cmp::Reverse(c.passes)) => Some(b),
        _ => Some(c),
    })
}

/// The name of the tuned gain set: `tuned`, or `tuned-2`, … when the study
/// already has one of that name.
pub fn tuned_name(study: &Study) -> String {
    (1..)
        .map(|i| if i == 1 { "tuned".to_string() } else { format!("tuned-{i}") })
        .find(|n| study.gains.iter().all(|g| g.name != *n))
        .expect("some name is free")
}

/// The validation study: `study` with `tuned` appended as a gain set, no
/// `[tune]`, named `<name>-tune`, on a fresh sample of `validate` points
/// from the same `[vary]` with a seed derived from the study seed (a grid or
/// saltelli plan becomes random points). Its rows of the start gain set and
/// of `tuned` are paired point by point.
pub fn validation_study(study: &Study, tuned: &Gains) -> Study {
    let t = study.tune.as_ref().expect("a study with [tune]");
    let mut v = study.clone();
    v.name = format!("{}-tune", study.name);
    if v.name.len() > crate::study::config::MAX_NAME_LEN {
        v.name = format!("{}-tune", &study.name[..crate::study::config::MAX_NAME_LEN - 5]);
    }
    // The study's name, not its path as typed: two spellings of one path
    // are one study.
    v.description = format!("validation of the gains tuned from study `{}`: fresh points", study.name);
    v.seed = splitmix64(study.seed ^ TUNE_TAG ^ 0x0000_0000_7A11_DA7E) >> 1;
    v.points = t.validate;
    if matches!(v.sampler, Sampler::Grid | Sampler::Saltelli) {
        v.sampler = Sampler::Random;
    }
    v.gains.push(tuned.clone());
    v.tune = None;
    v.sensitivity = SensitivitySettings::default_for(&v.tolerance);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn study(tune: &str) -> Study {
        Study::parse(
            &format!(
                r#"
[study]
name = "t"
seed = 9
runs = 64
[scenario]
duration = 1.5
ss_window = 0.5
[vary.wall_stiffness]
uniform = [6000.0, 60000.0]
[vary.stiffness_noise_std]
uniform = [0.0, 1000.0]
[[gains]]
name = "seed"
position_omega_n = 50.0
position_zeta = 1.0
force_kp = 0.5
force_ki = 0.5
force_kd = 50.0
[tolerance]
ss_error_max_abs = 0.5
contact_losses = 0
{tune}
"#
            ),
            "t.toml",
        )
        .unwrap()
    }

    const TUNE: &str = "[tune]\nstart = \"seed\"\ntrain = 16\nvalidate = 32\nbudget = 30\n[tune.gains]\nforce_ki = { log_uniform = [0.1, 20.0] }\nforce_kp = [0.0, 3.0]\n";

    #[test]
    fn the_space_maps_the_start_and_orders_fields_as_the_design_does() {
        let s = study(TUNE);
        let sp = TuneSpace::of(&s).unwrap();
        let names: Vec<&str> = sp.dims.iter().map(|d| d.name.as_str()).collect();
        assert_eq!(names, ["force_kp", "force_ki"]);
        let u = sp.start_point();
        let g = sp.gains(&u, "x");
        assert!((g.get("force_kp").unwrap() - 0.5).abs() < 1e-12 && (g.get("force_ki").unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(g.get("force_kd"), Some(50.0), "untuned fields keep the start's values");
        let again = Study::parse(&s.resolved_toml(), "r.toml").unwrap();
        assert_eq!(again.tune, s.tune);
        assert_eq!(again.hash(), s.hash());
    }

    #[test]
    fn a_candidate_scores_the_same_alone_in_a_batch_and_on_any_thread_count() {
        let s = study(TUNE);
        let sp = TuneSpace::of(&s).unwrap();
        let sample = training_sample(&s, 16);
        let a = sp.gains(&[0.3, 0.8], "a");
        let b = sp.gains(&[0.9, 0.1], "b");
        let alone = evaluate(&s, &sample, std::slice::from_ref(&a), 1).unwrap()[0];
        let batch = evaluate(&s, &sample, &[b.clone(), a.clone(), b], 2).unwrap();
        assert_eq!(alone.0.to_bits(), batch[1].0.to_bits());
        assert_eq!(alone.1, batch[1].1);
    }

    #[test]
    fn cvar_is_the_mean_of_the_worst_fraction_and_worst_the_largest() {
        let s = study(TUNE);
        let mk = |e: f64| {
            RunOutcome::completed(crate::metrics::Metrics {
                ss_error_max_abs: Some(e),
                contact_losses: Some(0),
                ..Default::default()
            })
        };
        let o: Vec<RunOutcome> = (0..20).map(|i| mk(0.05 * i as f64)).collect();
        // margins (e − 0.5)/0.5 = 0.1 i − 1; the worst 10 % are i = 19, 18.
        let (c, passes) = score(&s, TuneObjective::Cvar, 0.1, &o);
        assert!((c - (0.9 + 0.8) / 2.0).abs() < 1e-12, "{c}");
        assert_eq!(passes, 11);
        let (w, _) = score(&s, TuneObjective::Worst, 0.1, &o);
        assert!((w - 0.9).abs() < 1e-12);
    }

    #[test]
    fn the_validation_sample_is_fresh_and_reproducible() {
        let s = study(TUNE);
        let sp = TuneSpace::of(&s).unwrap();
        let tuned = sp.gains(&[0.5, 0.5], "tuned");
        let v = validation_study(&s, &tuned);
        assert_eq!(v, validation_study(&s, &tuned));
        let (train, fresh) = (training_sample(&s, 16), training_sample(&v, 32));
        for (ts, tseed) in &train {
            for (vs, vseed) in &fresh {
                assert_ne!(tseed, vseed, "a noise stream shared");
                assert!(ts.wall_stiffness != vs.wall_stiffness, "a training point reused");
            }
        }
        let again = Study::parse(&v.resolved_toml(), "tuned.toml").unwrap();
        assert_eq!(again.hash(), v.hash());
        assert_eq!(again.gains.last().unwrap(), &tuned);
    }
}
