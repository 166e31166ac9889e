//! `forcesweep tune`: gains that pass everywhere, with a certificate on
//! points nobody tuned on.
//!
//! 1. **Train.** CMA-ES over the `[tune]` fields from the start gain set,
//!    every candidate scored on the same first `train` points of the study
//!    (common random numbers); each generation's scores are recorded in the
//!    folder's `tune-cache/` as they finish, so a killed tune resumes from
//!    them and gives the same result.
//! 2. **Validate.** The best candidate, appended to the study as `tuned`, and
//!    every gain set of the study run on `validate` fresh points (a seed
//!    derived from the study seed); start and tuned are paired point by
//!    point: pass rates with Wilson intervals, the exact McNemar test.
//! 3. **Attack.** `search` (CMA-ES and random sampling) looks for the worst
//!    point of the study's box for the tuned gains.
//!
//! The folder `results/<name>-tune/` is a complete results folder of the
//! validation study (`study.toml`, `runs.parquet`, `summary.parquet`, so
//! `compare`, `check`, `rerun` and `report` work on it) plus `tune.parquet`
//! (every candidate), `tuned.toml` (the validation study, ready to run) and
//! `tune.json` (the certificate), all vouched for by its manifest.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

use anyhow::Result;
use polars::prelude::{Column, DataFrame};
use serde_json::{Value, json};

use super::{input_err, load_study, refusal};
use crate::analysis::{Arm, CompareSettings, Comparison, sig3};
use crate::output::kind::{FolderKind, TUNE_CACHE, TUNED_STUDY as TUNED};
use crate::output::manifest::Manifest;
use crate::output::results::{self, ResultsDir, Transaction};
use crate::output::search::SearchRecord;
use crate::output::{summary_frame, write_parquet_file};
use crate::search::tune::{Candidate, TuneSpace, best, training_sample, tune, tuned_name, validation_study};
use crate::search::{Method, ObjectiveError, SearchBox, check_budget, search_gain, simulate_command, worst_of};
use crate::study::{Plan, Study};

/// The table of every candidate.
pub const TUNE_TABLE: &str = "tune.parquet";
/// The certificate, as `--json` prints it.
pub const TUNE_SUMMARY: &str = "tune.json";
/// The validation study with the tuned gain set, ready to run.
pub const TUNED_STUDY: &str = TUNED;
/// Where a tune keeps the scores of finished generations until it commits.
const CACHE_DIR: &str = TUNE_CACHE;

/// Options of `tune`.
#[derive(Clone, Debug, Default)]
pub struct TuneOptions {
    /// Candidates (default: the study's `[tune] budget`).
    pub budget: Option<u64>,
    /// Evaluations of the search on the tuned gains, per method (default 400).
    pub search_budget: Option<u64>,
    /// Output folder, threads, report, progress and --force.
    pub folder: super::FolderOptions,
    /// Progress of the validation runs.
    pub progress: super::ProgressHandle,
}

/// What `tune` produced.
pub struct TuneSummary {
    /// The folder.
    pub dir: PathBuf,
    /// The text for the terminal.
    pub text: String,
    /// The certificate (also `tune.json`).
    pub json: Value,
    /// Every candidate.
    pub candidates: Vec<Candidate>,
}

/// One generation's scores, as the cache keeps them.
#[derive(serde::Serialize, serde::Deserialize)]
struct CachedGeneration {
    study_hash: String,
    /// Per candidate: the bits of its unit point, its objective's bits, its passes.
    scores: Vec<(Vec<u64>, u64, u64)>,
}

fn cache_name(generation: u64) -> String {
    format!("generation-{generation:06}.json")
}

/// Whether `e` is one of the cache's generation files (a regular file named
/// as [`cache_name`] names them): the only files a tune reads or removes there.
fn is_generation(e: &std::fs::DirEntry) -> bool {
    let name = e.file_name().to_string_lossy().into_owned();
    name.starts_with("generation-") && name.ends_with(".json") && e.file_type().is_ok_and(|t| t.is_file())
}

