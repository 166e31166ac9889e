//! `forcesweep run`.

use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

use anyhow::{Context, Result};

use super::{Reporter, input_err, load_study, refusal};
use crate::output::manifest::{Manifest, utc_iso};
use crate::output::results::{self, LockMode};
use crate::output::{runs_frame, summary_frame, write_parquet_file};
use crate::study::{Plan, RunRow, Shard, Study, run_range};

/// Options of `run`.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Output folder (default `results/<name>`).
    pub out: Option<PathBuf>,
    /// Worker threads (0: all cores).
    pub threads: usize,
    /// Overwrite existing results.
    pub force: bool,
    /// Skip the report.
    pub no_report: bool,
    /// No progress output.
    pub quiet: bool,
    /// Run one shard only.
    pub shard: Option<Shard>,
    /// Report folder (default `report/<name>`).
    pub report_dir: Option<PathBuf>,
}

/// What `run` produced.
pub struct RunSummary {
    /// The result folder.
    pub dir: PathBuf,
    /// The rows.
    pub rows: Vec<RunRow>,
    /// The study.
    pub study: Study,
}

/// Worker threads for `--threads N` (0: all cores); more than eight per
/// core (at least 64) is refused: it only adds overhead, and a typo such as
/// `--threads 20000` would exhaust the machine.
pub(crate) fn threads_used(threads: usize) -> Result<usize> {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let limit = (8 * cores).max(64);
    if threads > limit {
        return Err(input_err(format!("--threads {threads}: more than {limit} (8 per core on {cores} cores)")));
    }
    Ok(if threads == 0 { cores } else { threads })
}

/// The report folder of a study: `--report-dir`, or `report/<name>`.
pub(crate) fn report_dir_of(given: Option<&Path>, study: &Study) -> PathBuf {
    given.map(Path::to_path_buf).unwrap_or_else(|| Path::new("report").join(&study.name))
}

/// `forcesweep run`: validates, claims the results folder (refusing one it
/// did not make, another writer, or another study's results without
/// `--force`), runs every run (or one shard), writes the tables under
/// temporary names and commits them with the manifest last, then the report.
pub fn run(study_path: &Path, opts: &RunOptions) -> Result<RunSummary> {
    let study = load_study(study_path)?;
    let threads = threads_used(opts.threads)?;
    let dir = opts.out.clone().unwrap_or_else(|| Path::new("results").join(&study.name));
    let hash = study.hash();
    let rdir = (opts.shard.is_none() && !opts.no_report).then(|| report_dir_of(opts.report_dir.as_deref(), &study));
    if let Some(r) = &rdir {
        results::check_report_target(r).map_err(refusal)?;
    }
    results::prepare_results_dir(&dir).map_err(refusal)?;
    if let Some(r) = &rdir {
        results::check_report_target(r).map_err(refusal)?;
    }
    let doing = format!("run of study {}", study.name);
    let (table, manifest_name, _locks) = match opts.shard {
        Some(s) => {
            let folder = results::lock_folder(&dir, LockMode::Shared, &doing).map_err(refusal)?;
            let own = results::lock_shard(&dir, &s.suffix()).map_err(refusal)?;
            results::claim_study(&dir, &study.resolved_toml(), &hash).map_err(refusal)?;
            let (table, manifest) = (format!("runs-{}.parquet", s.suffix()), format!("manifest-{}.json", s.suffix()));
            if dir.join(&manifest).exists() && !opts.force {
                return Err(input_err(format!(
                    "{}: shard {} of this study is already complete; pass --force to run it again",
                    dir.display(),
                    s.suffix()
                )));
            }
            results::remove_stale_temps(&dir, Some(&[table.as_str(), manifest.as_str()]));
            (table, manifest, vec![folder, own])
        }
        None => {
            let folder = results::lock_folder(&dir, LockMode::Exclusive, &doing).map_err(refusal)?;
            let complete = dir.join(results::MANIFEST).exists();
            let other = results::folder_study_hash(&dir).map_err(refusal)?.filter(|h| *h != hash);
            if !opts.force && (complete || other.is_some()) {
                let what = match (complete, other.is_some()) {
                    (true, false) => "holds the finished results of this study",
                    (true, true) => "holds the finished results of another study",
                    _ => "holds the unfinished results of another study",
                };
                return Err(input_err(format!("{}: {what}; pass --force to replace them", dir.display())));
            }
            results::remove_stale_temps(&dir, None);
            ("runs.parquet".to_string(), results::MANIFEST.to_string(), vec![folder])
        }
    };
    let total = study.total_runs();
    let range = opts.shard.map_or(0..total, |s| s.range(total));
    let plan = Plan::new(&study);

    let started = SystemTime::now();
    let clock = Instant::now();
    let progress = Reporter::new(range.end - range.start, &study.name, opts.quiet);
    let rows = run_range(&study, &plan, range.clone(), threads, &progress).map_err(anyhow::Error::msg)?;
    progress.finish();
    let elapsed = clock.elapsed().as_secs_f64();

    let mut files: Vec<(&str, PathBuf)> = Vec::new();
    if opts.shard.is_none() {
        let tmp = results::temp_path(&dir.join(results::STUDY_FILE));
        std::fs::write(&tmp, study.resolved_toml()).with_context(|| format!("writing {}", tmp.display()))?;
        files.push((results::STUDY_FILE, tmp));
    }
    let runs_path = dir.join(&table);
    let runs_tmp = results::temp_path(&runs_path);
    let mut df = runs_frame(&study, &plan, &rows)?;
    write_parquet_file(&mut df, &runs_tmp)?;
    drop(df);
    if opts.shard.is_none() {
        let mut summary = summary_frame(&runs_tmp, &study)?;
        let tmp = results::temp_path(&dir.join("summary.parquet"));
        write_parquet_file(&mut summary, &tmp)?;
        files.insert(0, ("summary.parquet", tmp));
    }
    let mut obsolete = Vec::new();
    if opts.shard.is_none() {
        super::analyze::stage_analyses(&dir, &runs_tmp, &study, &mut files, &mut obsolete)?;
    }
    files.insert(0, (table.as_str(), runs_tmp));
    let manifest = Manifest {
        tool: "forcesweep".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        study: study.name.clone(),
        study_hash: hash,
        runs: rows.len() as u64,
        first_run: range.start,
        total_runs: total,
        shard: opts.shard,
        started: utc_iso(started),
        finished: utc_iso(SystemTime::now()),
        elapsed_s: elapsed,
        threads,
        runs_per_s: rows.len() as f64 / elapsed.max(1e-9),
        diverged: rows.iter().filter(|r| r.outcome.diverged).count() as u64,
        passed: rows.iter().filter(|r| r.pass).count() as u64,
        host: String::new(),
        pid: 0,
        tables: Default::default(),
    };
    let manifest = results::commit(&dir, &files, &obsolete, &manifest_name, manifest).map_err(refusal)?;
    drop(_locks);
    if !opts.quiet {
        eprintln!(
            "{}: {} runs in {:.1} s ({:.0} runs/s on {threads} threads), {} passed, {} diverged → {}",
            study.name,
            manifest.runs,
            elapsed,
            manifest.runs_per_s,
            manifest.passed,
            manifest.diverged,
            runs_path.display()
        );
    }
    if let Some(rdir) = rdir {
        super::report(&dir, &rdir)?;
        if !opts.quiet {
            eprintln!("report: {}", rdir.join("index.html").display());
        }
    }
    Ok(RunSummary { dir, rows, study })
}
