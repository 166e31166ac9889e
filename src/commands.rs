//! What each subcommand does: reading studies, running them, writing the
//! result folder, checking tolerances, re-running and merging. The command
//! line (`cli`) only parses arguments and calls these.
//!
//! This is the application edge: like `cli`, it adds context to errors with
//! anyhow, while the modules below it return typed errors ([`StudyError`],
//! polars errors, [`crate::report::ReportError`]). Bad input is an
//! [`InputError`] (exit code 2).

use std::fmt::Write as _;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use polars::prelude::{DataFrame, DataType};
use serde::{Deserialize, Serialize};

use crate::control::Gains;
use crate::metrics::{METRIC_NAMES, Metrics};
use crate::model::Scenario;
use crate::output::{self, read_parquet, runs_frame, summary_frame, wilson, write_parquet, write_trace};
use crate::report;
use crate::sim::{RunOutcome, simulate_scenario};
use crate::study::sampling::{NOISE_STREAM, stream};
use crate::study::{Plan, Progress, RunRow, Study, StudyError, Violation, run_one, run_range};

/// Bad input (exit code 2): the message says the file, key and reason.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

impl From<StudyError> for InputError {
    fn from(e: StudyError) -> Self {
        InputError(e.to_string())
    }
}

fn input_err(msg: impl Into<String>) -> anyhow::Error {
    InputError(msg.into()).into()
}

/// Loads a study file, mapping every problem to an [`InputError`].
pub fn load_study(path: &Path) -> Result<Study> {
    Study::load(path).map_err(|e| InputError::from(e).into())
}

/// Progress on stderr: an indicatif bar on a terminal, a plain line every
/// 10 % (at most every 5 s) otherwise, nothing when quiet.
pub struct Reporter {
    bar: Option<ProgressBar>,
    plain: Option<Mutex<(Instant, u64)>>,
    done: AtomicU64,
    total: u64,
    label: String,
}

impl Reporter {
    /// A reporter for `total` runs.
    pub fn new(total: u64, label: &str, quiet: bool) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = (!quiet && terminal).then(|| {
            let pb = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            pb.set_style(
                ProgressStyle::with_template(
                    "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} runs ({per_sec}, eta {eta})",
                )
                .expect("valid template"),
            );
            pb.set_prefix(label.to_string());
            pb
        });
        let plain = (!quiet && !terminal).then(|| Mutex::new((Instant::now(), 0)));
        Reporter { bar, plain, done: AtomicU64::new(0), total, label: label.to_string() }
    }

    /// Ends the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
}

impl Progress for Reporter {
    fn advance(&self, runs: u64) {
        let done = self.done.fetch_add(runs, Ordering::Relaxed) + runs;
        if let Some(b) = &self.bar {
            b.inc(runs);
        }
        if let Some(p) = &self.plain {
            let mut state = p.lock().expect("progress lock");
            let step = (self.total / 10).max(1);
            if done == self.total
                || (done >= state.1 + step && state.0.elapsed() >= Duration::from_secs(5))
                || done >= state.1 + 5 * step
            {
                eprintln!(
                    "{}: {done}/{} runs ({:.0} %)",
                    self.label,
                    self.total,
                    100.0 * done as f64 / self.total.max(1) as f64
                );
                *state = (Instant::now(), done);
            }
        }
    }
}

/// A UTC timestamp in RFC 3339 form.
pub fn utc_iso(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Howard Hinnant's civil-from-days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// Which part of a study one process runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based shard index.
    pub index: u64,
    /// Number of shards.
    pub count: u64,
}

/// Array-index variables of common schedulers, and whether each is 1-based.
pub const SCHEDULER_VARS: [(&str, bool); 5] = [
    ("SLURM_ARRAY_TASK_ID", false),
    ("PBS_ARRAY_INDEX", false),
    ("SGE_TASK_ID", true),
    ("LSB_JOBINDEX", true),
    ("JOB_COMPLETION_INDEX", false),
];

