//! The command line: clap definitions and dispatch to [`crate::commands`];
//! no logic of its own.

mod progress;

pub use progress::Reporter;

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

use crate::commands::ExitStatus;

use clap::{Arg, ArgMatches, Args, FromArgMatches, Parser, Subcommand, value_parser};

use crate::commands::{self, Baseline, CheckOptions, CompareOptions, InputError, Pairing, RunOptions, Shard};
use crate::control::{Design, GAIN_FIELDS, Gains};
use crate::model::{PARAMS, ParamKind, Scenario};

/// Monte Carlo robustness studies of an RPR arm under force control (hybrid,
/// admittance, impedance, or a law of your own).
#[derive(Parser, Debug)]
#[command(name = "forcesweep", version, about, long_about = None, after_help = "\
`forcesweep STUDY.toml` is short for `forcesweep run STUDY.toml`.\n\
Exit codes: 0 success, 1 `check` found runs out of tolerance or a regression against --baseline (or a rerun differs), 2 bad input, 3 other failure.")]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run every run of a study and write its tables and report.
    Run(RunArgs),
    /// Simulate one run of a scenario and print its metrics.
    Simulate(Box<SimulateArgs>),
    /// Draw the report of a result folder.
    Report {
        /// Result folder (holds runs.parquet, summary.parquet, study.toml).
        results: PathBuf,
        /// Report folder [default: report/<study name>].
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run a study (or read its results) and fail when runs leave tolerance
    /// (or, with --baseline, when it is worse than a baseline).
    Check(CheckArgs),
    /// Compare two gain sets (BASE and CANDIDATE, each DIR or DIR:GAIN_SET),
    /// paired by sample point when both come from the same sample plan.
    Compare(CompareArgs),
    /// Re-simulate one run of a result folder and compare with its row.
    Rerun {
        /// Result folder.
        results: PathBuf,
        /// Run index.
        #[arg(long)]
        run: u64,
        /// Also write the run's time series to this Parquet file.
        #[arg(long)]
        trace: Option<PathBuf>,
        /// Replace an existing --trace file that is not a trace of this tool's.
        #[arg(long)]
        force: bool,
    },
    /// Recompute the sensitivity indices and failure regions of a result
    /// folder from its tables (no simulation) and redraw its report.
    Analyze {
        /// Result folder (with study.toml and runs.parquet).
        results: PathBuf,
        /// The report.
        #[command(flatten)]
        report: ReportArgs,
    },
    /// Search each gain set's box of varied parameters for the point that
    /// breaks the tolerance most (CMA-ES and random sampling, same budget).
    Search(SearchArgs),
    /// Tune the gains of a study's [tune] table until they pass everywhere on
    /// its training points, then certify them on fresh points and search for
    /// their worst point.
    Tune(TuneArgs),
    /// Estimate how rare a failure is (a probability down to 1e-6 and below)
    /// by subset simulation over the study's distributions, per gain set.
    Estimate(EstimateArgs),
    /// Merge the shards of a study in DIR into runs.parquet and summary.parquet.
    Merge {
        /// Folder the shards wrote into.
        dir: PathBuf,
        /// The report.
        #[command(flatten)]
        report: ReportArgs,
    },
}

/// Arguments of `run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Study file (TOML).
    pub study: PathBuf,
    /// Output folder, threads, progress, --force.
    #[command(flatten)]
    pub folder: FolderArgs,
    /// The report.
    #[command(flatten)]
    pub report: ReportArgs,
    /// Run only shard I of N (`I/N`), or `auto/N` (`auto`: N too) to read I from the
    /// scheduler (SLURM_ARRAY_TASK_ID, PBS_ARRAY_INDEX, SGE_TASK_ID,
    /// LSB_JOBINDEX, JOB_COMPLETION_INDEX).
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
}

/// The folder flags every writing command shares (`run`, `check`,
/// `search`, `tune`, `estimate`).
#[derive(Args, Debug)]
pub struct FolderArgs {
    /// Output folder [default: results/<study name>; search, tune and estimate: results/<study name>-<command>, e.g. results/rare-estimate].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Replace finished results in the output folder (this command's, or another study's); check: also a JUnit
    /// file that is not this tool's.
    #[arg(long)]
    pub force: bool,
}