/// The cache in `dir`, read once: the scores of `hash`'s generations by
/// their unit point's bits, and whether a generation of another study is
/// there. A generation file edited or cut short is not trusted: its
/// candidates run again.
fn load_cache(dir: &Path, hash: &str) -> (HashMap<Vec<u64>, (f64, u64)>, bool) {
    let mut out = HashMap::new();
    let mut another = false;
    for g in crate::output::sealed::read_dir::<CachedGeneration>(dir, is_generation) {
        if g.study_hash != hash {
            another = true;
            continue;
        }
        for (u, v, p) in g.scores {
            out.insert(u, (f64::from_bits(v), p));
        }
    }
    (out, another)
}

fn candidates_frame(space: &TuneSpace, train: u64, c: &[Candidate]) -> polars::prelude::PolarsResult<DataFrame> {
    let mut cols = vec![
        Column::new("evaluation".into(), c.iter().map(|c| c.evaluation).collect::<Vec<u64>>()),
        Column::new("generation".into(), c.iter().map(|c| c.generation).collect::<Vec<u64>>()),
    ];
    for (j, d) in space.dims.iter().enumerate() {
        cols.push(Column::new(d.name.as_str().into(), c.iter().map(|c| c.values[j]).collect::<Vec<f64>>()));
    }
    cols.push(Column::new("objective".into(), c.iter().map(|c| c.objective).collect::<Vec<f64>>()));
    cols.push(Column::new("train_passes".into(), c.iter().map(|c| c.passes).collect::<Vec<u64>>()));
    cols.push(Column::new("train_points".into(), vec![train; c.len()]));
    DataFrame::new(c.len(), cols)
}

/// A parameter value for a sentence: enough digits to tell it from its
/// neighbours, no more.
fn num(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e5 || v.abs() < 1e-3) { format!("{v:.4e}") } else { sig3(v) }
}

/// Checks the study and budgets for a tune, before anything runs.
pub fn tune_plan(study: &Study, opts: &TuneOptions) -> Result<(TuneSpace, u64, u64, SearchBox)> {
    let space = TuneSpace::of(study).ok_or_else(|| {
        input_err(format!(
            "{}: tune: the study has no [tune] table (start, [tune.gains] with a range per field to tune)",
            study.source
        ))
    })?;
    let budget = opts.budget.unwrap_or(space.settings.budget);
    let least = crate::search::MIN_BUDGET_PER_DIM * space.dims.len() as u64;
    if budget < least || budget > crate::study::config::MAX_SEARCH_BUDGET {
        return Err(input_err(format!(
            "{}: --budget {budget}: give {least} to {} candidates ({} per tuned field)",
            study.source,
            crate::study::config::MAX_SEARCH_BUDGET,
            crate::search::MIN_BUDGET_PER_DIM
        )));
    }
    let sbox = SearchBox::of(study).map_err(|e| input_err(e.to_string()))?;
    let search_budget = opts.search_budget.unwrap_or(400);
    check_budget(study, &sbox, search_budget, "--search-budget").map_err(|e| input_err(e.to_string()))?;
    Ok((space, budget, search_budget, sbox))
}

/// `forcesweep tune`: see the module docs. Its steps: claim the folder,
/// train, validate, attack, write the certificate, commit, report.
pub fn tune_study(study_path: &Path, opts: &TuneOptions) -> Result<TuneSummary> {
    let study = load_study(study_path)?;
    let (space, budget, search_budget, _) = tune_plan(&study, opts)?;
    let threads = super::run::threads_used(opts.folder.threads)?;
    let dir = opts.folder.out_dir(&study, FolderKind::Tune);
    let rdir = opts.folder.report(&study, FolderKind::Tune);
    super::check_targets(&dir, rdir.as_deref())?;
    let mut tx = claim(&dir, &study, opts.folder.force)?;
    let started = SystemTime::now();
    let clock = Instant::now();
    let trained = train(&mut tx, &study, &space, budget, threads, &opts.folder)?;
    let validated = validate(&mut tx, &study, space.settings.start, &trained.tuned, threads, opts)?;
    let attack = attack(&validated.study, &trained.tuned, search_budget, threads)?;
    let (text, json) = certificate(&study, &space, &trained, &validated, &attack);

    let v = &validated.study;
    let (passed, diverged) = stage(&mut tx, &study, &space, &trained, &validated, &json)?;
    let total = v.total_runs();
    let mut manifest = Manifest::new(&v.name, &v.hash(), total)
        .timed(started, clock.elapsed().as_secs_f64(), total)
        .threads(threads)
        .counts(passed, diverged);
    // The validation's own rate (the training and the search ran other runs).
    manifest.runs_per_s = validated.fresh as f64 / validated.secs.max(1e-9);
    let done = tx.commit(manifest).map_err(refusal)?;
    // The cache and the validation's chunks are spent: the tool's own
    // generation files go, then the folder if empty.
    done.remove_cache(CACHE_DIR, is_generation);
    drop(done);
    ResultsDir::new(&dir).remove_chunks(None);
    if let Some(r) = rdir {
        let index = crate::report::write_tune_report(&dir, &r)?;
        opts.folder.printer().line(format!("report: {}", index.display()));
    }
    Ok(TuneSummary { dir, text, json, candidates: trained.candidates })
}

