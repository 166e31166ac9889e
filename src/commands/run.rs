//! `forcesweep run`.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Instant, SystemTime};

use anyhow::{Context, Result};

use super::{input_err, load_study, refusal};
use crate::output::chunks::{CHUNK_RUNS, ChunkRecord, ChunkWriter, assemble_chunks};
use crate::output::kind::FolderKind;
use crate::output::manifest::Manifest;
use crate::output::results::{self, LockMode, ResultsDir};
use crate::output::{summary_frame, write_parquet_file};
use crate::study::{NoProgress, Plan, Progress, Shard, Study, run_into};

/// Where `run` reports progress (handed in by the command line; commands
/// do not draw it themselves).
#[derive(Clone)]
pub struct ProgressHandle(pub Arc<dyn Progress>);

impl Default for ProgressHandle {
    fn default() -> Self {
        ProgressHandle(Arc::new(NoProgress))
    }
}

impl std::fmt::Debug for ProgressHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ProgressHandle")
    }
}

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
    /// Progress of the runs.
    pub progress: ProgressHandle,
}

/// What `run` produced.
pub struct RunSummary {
    /// The result folder.
    pub dir: PathBuf,
    /// The manifest it committed.
    pub manifest: Manifest,
    /// The study.
    pub study: Study,
    /// Runs found already done in the folder (a resume), not run again.
    pub resumed: u64,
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

/// `n` with thousands separators (`96,000`).
pub(crate) fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// One line per gain set from the per-gain-set rows of the summary at
/// `summary`: runs, passes with the pass rate and its Wilson interval,
/// divergences (empty if the summary cannot be read).
pub(crate) fn gain_set_lines(summary: &Path, study: &Study) -> String {
    use std::fmt::Write as _;
    let cols = ["gain_set", "runs", "passed", "diverged", "pass_rate", "pass_rate_lo", "pass_rate_hi"];
    let Ok(df) = crate::output::read_columns(summary, &cols) else { return String::new() };
    let get = |c: &str| df.column(c).ok().and_then(|c| c.cast(&polars::prelude::DataType::Float64).ok());
    let (Ok(names), Some(runs), Some(passed), Some(div), Some(rate), Some(lo), Some(hi)) = (
        df.column("gain_set").and_then(|c| Ok(c.str()?.clone())),
        get("runs"),
        get("passed"),
        get("diverged"),
        get("pass_rate"),
        get("pass_rate_lo"),
        get("pass_rate_hi"),
    ) else {
        return String::new();
    };
    let f = |c: &polars::prelude::Column, i: usize| c.f64().ok().and_then(|v| v.get(i)).unwrap_or(f64::NAN);
    let width = study.gains.iter().map(|g| g.name.len()).max().unwrap_or(0);
    let mut out = String::new();
    for i in 0..study.gains.len().min(df.height()) {
        let name = names.get(i).unwrap_or("");
        let _ = writeln!(
            out,
            "  {name:<width$}  {} of {} pass ({:.1} % [{:.1}, {:.1}], 95 % Wilson), {} diverged",
            thousands(f(&passed, i) as u64),
            thousands(f(&runs, i) as u64),
            100.0 * f(&rate, i),
            100.0 * f(&lo, i),
            100.0 * f(&hi, i),
            thousands(f(&div, i) as u64),
        );
    }
    out
}

/// The report folder of a study: `--report-dir`, or `report/<name>`.
pub(crate) fn report_dir_of(given: Option<&Path>, study: &Study) -> PathBuf {
    given.map(Path::to_path_buf).unwrap_or_else(|| Path::new("report").join(&study.name))
}

/// `forcesweep run`: validates, claims the results folder (refusing one it
/// did not make, another writer, or another study's results without
/// `--force`), runs every run (or one shard) with the rows committed to disk
/// chunk by chunk as they finish, resuming from the chunks an interrupted
/// run of the same study left, assembles the tables from the chunks under
/// temporary names and commits them with the manifest last, then the
/// report.
pub fn run(study_path: &Path, opts: &RunOptions) -> Result<RunSummary> {
    let study = load_study(study_path)?;
    let threads = threads_used(opts.threads)?;
    let dir = opts.out.clone().unwrap_or_else(|| Path::new("results").join(&study.name));
    let rd = ResultsDir::new(&dir);
    let hash = study.hash();
    let rdir = (opts.shard.is_none() && !opts.no_report).then(|| report_dir_of(opts.report_dir.as_deref(), &study));
    super::check_folders(&dir, rdir.as_deref())?;
    if let Some(r) = &rdir {
        results::check_report_target(r).map_err(refusal)?;
    }
    rd.prepare().map_err(refusal)?;
    if let Some(k) = FolderKind::of(&dir).filter(|k| !FolderKind::Run.may_replace(*k)) {
        return Err(input_err(FolderKind::Run.refusal(&dir, k)));
    }
    if let Some(r) = &rdir {
        results::check_report_target(r).map_err(refusal)?;
    }
    let total = study.total_runs();
    let range = opts.shard.map_or(0..total, |s| s.range(total));
    let doing = format!("run of study {}", study.name);
    let (table, manifest_name, _locks) = match opts.shard {
        Some(s) => {
            let folder = rd.lock(LockMode::Shared, &doing).map_err(refusal)?;
            let own = rd.lock_shard(&s.suffix()).map_err(refusal)?;
            rd.claim_study(&study.resolved_toml(), &hash).map_err(refusal)?;
            let (table, manifest) = (format!("runs-{}.parquet", s.suffix()), format!("manifest-{}.json", s.suffix()));
            if rd.file(&manifest).exists() && !opts.force {
                return Err(input_err(format!(
                    "{}: shard {} of this study is already complete; pass --force to run it again",
                    dir.display(),
                    s.suffix()
                )));
            }
            results::remove_stale_temps(&dir, Some(&[table.as_str(), manifest.as_str()]));
            // With --force the chunks of this study already on disk are still
            // this study's runs (each is checked against its record and the
            // study hash), so a killed `--force` run resumes from them.
            (table, manifest, vec![folder, own])
        }
        None => {
            let folder = rd.lock(LockMode::Exclusive, &doing).map_err(refusal)?;
            let complete = rd.is_complete();
            let other = rd.study_hash().map_err(refusal)?.filter(|h| *h != hash);
            if !opts.force && (complete || other.is_some()) {
                let interrupted = complete && rd.has_chunks();
                let what = match (complete, other.is_some()) {
                    _ if interrupted => {
                        "holds finished results and the chunks of an interrupted `run --force`; run the same \
                         command with --force again to resume it (its chunks are kept), or"
                    }
                    (true, false) => "holds the finished results of this study;",
                    (true, true) => "holds the finished results of another study;",
                    _ => "holds the unfinished results of another study;",
                };
                return Err(input_err(format!("{}: {what} pass --force to replace them", dir.display())));
            }
            results::remove_stale_temps(&dir, None);
            // With --force the finished tables stay until the new ones commit,
            // and chunks of this study already on disk are resumed (a chunk of
            // another study fails its record's study hash and is run again).
            // An unfinished folder names its study from the start, so an
            // interrupted run is resumed only by the same study.
            if !complete && rd.study_hash().map_err(refusal)?.as_deref() != Some(hash.as_str()) {
                results::write_atomic(&rd.file(results::STUDY_FILE), study.resolved_toml().as_bytes())
                    .map_err(refusal)?;
            }
            let keep: Vec<_> = crate::study::chunk_ranges(range.clone(), CHUNK_RUNS);
            crate::output::chunks::remove_chunks_except(&rd.chunks(), &keep);
            (results::RUNS_TABLE.to_string(), results::MANIFEST.to_string(), vec![folder])
        }
    };
    // Every temporary file this process stages is removed again if anything
    // fails before the commit (an error or a panic), so no `.tmp` is left.
    let _temps = (results::OwnTemps(dir.clone()), results::OwnTemps(rd.chunks()));
    let plan = Plan::new(&study);

    let chunks = rd.completed_chunks(range.clone(), &hash);
    let done: u64 = chunks.iter().filter_map(|(_, r)| r.as_ref()).map(|r| r.runs).sum();
    let todo: Vec<Range<u64>> = chunks.iter().filter(|(_, r)| r.is_none()).map(|(c, _)| c.clone()).collect();
    let runs_n = range.end - range.start;
    if done > 0 && !opts.quiet {
        eprintln!("resuming: {} of {} runs already done", thousands(done), thousands(runs_n));
    }

    let started = SystemTime::now();
    let clock = Instant::now();
    let progress = &*opts.progress.0;
    progress.begin(&study.name, runs_n, done);
    let mut writer = ChunkWriter::new(&rd.chunks(), &hash).map_err(refusal)?;
    let ran = run_into(&study, &plan, &todo, CHUNK_RUNS, threads, progress, &mut writer);
    progress.finish();
    ran.map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let elapsed = clock.elapsed().as_secs_f64();
    let mut records: Vec<ChunkRecord> = chunks.into_iter().filter_map(|(_, r)| r).collect();
    records.append(&mut writer.records);
    records.sort_by_key(|r| r.first_run);
    drop(writer);

    let mut files: Vec<(&str, PathBuf)> = Vec::new();
    let runs_path = rd.file(&table);
    let runs_tmp = rd.temp(&table);
    let mut obsolete = Vec::new();
    let staged = (|| -> Result<(u64, u64)> {
        if opts.shard.is_none() {
            let tmp = rd.temp(results::STUDY_FILE);
            std::fs::write(&tmp, study.resolved_toml()).with_context(|| format!("writing {}", tmp.display()))?;
            files.push((results::STUDY_FILE, tmp));
        }
        crate::output::map_large_allocations();
        let sources: Vec<(u64, u64, PathBuf)> = records
            .iter()
            .map(|r| (r.first_run, r.runs, rd.chunk_path(&(r.first_run..r.first_run + r.runs))))
            .collect();
        assemble_chunks(&sources, &runs_tmp, &study, &plan).with_context(|| {
            format!(
                "{}: assembling {table} from its chunks (they are kept: run the same command again to resume)",
                dir.display()
            )
        })?;
        let counts = crate::output::table_counts(&runs_tmp)?;
        if opts.shard.is_none() {
            let mut summary = summary_frame(&runs_tmp, &study)?;
            let tmp = rd.temp(results::SUMMARY_TABLE);
            files.push((results::SUMMARY_TABLE, tmp.clone()));
            write_parquet_file(&mut summary, &tmp)?;
            super::analyze::stage_analyses(&dir, &runs_tmp, &study, &mut files, &mut obsolete)?;
            // A run replacing a tune's folder (with --force) removes the tune's
            // own files: a certificate the new tables do not back is not left.
            obsolete.extend([super::TUNE_SUMMARY, super::TUNE_TABLE, super::TUNED_STUDY]);
        }
        Ok(counts)
    })();
    let (passed, diverged) = match staged {
        Ok(c) => c,
        Err(e) => {
            let _ = std::fs::remove_file(&runs_tmp);
            for (_, tmp) in &files {
                let _ = std::fs::remove_file(tmp);
            }
            return Err(e);
        }
    };
    files.insert(0, (table.as_str(), runs_tmp));
    let manifest = Manifest::new(&study.name, &hash, runs_n)
        .part(opts.shard, range.start, total)
        .timed(started, elapsed, runs_n - done)
        .threads(threads)
        .counts(passed, diverged);
    let manifest = rd.commit(&files, &obsolete, &manifest_name, manifest).map_err(refusal)?;
    // The committed table holds the rows now; the chunks are spent.
    rd.remove_chunks(opts.shard.map(|_| range.clone()));
    drop(_locks);
    if !opts.quiet {
        if opts.shard.is_none() {
            eprint!("{}", gain_set_lines(&rd.file(results::SUMMARY_TABLE), &study));
        }
        let ran = runs_n - done;
        let speed = if ran == 0 {
            format!("all {} resumed from chunks, none run again", thousands(done))
        } else if done > 0 {
            format!(
                "{} run in {elapsed:.1} s, {:.0} runs/s on {threads} threads; {} resumed from chunks",
                thousands(ran),
                manifest.runs_per_s,
                thousands(done)
            )
        } else {
            format!("{elapsed:.1} s, {:.0} runs/s on {threads} threads", manifest.runs_per_s)
        };
        eprintln!(
            "{}: {} runs ({speed}), {} passed, {} diverged → {}",
            study.name,
            thousands(manifest.runs),
            thousands(manifest.passed),
            thousands(manifest.diverged),
            runs_path.display()
        );
    }
    if let Some(rdir) = rdir {
        super::report(&dir, &rdir)?;
        if !opts.quiet {
            eprintln!("report: {}", rdir.join("index.html").display());
        }
    }
    Ok(RunSummary { dir, manifest, study, resumed: done })
}