/// The report flags.
#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Skip the report.
    #[arg(long)]
    pub no_report: bool,
    /// Report folder [default: report/<study name>; search, tune, estimate and check: report/<study name>-<command>].
    #[arg(long)]
    pub report_dir: Option<PathBuf>,
}

/// The output flags of `search`, `tune` and `estimate`: the folder and
/// report flags, and `--json`.
#[derive(Args, Debug)]
pub struct OutputArgs {
    /// Print the result as JSON (search: the worst points; tune: the certificate; estimate: one object per gain set).
    #[arg(long)]
    pub json: bool,
    /// Output folder, threads, progress, --force.
    #[command(flatten)]
    pub folder: FolderArgs,
    /// The report.
    #[command(flatten)]
    pub report: ReportArgs,
}

impl OutputArgs {
    /// The command's folder options.
    fn options(&self) -> commands::FolderOptions {
        self.folder.options(Some(&self.report))
    }
}

impl FolderArgs {
    /// The command's folder options, with `report` (`None`: no report);
    /// the defaults are decided in [`commands::FolderOptions`].
    fn options(&self, report: Option<&ReportArgs>) -> commands::FolderOptions {
        commands::FolderOptions {
            out: self.out.clone(),
            threads: self.threads.unwrap_or(0),
            no_report: report.is_none_or(|r| r.no_report),
            report_dir: report.and_then(|r| r.report_dir.clone()),
            quiet: self.quiet,
            force: self.force,
        }
    }
}

/// Arguments of `search`.
#[derive(Args, Debug)]
pub struct SearchArgs {
    /// Study file (TOML) with [tolerance] bounds and at least one [vary.<param>].
    pub study: PathBuf,
    /// Evaluations per method and gain set [default: the study's `[search] budget`, else 400].
    #[arg(long)]
    pub budget: Option<u64>,
    /// Output folder, threads, progress, --force, the report, --json.
    #[command(flatten)]
    pub output: OutputArgs,
}

/// Arguments of `tune`.
#[derive(Args, Debug)]
pub struct TuneArgs {
    /// Study file (TOML) with a [tune] table and [tolerance] bounds.
    pub study: PathBuf,
    /// Candidate gain sets [default: the study's `[tune] budget`, else 400].
    #[arg(long)]
    pub budget: Option<u64>,
    /// Evaluations of the search on the tuned gains, per method [default: 400].
    #[arg(long)]
    pub search_budget: Option<u64>,
    /// Output folder, threads, progress, --force, the report, --json.
    #[command(flatten)]
    pub output: OutputArgs,
}

/// Arguments of `estimate`.
#[derive(Args, Debug)]
pub struct EstimateArgs {
    /// Study file (TOML) with [tolerance] bounds or requirements and at least one [vary.<param>].
    pub study: PathBuf,
    /// Only this gain set [default: every one].
    #[arg(long)]
    pub gain_set: Option<String>,
    /// Stop at this coefficient of variation [default: the study's `[estimate] target_cov`, else 0.3].
    #[arg(long)]
    pub target_cov: Option<f64>,
    /// Most runs per gain set [default: the study's `[estimate] budget`, else 50000].
    #[arg(long)]
    pub budget: Option<u64>,
    /// Output folder, threads, progress, --force, the report, --json.
    #[command(flatten)]
    pub output: OutputArgs,
}