/// Claims the tune's folder: a tune's (finished only with `force`), or
/// with `force` a run's; never another kind, nor the unfinished results of
/// a run without `force`.
fn claim(dir: &Path, study: &Study, force: bool) -> Result<Transaction> {
    let tx = Transaction::begin(dir, FolderKind::Tune, &format!("tune of study {}", study.name)).map_err(refusal)?;
    let rd = ResultsDir::new(dir);
    if rd.is_complete() && !force {
        return Err(input_err(format!("{}: holds a finished tune or run; pass --force to replace it", dir.display())));
    }
    if !rd.is_complete()
        && rd.study_hash().map_err(refusal)?.is_some()
        && !rd.file(TUNED_STUDY).exists()
        && !rd.file(CACHE_DIR).exists()
        && !force
    {
        return Err(input_err(format!(
            "{}: holds the unfinished results of a run; a tune needs a folder of its own (or pass --force)",
            dir.display()
        )));
    }
    tx.clear_stale(None);
    Ok(tx)
}

/// The training's outcome.
struct Trained {
    /// Training points.
    points: usize,
    /// Every candidate, the start first.
    candidates: Vec<Candidate>,
    /// The best candidate (the start when none beat it).
    winner: Candidate,
    /// The tuned gain set.
    tuned: crate::control::Gains,
    /// Seconds.
    secs: f64,
}

impl Trained {
    /// No candidate beat the start: the tuned set is the start itself.
    fn kept_start(&self) -> bool {
        self.winner.evaluation == 0
    }
}

/// Step 1: CMA-ES on the training points, each generation's scores
/// recorded in the folder's cache as they finish (a killed tune resumes
/// from them), with progress on the terminal or, in a log, a line at every
/// tenth of the budget.
fn train(
    tx: &mut Transaction,
    study: &Study,
    space: &TuneSpace,
    budget: u64,
    threads: usize,
    folder: &super::FolderOptions,
) -> Result<Trained> {
    let cache_dir = tx.cache(CACHE_DIR).map_err(refusal)?;
    // Scores are keyed by the study and each candidate's exact point, so any
    // budget reuses them (CMA-ES asks the same points in the same order).
    let tune_key = study.hash();
    let (known, another) = load_cache(&cache_dir, &tune_key);
    if !folder.force && another {
        return Err(input_err(format!(
            "{}: holds the unfinished tune of another study (its {CACHE_DIR}/); pass --force to discard it",
            tx.dir().display()
        )));
    }
    let clock = Instant::now();
    let sample = training_sample(study, space.settings.train);
    let mut printer = folder.printer();
    let resumed = known.len();
    if resumed > 0 {
        printer.line(format!("resuming: up to {} of {budget} candidates already scored", resumed.min(budget as usize)));
    }
    let mut generation = 0u64;
    let key_of = |u: &[f64]| u.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
    let mut record = |cands: &[Candidate]| -> Result<(), ObjectiveError> {
        let g = CachedGeneration {
            study_hash: tune_key.clone(),
            scores: cands.iter().map(|c| (key_of(&c.u), c.objective.to_bits(), c.passes)).collect(),
        };
        let text = crate::output::sealed::seal(&g).map_err(ObjectiveError::record)?;
        results::write_atomic(&cache_dir.join(cache_name(generation)), text.as_bytes())
            .map_err(ObjectiveError::record)?;
        generation += 1;
        let done = cands.last().map_or(0, |c| c.evaluation + 1);
        printer.progress(
            done,
            budget,
            || format!("{}: {done} of {budget} candidates", study.name),
            || format!("{}: {done} of {budget} candidates scored", study.name),
        );
        Ok(())
    };
    let lookup = |u: &[f64]| known.get(&key_of(u)).copied();
    let candidates = tune(study, space, &sample, budget as usize, threads, &lookup, &mut record)
        .map_err(|e| anyhow::anyhow!("{}: {e}", tx.dir().display()))?;
    printer.end_progress();
    let winner = best(&candidates).expect("a budget of at least 10 candidates").clone();
    let name = tuned_name(study);
    let tuned = if winner.evaluation == 0 {
        let mut g = space.start.clone();
        g.name = name;
        g
    } else {
        space.gains(&winner.u, &name)
    };
    Ok(Trained { points: sample.len(), candidates, winner, tuned, secs: clock.elapsed().as_secs_f64() })
}