impl Shard {
    /// Parses `I/N`, `auto/N`, `N` (auto) or `auto` (index and count from the
    /// scheduler: the count from `SLURM_ARRAY_TASK_COUNT`), reading the index
    /// of `auto` from the scheduler's environment through `env`.
    pub fn parse(spec: &str, env: impl Fn(&str) -> Option<String>) -> Result<Shard, String> {
        let slurm_count = env("SLURM_ARRAY_TASK_COUNT");
        let (i, n) = match spec.split_once('/') {
            Some(parts) => parts,
            None if spec == "auto" => match slurm_count.as_deref() {
                Some(c) => ("auto", c),
                None => {
                    return Err("--shard auto: give the shard count (auto/N); SLURM_ARRAY_TASK_COUNT is not set".into());
                }
            },
            None => ("auto", spec),
        };
        let count: u64 = n.trim().parse().map_err(|_| format!("--shard {spec}: `{n}` is not a shard count"))?;
        if count == 0 {
            return Err(format!("--shard {spec}: the shard count must be >= 1"));
        }
        let index = if i == "auto" {
            let (var, value, one_based) =
                SCHEDULER_VARS.iter().find_map(|(v, one)| env(v).map(|x| (*v, x, *one))).ok_or_else(|| {
                    format!(
                        "--shard {spec}: no array index in the environment (looked for {})",
                        SCHEDULER_VARS.map(|v| v.0).join(", ")
                    )
                })?;
            let raw: u64 =
                value.trim().parse().map_err(|_| format!("--shard {spec}: {var}={value} is not an index"))?;
            if one_based {
                raw.checked_sub(1).ok_or_else(|| format!("--shard {spec}: {var}=0 but it counts from 1"))?
            } else {
                raw
            }
        } else {
            i.parse().map_err(|_| format!("--shard {spec}: `{i}` is not a shard index"))?
        };
        if index >= count {
            return Err(format!(
                "--shard {spec}: index {index} is not below the count {count} (indices run 0..{})",
                count - 1
            ));
        }
        Ok(Shard { index, count })
    }

    /// This shard's contiguous range of run indices out of `total`.
    pub fn range(&self, total: u64) -> std::ops::Range<u64> {
        let at = |i: u64| ((total as u128 * i as u128) / self.count as u128) as u64;
        at(self.index)..at(self.index + 1)
    }

    fn suffix(&self) -> String {
        format!("{}-of-{}", self.index, self.count)
    }
}

/// `manifest.json` (or `manifest-I-of-N.json` for a shard).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Manifest {
    /// Always "forcesweep".
    pub tool: String,
    /// Tool version.
    pub version: String,
    /// Study name.
    pub study: String,
    /// BLAKE3 of the resolved study.
    pub study_hash: String,
    /// Runs in this table.
    pub runs: u64,
    /// First run index of this table.
    pub first_run: u64,
    /// Runs in the whole study.
    pub total_runs: u64,
    /// The shard, if this is one.
    pub shard: Option<Shard>,
    /// Start time (UTC).
    pub started: String,
    /// End time (UTC).
    pub finished: String,
    /// Wall time (s).
    pub elapsed_s: f64,
    /// Worker threads.
    pub threads: usize,
    /// Runs per second of wall time.
    pub runs_per_s: f64,
    /// Runs that diverged.
    pub diverged: u64,
    /// Runs that passed.
    pub passed: u64,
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

/// Removes temporary files a killed earlier run left in `dir`.
fn remove_stale_temps(dir: &Path) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') && name.ends_with(".tmp") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// Writes `text` to `path` atomically.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    let tmp = output::temp_path(path);
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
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

/// Formats a metric for printing: shortest round-trip form, `null` if absent.
pub fn fmt_value(v: Option<f64>) -> String {
    v.map_or_else(|| "null".to_string(), |x| format!("{x}"))
}

/// The metrics of one outcome, one `name value` line each.
pub fn metrics_table(o: &RunOutcome) -> String {
    let mut s = String::new();
    for name in METRIC_NAMES {
        let _ = writeln!(s, "{name:<22} {}", fmt_value(o.metrics.get(name)));
    }
    let _ = writeln!(s, "{:<22} {}", "diverged", o.diverged);
    s
}