/// Arguments of `check`.
#[derive(Args, Debug)]
pub struct CheckArgs {
    /// Study file (optional with --results: the folder's study.toml is used).
    pub study: Option<PathBuf>,
    /// Check the tables in this result folder instead of running.
    #[arg(long)]
    pub results: Option<PathBuf>,
    /// Also write a JUnit XML report.
    #[arg(long)]
    pub junit: Option<PathBuf>,
    /// Most failing runs to list.
    #[arg(long, default_value_t = 20)]
    pub max_lines: usize,
    /// Output folder when running, threads, progress, --force.
    #[command(flatten)]
    pub folder: FolderArgs,
    /// The check's page (failing runs first, then the closest calls)
    /// [default: report/<study name>-check].
    #[command(flatten)]
    pub report: ReportArgs,
    /// Gate on a comparison with these results (DIR or DIR:GAIN_SET): fail
    /// when significantly worse or when the pass rate drops by more than
    /// --max-drop, instead of when any run fails.
    #[arg(long, value_name = "DIR[:GAIN_SET]")]
    pub baseline: Option<String>,
    /// One-sided significance level of "worse" (with --baseline).
    #[arg(long, default_value_t = 0.05, requires = "baseline")]
    pub alpha: f64,
    /// Largest allowed drop in pass rate, as a fraction (with --baseline).
    #[arg(long, default_value_t = 0.0, requires = "baseline")]
    pub max_drop: f64,
}

/// Arguments of `compare`.
#[derive(Args, Debug)]
pub struct CompareArgs {
    /// The base: a result folder, or FOLDER:GAIN_SET.
    pub base: String,
    /// The candidate: a result folder, or FOLDER:GAIN_SET.
    pub candidate: String,
    /// Judge both by this study file's (or result folder's) tolerance
    /// [default: the candidate's].
    #[arg(long, value_name = "STUDY_OR_DIR")]
    pub tolerance_from: Option<PathBuf>,
    /// Significance level of the verdict (two-sided).
    #[arg(long, default_value_t = 0.05)]
    pub alpha: f64,
    /// Require pairing by sample point (exit 2 when the sample plans differ).
    #[arg(long, conflicts_with = "unpaired")]
    pub paired: bool,
    /// Compare as independent samples even when the plans match.
    #[arg(long)]
    pub unpaired: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `simulate`: one flag per scenario parameter and gain
/// (`--wall-stiffness 30000`, `--force-ki 2`, ...), the noise seed and the trace.
#[derive(Debug)]
pub struct SimulateArgs {
    /// The scenario (defaults overridden by flags).
    pub scenario: Scenario,
    /// The gains (seed gains overridden by flags).
    pub gains: Gains,
    /// Noise seed (a study row's `seed` reproduces that row).
    pub seed: u64,
    /// Trace output.
    pub trace: Option<PathBuf>,
    /// Replace an existing trace file that is not a trace of this tool's.
    pub force: bool,
    /// Requirement formulas to evaluate on the run (`--requirement`).
    pub requirements: Vec<String>,
    /// Why a parameter, design, law or gain flag was refused (`--design foo:
    /// not a design; …`): said as every other bad input is, one line and
    /// exit 2, before the run.
    pub refusal: Option<InputError>,
}

fn flag(name: &str) -> String {
    name.replace('_', "-")
}

impl Args for SimulateArgs {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        let defaults = Scenario::default();
        let mut cmd = cmd
            .arg(
                Arg::new("seed")
                    .long("seed")
                    .value_parser(value_parser!(u64))
                    .default_value("0")
                    .help("Noise seed (a study row's `seed` reproduces it)"),
            )
            .arg(
                Arg::new("trace")
                    .long("trace")
                    .value_parser(value_parser!(PathBuf))
                    .help("Write the time series to this Parquet file"),
            )
            .arg(
                Arg::new("force")
                    .long("force")
                    .action(clap::ArgAction::SetTrue)
                    .help("Replace an existing --trace file that is not a trace of this tool's"),
            )
            .arg(
                Arg::new("requirement").long("requirement").value_name("FORMULA").action(clap::ArgAction::Append).help(
                    "A requirement formula (docs/requirements.md), repeatable: prints `req_<i> <ρ> <t>` after \
                         the metrics",
                ),
            );
        for p in PARAMS {
            let default = if let Some(per_joint) = defaults.joints(p.name) {
                if per_joint.iter().all(|v| v.is_infinite()) {
                    "none".to_string()
                } else {
                    per_joint.map(|b| b.to_string()).join(",")
                }
            } else {
                defaults.get(p.name).expect("known").to_string()
            };
            cmd = cmd.arg(
                Arg::new(p.name)
                    .long(flag(p.name))
                    .allow_negative_numbers(true)
                    .value_name(if p.kind == ParamKind::PerJoint {
                        "J1,J2,J3".to_string()
                    } else {
                        "VALUE".to_string()
                    })
                    .help(format!("{} ({}) [default: {default}]", p.doc, p.unit)),
            );
        }
        let designs: Vec<&str> = Design::ALL.iter().map(|d| d.name()).collect();
        cmd = cmd.arg(
            Arg::new("design")
                .long("design")
                .value_name("DESIGN")
                .help(format!("Controller design: {} [default: hybrid]", designs.join(", "))),
        );
        cmd = cmd.arg(Arg::new("law").long("law").value_name("LAW").help(
            "A control law this program registered (forcesweep::sim::register_law) in place of the design's; the \
             design still names the gains",
        ));
        for f in GAIN_FIELDS {
            let of: Vec<&str> = Design::ALL.iter().filter(|d| d.fields().contains(&f.name)).map(|d| d.name()).collect();
            let which = if f.optional { "any design".to_string() } else { of.join(", ") };
            cmd = cmd.arg(
                Arg::new(f.name)
                    .long(flag(f.name))
                    .allow_negative_numbers(true)
                    .value_parser(value_parser!(f64))
                    .help(format!("{} ({}; {which}) [default: {}]", f.doc, f.unit, f.default)),
            );
        }
        cmd
    }
    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Self::augment_args(cmd)
    }
}