/// The validation's outcome.
struct Validated {
    /// The validation study: every gain set, the tuned one appended, on fresh points.
    study: Study,
    /// Its runs table, staged (assembled from the chunks).
    runs: PathBuf,
    /// Its passes and divergences.
    counts: (u64, u64),
    /// Start against tuned, paired point by point.
    paired: Comparison,
    /// Runs this process ran (not found done in chunks).
    fresh: u64,
    /// Seconds they took.
    secs: f64,
}

/// Step 2: every gain set and the tuned one on fresh points, streamed to
/// the folder's chunks as `run` does (memory does not grow with the points;
/// a killed tune resumes its validation from them) and assembled into the
/// staged runs table; the start and the tuned set compared point by point
/// as `compare` does (Wilson intervals, the exact McNemar test).
fn validate(
    tx: &mut Transaction,
    study: &Study,
    start: usize,
    tuned: &crate::control::Gains,
    threads: usize,
    opts: &TuneOptions,
) -> Result<Validated> {
    let v = validation_study(study, tuned);
    let plan = Plan::new(&v);
    let rd = ResultsDir::new(tx.dir());
    tx.own_temps_in(&rd.chunks());
    let mut printer = opts.folder.printer();
    let ran = super::run::run_chunks(&rd, &v, &plan, 0..v.total_runs(), threads, &opts.progress, &mut printer)?;
    let (runs, counts) = super::run::stage_runs(tx, &v, &plan, &ran.records, results::RUNS_TABLE)?;
    // Only the pass column is read back: run r is point r / g of gain set r % g.
    let mut pass = Vec::with_capacity(v.total_runs() as usize);
    crate::output::for_each_value(&runs, "pass", |_, x| pass.push(x == Some(1.0)))?;
    let g = v.gains.len();
    let arm = |gi: usize| Arm {
        point: (0..v.points).collect(),
        pass: pass.iter().skip(gi).step_by(g).copied().collect(),
        metrics: vec![],
        requirements: vec![],
    };
    let conf = v.tolerance.confidence;
    let settings = CompareSettings { alpha: 1.0 - conf, confidence: conf, resamples: 0, seed: 0 };
    let paired = crate::analysis::compare::compare(&arm(start), &arm(g - 1), true, &settings)
        .map_err(|e| anyhow::anyhow!("{}: validation: {e}", study.source))?;
    Ok(Validated { study: v, runs, counts, paired, fresh: ran.runs - ran.resumed, secs: ran.elapsed })
}

/// The attack's outcome: the worst point the search found for the tuned gains.
struct Attack {
    /// The search box of the validation study.
    sbox: SearchBox,
    /// The worst evaluation.
    worst: SearchRecord,
    /// Evaluations per method.
    budget: u64,
    /// Seconds.
    secs: f64,
}

/// Step 3: `search` (both methods) on the tuned gains over the study's box.
fn attack(v: &Study, tuned: &crate::control::Gains, budget: u64, threads: usize) -> Result<Attack> {
    let clock = Instant::now();
    let sbox = SearchBox::of(v).map_err(|e| input_err(e.to_string()))?;
    let ti = v.gains.iter().position(|g| g.name == tuned.name).expect("the tuned set is in its validation study");
    let mut records = Vec::new();
    for m in Method::ALL {
        records.extend(search_gain(v, &sbox, ti, m, budget as usize, threads)?);
    }
    let worst = worst_of(&records).expect("a search budget of at least 10").record;
    Ok(Attack { sbox, worst, budget, secs: clock.elapsed().as_secs_f64() })
}

