//! `forcesweep estimate`: how rare a failure is, by subset simulation in
//! the standard-normal image of the study's distributions (REQUIREMENTS.md
//! section 2; the estimator is [`crate::search::subset`], the study's side
//! [`crate::search::estimate`]).
//!
//! The folder `results/<name>-estimate/` holds `study.toml`,
//! `estimate.parquet` (every evaluated sample), `estimate.json` (the
//! estimate per gain set) and its manifest, written last. Each batch's
//! margins are kept in `estimate-cache/` as it finishes, so a killed
//! estimate resumes from them and gives the same bytes.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

use anyhow::Result;
use serde_json::{Value, json};

use super::{Printer, input_err, load_study, refusal};
use crate::analysis::sig3;
use crate::output::estimate::{ESTIMATE_CACHE, ESTIMATE_SUMMARY, ESTIMATE_TABLE, EstimateRow, estimate_frame};
use crate::output::kind::FolderKind;
use crate::output::manifest::Manifest;
use crate::output::results;
use crate::output::write_parquet_file;
use crate::search::estimate::{
    EstimateSpace, GainEstimate, StudyLimitState, combine, most_probable_failure, settings, stratum_seed,
};
use crate::search::objective::{Objective, ObjectiveError};
use crate::search::subset::{self, Sample, Stop, SubsetSettings};
use crate::study::Study;

/// Options of `estimate`.
#[derive(Clone, Debug, Default)]
pub struct EstimateOptions {
    /// Only this gain set (default: every one).
    pub gain_set: Option<String>,
    /// The coefficient of variation to stop at (default: the study's `[estimate] target_cov`).
    pub target_cov: Option<f64>,
    /// Most runs per gain set (default: the study's `[estimate] budget`).
    pub budget: Option<u64>,
    /// Output folder, threads, report, progress and --force.
    pub folder: super::FolderOptions,
}

/// What `estimate` produced.
pub struct EstimateSummary {
    /// The folder.
    pub dir: PathBuf,
    /// The text for the terminal.
    pub text: String,
    /// `estimate.json`.
    pub json: Value,
    /// Per gain set, what `--json` prints.
    pub per_gain: Vec<Value>,
    /// Per gain set, the estimate.
    pub estimates: Vec<GainEstimate>,
}

/// What the estimate of a study will do, checked before any run.
pub struct EstimatePlan {
    /// The space.
    pub space: EstimateSpace,
    /// The estimator's settings per stratum.
    pub settings: SubsetSettings,
    /// The gain sets estimated (indices into the study's).
    pub gains: Vec<usize>,
}

/// Checks the study and options of an estimate, before anything runs.
pub fn estimate_plan(study: &Study, opts: &EstimateOptions) -> Result<EstimatePlan> {
    let space = EstimateSpace::of(study).map_err(|e| input_err(e.to_string()))?;
    let gains: Vec<usize> = match &opts.gain_set {
        None => (0..study.gains.len()).collect(),
        Some(name) => match study.gains.iter().position(|g| &g.name == name) {
            Some(i) => vec![i],
            None => {
                let names: Vec<&str> = study.gains.iter().map(|g| g.name.as_str()).collect();
                return Err(input_err(format!(
                    "{}: --gain-set {name}: no such gain set (the study has {})",
                    study.source,
                    names.join(", ")
                )));
            }
        },
    };
    if let Some(c) = opts.target_cov
        && !(c > 0.0 && c.is_finite())
    {
        return Err(input_err(format!("--target-cov {c}: must be a positive number (0.3 is the usual choice)")));
    }
    let s = settings(study, space.strata.len(), opts.budget, opts.target_cov);
    let total = opts.budget.unwrap_or(study.estimate.budget);
    let least = s.two_levels() * space.strata.len() as u64;
    if total < least {
        let key = if opts.budget.is_some() { "--budget" } else { "estimate.budget" };
        return Err(input_err(format!(
            "{}: {key} {total}: cannot hold two levels of {} samples{}; give at least {least} runs",
            study.source,
            s.per_level,
            if space.strata.len() > 1 {
                format!(" in each of the {} strata", space.strata.len())
            } else {
                String::new()
            }
        )));
    }
    Ok(EstimatePlan { space, settings: s, gains })
}

