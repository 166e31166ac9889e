//! `forcesweep search`: the worst case of a study, per gain set, by CMA-ES
//! and by random sampling on the same budget.

use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

use anyhow::Result;
use serde_json::{Value, json};

use super::{input_err, load_study, refusal};
use crate::output::kind::FolderKind;
use crate::output::manifest::Manifest;
use crate::output::results;
use crate::output::search::{SEARCH_SUMMARY, SEARCH_TABLE, SearchRecord, search_frame};
use crate::output::write_parquet_file;
use crate::search::{
    Method, SearchBox, Worst, check_budget, noise_seeds, search_gain, simulate_command, violated, worst_of,
};
use crate::study::tolerance::names;
use crate::study::{Study, StudyError};

/// Options of `search`.
#[derive(Clone, Debug, Default)]
pub struct SearchOptions {
    /// Evaluations per method and gain set (default: the study's `[search] budget`).
    pub budget: Option<u64>,
    /// Output folder, threads, report, progress and --force.
    pub folder: super::FolderOptions,
}

/// What `search` found.
pub struct SearchSummary {
    /// The search folder.
    pub dir: PathBuf,
    /// Every evaluation.
    pub records: Vec<SearchRecord>,
    /// The text for the terminal.
    pub text: String,
    /// The JSON summary (also written as `search.json`).
    pub json: Value,
}

fn worst_json(study: &Study, sbox: &SearchBox, gain: usize, method: Method, w: &Worst) -> Value {
    let r = &w.record;
    let params: serde_json::Map<String, Value> =
        sbox.names().into_iter().zip(&r.params).map(|(n, v)| (n, json!(v))).collect();
    json!({
        "method": method.name(),
        "parameters": params,
        "objective": r.objective,
        "violated": violated(&study.tolerance, &r.outcome),
        "evaluations": w.evaluations,
        "first_failure": w.first_failure,
        "budget": w.budget,
        "seed": r.seed,
        "command": simulate_command(study, sbox, &study.gains[gain], r),
    })
}

/// Checks the study and budget for a search, before anything runs.
pub fn search_plan(study: &Study, budget: Option<u64>) -> Result<(SearchBox, u64)> {
    let sbox = SearchBox::of(study).map_err(|e: StudyError| input_err(e.to_string()))?;
    let (n, key) = match budget {
        Some(b) => (b, "--budget"),
        None => (study.search.budget, "search.budget"),
    };
    check_budget(study, &sbox, n, key).map_err(|e| input_err(e.to_string()))?;
    Ok((sbox, n))
}

/// `forcesweep search`: validates, claims the search folder (never one the
/// tool did not make, nor a study's results folder), searches every gain set
/// with both methods, commits `search.parquet`, `search.json` and
/// `study.toml` with the manifest last, then draws the report.
pub fn search(study_path: &Path, opts: &SearchOptions) -> Result<SearchSummary> {
    let study = load_study(study_path)?;
    let (sbox, budget) = search_plan(&study, opts.budget)?;
    let dir = opts.folder.out_dir(&study, FolderKind::Search);
    let rdir = opts.folder.report(&study, FolderKind::Search);
    super::check_targets(&dir, rdir.as_deref())?;
    let mut tx = super::begin(&dir, FolderKind::Search, &study, opts.folder.force)?;
    let mut printer = opts.folder.printer();

    let started = SystemTime::now();
    let clock = Instant::now();
    let mut records = Vec::new();
    let mut per_gain = serde_json::Map::new();
    let mut text = String::new();
    let seeds = noise_seeds(&study);
    for (gi, g) in study.gains.iter().enumerate() {
        let mut found: Vec<(Method, Worst)> = Vec::new();
        for method in Method::ALL {
            let t = Instant::now();
            let recs = search_gain(&study, &sbox, gi, method, budget as usize, opts.folder.threads)?;
            printer.line(format!(
                "{}: gain set {}, {}: {} evaluations × {} noise streams in {:.1} s",
                study.name,
                g.name,
                method.name(),
                recs.len(),
                seeds.len(),
                t.elapsed().as_secs_f64()
            ));
            if let Some(w) = worst_of(&recs) {
                found.push((method, w));
            }
            records.extend(recs);
        }
        // The gain set's worst: the larger objective; CMA-ES on a tie.
        let Some((bm, bw)) = found.iter().fold(None::<&(Method, Worst)>, |b, x| match b {
            Some(b) if b.1.record.objective >= x.1.record.objective => Some(b),
            _ => Some(x),
        }) else {
            continue;
        };
        let mut entry = worst_json(&study, &sbox, gi, *bm, bw);
        let by: serde_json::Map<String, Value> =
            found.iter().map(|(m, w)| (m.name().to_string(), worst_json(&study, &sbox, gi, *m, w))).collect();
        entry["by_method"] = Value::Object(by);
        per_gain.insert(g.name.clone(), entry);
        use std::fmt::Write as _;
        let _ = writeln!(text, "gain set {}:", g.name);
        for (m, w) in &found {
            let r = &w.record;
            let v = violated(&study.tolerance, &r.outcome);
            let params: Vec<String> = sbox.names().iter().zip(&r.params).map(|(n, p)| format!("{n} = {p}")).collect();
            let _ = writeln!(
                text,
                "  {:<7} worst margin {:.4} ({}) after {} of {} evaluations{}\n          at {}\n          {}",
                m.name(),
                r.objective,
                if v.is_empty() { "within tolerance".to_string() } else { format!("violates {}", names(&v)) },
                w.evaluations,
                w.budget,
                w.first_failure.map_or_else(String::new, |n| format!("; first failure after {n}")),
                params.join(", "),
                simulate_command(&study, &sbox, g, r)
            );
        }
    }
    let elapsed = clock.elapsed().as_secs_f64();
    let json = json!({
        "study": study.name,
        "budget": budget,
        "noise_seeds": seeds.len(),
        "dimensions": sbox.names(),
        "gain_sets": Value::Object(per_gain),
    });

    tx.stage_bytes(results::STUDY_FILE, study.resolved_toml().as_bytes()).map_err(refusal)?;
    let req_cols: Vec<String> = study.tolerance.requirements.list().iter().map(|r| r.column()).collect();
    let mut df = search_frame(&sbox.names(), &req_cols, &records)?;
    tx.stage(SEARCH_TABLE, |p| write_parquet_file(&mut df, p))?;
    tx.stage_bytes(SEARCH_SUMMARY, (serde_json::to_string_pretty(&json)? + "\n").as_bytes()).map_err(refusal)?;
    let runs = records.len() as u64 * seeds.len() as u64;
    let manifest = Manifest::new(&study.name, &study.hash(), runs)
        .timed(started, elapsed, runs)
        .threads(super::run::threads_used(opts.folder.threads)?)
        .counts(
            records.iter().filter(|r| r.objective <= 0.0).count() as u64,
            records.iter().filter(|r| r.outcome.diverged()).count() as u64,
        );
    drop(tx.commit(manifest).map_err(refusal)?);
    printer.line(format!("{}: {runs} runs in {elapsed:.1} s → {}", study.name, dir.join(SEARCH_TABLE).display()));
    if let Some(r) = rdir {
        let index = crate::report::write_search_report(&dir, &r)?;
        printer.line(format!("report: {}", index.display()));
    }
    Ok(SearchSummary { dir, records, text, json })
}