/// Step 4: the certificate: the text for the terminal and `tune.json`.
fn certificate(study: &Study, space: &TuneSpace, t: &Trained, v: &Validated, a: &Attack) -> (String, Value) {
    let (c, s) = (&v.paired, &space.settings);
    let (n, tk) = (c.candidate_runs, c.candidate_passes);
    let (better, worse) = (c.candidate_only_pass.unwrap_or(0), c.base_only_pass.unwrap_or(0));
    let ([tlo, thi], [slo, shi]) = (c.candidate_interval, c.base_interval);
    let (rate, start_rate) = (c.candidate_pass_rate, c.base_pass_rate);
    let (w, name) = (&a.worst, &t.tuned.name);
    let command = simulate_command(&v.study, &a.sbox, &t.tuned, w);
    let at: Vec<String> = a.sbox.names().iter().zip(&w.params).map(|(k, x)| format!("{k} = {}", num(*x))).collect();
    let pct = |x: f64| format!("{:.1}", 100.0 * x);
    let start_name = &study.gains[s.start].name;
    // A worst point inside tolerance while fresh points fail: the search
    // did not reach them, and the certificate says so.
    let milder = if w.objective <= 0.0 && tk < n {
        format!(", inside tolerance though {} of the fresh points fail: the search's budget did not reach them", n - tk)
    } else {
        String::new()
    };
    let cert = format!(
        "{name}: passes {tk} of {n} fresh points, pass rate ≥ {tlo:.4} ({:.0} % Wilson); {start_name}: {} [{}, {}]; \
         {better} points better, {worse} worse ({}); worst point found: margin {} at {}{milder} (reproduce: {command})",
        c.confidence * 100.0,
        sig3(start_rate),
        sig3(slo),
        sig3(shi),
        mcnemar_text(c.p_value, c.confidence),
        sig3(w.objective),
        at.join(", ")
    );
    let train_rate = t.winner.passes as f64 / t.points.max(1) as f64;
    let mut text = String::new();
    let best = if t.kept_start() {
        "no candidate beat the start (evaluation 0): the tuned set is the start".to_string()
    } else {
        format!(
            "best at evaluation {} (generation {}; evaluation 0 is the start)",
            t.winner.evaluation, t.winner.generation
        )
    };
    let _ = writeln!(
        text,
        "tune of {}: {} candidates × {} training points ({:.1} s), {best}",
        study.name,
        t.candidates.len(),
        t.points,
        t.secs
    );
    let _ = writeln!(text, "  start ({start_name}): {}", space.start.describe());
    let _ = writeln!(text, "  tuned ({name}):  {}", t.tuned.describe());
    let _ = writeln!(
        text,
        "  objective ({}) {} → {}; training passes {} of {} ({} %) against {} % fresh (overfitting shows as a gap)",
        objective_label(s.objective, s.cvar_level),
        sig3(t.candidates[0].objective),
        sig3(t.winner.objective),
        t.winner.passes,
        t.points,
        pct(train_rate),
        pct(rate)
    );
    let _ = writeln!(
        text,
        "  validation: {n} fresh points ({:.1} s): tuned {} % [{}, {}], {start_name} {} % [{}, {}]; search: {} \
         evaluations per method ({:.1} s)",
        v.secs,
        pct(rate),
        pct(tlo),
        pct(thi),
        pct(start_rate),
        pct(slo),
        pct(shi),
        a.budget,
        a.secs
    );
    let _ = writeln!(text, "{cert}");
    let kind = match s.objective {
        crate::study::tune::TuneObjective::Cvar => "cvar",
        _ => "worst",
    };
    let json = json!({
        "start": {"name": start_name, "gains": gains_json(&space.start)},
        "tuned": {"name": name, "gains": gains_json(&t.tuned)},
        "objective": {"kind": kind, "cvar_level": s.cvar_level, "start": t.candidates[0].objective, "tuned": t.winner.objective, "beat_start": !t.kept_start(), "best_evaluation": t.winner.evaluation},
        "train_pass_rate": train_rate,
        "start_train_pass_rate": t.candidates[0].passes as f64 / t.points.max(1) as f64,
        "train_points": t.points,
        "validate_points": n,
        "objective_label": objective_label(s.objective, s.cvar_level),
        "validate_pass_rate": rate,
        "validate_interval": [tlo, thi],
        "start_validate_pass_rate": start_rate,
        "start_validate_interval": [slo, shi],
        "better": better,
        "worse": worse,
        "p_value": c.p_value,
        "worst": {
            "margin": w.objective,
            "method": w.method,
            "parameters": a.sbox.names().iter().zip(&w.params).map(|(k, x)| (k.clone(), json!(x))).collect::<serde_json::Map<_, _>>(),
            "seed": w.seed,
            "command": command,
        },
        "certificate": cert,
    });
    (text, json)
}