/// One cached batch: the study, the gain set, and per sample its seed, the
/// bits of its standard normals and of its margin.
#[derive(serde::Serialize, serde::Deserialize)]
struct CachedBatch {
    study_hash: String,
    gain_set: String,
    samples: Vec<(u64, Vec<u64>, u64)>,
}

/// Whether `e` is one of the cache's batch files: the only files an
/// estimate reads or removes there.
fn is_batch(e: &std::fs::DirEntry) -> bool {
    let name = e.file_name().to_string_lossy().into_owned();
    name.starts_with("batch-") && name.ends_with(".json") && e.file_type().is_ok_and(|t| t.is_file())
}

/// Per gain set, margins by (noise seed, bits of the standard normals).
type Cache = HashMap<String, HashMap<(u64, Vec<u64>), f64>>;

/// The cache in `dir`, read once: the margins of `hash`'s batches, and
/// whether a batch of another study is there.
fn load_cache(dir: &Path, hash: &str) -> (Cache, bool) {
    let mut out: Cache = HashMap::new();
    let mut another = false;
    for b in crate::output::sealed::read_dir::<CachedBatch>(dir, is_batch) {
        if b.study_hash != hash {
            another = true;
            continue;
        }
        let of = out.entry(b.gain_set).or_default();
        for (seed, u, m) in b.samples {
            of.insert((seed, u), f64::from_bits(m));
        }
    }
    (out, another)
}

/// The limit state with the cache in front: known samples are not run
/// again, each batch's new margins are written before they are used.
struct Cached<'a> {
    inner: StudyLimitState<'a>,
    known: Option<&'a HashMap<(u64, Vec<u64>), f64>>,
    dir: &'a Path,
    hash: &'a str,
    runs: u64,
    /// What the progress line says before its level and runs.
    label: String,
    printer: &'a mut Printer,
}

impl Objective for Cached<'_> {
    type Point = Sample;

    fn dims(&self) -> usize {
        self.inner.dims()
    }

    fn evaluate(&mut self, batch: &[Sample]) -> Result<Vec<f64>, ObjectiveError> {
        let name = &self.inner.gains.name;
        let bits = |x: &Sample| x.u.iter().map(|v| v.to_bits()).collect::<Vec<u64>>();
        let mut out: Vec<Option<f64>> =
            batch.iter().map(|x| self.known.and_then(|k| k.get(&(x.seed, bits(x))).copied())).collect();
        let todo: Vec<usize> = (0..batch.len()).filter(|&i| out[i].is_none()).collect();
        if !todo.is_empty() {
            let misses: Vec<Sample> = todo.iter().map(|&i| batch[i].clone()).collect();
            let margins = self.inner.evaluate(&misses)?;
            let record = CachedBatch {
                study_hash: self.hash.to_string(),
                gain_set: name.clone(),
                samples: misses.iter().zip(&margins).map(|(x, m)| (x.seed, bits(x), m.to_bits())).collect(),
            };
            let text = crate::output::sealed::seal(&record).map_err(ObjectiveError::record)?;
            // Named by where the batch sits (one batch per level 0 and per chain
            // step): a kept noise seed may repeat, so a seed would not name it.
            let k = misses[0].key;
            let file = self.dir.join(format!(
                "batch-{}-{}-{}-{}-{}.json",
                crate::study::config::file_stem(name),
                self.inner.stratum,
                k.repetition,
                k.level,
                k.step
            ));
            results::write_atomic(&file, text.as_bytes()).map_err(ObjectiveError::record)?;
            for (&i, m) in todo.iter().zip(margins) {
                out[i] = Some(m);
            }
        }
        self.runs += batch.len() as u64;
        let k = batch.first().map_or(0, |x| x.key.level);
        self.printer.redraw(|| format!("{}: level {k}, {} runs   ", self.label, self.runs));
        Ok(out.into_iter().map(|m| m.expect("every sample scored")).collect())
    }
}