impl FromArgMatches for SimulateArgs {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        let seed = *m.get_one::<u64>("seed").expect("has a default");
        let (scenario, gains, refusal) = match simulate_inputs(m) {
            Ok((s, g)) => (s, g, None),
            Err(why) => (Scenario::default(), Gains::default(), Some(why)),
        };
        Ok(SimulateArgs {
            scenario,
            gains,
            seed,
            trace: m.get_one::<PathBuf>("trace").cloned(),
            force: m.get_flag("force"),
            requirements: m.get_many::<String>("requirement").map(|v| v.cloned().collect()).unwrap_or_default(),
            refusal,
        })
    }
    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

/// The scenario and gains `simulate`'s flags give, or why a flag is refused.
fn simulate_inputs(m: &ArgMatches) -> Result<(Scenario, Gains), InputError> {
    let bad = |name: &str, v: &str, why: &str| InputError(format!("--{} {v}: {why}", flag(name)));
    let mut scenario = Scenario::default();
    for p in PARAMS {
        let Some(v) = m.get_one::<String>(p.name) else {
            continue;
        };
        match p.kind {
            ParamKind::Real => scenario.set(p.name, v.parse().map_err(|_| bad(p.name, v, "not a number"))?),
            ParamKind::Count => {
                scenario.set(p.name, v.parse::<u32>().map_err(|_| bad(p.name, v, "not a whole number"))? as f64)
            }
            ParamKind::PerJoint => {
                let vals: Vec<f64> = v
                    .split(',')
                    .map(|x| x.trim().parse())
                    .collect::<Result<_, _>>()
                    .map_err(|_| bad(p.name, v, "not numbers"))?;
                match vals.as_slice() {
                    [b] => scenario.set_joints(p.name, [*b; 3]),
                    [a, b, c] => scenario.set_joints(p.name, [*a, *b, *c]),
                    _ => {
                        return Err(bad(p.name, v, "give one value or three, comma-separated"));
                    }
                }
            }
        };
    }
    let design = match m.get_one::<String>("design") {
        None => Design::Hybrid,
        Some(d) => Design::parse(d).ok_or_else(|| {
            let all: Vec<&str> = Design::ALL.iter().map(|d| d.name()).collect();
            bad("design", d, &format!("not a design; one of {}", all.join(", ")))
        })?,
    };
    let mut gains = Gains::of(design, "cli");
    if let Some(law) = m.get_one::<String>("law") {
        if let Err(e) = crate::sim::known_law(law) {
            return Err(bad("law", law, &format!("not a control law this program knows ({})", e.have())));
        }
        gains.own_law = Some(law.clone());
    }
    for f in GAIN_FIELDS {
        if let Some(v) = m.get_one::<f64>(f.name)
            && !gains.set(f.name, *v)
        {
            let why = format!(
                "not a gain of the {} design (its gains: {}); choose the design with --design",
                design.name(),
                design.fields().iter().map(|k| format!("--{}", flag(k))).collect::<Vec<_>>().join(", ")
            );
            return Err(bad(f.name, &v.to_string(), &why));
        }
    }
    Ok((scenario, gains))
}

