//! What each subcommand does: reading studies, running them, writing the
//! result folder, checking tolerances, re-running and merging. The command
//! line (`cli`) only parses arguments and calls these.
//!
//! This is the application edge: like `cli`, it adds context to errors with
//! anyhow, while the modules below it return typed errors ([`StudyError`],
//! polars errors, [`crate::report::ReportError`]). Bad input is an
//! [`InputError`] (exit code 2).

mod analyze;
mod check;
mod compare;
mod estimate;
mod exit;
mod merge;
mod printer;
mod report;
mod rerun;
mod run;
mod search;
mod simulate;
mod tune;

use std::fmt::Write as _;
use std::ops::Range;
use std::path::Path;

use anyhow::Result;

pub use analyze::analyze;
pub use check::{CheckOptions, CheckReport, Failure, check};
pub use compare::{Baseline, CompareOptions, CompareReport, Pairing, compare};
pub use estimate::{EstimateOptions, EstimatePlan, EstimateSummary, estimate, estimate_plan};
pub use exit::ExitStatus;
pub use merge::merge;
pub use printer::Printer;
pub use report::report;
pub use rerun::rerun;
pub use run::{ProgressHandle, RunOptions, RunSummary, run};
pub use search::{SearchOptions, SearchSummary, search, search_plan};
pub use simulate::simulate;
pub use tune::{TUNE_SUMMARY, TUNE_TABLE, TUNED_STUDY, TuneOptions, TuneSummary, tune_plan, tune_study};

use crate::output::columns;
pub use crate::output::manifest::{Manifest, utc_iso};
use crate::output::read_parquet;
pub use crate::output::rows::table_rows;
pub use crate::study::shard::{SCHEDULER_VARS, Shard};

use crate::metrics::Metric;
use crate::output::kind::FolderKind;
use crate::output::results::{self, ResultsError, Transaction};
use crate::sim::RunOutcome;
use crate::study::{RunRow, Study, StudyError};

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

/// The folder options every writing command shares (`run`, `check`,
/// `search`, `tune`, `estimate`), with their defaults decided here:
/// `results/<name><suffix>` and `report/<name><suffix>`, the suffix being
/// the command's (none for `run`, `-search`, `-tune`, `-estimate`).
#[derive(Clone, Debug, Default)]
pub struct FolderOptions {
    /// Output folder (default `results/<name><suffix>`).
    pub out: Option<std::path::PathBuf>,
    /// Worker threads (0: all cores).
    pub threads: usize,
    /// Skip the report.
    pub no_report: bool,
    /// Report folder (default `report/<name><suffix>`).
    pub report_dir: Option<std::path::PathBuf>,
    /// No progress output.
    pub quiet: bool,
    /// Replace this command's finished results in the folder.
    pub force: bool,
}

impl FolderOptions {
    /// The output folder of a `kind` command on `study`.
    pub fn out_dir(&self, study: &Study, kind: crate::output::kind::FolderKind) -> std::path::PathBuf {
        self.out.clone().unwrap_or_else(|| Path::new("results").join(format!("{}{}", study.name, kind.suffix())))
    }

    /// The report folder of a `kind` command on `study` (`None` with `--no-report`).
    pub fn report(&self, study: &Study, kind: crate::output::kind::FolderKind) -> Option<std::path::PathBuf> {
        (!self.no_report).then(|| report_dir_for(self.report_dir.as_deref(), &study.name, kind))
    }

    /// The printer of the command's status lines (silent with `quiet`).
    pub fn printer(&self) -> Printer {
        Printer::new(self.quiet)
    }
}

/// The report folder of a `kind` folder of the study `name`: `given`, or
/// `report/<name><suffix>`.
pub fn report_dir_for(given: Option<&Path>, name: &str, kind: FolderKind) -> std::path::PathBuf {
    given
        .map(Path::to_path_buf)
        .unwrap_or_else(|| Path::new(crate::report::REPORT_ROOT).join(format!("{name}{}", kind.suffix())))
}

/// Begins the write of a `kind` command of one manifest (`search`,
/// `estimate`) of `study` into `dir`: claims and locks the folder (see
/// [`Transaction::begin`]), refuses a finished one of this kind without
/// `force`, and clears what killed writers left.
pub(crate) fn begin(dir: &Path, kind: FolderKind, study: &Study, force: bool) -> Result<Transaction> {
    let tx = Transaction::begin(dir, kind, &format!("{} of study {}", kind.command(), study.name)).map_err(refusal)?;
    tx.refuse_finished(&study.hash(), force).map_err(refusal)?;
    tx.clear_stale(None);
    Ok(tx)
}