/// A probability for a sentence.
fn prob(p: f64) -> String {
    if p == 0.0 {
        "0".into()
    } else if p >= 1e-3 {
        sig3(p)
    } else {
        format!("{p:.2e}")
    }
}

/// Plain Monte Carlo runs for coefficient of variation `cov` at `p`.
fn monte_carlo_runs(p: f64, cov: f64) -> f64 {
    (1.0 - p) / (p * cov * cov)
}

fn level_json(stratum: usize, l: &subset::Level) -> Value {
    json!({
        "stratum": stratum,
        "repetition": l.repetition,
        "level": l.level,
        "condition": l.condition,
        "threshold": l.threshold,
        "probability": l.probability,
        "acceptance": l.acceptance,
        "spread": l.spread,
        "gamma": l.gamma,
        "cov": if l.cov.is_finite() { json!(l.cov) } else { Value::Null },
        "runs": l.runs,
    })
}

/// The most probable failure of a gain set's estimate: its stratum, its
/// sample's index there and the `simulate` line that repeats it.
type Failing = Option<(usize, usize, String)>;

/// The most probable failure of `e` with its command, found once for the
/// JSON and the text.
fn failing(study: &Study, plan: &EstimatePlan, e: &GainEstimate) -> Failing {
    let gains = study.gains.iter().find(|g| g.name == e.gain_set).expect("an estimated gain set");
    most_probable_failure(&plan.space, e)
        .map(|(s, i)| (s, i, simulate_line(study, &plan.space, gains, s, &e.strata[s].samples[i].sample)))
}