/// Writes `text` to standard output. A reader that went away (`| head`)
/// ends the output quietly, as other Unix tools do, instead of a panic.
fn emit(text: &str) {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|()| out.flush());
}

/// Inserts `run` when the first argument is a study file.
pub fn normalize(mut args: Vec<OsString>) -> Vec<OsString> {
    if args.get(1).is_some_and(|a| a.to_string_lossy().ends_with(".toml")) {
        args.insert(1, "run".into());
    }
    args
}

fn dispatch(cli: Cli) -> anyhow::Result<ExitStatus> {
    match cli.command {
        Command::Run(a) => {
            let shard = a
                .shard
                .as_deref()
                .map(|s| Shard::parse(s, |k| std::env::var(k).ok()))
                .transpose()
                .map_err(|e| InputError(e.to_string()))?;
            let opts = RunOptions {
                folder: a.folder.options(Some(&a.report)),
                shard,
                progress: commands::ProgressHandle(std::sync::Arc::new(Reporter::new(a.folder.quiet))),
            };
            commands::run(&a.study, &opts)?;
            Ok(ExitStatus::Success)
        }
        Command::Simulate(a) => {
            if let Some(why) = a.refusal {
                return Err(why.into());
            }
            emit(&commands::simulate(&a.scenario, &a.gains, a.seed, a.trace.as_deref(), a.force, &a.requirements)?);
            Ok(ExitStatus::Success)
        }
        Command::Report { results, out } => {
            let out = match out {
                Some(o) => o,
                None => {
                    // An estimate's folder holds the study itself: its report is `<name>-estimate`.
                    let name = commands::load_results_study(&results)?.name;
                    let estimate = crate::output::kind::FolderKind::of(&results)
                        .filter(|k| *k == crate::output::kind::FolderKind::Estimate);
                    commands::report_dir_for(None, &name, estimate.unwrap_or(crate::output::kind::FolderKind::Run))
                }
            };
            let index = commands::report(&results, &out)?;
            emit(&format!("{}\n", index.display()));
            Ok(ExitStatus::Success)
        }
        Command::Check(a) => {
            let opts = CheckOptions {
                results: a.results,
                junit: a.junit,
                max_lines: a.max_lines,
                baseline: a.baseline.map(|spec| Baseline { spec, alpha: a.alpha, max_drop: a.max_drop }),
                // Its page, unless --no-report: failing runs, closest calls.
                folder: a.folder.options(Some(&a.report)),
            };
            let r = commands::check(a.study.as_deref(), &opts)?;
            emit(&r.text);
            Ok(ExitStatus::holds(r.ok))
        }
        Command::Compare(a) => {
            let opts = CompareOptions {
                tolerance_from: a.tolerance_from,
                alpha: a.alpha,
                pairing: if a.paired {
                    Pairing::Require
                } else if a.unpaired {
                    Pairing::Never
                } else {
                    Pairing::Auto
                },
            };
            let r = commands::compare(&a.base, &a.candidate, &opts)?;
            if a.json {
                emit(&format!("{}\n", r.json));
            } else {
                emit(&r.text);
            }
            Ok(ExitStatus::Success)
        }
        Command::Rerun { results, run, trace, force } => {
            let (text, same) = commands::rerun(&results, run, trace.as_deref(), force)?;
            emit(&text);
            Ok(ExitStatus::holds(same))
        }
        Command::Analyze { results, report } => {
            let (rdir, secs) = commands::analyze(&results, report.no_report, report.report_dir.as_deref())?;
            eprintln!("analyses of {} in {secs:.2} s", results.display());
            if let Some(r) = rdir {
                emit(&format!("{}\n", r.join("index.html").display()));
            }
            Ok(ExitStatus::Success)
        }
        Command::Search(a) => {
            let opts = commands::SearchOptions { budget: a.budget, folder: a.output.options() };
            let r = commands::search(&a.study, &opts)?;
            emit_summary(a.output.json, &r.json, &r.text)?;
            Ok(ExitStatus::Success)
        }
        Command::Tune(a) => {
            let folder = a.output.options();
            let progress = commands::ProgressHandle(std::sync::Arc::new(Reporter::new(folder.quiet)));
            let opts = commands::TuneOptions { budget: a.budget, search_budget: a.search_budget, folder, progress };
            let r = commands::tune_study(&a.study, &opts)?;
            emit_summary(a.output.json, &r.json, &r.text)?;
            Ok(ExitStatus::Success)
        }
        Command::Estimate(a) => {
            let opts = commands::EstimateOptions {
                gain_set: a.gain_set,
                target_cov: a.target_cov,
                budget: a.budget,
                folder: a.output.options(),
            };
            let r = commands::estimate(&a.study, &opts)?;
            emit_summary(a.output.json, &serde_json::Value::Array(r.per_gain), &r.text)?;
            Ok(ExitStatus::Success)
        }
        Command::Merge { dir, report } => {
            let path = commands::merge(&dir, report.no_report, report.report_dir.as_deref())?;
            emit(&format!("{}\n", path.display()));
            Ok(ExitStatus::Success)
        }
    }
}

