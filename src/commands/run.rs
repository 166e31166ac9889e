//! `forcesweep run`.

use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

use anyhow::{Context, Result};

use super::{Reporter, input_err, load_study, remove_stale_temps, write_text};
use crate::output::manifest::{Manifest, utc_iso};
use crate::output::{runs_frame, summary_frame, write_parquet};
use crate::report;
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

fn threads_used(threads: usize) -> usize {
    if threads == 0 { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) } else { threads }
}

/// `forcesweep run`: validates, runs every run (or one shard), writes the
/// tables, the resolved study and the manifest, then the report.
pub fn run(study_path: &Path, opts: &RunOptions) -> Result<RunSummary> {
    let study = load_study(study_path)?;
    let dir = opts.out.clone().unwrap_or_else(|| Path::new("results").join(&study.name));
    let (table, manifest_name) = match opts.shard {
        Some(s) => (format!("runs-{}.parquet", s.suffix()), format!("manifest-{}.json", s.suffix())),
        None => ("runs.parquet".to_string(), "manifest.json".to_string()),
    };
    if dir.join(&table).exists() && !opts.force {
        return Err(input_err(format!(
            "{}: results already exist; pass --force to overwrite them",
            dir.join(&table).display()
        )));
    }
    let total = study.total_runs();
    let range = opts.shard.map_or(0..total, |s| s.range(total));
    let threads = threads_used(opts.threads);
    let plan = Plan::new(&study);

    let started = SystemTime::now();
    let clock = Instant::now();
    let progress = Reporter::new(range.end - range.start, &study.name, opts.quiet);
    let rows = run_range(&study, &plan, range.clone(), threads, &progress).map_err(anyhow::Error::msg)?;
    progress.finish();
    let elapsed = clock.elapsed().as_secs_f64();

    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    remove_stale_temps(&dir);
    // The manifest marks a complete result: drop the old one first, write the new one last.
    let _ = std::fs::remove_file(dir.join(&manifest_name));
    write_text(&dir.join("study.toml"), &study.resolved_toml())?;
    let mut df = runs_frame(&study, &plan, &rows)?;
    let runs_path = dir.join(&table);
    write_parquet(&mut df, &runs_path).with_context(|| format!("writing {}", runs_path.display()))?;
    drop(df);
    if opts.shard.is_none() {
        let mut summary = summary_frame(&runs_path, &study)?;
        write_parquet(&mut summary, &dir.join("summary.parquet"))?;
        super::analyze_tables(&dir, &study)?;
    }
    let manifest = Manifest {
        tool: "forcesweep".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        study: study.name.clone(),
        study_hash: study.hash(),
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
    };
    write_text(&dir.join(&manifest_name), &serde_json::to_string_pretty(&manifest)?)?;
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
    if opts.shard.is_none() && !opts.no_report {
        let rdir = opts.report_dir.clone().unwrap_or_else(|| Path::new("report").join(&study.name));
        report::write_report(&dir, &rdir)?;
        if !opts.quiet {
            eprintln!("report: {}", rdir.join("index.html").display());
        }
    }
    Ok(RunSummary { dir, rows, study })
}