/// Step 5: stages the validation study's tables and analyses, `tuned.toml`,
/// `tune.parquet` and `tune.json`; returns the validation's passes and
/// divergences.
fn stage(
    tx: &mut Transaction,
    study: &Study,
    space: &TuneSpace,
    t: &Trained,
    v: &Validated,
    json: &Value,
) -> Result<(u64, u64)> {
    let vs = &v.study;
    let resolved = vs.resolved_toml();
    tx.stage_bytes(results::STUDY_FILE, resolved.as_bytes()).map_err(refusal)?;
    let head = format!(
        "# Written by `forcesweep tune {}`: the study with the tuned gain set `{}` appended,\n# on the fresh \
         validation sample (seed {}, {} points). Run, compare or check it as it is.\n",
        study.source, t.tuned.name, vs.seed, vs.points
    );
    tx.stage_bytes(TUNED_STUDY, (head + &resolved).as_bytes()).map_err(refusal)?;
    let mut summary = summary_frame(&v.runs, vs)?;
    tx.stage(results::SUMMARY_TABLE, |p| write_parquet_file(&mut summary, p))?;
    super::analyze::stage_analyses(tx, &v.runs, vs)?;
    let mut table = candidates_frame(space, t.points as u64, &t.candidates)?;
    tx.stage(TUNE_TABLE, |p| write_parquet_file(&mut table, p))?;
    tx.stage_bytes(TUNE_SUMMARY, (serde_json::to_string_pretty(json)? + "\n").as_bytes()).map_err(refusal)?;
    Ok(v.counts)
}

fn gains_json(g: &crate::control::Gains) -> Value {
    let mut m = serde_json::Map::new();
    m.insert("design".into(), json!(g.design().name()));
    for f in g.fields() {
        m.insert(f.into(), json!(g.get(f)));
    }
    Value::Object(m)
}

/// The objective as the certificate names it: `CVaR 0.1`, `CVaR 1e-300`
/// (short form: never hundreds of digits), `worst margin`.
fn objective_label(objective: crate::study::tune::TuneObjective, cvar_level: f64) -> String {
    match objective {
        crate::study::tune::TuneObjective::Cvar => format!("CVaR {}", crate::model::short(cvar_level)),
        crate::study::tune::TuneObjective::Worst => "worst margin".to_string(),
    }
}

/// The paired test's line: `McNemar p = …, significant at the 95 % level`
/// (or `not significant`), so that "4 points better, 0 worse" at p = 0.125
/// is not read as a win.
fn mcnemar_text(p: f64, conf: f64) -> String {
    let p_text = crate::analysis::p_text(p);
    let verdict = if p < 1.0 - conf { "significant" } else { "not significant" };
    format!("McNemar {p_text}, {verdict} at the {:.0} % level", conf * 100.0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_paired_test_says_whether_it_is_significant() {
        assert_eq!(super::mcnemar_text(0.125, 0.95), "McNemar p = 0.125, not significant at the 95 % level");
        assert_eq!(super::mcnemar_text(0.01, 0.95), "McNemar p = 0.0100, significant at the 95 % level");
        assert_eq!(super::mcnemar_text(0.0, 0.99), "McNemar p < 1e-300, significant at the 99 % level");
    }

    use super::objective_label;
    use crate::study::tune::TuneObjective;

    #[test]
    fn the_objective_label_is_short_for_any_level() {
        assert_eq!(objective_label(TuneObjective::Cvar, 0.1), "CVaR 0.1");
        assert_eq!(objective_label(TuneObjective::Cvar, 1e-300), "CVaR 1e-300");
        assert_eq!(objective_label(TuneObjective::Worst, 0.1), "worst margin");
    }
}
