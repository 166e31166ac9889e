//! The worst case: for each gain set, a search of the box of a study's
//! varied parameters for the point that breaks the controller most.
//!
//! **Box.** Every varied parameter is one dimension of the unit box
//! `[0, 1]^d`: a uniform range maps linearly, a log-uniform range
//! logarithmically, a truncated normal linearly onto its `[min, max]`, and a
//! `values` list is a discrete choice (the sorted values, each an equal
//! share of `[0, 1]`).
//!
//! **Objective** ([`margin`], in `study::tolerance`): for each bound of the
//! study's `[tolerance]`, `(|metric| − bound) / bound`; a zero bound says −1
//! while it holds (so the other bounds decide) and its value when broken;
//! the largest of them. Positive means the run fails; negative values inside the
//! tolerance still tell the optimizer which way is worse. A diverged run or
//! a missing metric counts as [`MISSING_MARGIN`]. Each candidate is
//! simulated on the same [`noise_seeds`] (derived from the study seed) and
//! the worst stream counts, so a search is deterministic and every point it
//! evaluates can be re-run exactly with `forcesweep simulate`.
//!
//! **Methods.** [`Method::Cmaes`] (IPOP-CMA-ES, [`cmaes`]) and
//! [`Method::Random`] (uniform sampling, the baseline), on the same budget
//! of evaluations; each CMA-ES generation is one batch of runs through
//! [`crate::study::simulate_jobs`] (SIMD lanes, rayon), and the random
//! baseline is evaluated in batches of [`RANDOM_BATCH`]. Results are the
//! same for any thread count.

pub mod cmaes;
pub mod estimate;
pub mod objective;
pub mod subset;
pub mod tune;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

pub use cmaes::Evaluated;
pub use objective::{Objective, ObjectiveError};

use crate::control::Gains;
use crate::model::{PARAMS, ParamKind, Scenario};
use crate::output::search::SearchRecord;
use crate::study::sampling::{point_seed, splitmix64, stream};
pub use crate::study::tolerance::{MISSING_MARGIN, margin, margins, violated};
use crate::study::{Dist, Job, Study, StudyError, simulate_jobs};

/// Points per batch of the random baseline.
pub const RANDOM_BATCH: usize = 64;
pub use crate::study::config::MIN_BUDGET_PER_DIM;
/// Mixed into the study seed for the search's own seeds, so they are
/// distinct from the study's sample-point seeds.
const SEARCH_TAG: u64 = 0x5EA2_C4ED_0000_0001;

/// A search method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// CMA-ES with IPOP restarts.
    Cmaes,
    /// Uniform random sampling of the box.
    Random,
}

impl Method {
    /// Both methods, in report order.
    pub const ALL: [Method; 2] = [Method::Cmaes, Method::Random];

    /// The name in tables and JSON (`cmaes`, `random`).
    pub fn name(self) -> &'static str {
        match self {
            Method::Cmaes => "cmaes",
            Method::Random => "random",
        }
    }

    /// Maximizes `f` over `[0, 1]^d` with exactly `budget` evaluations,
    /// drawing every random number from `rng`. `f` gets one batch at a time
    /// and returns a value per point, or an error, which ends the search.
    pub fn maximize(
        self,
        d: usize,
        budget: usize,
        rng: &mut ChaCha8Rng,
        f: &mut dyn Objective<Point = Vec<f64>>,
    ) -> Result<Vec<Evaluated>, ObjectiveError> {
        match self {
            Method::Cmaes => cmaes::maximize(d, budget, rng, f),
            Method::Random => {
                let mut out = Vec::with_capacity(budget);
                while out.len() < budget {
                    let n = RANDOM_BATCH.min(budget - out.len());
                    let xs: Vec<Vec<f64>> = (0..n).map(|_| (0..d).map(|_| rng.random::<f64>()).collect()).collect();
                    let vs = f.evaluate(&xs)?;
                    out.extend(xs.into_iter().zip(vs).map(|(u, value)| Evaluated { u, value }));
                }
                Ok(out)
            }
        }
    }
}

/// One dimension of the search box.
#[derive(Clone, Debug, PartialEq)]
pub struct Dimension {
    /// The scenario parameter.
    pub name: String,
    /// How `[0, 1]` maps onto it.
    pub map: DimMap,
}