/// `forcesweep simulate`: one run of a scenario; prints its metrics and
/// optionally writes its trace.
pub fn simulate(scenario: &Scenario, gains: &Gains, seed: u64, trace: Option<&Path>) -> Result<String> {
    scenario.validate().map_err(|e| input_err(format!("--{}: {}", e.key.replace('_', "-"), e.reason)))?;
    gains.validate().map_err(|(k, r)| input_err(format!("--{}: {r}", k.replace('_', "-"))))?;
    crate::sim::Reference::new(scenario).map_err(input_err)?;
    let mut rows = Vec::new();
    let out = simulate_scenario(scenario, gains, stream(seed, NOISE_STREAM), trace.is_some().then_some(&mut rows));
    if let Some(path) = trace {
        write_trace(&rows, path).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(metrics_table(&out))
}

/// One row of a runs table, read back.
pub struct TableRow {
    /// Run index.
    pub run: u64,
    /// The run's seed.
    pub seed: u64,
    /// Gain-set name.
    pub gain_set: String,
    /// Metrics and divergence.
    pub outcome: RunOutcome,
    /// The stored `pass`.
    pub pass: bool,
}

/// Every row of a runs table (each column read once).
pub fn table_rows(df: &DataFrame) -> Result<Vec<TableRow>> {
    let mut metric_cols = std::collections::HashMap::new();
    for name in METRIC_NAMES {
        metric_cols.insert(name, df.column(name)?.cast(&DataType::Float64)?.f64()?.clone());
    }
    let (runs, seeds) = (df.column("run")?.u64()?, df.column("seed")?.u64()?);
    let names = df.column("gain_set")?.str()?;
    let (diverged, pass) = (df.column("diverged")?.bool()?, df.column("pass")?.bool()?);
    Ok((0..df.height())
        .map(|i| TableRow {
            run: runs.get(i).unwrap_or(0),
            seed: seeds.get(i).unwrap_or(0),
            gain_set: names.get(i).unwrap_or("").to_string(),
            outcome: RunOutcome {
                metrics: Metrics::from_values(|name| metric_cols[name].get(i)),
                diverged: diverged.get(i).unwrap_or(false),
            },
            pass: pass.get(i).unwrap_or(false),
        })
        .collect())
}

/// Loads the resolved study of a result folder.
pub fn load_results_study(dir: &Path) -> Result<Study> {
    let path = dir.join("study.toml");
    if !path.exists() {
        return Err(input_err(format!(
            "{}: no study.toml here; is this a result folder written by `forcesweep run`?",
            dir.display()
        )));
    }
    load_study(&path)
}

/// `forcesweep rerun`: re-simulates run `run` from the resolved study alone,
/// prints its metrics and compares them with its row.
pub fn rerun(dir: &Path, run: u64, trace: Option<&Path>) -> Result<(String, bool)> {
    let study = load_results_study(dir)?;
    if run >= study.total_runs() {
        return Err(input_err(format!("--run {run}: the study has runs 0..{}", study.total_runs() - 1)));
    }
    let plan = Plan::new(&study);
    let mut rows = Vec::new();
    let row = run_one(&study, &plan, run, trace.is_some().then_some(&mut rows));
    if let Some(path) = trace {
        write_trace(&rows, path).with_context(|| format!("writing {}", path.display()))?;
    }
    let mut text =
        format!("run {run} of {} (seed {}, gain set {})\n", study.name, row.seed, study.gains[row.gain].name);
    let s = plan.scenario(run / study.gains.len() as u64);
    for (name, _) in &study.vary {
        let _ = writeln!(text, "{name:<22} {}", s.get(name).expect("known parameter"));
    }
    text.push_str(&metrics_table(&row.outcome));
    let _ = writeln!(text, "{:<22} {}", "pass", row.pass);
    let table = dir.join("runs.parquet");
    let mut same = true;
    if table.exists() {
        let rows = table_rows(&read_parquet(&table)?)?;
        match rows.into_iter().find(|r| r.run == run) {
            Some(stored) => {
                same = bits(&stored.outcome) == bits(&row.outcome) && stored.pass == row.pass;
                let verdict = if same { "identical, bit for bit, to its row in" } else { "DIFFERENT from its row in" };
                let _ = writeln!(text, "{verdict} {}", table.display());
            }
            None => {
                let _ = writeln!(text, "run {run} is not in {}", table.display());
            }
        }
    }
    Ok((text, same))
}

/// A comparable bit pattern of an outcome.
pub fn bits(o: &RunOutcome) -> Vec<Option<u64>> {
    let mut v: Vec<Option<u64>> = METRIC_NAMES.iter().map(|m| o.metrics.get(m).map(f64::to_bits)).collect();
    v.push(Some(u64::from(o.diverged)));
    v
}

/// One failing run, for `check`.
#[derive(Clone, Debug)]
pub struct Failure {
    /// Run index.
    pub run: u64,
    /// Its seed.
    pub seed: u64,
    /// Gain set name.
    pub gain_set: String,
    /// Varied parameters and values.
    pub params: Vec<(String, f64)>,
    /// Broken bounds, worst first.
    pub violations: Vec<Violation>,
}

impl Failure {
    fn severity(&self) -> f64 {
        self.violations.iter().map(Violation::severity).fold(0.0, f64::max)
    }

    fn message(&self) -> String {
        self.violations
            .iter()
            .map(|v| match (v.metric.as_str(), v.value) {
                ("diverged", _) => "diverged".to_string(),
                (m, None) => format!("{m} = null (never reached), bound {}", v.bound),
                (m, Some(x)) => format!("{m} = {x} exceeds {} ({:.2}x)", v.bound, v.severity()),
            })
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// What `check` found.
pub struct CheckReport {
    /// Text to print.
    pub text: String,
    /// Whether the gate passed.
    pub ok: bool,
}

/// Options of `check`.
#[derive(Clone, Debug, Default)]
pub struct CheckOptions {
    /// Check these existing results instead of running.
    pub results: Option<PathBuf>,
    /// Write a JUnit XML report here.
    pub junit: Option<PathBuf>,
    /// Most failing runs to print.
    pub max_lines: usize,
    /// Worker threads.
    pub threads: usize,
    /// Output folder when running.
    pub out: Option<PathBuf>,
    /// No progress.
    pub quiet: bool,
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// `forcesweep check`: exit 0 only when every run passes (or, with
/// `min_pass_rate`, when the Wilson lower bound of the pass rate exceeds it).
pub fn check(study_path: Option<&Path>, opts: &CheckOptions) -> Result<CheckReport> {
    let (study, dir, rows) = match &opts.results {
        Some(dir) => {
            let study = match study_path {
                Some(p) => load_study(p)?,
                None => load_results_study(dir)?,
            };
            let table = dir.join("runs.parquet");
            if !table.exists() {
                return Err(input_err(format!(
                    "{}: no runs.parquet (run the study first, or merge its shards)",
                    dir.display()
                )));
            }
            let rows = table_rows(&read_parquet(&table)?)?
                .into_iter()
                .map(|t| {
                    let gain = study.gains.iter().position(|g| g.name == t.gain_set).unwrap_or(0);
                    // Judge against this study's tolerance, not the stored `pass`.
                    let pass = study.tolerance.passes(&t.outcome);
                    RunRow { run: t.run, seed: t.seed, gain, outcome: t.outcome, pass }
                })
                .collect();
            (study, dir.clone(), rows)
        }
        None => {
            let path = study_path.ok_or_else(|| input_err("check: give a study file or --results DIR"))?;
            let ro = RunOptions {
                out: opts.out.clone(),
                threads: opts.threads,
                force: true,
                no_report: true,
                quiet: opts.quiet,
                ..RunOptions::default()
            };
            let r = run(path, &ro)?;
            (r.study, r.dir, r.rows)
        }
    };
    let plan = Plan::new(&study);
    let g = study.gains.len() as u64;
    let mut failures: Vec<Failure> = rows
        .iter()
        .filter(|r| !r.pass)
        .map(|r| {
            let s = plan.scenario(r.run / g);
            Failure {
                run: r.run,
                seed: r.seed,
                gain_set: study.gains[r.gain].name.clone(),
                params: study.vary.iter().map(|(n, _)| (n.clone(), s.get(n).expect("known"))).collect(),
                violations: {
                    let mut v = study.tolerance.violations(&r.outcome);
                    v.sort_by(|a, b| b.severity().total_cmp(&a.severity()));
                    v
                },
            }
        })
        .collect();
    failures.sort_by(|a, b| b.severity().total_cmp(&a.severity()).then(a.run.cmp(&b.run)));

    let n = rows.len() as u64;
    let passed = n - failures.len() as u64;
    let conf = study.tolerance.confidence;
    let (lo, hi) = wilson(passed, n, conf);
    let ok = match study.tolerance.min_pass_rate {
        Some(min) => lo > min,
        None => failures.is_empty(),
    };
    let mut text = String::new();
    let bounds: Vec<String> = study.tolerance.bounds.iter().map(|(m, b)| format!("|{m}| <= {b}")).collect();
    let _ = writeln!(
        text,
        "{}: {passed} of {n} runs pass ({}; not diverged); pass rate {:.4}, {:.0} % Wilson interval [{lo:.4}, {hi:.4}]",
        study.name,
        if bounds.is_empty() { "no bounds".to_string() } else { bounds.join(", ") },
        passed as f64 / n.max(1) as f64,
        conf * 100.0
    );
    let dir_s = dir.display().to_string();
    for f in failures.iter().take(opts.max_lines) {
        let params: Vec<String> = f.params.iter().map(|(k, v)| format!("{k}={v}")).collect();
        let _ = writeln!(
            text,
            "FAIL run {} (seed {}, gain_set {}{}{}): {}",
            f.run,
            f.seed,
            f.gain_set,
            if params.is_empty() { "" } else { ", " },
            params.join(", "),
            f.message()
        );
        let _ = writeln!(text, "     reproduce: forcesweep rerun {dir_s} --run {}", f.run);
    }
    if failures.len() > opts.max_lines {
        let _ = writeln!(
            text,
            "... and {} more failing runs ({} of {n} fail in all)",
            failures.len() - opts.max_lines,
            failures.len()
        );
    }
    match study.tolerance.min_pass_rate {
        Some(min) => {
            let _ = writeln!(
                text,
                "gate: lower {:.0} % Wilson bound {lo:.4} {} min_pass_rate {min} → {}",
                conf * 100.0,
                if lo > min { ">" } else { "<=" },
                if ok { "PASS" } else { "FAIL" }
            );
        }
        None => {
            let _ = writeln!(text, "gate: every run must pass → {}", if ok { "PASS" } else { "FAIL" });
        }
    }
    if let Some(path) = &opts.junit {
        let by_run: std::collections::HashMap<u64, &Failure> = failures.iter().map(|f| (f.run, f)).collect();
        let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
        let _ = writeln!(x, "<testsuites name=\"forcesweep\" tests=\"{n}\" failures=\"{}\">", failures.len());
        let _ = writeln!(
            x,
            "  <testsuite name=\"{}\" tests=\"{n}\" failures=\"{}\">",
            xml_escape(&study.name),
            failures.len()
        );
        for r in &rows {
            let name = format!("run {} (seed {})", r.run, r.seed);
            let class = format!("{}.{}", study.name, study.gains[r.gain].name);
            match by_run.get(&r.run) {
                None => {
                    let _ = writeln!(
                        x,
                        "    <testcase classname=\"{}\" name=\"{}\"/>",
                        xml_escape(&class),
                        xml_escape(&name)
                    );
                }
                Some(f) => {
                    let msg = f.message();
                    let _ = writeln!(
                        x,
                        "    <testcase classname=\"{}\" name=\"{}\">",
                        xml_escape(&class),
                        xml_escape(&name)
                    );
                    let _ = writeln!(
                        x,
                        "      <failure message=\"{}\">{}\nreproduce: forcesweep rerun {} --run {}</failure>",
                        xml_escape(&msg),
                        xml_escape(&msg),
                        xml_escape(&dir_s),
                        f.run
                    );
                    x.push_str("    </testcase>\n");
                }
            }
        }
        x.push_str("  </testsuite>\n</testsuites>\n");
        write_text(path, &x)?;
    }
    Ok(CheckReport { text, ok })
}

/// `forcesweep merge`: checks that the folder holds every shard of one study
/// exactly once, then writes `runs.parquet`, `summary.parquet`, the manifest
/// and (unless `no_report`) the report.
pub fn merge(dir: &Path, no_report: bool, report_dir: Option<&Path>) -> Result<PathBuf> {
    let study = load_results_study(dir)?;
    let hash = study.hash();
    let mut shards: Vec<(Shard, Manifest)> = Vec::new();
    let mut counts = std::collections::BTreeSet::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let name = e?.file_name().to_string_lossy().into_owned();
        let Some(mid) = name.strip_prefix("manifest-").and_then(|r| r.strip_suffix(".json")) else {
            continue;
        };
        let path = dir.join(&name);
        let m: Manifest = serde_json::from_str(&std::fs::read_to_string(&path)?)
            .with_context(|| format!("reading {}", path.display()))?;
        let Some(s) = m.shard else { bail!("{}: not a shard manifest", path.display()) };
        if format!("{}-of-{}", s.index, s.count) != mid {
            bail!("{}: names shard {mid} but holds shard {}-of-{}", path.display(), s.index, s.count);
        }
        if m.study_hash != hash {
            bail!(
                "{}: shard of another study (hash {} ≠ {hash} of {}/study.toml)",
                path.display(),
                m.study_hash,
                dir.display()
            );
        }
        counts.insert(s.count);
        shards.push((s, m));
    }
    if shards.is_empty() {
        bail!("{}: no shard manifests (manifest-I-of-N.json) to merge", dir.display());
    }
    if counts.len() > 1 {
        bail!("{}: shards of different splits ({:?} shards); keep one split", dir.display(), counts);
    }
    let count = *counts.first().expect("one count");
    shards.sort_by_key(|(s, _)| s.index);
    let missing: Vec<String> =
        (0..count).filter(|i| !shards.iter().any(|(s, _)| s.index == *i)).map(|i| i.to_string()).collect();
    if !missing.is_empty() {
        bail!(
            "{}: shard(s) {} of {count} missing or not finished (no manifest-I-of-{count}.json); rerun them with --shard I/{count}",
            dir.display(),
            missing.join(", ")
        );
    }
    let total = study.total_runs();
    let mut frames = Vec::new();
    for (s, m) in &shards {
        let range = s.range(total);
        let path = dir.join(format!("runs-{}.parquet", s.suffix()));
        let df =
            read_parquet(&path).with_context(|| format!("shard {} of {count}: reading {}", s.index, path.display()))?;
        if df.height() as u64 != range.end - range.start || m.first_run != range.start {
            bail!(
                "{}: holds {} rows from run {}, expected runs {}..{}",
                path.display(),
                df.height(),
                m.first_run,
                range.start,
                range.end
            );
        }
        frames.push(df);
    }
    let mut all = frames.remove(0);
    for f in &frames {
        all.vstack_mut(f)?;
    }
    all.rechunk_mut();
    remove_stale_temps(dir);
    let _ = std::fs::remove_file(dir.join("manifest.json"));
    let runs_path = dir.join("runs.parquet");
    write_parquet(&mut all, &runs_path)?;
    let mut summary = summary_frame(&runs_path, &study)?;
    write_parquet(&mut summary, &dir.join("summary.parquet"))?;
    let elapsed: f64 = shards.iter().map(|(_, m)| m.elapsed_s).sum();
    let manifest = Manifest {
        tool: "forcesweep".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        study: study.name.clone(),
        study_hash: hash,
        runs: total,
        first_run: 0,
        total_runs: total,
        shard: None,
        started: shards.iter().map(|(_, m)| m.started.clone()).min().unwrap_or_default(),
        finished: utc_iso(SystemTime::now()),
        elapsed_s: elapsed,
        threads: shards.iter().map(|(_, m)| m.threads).sum(),
        runs_per_s: total as f64 / elapsed.max(1e-9),
        diverged: shards.iter().map(|(_, m)| m.diverged).sum(),
        passed: shards.iter().map(|(_, m)| m.passed).sum(),
    };
    write_text(&dir.join("manifest.json"), &serde_json::to_string_pretty(&manifest)?)?;
    if !no_report {
        let rdir = report_dir.map(Path::to_path_buf).unwrap_or_else(|| Path::new("report").join(&study.name));
        report::write_report(dir, &rdir)?;
    }
    Ok(runs_path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso_dates() {
        assert_eq!(utc_iso(UNIX_EPOCH), "1970-01-01T00:00:00Z");
        assert_eq!(utc_iso(UNIX_EPOCH + Duration::from_secs(1_781_000_000)), "2026-06-09T10:13:20Z");
    }

    #[test]
    fn shards_cover_the_runs_once() {
        let env = |_: &str| None;
        let total = 103;
        let mut next = 0;
        for i in 0..4 {
            let r = Shard::parse(&format!("{i}/4"), env).unwrap().range(total);
            assert_eq!(r.start, next);
            next = r.end;
        }
        assert_eq!(next, total);
        assert!(Shard::parse("4/4", env).is_err());
        assert!(Shard::parse("auto/4", env).is_err());
    }

    #[test]
    fn auto_shards_read_the_scheduler() {
        let slurm = |k: &str| (k == "SLURM_ARRAY_TASK_ID").then(|| "2".to_string());
        assert_eq!(Shard::parse("auto/4", slurm).unwrap(), Shard { index: 2, count: 4 });
        let lsf = |k: &str| (k == "LSB_JOBINDEX").then(|| "1".to_string());
        assert_eq!(Shard::parse("4", lsf).unwrap(), Shard { index: 0, count: 4 });
        let k8s = |k: &str| (k == "JOB_COMPLETION_INDEX").then(|| "3".to_string());
        assert_eq!(Shard::parse("auto/4", k8s).unwrap().index, 3);
        let array = |k: &str| match k {
            "SLURM_ARRAY_TASK_ID" => Some("5".to_string()),
            "SLURM_ARRAY_TASK_COUNT" => Some("8".to_string()),
            _ => None,
        };
        assert_eq!(Shard::parse("auto", array).unwrap(), Shard { index: 5, count: 8 });
        assert!(Shard::parse("auto", slurm).is_err());
    }
}