/// `p` made absolute and normalised without touching the file system
/// (`.` dropped, `..` taken back), so a folder not yet made compares.
fn lexical(p: &Path) -> std::path::PathBuf {
    let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let mut out = std::path::PathBuf::new();
    for c in abs.components() {
        match c {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    out
}

/// Refuses, before anything runs or is written, the output folder `out`
/// and report folder `report` a command cannot write (see
/// [`check_folders`] and [`results::check_report_target`]).
pub(crate) fn check_targets(out: &Path, report: Option<&Path>) -> Result<()> {
    check_folders(out, report)?;
    if let Some(r) = report {
        results::check_report_target(r).map_err(refusal)?;
    }
    Ok(())
}

/// Refuses, before anything runs or is written, an output or report folder
/// whose path is not UTF-8 (the tables name their files in UTF-8) and a
/// report folder that is the output folder or inside it (the next report
/// would replace the results).
pub(crate) fn check_folders(out: &Path, report: Option<&Path>) -> Result<()> {
    for (flag, p) in [("--out", Some(out)), ("--report-dir", report)] {
        if let Some(p) = p
            && p.to_str().is_none()
        {
            return Err(input_err(format!("{flag} {}: is not valid UTF-8; give a UTF-8 path", p.display())));
        }
    }
    if let Some(r) = report {
        let (o, rl) = (lexical(out), lexical(r));
        let real = |p: &Path| std::fs::canonicalize(p).ok();
        if rl.starts_with(&o) || real(r).zip(real(out)).is_some_and(|(a, b)| a.starts_with(b)) {
            return Err(input_err(format!(
                "--report-dir {}: is inside the results folder {} (or is it); a report needs a folder of its own",
                r.display(),
                out.display()
            )));
        }
    }
    Ok(())
}

/// Loads a study file, mapping every problem to an [`InputError`].
pub fn load_study(path: &Path) -> Result<Study> {
    Study::load(path).map_err(|e| InputError::from(e).into())
}

/// Writes `text` to `path` atomically.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    results::write_atomic(path, text.as_bytes()).map_err(refusal)
}

/// A results-folder error for the command line: a refusal is bad input
/// (exit 2), an I/O failure is not.
pub(crate) fn refusal(e: ResultsError) -> anyhow::Error {
    match e {
        ResultsError::Refused(m) => InputError(m.to_string()).into(),
        io => io.into(),
    }
}

/// `forcesweep rerun DIR --run N`, quoted for a shell.
pub fn rerun_line(dir: &Path, run: u64) -> String {
    let d = dir.display().to_string();
    crate::output::shell_line(&["forcesweep", "rerun", d.as_str(), "--run", &run.to_string()])
}

/// Formats a metric for printing: shortest round-trip form, `null` if absent.
pub fn fmt_value(v: Option<f64>) -> String {
    v.map_or_else(|| "null".to_string(), |x| format!("{x}"))
}

/// The metrics of one outcome, one `name value` line each.
pub fn metrics_table(o: &RunOutcome) -> String {
    let mut s = String::new();
    for &m in Metric::ALL {
        let _ = writeln!(s, "{:<22} {}", m.name(), fmt_value(o.metrics.get(m)));
    }
    let _ = writeln!(s, "{:<22} {}", "diverged", o.diverged());
    if let Some(why) = o.failure() {
        let _ = writeln!(s, "{:<22} {why}", "status");
    }
    s
}

/// Loads the resolved study of a result folder.
pub fn load_results_study(dir: &Path) -> Result<Study> {
    results::load_folder_study(dir).map_err(refusal)
}

/// A complete results folder, verified against its manifest: the study it
/// holds and the manifest.
pub fn open_results(dir: &Path) -> Result<(Study, Manifest)> {
    open_results_except(dir, &[])
}

/// [`open_results`], allowing the `derived` tables to be missing or changed.
pub(crate) fn open_results_except(dir: &Path, derived: &[&str]) -> Result<(Study, Manifest)> {
    results::open_complete(dir, derived).map_err(refusal)
}

/// The rows of the verified runs table of `dir`, checked to be exactly the
/// study's runs `0..N`, once each, in order, each with its own gain set,
/// and judged against `study`'s tolerance.
pub fn read_rows(dir: &Path, study: &Study) -> Result<Vec<RunRow>> {
    let table = dir.join(results::RUNS_TABLE);
    check_run_column(&table, study, 0..study.total_runs())?;
    Ok(crate::output::rows::table_rows(&read_parquet(&table)?, study)?)
}

/// Refuses a runs table at `table` whose rows are not exactly `range` of
/// `study`, once each and in order, with the seed and gain set each run
/// index stands for (its `run`, `seed` and `gain_set` columns are read,
/// not the whole table).
pub(crate) fn check_run_column(table: &Path, study: &Study, range: Range<u64>) -> Result<()> {
    let df = crate::output::read_columns(table, &[columns::RUN, columns::SEED, columns::GAIN_SET])?;
    let (runs, seeds, names) =
        (df.column(columns::RUN)?.u64()?, df.column(columns::SEED)?.u64()?, df.column(columns::GAIN_SET)?.str()?);
    let want = range.end - range.start;
    if df.height() as u64 != want {
        return Err(input_err(format!(
            "{}: holds {} rows where runs {}..{} need {want}; the table is not complete",
            table.display(),
            df.height(),
            range.start,
            range.end
        )));
    }
    let g = study.gains.len() as u64;
    let seed_of = |point: u64| crate::study::sampling::seed_of(study, point);
    for (i, want) in range.enumerate() {
        let (run, seed) = (runs.get(i).unwrap_or(u64::MAX), seeds.get(i).unwrap_or(0));
        let name = names.get(i).unwrap_or("");
        if run != want {
            return Err(input_err(format!(
                "{}: run {want} expected, found run {run} (rows missing, duplicated or out of order)",
                table.display()
            )));
        }
        if seed != seed_of(want / g) {
            return Err(input_err(format!(
                "{}: run {want} has seed {seed}, the study's seed rule gives {}: these rows are not this study's",
                table.display(),
                seed_of(want / g)
            )));
        }
        let gain = &study.gains[(want % g) as usize].name;
        if name != gain.as_str() {
            return Err(input_err(format!(
                "{}: run {want} has gain_set `{name}`, the study gives it `{gain}`",
                table.display()
            )));
        }
    }
    Ok(())
}