/// How a unit coordinate becomes a parameter value.
#[derive(Clone, Debug, PartialEq)]
pub enum DimMap {
    /// `a + u (b − a)`.
    Linear(f64, f64),
    /// `a (b / a)^u`.
    Log(f64, f64),
    /// The `⌊u n⌋`-th of `n` sorted values.
    Choice(Vec<f64>),
}

impl Dimension {
    /// The parameter value at unit coordinate `u ∈ [0, 1]`.
    pub fn value(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        match &self.map {
            // Clamped: a + 1 · (b − a) can round past b.
            DimMap::Linear(a, b) => (a + u * (b - a)).clamp(a.min(*b), a.max(*b)),
            DimMap::Log(a, b) => (a.ln() + u * (b.ln() - a.ln())).exp().clamp(*a, *b),
            DimMap::Choice(v) => v[((u * v.len() as f64) as usize).min(v.len() - 1)],
        }
    }
}

/// The box of a study's varied parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchBox {
    /// One dimension per varied parameter, in the study's order.
    pub dims: Vec<Dimension>,
}

impl SearchBox {
    /// The box of `study`'s varied parameters; refuses (naming the file and
    /// key) a study without `[tolerance]` bounds, without varied parameters,
    /// or with an unbounded distribution.
    pub fn of(study: &Study) -> Result<SearchBox, StudyError> {
        let err = |key: &str, reason: String| StudyError { file: study.source.clone(), key: key.into(), reason };
        if !study.tolerance.has_criteria() {
            return Err(err(
                "tolerance",
                "a search maximizes the violation of the [tolerance] bounds and requirements; the study has none"
                    .into(),
            ));
        }
        if study.vary.is_empty() {
            return Err(err(
                "vary",
                "a search needs at least one [vary.<param>] to search over; the study has none".into(),
            ));
        }
        let mut dims = Vec::new();
        for (name, dist) in &study.vary {
            let key = format!("vary.{name}");
            let map = match dist {
                Dist::Uniform([a, b]) => DimMap::Linear(*a, *b),
                Dist::LogUniform([a, b]) => DimMap::Log(*a, *b),
                Dist::Normal { min: Some(a), max: Some(b), .. } => DimMap::Linear(*a, *b),
                Dist::Normal { .. } => {
                    return Err(err(
                        &key,
                        "an unbounded normal has no box to search; give it both `min` and `max`".into(),
                    ));
                }
                Dist::Values(v) => {
                    let mut v = v.clone();
                    v.sort_by(f64::total_cmp);
                    v.dedup();
                    DimMap::Choice(v)
                }
            };
            dims.push(Dimension { name: name.clone(), map });
        }
        Ok(SearchBox { dims })
    }

    /// The number of dimensions.
    pub fn len(&self) -> usize {
        self.dims.len()
    }

    /// Whether the box has no dimension (never, for a box from [`SearchBox::of`]).
    pub fn is_empty(&self) -> bool {
        self.dims.is_empty()
    }

    /// `base` with every varied parameter set from the unit point `u`.
    pub fn scenario(&self, base: &Scenario, u: &[f64]) -> Scenario {
        let mut s = base.clone();
        for (d, x) in self.dims.iter().zip(u) {
            s.set(&d.name, d.value(*x));
        }
        s
    }

    /// The parameter names.
    pub fn names(&self) -> Vec<String> {
        self.dims.iter().map(|d| d.name.clone()).collect()
    }
}

/// Checks a search budget: at least [`MIN_BUDGET_PER_DIM`] evaluations per
/// dimension. `key` names where it came from (`--budget` or `search.budget`).
pub fn check_budget(study: &Study, sbox: &SearchBox, budget: u64, key: &str) -> Result<(), StudyError> {
    let least = MIN_BUDGET_PER_DIM * sbox.len() as u64;
    let most = crate::study::config::MAX_SEARCH_BUDGET;
    if budget > most {
        return Err(StudyError {
            file: study.source.clone(),
            key: key.into(),
            reason: format!("{budget} evaluations is more than {most} per method and gain set"),
        });
    }
    if budget < least {
        return Err(StudyError {
            file: study.source.clone(),
            key: key.into(),
            reason: format!(
                "a budget of {budget} evaluations is under {MIN_BUDGET_PER_DIM} × the {} searched dimensions; give at least {least}",
                sbox.len()
            ),
        });
    }
    Ok(())
}

