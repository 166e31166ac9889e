//! `forcesweep run`.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Instant, SystemTime};

use anyhow::{Context, Result};

use super::{Printer, input_err, load_study, refusal};
use crate::analysis::{GainSetVerdict, thousands};
use crate::output::chunks::{CHUNK_RUNS, ChunkRecord, ChunkWriter, assemble_chunks};
use crate::output::kind::FolderKind;
use crate::output::manifest::Manifest;
use crate::output::results::{self, ResultsDir, Transaction};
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
    /// Output folder, threads, report, progress and --force (replace
    /// finished results, or another study's).
    pub folder: super::FolderOptions,
    /// Run one shard only (no report).
    pub shard: Option<Shard>,
    /// Progress of the runs.
    pub progress: ProgressHandle,
}

impl RunOptions {
    /// Runs quietly into the folder `out`, without a report (a program
    /// driving studies, a test).
    pub fn into_folder(out: impl Into<PathBuf>) -> Self {
        let folder = super::FolderOptions { out: Some(out.into()), no_report: true, quiet: true, ..Default::default() };
        RunOptions { folder, ..RunOptions::default() }
    }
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

/// One line per gain set from the per-gain-set rows of the summary at
/// `summary` ([`GainSetVerdict::lines`]; empty if the summary cannot be read).
pub(crate) fn gain_set_lines(summary: &Path, study: &Study) -> String {
    let Ok(df) = crate::output::read_parquet(summary) else { return String::new() };
    let Ok(counts) = crate::output::summary_failure_counts(&df, study) else { return String::new() };
    let width = study.gains.iter().map(|g| g.name.len()).max().unwrap_or(0);
    study
        .gains
        .iter()
        .zip(counts)
        .map(|(g, c)| GainSetVerdict::new(&g.name, c, &study.tolerance).lines(width))
        .collect()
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
    let folder = &opts.folder;
    let threads = threads_used(folder.threads)?;
    let dir = folder.out_dir(&study, FolderKind::Run);
    let rdir = folder.report(&study, FolderKind::Run).filter(|_| opts.shard.is_none());
    let mut printer = folder.printer();
    super::check_targets(&dir, rdir.as_deref())?;
    let total = study.total_runs();
    let range = opts.shard.map_or(0..total, |s| s.range(total));
    let mut tx = match opts.shard {
        Some(s) => claim_shard(&dir, &study, s, folder.force)?,
        None => claim_whole(&dir, &study, range.clone(), folder.force)?,
    };
    let rd = ResultsDir::new(&dir);
    tx.own_temps_in(&rd.chunks());
    let plan = Plan::new(&study);
    let ran = run_chunks(&rd, &study, &plan, range.clone(), threads, &opts.progress, &mut printer)?;
    let (passed, diverged) = stage_tables(&mut tx, &study, &plan, &ran.records, opts.shard)?;
    let manifest = Manifest::new(&study.name, &study.hash(), ran.runs)
        .part(opts.shard, range.start, total)
        .timed(ran.started, ran.elapsed, ran.runs - ran.resumed)
        .threads(threads)
        .counts(passed, diverged);
    let done = tx.commit(manifest).map_err(refusal)?;
    // The committed table holds the rows now; the chunks are spent.
    rd.remove_chunks(opts.shard.map(|_| range.clone()));
    let manifest = done.manifest.clone();
    drop(done);
    print_outcome(&mut printer, &study, &rd, opts.shard, &ran, &manifest, threads);
    if let Some(rdir) = rdir {
        super::report(&dir, &rdir)?;
        printer.line(format!("report: {}", rdir.join("index.html").display()));
    }
    Ok(RunSummary { dir, manifest, study, resumed: ran.resumed })
}

/// Claims `dir` for one shard of `study`: refused when the shard is
/// already complete (without `force`); only the shard's own stale
/// temporary files are removed. With `force` the chunks of this study
/// already on disk are still this study's runs (each is checked against its
/// record and the study hash), so a killed `--force` run resumes from them.
fn claim_shard(dir: &Path, study: &Study, s: Shard, force: bool) -> Result<Transaction> {
    let doing = format!("run of study {}", study.name);
    let tx =
        Transaction::begin_shard(dir, &doing, &s.suffix(), &study.resolved_toml(), &study.hash()).map_err(refusal)?;
    let table = format!("runs-{}.parquet", s.suffix());
    if tx.file(tx.manifest_name()).exists() && !force {
        return Err(input_err(format!(
            "{}: shard {} of this study is already complete; pass --force to run it again",
            dir.display(),
            s.suffix()
        )));
    }
    tx.clear_stale(Some(&[table.as_str(), tx.manifest_name()]));
    Ok(tx)
}

/// Claims `dir` for the whole of `study` under the exclusive lock:
/// refuses finished results, or another study's, without `force`; names
/// the study in an unfinished folder from the start (so an interrupted run
/// is resumed only by the same study) and removes the chunks outside
/// `range`. With `force` the finished tables stay until the new ones
/// commit, and chunks of this study already on disk are resumed (a chunk of
/// another study fails its record's study hash and is run again).
fn claim_whole(dir: &Path, study: &Study, range: Range<u64>, force: bool) -> Result<Transaction> {
    let tx = Transaction::begin(dir, FolderKind::Run, &format!("run of study {}", study.name)).map_err(refusal)?;
    let rd = ResultsDir::new(dir);
    let hash = study.hash();
    let complete = rd.is_complete();
    let other = rd.study_hash().map_err(refusal)?.filter(|h| *h != hash);
    if !force && (complete || other.is_some()) {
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
    tx.clear_stale(None);
    if !complete && rd.study_hash().map_err(refusal)?.as_deref() != Some(hash.as_str()) {
        results::write_atomic(&rd.file(results::STUDY_FILE), study.resolved_toml().as_bytes()).map_err(refusal)?;
    }
    let keep: Vec<_> = crate::study::chunk_ranges(range, CHUNK_RUNS);
    crate::output::chunks::remove_chunks_except(&rd.chunks(), &keep);
    Ok(tx)
}

/// What running the chunks gave.
pub(super) struct Ran {
    /// Every chunk's record, in run order.
    pub(super) records: Vec<ChunkRecord>,
    /// Runs of the range.
    pub(super) runs: u64,
    /// Of them, found done in chunks (a resume).
    pub(super) resumed: u64,
    /// When the runs started.
    pub(super) started: SystemTime,
    /// Seconds they took.
    pub(super) elapsed: f64,
}

/// Runs the runs of `range` not already in trusted chunks, each chunk
/// committed to disk as it finishes, with progress (`run`, and `tune`'s
/// validation).
pub(super) fn run_chunks(
    rd: &ResultsDir,
    study: &Study,
    plan: &Plan,
    range: Range<u64>,
    threads: usize,
    progress: &ProgressHandle,
    printer: &mut Printer,
) -> Result<Ran> {
    let chunks = rd.completed_chunks(range.clone(), &study.hash());
    let resumed: u64 = chunks.iter().filter_map(|(_, r)| r.as_ref()).map(|r| r.runs).sum();
    let todo: Vec<Range<u64>> = chunks.iter().filter(|(_, r)| r.is_none()).map(|(c, _)| c.clone()).collect();
    let runs = range.end - range.start;
    if resumed > 0 {
        printer.line(format!("resuming: {} of {} runs already done", thousands(resumed), thousands(runs)));
    }
    let started = SystemTime::now();
    let clock = Instant::now();
    let progress = &*progress.0;
    progress.begin(&study.name, runs, resumed);
    let mut writer = ChunkWriter::new(&rd.chunks(), &study.hash()).map_err(refusal)?;
    let result = run_into(study, plan, &todo, CHUNK_RUNS, threads, progress, &mut writer);
    progress.finish();
    result.map_err(|e| anyhow::anyhow!("{}: {e}", rd.path().display()))?;
    let elapsed = clock.elapsed().as_secs_f64();
    let mut records: Vec<ChunkRecord> = chunks.into_iter().filter_map(|(_, r)| r).collect();
    records.append(&mut writer.records);
    records.sort_by_key(|r| r.first_run);
    Ok(Ran { records, runs, resumed, started, elapsed })
}

/// Stages the runs table assembled from the chunks (a shard's
/// `runs-I-of-N.parquet`) and, for the whole study, `study.toml`, the
/// summary and the analyses; returns the passes and divergences. A run
/// replacing a tune's folder (with --force) removes the tune's own files:
/// a certificate the new tables do not back is not left.
fn stage_tables(
    tx: &mut Transaction,
    study: &Study,
    plan: &Plan,
    records: &[ChunkRecord],
    shard: Option<Shard>,
) -> Result<(u64, u64)> {
    let table = shard.map_or(results::RUNS_TABLE.to_string(), |s| format!("runs-{}.parquet", s.suffix()));
    if shard.is_none() {
        tx.stage_bytes(results::STUDY_FILE, study.resolved_toml().as_bytes()).map_err(refusal)?;
    }
    let (runs_tmp, counts) = stage_runs(tx, study, plan, records, &table)?;
    if shard.is_none() {
        let mut summary = summary_frame(&runs_tmp, study)?;
        tx.stage(results::SUMMARY_TABLE, |p| write_parquet_file(&mut summary, p))?;
        super::analyze::stage_analyses(tx, &runs_tmp, study)?;
        for name in [super::TUNE_SUMMARY, super::TUNE_TABLE, super::TUNED_STUDY] {
            tx.obsolete(name);
        }
    }
    Ok(counts)
}

/// Stages the runs table `table` assembled from the chunks of `records`;
/// returns its staged path and its passes and divergences.
pub(super) fn stage_runs(
    tx: &mut Transaction,
    study: &Study,
    plan: &Plan,
    records: &[ChunkRecord],
    table: &str,
) -> Result<(PathBuf, (u64, u64))> {
    let rd = ResultsDir::new(tx.dir());
    crate::output::map_large_allocations();
    let sources: Vec<(u64, u64, PathBuf)> =
        records.iter().map(|r| (r.first_run, r.runs, rd.chunk_path(&(r.first_run..r.first_run + r.runs)))).collect();
    tx.stage(table, |p| -> Result<_> {
        assemble_chunks(&sources, p, study, plan).with_context(|| {
            format!(
                "{}: assembling {table} from its chunks (they are kept: run the same command again to resume)",
                rd.path().display()
            )
        })?;
        Ok((p.to_path_buf(), crate::output::table_counts(p)?))
    })
}

/// What a finished run prints: the gain sets' lines (whole study), then the
/// runs, speed, passes and divergences.
fn print_outcome(
    printer: &mut Printer,
    study: &Study,
    rd: &ResultsDir,
    shard: Option<Shard>,
    ran: &Ran,
    manifest: &Manifest,
    threads: usize,
) {
    if printer.is_quiet() {
        return;
    }
    if shard.is_none() {
        printer.text(&gain_set_lines(&rd.file(results::SUMMARY_TABLE), study));
    }
    let table = rd.file(&shard.map_or(results::RUNS_TABLE.to_string(), |s| format!("runs-{}.parquet", s.suffix())));
    let (done, elapsed) = (ran.resumed, ran.elapsed);
    let fresh = ran.runs - done;
    let speed = if fresh == 0 {
        format!("all {} resumed from chunks, none run again", thousands(done))
    } else if done > 0 {
        format!(
            "{} run in {elapsed:.1} s, {:.0} runs/s on {threads} threads; {} resumed from chunks",
            thousands(fresh),
            manifest.runs_per_s,
            thousands(done)
        )
    } else {
        format!("{elapsed:.1} s, {:.0} runs/s on {threads} threads", manifest.runs_per_s)
    };
    printer.line(format!(
        "{}: {} runs ({speed}), {} passed, {} diverged → {}",
        study.name,
        thousands(manifest.runs),
        thousands(manifest.passed),
        thousands(manifest.diverged),
        table.display()
    ));
}