/// Prints a command's summary: its JSON with `--json`, else its text.
fn emit_summary(json: bool, value: &serde_json::Value, text: &str) -> anyhow::Result<()> {
    if json {
        emit(&(serde_json::to_string_pretty(value)? + "\n"));
    } else {
        emit(text);
    }
    Ok(())
}

/// Parses the command line and runs it; maps errors to exit codes
/// (2 bad input, 3 other failures).
pub fn main_with(args: Vec<OsString>) -> ExitCode {
    let cli = match Cli::try_parse_from(normalize(args)) {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return (if e.use_stderr() { ExitStatus::BadInput } else { ExitStatus::Success }).into();
        }
    };
    // A forced SIMD path this CPU lacks is refused before any work starts.
    if let Err(e) = crate::sim::SimdPath::from_env() {
        eprintln!("error: {e}");
        return ExitStatus::BadInput.into();
    }
    // A panic in a dependency (polars cannot open a file under a low
    // `ulimit -n`, say) is a failure with its cause, exit 3, not a crash with
    // a backtrace.
    static PANIC: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown cause".into());
        let at = info.location().map(|l| format!(" (at {}:{})", l.file(), l.line())).unwrap_or_default();
        if let Ok(mut p) = PANIC.lock()
            && p.is_none()
        {
            *p = Some(format!("{msg}{at}"));
        }
        if std::env::var_os("RUST_BACKTRACE").is_some() {
            default_hook(info);
        }
    }));
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| dispatch(cli))) {
        Ok(Ok(status)) => status.into(),
        Ok(Err(e)) => {
            let msg = format!("{e:#}");
            eprintln!("error: {msg}{}", fd_hint(&msg));
            (if e.downcast_ref::<InputError>().is_some() { ExitStatus::BadInput } else { ExitStatus::Error }).into()
        }
        Err(_) => {
            let msg = PANIC.lock().ok().and_then(|p| p.clone()).unwrap_or_else(|| "unknown cause".into());
            eprintln!("error: forcesweep stopped: {msg}{}", fd_hint(&msg));
            ExitStatus::Error.into()
        }
    }
}

/// What to do about an error that is the limit of open files.
fn fd_hint(msg: &str) -> &'static str {
    if msg.contains("Too many open files") || msg.contains("os error 24") {
        "; raise the limit of open files (`ulimit -n 4096`) and run the same command again"
    } else {
        ""
    }
}