/// The noise seeds every candidate of `study`'s search is simulated on.
pub fn noise_seeds(study: &Study) -> Vec<u64> {
    (0..study.search.noise_seeds).map(|j| point_seed(study.seed ^ SEARCH_TAG, j)).collect()
}

/// The RNG of `method`'s own draws (the same for every gain set, so the
/// random baseline tries the same points on each).
pub fn method_rng(study: &Study, method: Method) -> ChaCha8Rng {
    stream(splitmix64(study.seed ^ SEARCH_TAG), 16 + method as u64)
}

/// The worst-case objective of one gain set over a study's box: each point
/// simulated on every noise seed, the worst margin counts; every evaluation
/// is kept as a table row.
pub struct WorstCase<'a> {
    study: &'a Study,
    sbox: &'a SearchBox,
    gains: &'a Gains,
    method: Method,
    seeds: Vec<u64>,
    threads: usize,
    /// Every evaluation so far, in order.
    pub records: Vec<SearchRecord>,
}

impl<'a> WorstCase<'a> {
    /// The objective of gain set `gain` of `study` over `sbox`, recorded as `method`'s.
    pub fn new(study: &'a Study, sbox: &'a SearchBox, gain: usize, method: Method, threads: usize) -> Self {
        WorstCase {
            study,
            sbox,
            gains: &study.gains[gain],
            method,
            seeds: noise_seeds(study),
            threads,
            records: Vec::new(),
        }
    }
}

impl Objective for WorstCase<'_> {
    type Point = Vec<f64>;

    fn dims(&self) -> usize {
        self.sbox.len()
    }

    fn evaluate(&mut self, us: &[Vec<f64>]) -> Result<Vec<f64>, ObjectiveError> {
        let (study, seeds) = (self.study, &self.seeds);
        let scenarios: Vec<Scenario> = us.iter().map(|u| self.sbox.scenario(&study.scenario, u)).collect();
        let gains = self.gains;
        let jobs: Vec<Job> = scenarios
            .iter()
            .flat_map(|s| seeds.iter().map(move |&seed| Job { scenario: s.clone(), gains, seed }))
            .collect();
        let outcomes = simulate_jobs(&jobs, self.threads, &study.tolerance.requirements)?;
        let mut values = Vec::with_capacity(us.len());
        for (c, s) in scenarios.iter().enumerate() {
            let mut worst = (f64::NEG_INFINITY, 0usize);
            for k in 0..seeds.len() {
                let m = margin(&study.tolerance, &outcomes[c * seeds.len() + k]);
                if m > worst.0 {
                    worst = (m, k);
                }
            }
            let (objective, k) = worst;
            self.records.push(SearchRecord {
                gain_set: gains.name.clone(),
                method: self.method.name().to_string(),
                evaluation: self.records.len() as u64,
                params: self.sbox.dims.iter().map(|d| s.get(&d.name).expect("a scenario parameter")).collect(),
                objective,
                seed: seeds[k],
                outcome: outcomes[c * seeds.len() + k].clone(),
            });
            values.push(objective);
        }
        Ok(values)
    }
}

/// Searches gain set `gain` of `study` over `sbox` with `method` for
/// `budget` evaluations on `threads` threads (0: all cores); returns every
/// evaluation as a table row, in order.
pub fn search_gain(
    study: &Study,
    sbox: &SearchBox,
    gain: usize,
    method: Method,
    budget: usize,
    threads: usize,
) -> Result<Vec<SearchRecord>, ObjectiveError> {
    let mut obj = WorstCase::new(study, sbox, gain, method, threads);
    let mut rng = method_rng(study, method);
    method.maximize(sbox.len(), budget, &mut rng, &mut obj)?;
    Ok(obj.records)
}

/// The worst evaluation of one method on one gain set.
#[derive(Clone, Debug, PartialEq)]
pub struct Worst {
    /// The evaluation.
    pub record: SearchRecord,
    /// Evaluations until it was first reached (its index + 1).
    pub evaluations: u64,
    /// Evaluations until the first failing point (objective > 0), if any.
    pub first_failure: Option<u64>,
    /// Evaluations made.
    pub budget: u64,
}

/// The worst of `records` (the first of equals), with how many evaluations
/// it took; `None` for no records.
pub fn worst_of(records: &[SearchRecord]) -> Option<Worst> {
    let first = records.first()?;
    let best = records.iter().fold(first, |b, r| if r.objective > b.objective { r } else { b });
    Some(Worst {
        record: best.clone(),
        evaluations: best.evaluation + 1,
        first_failure: records.iter().find(|r| r.objective > 0.0).map(|r| r.evaluation + 1),
        budget: records.len() as u64,
    })
}

