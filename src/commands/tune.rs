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

use anyhow::{Context, Result};
use polars::prelude::{Column, DataFrame};
use serde_json::{Value, json};

use super::{input_err, load_study, refusal};
use crate::analysis::{mcnemar_exact, sig3, wilson};
use crate::output::kind::{FolderKind, TUNE_CACHE, TUNED_STUDY as TUNED};
use crate::output::manifest::Manifest;
use crate::output::results::{self, LockMode, OwnTemps, ResultsDir};
use crate::output::{runs_frame, summary_frame, table_counts, write_parquet_file};
use crate::search::tune::{Candidate, TuneSpace, best, training_sample, tune, tuned_name, validation_study};
use crate::search::{Method, ObjectiveError, SearchBox, check_budget, search_gain, simulate_command, worst_of};
use crate::study::{Plan, RunRow, Study, run_range};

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

/// `forcesweep tune`: see the module docs.
pub fn tune_study(study_path: &Path, opts: &TuneOptions) -> Result<TuneSummary> {
    let study = load_study(study_path)?;
    let (space, budget, search_budget, _) = tune_plan(&study, opts)?;
    let threads = super::run::threads_used(opts.folder.threads)?;
    let dir = opts.folder.out_dir(&study, FolderKind::Tune);
    let rdir = opts.folder.report(&study, FolderKind::Tune);
    super::check_folders(&dir, rdir.as_deref())?;
    if let Some(r) = &rdir {
        results::check_report_target(r).map_err(refusal)?;
    }
    let rd = ResultsDir::new(&dir);
    rd.prepare().map_err(refusal)?;
    let lock = rd.lock(LockMode::Exclusive, &format!("tune of study {}", study.name)).map_err(refusal)?;
    let hash = study.hash();
    // A run's folder is refused below unless finished (and --force).
    if let Some(k) = FolderKind::of(&dir).filter(|k| !matches!(k, FolderKind::Tune | FolderKind::Run)) {
        return Err(input_err(FolderKind::Tune.refusal(&dir, k)));
    }
    if rd.is_complete() && !opts.folder.force {
        return Err(input_err(format!("{}: holds a finished tune or run; pass --force to replace it", dir.display())));
    }
    if !rd.is_complete()
        && rd.study_hash().map_err(refusal)?.is_some()
        && !rd.file(TUNED_STUDY).exists()
        && !rd.file(CACHE_DIR).exists()
        && !opts.folder.force
    {
        return Err(input_err(format!(
            "{}: holds the unfinished results of a run; a tune needs a folder of its own (or pass --force)",
            dir.display()
        )));
    }
    results::remove_stale_temps(&dir, None);
    let _temps = OwnTemps(dir.clone());
    let cache_dir = rd.file(CACHE_DIR);
    results::refuse_link(&cache_dir).map_err(refusal)?;
    std::fs::create_dir_all(&cache_dir).with_context(|| format!("creating {}", cache_dir.display()))?;
    // Under the exclusive lock a temporary file there is a killed tune's.
    results::remove_stale_temps(&cache_dir, None);
    // The tune's identity: the study and the budget (a resume must ask for the same).
    // Scores are keyed by the study and each candidate's exact point, so any
    // budget reuses them (CMA-ES asks the same points in the same order).
    let tune_key = hash.clone();
    let (known, another) = load_cache(&cache_dir, &tune_key);
    if !opts.folder.force && another {
        return Err(input_err(format!(
            "{}: holds the unfinished tune of another study (its {CACHE_DIR}/); pass --force to discard it",
            dir.display()
        )));
    }
    let started = SystemTime::now();
    let clock = Instant::now();
    let t = &space.settings;
    let sample = training_sample(&study, t.train);
    let mut generation = 0u64;
    let resumed = known.len();
    if resumed > 0 && !opts.folder.quiet {
        eprintln!("resuming: up to {} of {budget} candidates already scored", resumed.min(budget as usize));
    }
    // Progress: a line redrawn in place on a terminal; in a log, a line at
    // every tenth of the budget, as `run` does, so CI is not silent.
    let terminal = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let show = !opts.folder.quiet && terminal;
    let mut logged = 0u64;
    let key_of = |u: &[f64]| u.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
    let mut record = |cands: &[Candidate]| -> Result<(), ObjectiveError> {
        let err = |e: String| ObjectiveError::Record(e);
        let g = CachedGeneration {
            study_hash: tune_key.clone(),
            scores: cands.iter().map(|c| (key_of(&c.u), c.objective.to_bits(), c.passes)).collect(),
        };
        let text = crate::output::sealed::seal(&g).map_err(|e| err(e.to_string()))?;
        results::write_atomic(&cache_dir.join(cache_name(generation)), text.as_bytes())
            .map_err(|e| err(e.to_string()))?;
        generation += 1;
        let done = cands.last().map_or(0, |c| c.evaluation + 1);
        if show {
            eprint!("\r{}: {done} of {budget} candidates", study.name);
        } else if !opts.folder.quiet && !terminal && done * 10 / budget.max(1) > logged {
            logged = done * 10 / budget.max(1);
            eprintln!("{}: {done} of {budget} candidates scored", study.name);
        }
        Ok(())
    };
    let lookup = |u: &[f64]| known.get(&key_of(u)).copied();
    let candidates = tune(&study, &space, &sample, budget as usize, threads, &lookup, &mut record)
        .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    if show {
        eprintln!();
    }
    let train_secs = clock.elapsed().as_secs_f64();
    let winner = best(&candidates).expect("a budget of at least 10 candidates").clone();
    let name = tuned_name(&study);
    // No candidate beat the start: the tuned set is the start itself.
    let kept_start = winner.evaluation == 0;
    let tuned = if kept_start {
        let mut g = space.start.clone();
        g.name = name.clone();
        g
    } else {
        space.gains(&winner.u, &name)
    };

    // Validation on fresh points: every gain set, the tuned one appended.
    let v = validation_study(&study, &tuned);
    let vplan = Plan::new(&v);
    let vclock = Instant::now();
    let rows =
        run_range(&v, &vplan, 0..v.total_runs(), threads, &crate::study::NoProgress).map_err(anyhow::Error::msg)?;
    let validate_secs = vclock.elapsed().as_secs_f64();
    let g = v.gains.len() as u64;
    let (si, ti) = (t.start as u64, g - 1);
    let of = |gi: u64| -> Vec<&RunRow> { rows.iter().filter(|r| r.run % g == gi).collect() };
    let (srows, trows) = (of(si), of(ti));
    let n = trows.len() as u64;
    let conf = v.tolerance.confidence;
    let (tk, sk) = (trows.iter().filter(|r| r.pass).count() as u64, srows.iter().filter(|r| r.pass).count() as u64);
    let (better, worse) = srows.iter().zip(&trows).fold((0u64, 0u64), |(b, w), (s, t)| match (s.pass, t.pass) {
        (false, true) => (b + 1, w),
        (true, false) => (b, w + 1),
        _ => (b, w),
    });
    let p = mcnemar_exact(better, worse);
    let (tlo, thi) = wilson(tk, n, conf);
    let (slo, shi) = wilson(sk, n, conf);
    let train_rate = winner.passes as f64 / sample.len().max(1) as f64;

    // The attack: the worst point of the study's box for the tuned gains.
    let sclock = Instant::now();
    let vbox = SearchBox::of(&v).map_err(|e| input_err(e.to_string()))?;
    let mut records = Vec::new();
    for m in Method::ALL {
        records.extend(search_gain(&v, &vbox, ti as usize, m, search_budget as usize, threads)?);
    }
    let search_secs = sclock.elapsed().as_secs_f64();
    let worst = worst_of(&records).expect("a search budget of at least 10");
    let wr = &worst.record;
    let command = simulate_command(&v, &vbox, &tuned, wr);
    let at: Vec<String> = vbox.names().iter().zip(&wr.params).map(|(k, x)| format!("{k} = {}", num(*x))).collect();

    let pct = |x: f64| format!("{:.1}", 100.0 * x);
    let p_text = mcnemar_text(p, conf);
    let start_name = &study.gains[t.start].name;
    let cert = format!(
        "{name}: passes {tk} of {n} fresh points, pass rate ≥ {:.4} ({:.0} % Wilson); {start_name}: {} [{}, {}]; {better} points better, {worse} worse ({p_text}); worst point found: margin {} at {} (reproduce: {command})",
        tlo,
        conf * 100.0,
        sig3(sk as f64 / n.max(1) as f64),
        sig3(slo),
        sig3(shi),
        sig3(wr.objective),
        at.join(", ")
    );
    let mut text = String::new();
    let _ = writeln!(
        text,
        "tune of {}: {} candidates × {} training points ({:.1} s), {}",
        study.name,
        candidates.len(),
        sample.len(),
        train_secs,
        if kept_start {
            "no candidate beat the start (evaluation 0): the tuned set is the start".to_string()
        } else {
            format!(
                "best at evaluation {} (generation {}; evaluation 0 is the start)",
                winner.evaluation, winner.generation
            )
        }
    );
    let _ = writeln!(text, "  start ({start_name}): {}", space.start.describe());
    let _ = writeln!(text, "  tuned ({name}):  {}", tuned.describe());
    let _ = writeln!(
        text,
        "  objective ({}) {} → {}; training passes {} of {} ({} %) against {} % fresh (overfitting shows as a gap)",
        objective_label(t.objective, t.cvar_level),
        sig3(candidates[0].objective),
        sig3(winner.objective),
        winner.passes,
        sample.len(),
        pct(train_rate),
        pct(tk as f64 / n.max(1) as f64)
    );
    let _ = writeln!(
        text,
        "  validation: {n} fresh points ({:.1} s): tuned {} % [{}, {}], {start_name} {} % [{}, {}]; search: {} evaluations per method ({:.1} s)",
        validate_secs,
        pct(tk as f64 / n.max(1) as f64),
        pct(tlo),
        pct(thi),
        pct(sk as f64 / n.max(1) as f64),
        pct(slo),
        pct(shi),
        search_budget,
        search_secs
    );
    let _ = writeln!(text, "{cert}");
    let json = json!({
        "start": {"name": start_name, "gains": gains_json(&space.start)},
        "tuned": {"name": name, "gains": gains_json(&tuned)},
        "objective": {"kind": match t.objective { crate::study::tune::TuneObjective::Cvar => "cvar", _ => "worst" }, "cvar_level": t.cvar_level, "start": candidates[0].objective, "tuned": winner.objective, "beat_start": !kept_start, "best_evaluation": winner.evaluation},
        "train_pass_rate": train_rate,
        "validate_pass_rate": tk as f64 / n.max(1) as f64,
        "validate_interval": [tlo, thi],
        "start_validate_pass_rate": sk as f64 / n.max(1) as f64,
        "start_validate_interval": [slo, shi],
        "better": better,
        "worse": worse,
        "p_value": p,
        "worst": {
            "margin": wr.objective,
            "method": wr.method,
            "parameters": vbox.names().iter().zip(&wr.params).map(|(k, x)| (k.clone(), json!(x))).collect::<serde_json::Map<_, _>>(),
            "seed": wr.seed,
            "command": command,
        },
        "certificate": cert,
    });

    // Stage and commit.
    let mut files: Vec<(&str, PathBuf)> = Vec::new();
    let resolved = v.resolved_toml();
    let study_tmp = rd.temp(results::STUDY_FILE);
    std::fs::write(&study_tmp, &resolved).with_context(|| format!("writing {}", study_tmp.display()))?;
    files.push((results::STUDY_FILE, study_tmp));
    let tuned_tmp = rd.temp(TUNED_STUDY);
    let head = format!(
        "# Written by `forcesweep tune {}`: the study with the tuned gain set `{name}` appended,\n# on the fresh validation sample (seed {}, {} points). Run, compare or check it as it is.\n",
        study.source, v.seed, v.points
    );
    std::fs::write(&tuned_tmp, head + &resolved).with_context(|| format!("writing {}", tuned_tmp.display()))?;
    files.push((TUNED_STUDY, tuned_tmp));
    let runs_tmp = rd.temp(results::RUNS_TABLE);
    write_parquet_file(&mut runs_frame(&v, &vplan, &rows)?, &runs_tmp)?;
    let (passed, diverged) = table_counts(&runs_tmp)?;
    let summary_tmp = rd.temp(results::SUMMARY_TABLE);
    write_parquet_file(&mut summary_frame(&runs_tmp, &v)?, &summary_tmp)?;
    files.push((results::RUNS_TABLE, runs_tmp.clone()));
    files.push((results::SUMMARY_TABLE, summary_tmp));
    let mut obsolete = Vec::new();
    super::analyze::stage_analyses(&dir, &runs_tmp, &v, &mut files, &mut obsolete)?;
    let table_tmp = rd.temp(TUNE_TABLE);
    write_parquet_file(&mut candidates_frame(&space, sample.len() as u64, &candidates)?, &table_tmp)?;
    files.push((TUNE_TABLE, table_tmp));
    let json_tmp = rd.temp(TUNE_SUMMARY);
    std::fs::write(&json_tmp, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", json_tmp.display()))?;
    files.push((TUNE_SUMMARY, json_tmp));
    let total = v.total_runs();
    let elapsed = clock.elapsed().as_secs_f64();
    let mut manifest = Manifest::new(&v.name, &v.hash(), total)
        .timed(started, elapsed, total)
        .threads(threads)
        .counts(passed, diverged);
    // The validation's own rate (the training and the search ran other runs).
    manifest.runs_per_s = total as f64 / validate_secs.max(1e-9);
    rd.commit(&files, &obsolete, results::MANIFEST, manifest).map_err(refusal)?;
    // The cache is spent: remove the tool's own generation files, then the folder if empty.
    if let Ok(es) = std::fs::read_dir(&cache_dir) {
        for e in es.flatten().filter(is_generation) {
            let _ = std::fs::remove_file(e.path());
        }
    }
    let _ = std::fs::remove_dir(&cache_dir);
    drop(lock);
    if let Some(r) = rdir {
        let index = crate::report::write_tune_report(&dir, &r)?;
        if !opts.folder.quiet {
            eprintln!("report: {}", index.display());
        }
    }
    Ok(TuneSummary { dir, text, json, candidates })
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