/// The JSON of one gain set's estimate.
fn gain_json(plan: &EstimatePlan, e: &GainEstimate, failure: &Failing) -> Value {
    let space = &plan.space;
    let levels: Vec<Value> =
        e.strata.iter().enumerate().flat_map(|(s, x)| x.levels.iter().map(move |l| level_json(s, l))).collect();
    let strata: Vec<Value> = space
        .strata
        .iter()
        .zip(&e.strata)
        .map(|(s, x)| {
            json!({
                "values": s.values.iter().map(|(n, v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
                "weight": s.weight,
                "p_f": x.p_f,
                "cov": x.cov,
                "interval": [x.interval.0, x.interval.1],
                "bound": x.bound,
                "monte_carlo": x.monte_carlo,
                "stop": x.stop.name(),
                "runs": x.runs,
                "repetitions": x.repetitions,
            })
        })
        .collect();
    let mpf = failure.as_ref().map(|(s, i, command)| {
        let (s, x) = (*s, &e.strata[*s].samples[*i]);
        let names = space.columns();
        let values = space.values(s, &x.sample.u);
        json!({
            "parameters": names.iter().cloned().zip(values.iter().map(|v| json!(v))).collect::<serde_json::Map<_, _>>(),
            "u": x.sample.u,
            "margin": x.margin,
            "seed": x.sample.seed,
            "stratum": s,
            "command": command,
        })
    });
    json!({
        "gain_set": e.gain_set,
        "p_f": e.p_f,
        "cov": e.cov,
        "interval": [e.interval.0, e.interval.1],
        "bound": e.bound,
        "confidence": 0.95,
        "runs": e.runs,
        "monte_carlo": e.monte_carlo,
        "stop": e.stop.name(),
        "monte_carlo_runs_for_same_cov": e.cov.filter(|_| e.p_f > 0.0 && !e.monte_carlo).map(|c| monte_carlo_runs(e.p_f, c)),
        "levels": levels,
        "strata": strata,
        "most_probable_failure": mpf,
    })
}

/// The `forcesweep simulate` line that repeats sample `x` of stratum `s`.
pub fn simulate_line(
    study: &Study,
    space: &EstimateSpace,
    gains: &crate::control::Gains,
    s: usize,
    x: &Sample,
) -> String {
    let sc = space.scenario(&study.scenario, s, &x.u);
    let mut args = crate::search::simulate_args(&sc, gains, x.seed);
    for r in study.tolerance.requirements.list() {
        args.push("--requirement".into());
        args.push(r.text.clone());
    }
    crate::output::shell_line(&args)
}

/// The terminal's lines of one gain set.
fn gain_text(plan: &EstimatePlan, e: &GainEstimate, failure: &Failing, out: &mut String) {
    let _ = writeln!(out, "gain set {}:", e.gain_set);
    let (lo, hi) = e.interval;
    match (e.cov, e.bound) {
        (None, Some(b)) => {
            let levels = e.strata.iter().map(|x| x.levels.len()).max().unwrap_or(0);
            let _ = writeln!(out, "  p_f < {} at 95 % (no run failed: {} levels, {} runs)", prob(b), levels, e.runs);
        }
        (Some(c), _) => {
            let how = if e.monte_carlo {
                " by plain Monte Carlo at level 0 (failures are common enough)".to_string()
            } else {
                format!("; plain Monte Carlo would need about {:.2e} runs for the same CoV", monte_carlo_runs(e.p_f, c))
            };
            let _ = writeln!(
                out,
                "  p_f = {} (CoV {:.2}, 95 % interval {} … {}) in {} runs{how}",
                prob(e.p_f),
                c,
                prob(lo),
                prob(hi),
                e.runs,
            );
            if let Some(b) = e.bound {
                let _ = writeln!(out, "  (strata where no run failed add at most {} at 95 %)", prob(b));
            }
        }
        (None, None) => {}
    }
    for (s, x) in e.strata.iter().enumerate() {
        let label = plan.space.strata[s].label();
        let mut parts = Vec::new();
        for l in x.levels.iter().filter(|l| l.repetition == 0) {
            let what = match l.condition {
                None => "level 0".to_string(),
                Some(c) => format!(
                    "level {} (margin ≥ {}, acceptance {:.2}, γ {:.1})",
                    l.level,
                    sig3(c),
                    l.acceptance.unwrap_or(0.0),
                    l.gamma
                ),
            };
            parts.push(format!("{what}: P {:.3}", l.probability));
        }
        let _ = writeln!(out, "  stratum {label}: {}", parts.join("; "));
        if x.repetitions > 1 {
            let _ = writeln!(out, "    {} repetitions averaged", x.repetitions);
        }
    }
    let why = match e.stop {
        Stop::TargetCov => format!("stopped: CoV at or under the target {}", plan.settings.target_cov),
        Stop::Budget => "stopped: the budget could not hold another level or repetition".to_string(),
        Stop::MaxLevels => format!("stopped: {} levels without reaching the failure region", plan.settings.max_levels),
    };
    let _ = writeln!(out, "  {why}");
    if let Some((s, i, command)) = failure {
        let (s, x) = (*s, &e.strata[*s].samples[*i]);
        let vals: Vec<String> = plan
            .space
            .columns()
            .iter()
            .zip(plan.space.values(s, &x.sample.u))
            .map(|(n, v)| format!("{n} = {}", sig3(v)))
            .collect();
        let _ = writeln!(out, "  most probable failure (margin {:+.4}): {}\n    {command}", x.margin, vals.join(", "));
    }
}

/// `forcesweep estimate`: see the module docs.
pub fn estimate(study_path: &Path, opts: &EstimateOptions) -> Result<EstimateSummary> {
    let study = load_study(study_path)?;
    let plan = estimate_plan(&study, opts)?;
    let threads = super::run::threads_used(opts.folder.threads)?;
    let dir = opts.folder.out_dir(&study, FolderKind::Estimate);
    let rdir = opts.folder.report(&study, FolderKind::Estimate);
    super::check_targets(&dir, rdir.as_deref())?;
    let mut tx = super::begin(&dir, FolderKind::Estimate, &study, opts.folder.force)?;
    let cache_dir = tx.cache(ESTIMATE_CACHE).map_err(refusal)?;
    let hash = study.hash();
    let (known, another) = load_cache(&cache_dir, &hash);
    if !opts.folder.force && another {
        return Err(input_err(format!(
            "{}: holds the unfinished estimate of another study (its {ESTIMATE_CACHE}/); pass --force to discard it",
            dir.display()
        )));
    }
    let resumed: usize = known.values().map(HashMap::len).sum();
    let mut printer = opts.folder.printer();
    if resumed > 0 {
        printer.line(format!("resuming: {resumed} samples already run"));
    }
    let started = SystemTime::now();
    let clock = Instant::now();
    let mut estimates = Vec::new();
    for &gi in &plan.gains {
        let g = &study.gains[gi];
        let t = Instant::now();
        let mut strata = Vec::new();
        for s in 0..plan.space.strata.len() {
            let label = plan.space.strata[s].label();
            let mut obj = Cached {
                inner: StudyLimitState { study: &study, space: &plan.space, gains: g, stratum: s, threads },
                known: known.get(&g.name),
                dir: &cache_dir,
                hash: &hash,
                runs: 0,
                label: format!("{}: gain set {}, stratum {label}", study.name, g.name),
                printer: &mut printer,
            };
            let e = subset::estimate(&mut obj, &plan.settings, stratum_seed(&study, s))
                .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
            strata.push(e);
        }
        let e = combine(&g.name, &plan.space, strata);
        printer.line(format!(
            "{}: gain set {}: {} runs in {:.1} s",
            study.name,
            g.name,
            e.runs,
            t.elapsed().as_secs_f64()
        ));
        estimates.push(e);
    }
    let elapsed = clock.elapsed().as_secs_f64();
    let mut text = String::new();
    let mut per_gain = Vec::new();
    for e in &estimates {
        let failure = failing(&study, &plan, e);
        gain_text(&plan, e, &failure, &mut text);
        per_gain.push(gain_json(&plan, e, &failure));
    }
    let s = &plan.settings;
    let json = json!({
        "study": study.name,
        "method": "subset",
        "settings": {
            "level_probability": s.level_probability,
            "per_level": s.per_level,
            "max_levels": s.max_levels,
            "target_cov": s.target_cov,
            "budget": opts.budget.unwrap_or(study.estimate.budget),
        },
        "parameters": plan.space.names(),
        "strata": plan.space.strata.len(),
        "gain_sets": per_gain,
    });
    let columns = plan.space.columns();
    let mut rows = Vec::new();
    for e in &estimates {
        for (s, x) in e.strata.iter().enumerate() {
            rows.extend(x.samples.iter().map(|x| EstimateRow {
                gain_set: e.gain_set.clone(),
                stratum: s as u32,
                repetition: x.sample.key.repetition,
                level: x.sample.key.level,
                chain: x.sample.key.chain,
                step: x.sample.key.step,
                seed: x.sample.seed,
                state: x.state,
                params: plan.space.values(s, &x.sample.u),
                margin: x.margin,
            }));
        }
    }
    tx.stage_bytes(results::STUDY_FILE, study.resolved_toml().as_bytes()).map_err(refusal)?;
    let mut frame = estimate_frame(&columns, &rows)?;
    tx.stage(ESTIMATE_TABLE, |p| write_parquet_file(&mut frame, p))?;
    tx.stage_bytes(ESTIMATE_SUMMARY, (serde_json::to_string_pretty(&json)? + "\n").as_bytes()).map_err(refusal)?;
    let runs = rows.len() as u64;
    let manifest = Manifest::new(&study.name, &hash, runs)
        .timed(started, elapsed, runs)
        .threads(threads)
        .counts(rows.iter().filter(|r| r.margin <= 0.0).count() as u64, 0);
    let done = tx.commit(manifest).map_err(refusal)?;
    // The cache is spent: the tool's own batch files go, then the folder if empty.
    done.remove_cache(ESTIMATE_CACHE, is_batch);
    drop(done);
    printer.line(format!("{}: {runs} runs in {elapsed:.1} s → {}", study.name, dir.join(ESTIMATE_SUMMARY).display()));
    if let Some(r) = rdir {
        let index = crate::report::write_estimate_report(&dir, &r)?;
        printer.line(format!("report: {}", index.display()));
    }
    Ok(EstimateSummary { dir, text, json, per_gain, estimates })
}