/// The `forcesweep simulate` command line that repeats `record` of `study`
/// (gain set `gains`): a flag for every scenario parameter that differs from
/// the defaults (the study's fixed ones and the point's), the five gains and
/// `--seed`. Values print in shortest round-trip form, so the command gives
/// the record's metrics bit for bit.
pub fn simulate_command(study: &Study, sbox: &SearchBox, gains: &Gains, record: &SearchRecord) -> String {
    let mut s = study.scenario.clone();
    for (d, v) in sbox.dims.iter().zip(&record.params) {
        s.set(&d.name, *v);
    }
    let mut args = simulate_args(&s, gains, record.seed);
    for r in study.tolerance.requirements.list() {
        args.push("--requirement".into());
        args.push(r.text.clone());
    }
    crate::output::shell_line(&args)
}

/// A number for a command line: its shortest round-trip form, with an
/// exponent when the plain form runs long (`1e-300`, not 300 zeros).
pub fn arg_number(v: f64) -> String {
    let plain = format!("{v}");
    if plain.len() > 24 { format!("{v:e}") } else { plain }
}

/// The arguments (after the program name) of `forcesweep simulate` for
/// scenario `s`, `gains` and noise seed `seed`.
pub fn simulate_args(s: &Scenario, gains: &Gains, seed: u64) -> Vec<String> {
    let default = Scenario::default();
    let mut args = vec!["forcesweep".to_string(), "simulate".to_string()];
    for p in PARAMS {
        let flag = format!("--{}", p.name.replace('_', "-"));
        if p.kind == ParamKind::PerJoint {
            let (v, d) = (s.joints(p.name).expect("per joint"), default.joints(p.name).expect("per joint"));
            if v.map(f64::to_bits) != d.map(f64::to_bits) {
                args.push(flag);
                args.push(v.map(arg_number).join(","));
            }
        } else if s.get(p.name).map(f64::to_bits) != default.get(p.name).map(f64::to_bits) {
            args.push(flag);
            args.push(arg_number(s.get(p.name).expect("a scenario parameter")));
        }
    }
    if gains.design() != crate::control::Design::Hybrid {
        args.push("--design".into());
        args.push(gains.design().name().into());
    }
    if let Some(law) = &gains.own_law {
        args.push("--law".into());
        args.push(law.clone());
    }
    for f in gains.fields() {
        let v = gains.get(f).expect("own field");
        let default = crate::control::gain_field(f).map(|g| g.default);
        if f.starts_with("seek_") && default.map(f64::to_bits) == Some(v.to_bits()) {
            continue;
        }
        args.push(format!("--{}", f.replace('_', "-")));
        args.push(arg_number(v));
    }
    args.push("--seed".into());
    args.push(seed.to_string());
    args
}

#[cfg(test)]
mod tests {
    use super::*;

    use rand::SeedableRng;

    fn best_of(evals: &[Evaluated]) -> &Evaluated {
        evals.iter().fold(&evals[0], |b, e| if e.value > b.value { e } else { b })
    }

    fn run(method: Method, d: usize, budget: usize, seed: u64, f: impl Fn(&[f64]) -> f64) -> Vec<Evaluated> {
        let batch = |xs: &[Vec<f64>]| xs.iter().map(|x| f(x)).collect::<Vec<f64>>();
        method
            .maximize(d, budget, &mut ChaCha8Rng::seed_from_u64(seed), &mut objective::Batch { dims: d, f: batch })
            .unwrap()
    }

    #[test]
    fn cmaes_finds_a_corner_maximum_within_one_percent_of_the_box() {
        let corner = [1.0, 0.0, 1.0];
        for seed in 0..5 {
            let evals = run(Method::Cmaes, 3, 300, seed, |x| {
                // Rising toward the corner along every axis, with a ridge in between.
                x.iter().zip(corner).map(|(v, c)| -(v - c).powi(2) - 0.2 * (v - c).abs()).sum::<f64>()
                    + 0.05 * (6.0 * x[0]).sin() * (x[1] - corner[1])
            });
            let b = best_of(&evals);
            assert!(b.u.iter().zip(corner).all(|(v, c)| (v - c).abs() <= 0.01), "seed {seed}: {:?}", b.u);
        }
    }

    #[test]
    fn cmaes_finds_an_interior_maximum_within_one_percent_of_the_box() {
        let peak = [0.3, 0.72, 0.55, 0.1];
        for seed in 0..5 {
            let evals = run(Method::Cmaes, 4, 400, seed, |x| {
                // A tilted, coupled quadratic: its maximum is `peak`.
                let e: Vec<f64> = x.iter().zip(peak).map(|(v, c)| v - c).collect();
                -(e[0] * e[0] + 4.0 * e[1] * e[1] + 0.5 * e[2] * e[2] + 2.0 * e[3] * e[3] + 1.5 * e[0] * e[1])
            });
            let b = best_of(&evals);
            assert!(b.u.iter().zip(peak).all(|(v, c)| (v - c).abs() <= 0.01), "seed {seed}: {:?}", b.u);
        }
    }

    /// A failure region covering 1 % of the 4-dimensional box: the cube of
    /// side 0.01^(1/4) around `c`; outside it the objective is the negative
    /// distance in units of the half-side (as a margin inside tolerance).
    fn narrow(c: [f64; 4]) -> impl Fn(&[f64]) -> f64 {
        let h = 0.01f64.powf(0.25) / 2.0;
        move |x: &[f64]| 1.0 - x.iter().zip(c).map(|(v, c)| (v - c).abs() / h).fold(0.0, f64::max)
    }

    #[test]
    fn a_narrow_failure_region_is_found_by_cmaes_in_most_seeds() {
        let (seeds, budget) = (50u64, 120usize);
        let h = 0.01f64.powf(0.25) / 2.0;
        let mut found = [0u32; 2];
        for seed in 0..seeds {
            let mut place = ChaCha8Rng::seed_from_u64(1000 + seed);
            let c: [f64; 4] = std::array::from_fn(|_| h + (1.0 - 2.0 * h) * place.random::<f64>());
            for (i, m) in Method::ALL.into_iter().enumerate() {
                let evals = run(m, 4, budget, seed, narrow(c));
                assert_eq!(evals.len(), budget);
                if best_of(&evals).value > 0.0 {
                    found[i] += 1;
                }
            }
        }
        eprintln!(
            "narrow region (1 % of [0,1]^4), {budget} evaluations, {seeds} seeds: CMA-ES found it {} times, random {}",
            found[0], found[1]
        );
        assert!(found[0] as f64 >= 0.8 * seeds as f64, "CMA-ES found it in {} of {seeds} seeds", found[0]);
        // Random sampling finds it with probability 1 − 0.99^120 ≈ 0.70 per seed.
        assert!(found[1] > 0 && found[1] < seeds as u32, "random found it in {} of {seeds} seeds", found[1]);
    }

    #[test]
    fn command_line_numbers_round_trip_and_stay_short() {
        for v in [50.0, 0.5, 1e-300, 1.2345678901234567e-300, 6.02e23, 117.0e100, -3.5e-20, 56769.7894] {
            let s = arg_number(v);
            assert!(s.len() <= 24, "{v}: {s}");
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{s}");
        }
        assert_eq!(arg_number(50.0), "50");
        assert_eq!(arg_number(1e-300), "1e-300");
    }

    #[test]
    fn dimensions_map_the_unit_interval_onto_their_ranges() {
        let lin = Dimension { name: "a".into(), map: DimMap::Linear(2.0, 4.0) };
        assert_eq!((lin.value(0.0), lin.value(0.5), lin.value(1.0)), (2.0, 3.0, 4.0));
        let log = Dimension { name: "b".into(), map: DimMap::Log(1.0, 100.0) };
        assert!((log.value(0.5) - 10.0).abs() < 1e-12);
        assert_eq!(log.value(1.0), 100.0);
        // a + 1 · (b − a) rounds to 3.0 past b here: clamped onto the range.
        let b = 2.9999999999999996;
        let edge = Dimension { name: "s".into(), map: DimMap::Linear(0.7, b) };
        assert!(0.7 + (b - 0.7) > b);
        assert_eq!(edge.value(1.0), b);
        let choice = Dimension { name: "c".into(), map: DimMap::Choice(vec![1.0, 2.0, 3.0]) };
        assert_eq!([0.0, 0.34, 0.99, 1.0].map(|u| choice.value(u)), [1.0, 2.0, 3.0, 3.0]);
    }
}
