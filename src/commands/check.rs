//! `forcesweep check`: the CI gate.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;

use super::compare::{Baseline, baseline_check};
use super::{RunOptions, input_err, load_study, open_results, read_rows, refusal, run, write_text};
use crate::analysis::{GainSetVerdict, wilson};
use crate::output::junit::{JunitCase, junit_xml};
use crate::output::results;
use crate::study::tolerance::FailureCounts;
use crate::study::{Plan, RunRow, Violation};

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
    /// Run `r` of `study` as a failure: its varied parameters (from `plan`)
    /// and the bounds it breaks, worst first.
    pub fn of(study: &crate::study::Study, plan: &Plan, r: &RunRow) -> Failure {
        let mut violations = study.tolerance.violations(&r.outcome);
        violations.sort_by(|a, b| b.severity().total_cmp(&a.severity()));
        Failure {
            run: r.run,
            seed: r.seed,
            gain_set: study.gains[r.gain].name.clone(),
            params: varied(study, plan, r),
            violations,
        }
    }

    /// The worst violation's severity (bound multiples).
    pub fn severity(&self) -> f64 {
        self.violations.iter().map(Violation::severity).fold(0.0, f64::max)
    }

    /// The violations, worst first, as one line.
    pub fn message(&self) -> String {
        self.violations
            .iter()
            .map(|v| match v {
                Violation::Diverged => "diverged".to_string(),
                Violation::Bound { metric, value: None, bound } => {
                    format!("{metric} = null (never reached), bound {bound}")
                }
                Violation::Bound { metric, value: Some(x), bound } if *bound == 0.0 => {
                    format!("{metric} = {x} exceeds 0")
                }
                Violation::Bound { metric, value: Some(x), bound } => {
                    let u = crate::report::unit_suffix(metric.unit());
                    let past = crate::analysis::sig3(x.abs() - bound);
                    format!("{metric} = {x} exceeds {bound}{u} by {past}{u} ({:.2}x)", v.severity())
                }
                Violation::Requirement { name, rho: Some(r), unit, .. } => {
                    format!("requirement {name} broken: ρ = {} {unit}", crate::requirement::format_rho(*r))
                }
                Violation::Requirement { name, rho: None, .. } => format!("requirement {name}: ρ = null"),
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
#[derive(Clone, Debug)]
pub struct CheckOptions {
    /// Check these existing results instead of running.
    pub results: Option<PathBuf>,
    /// Write a JUnit XML report here.
    pub junit: Option<PathBuf>,
    /// Most failing runs to print.
    pub max_lines: usize,
    /// Gate on a comparison with these results instead of "every run passes".
    pub baseline: Option<Baseline>,
    /// The output folder when running (`check` re-runs its own study's
    /// folder freely), threads, progress, the report (`no_report` unless a
    /// report is wanted), and --force (replace another study's results, or a
    /// `--junit` file that is not a JUnit report of this tool's).
    pub folder: super::FolderOptions,
}

impl Default for CheckOptions {
    /// No `--results`, `--junit` or baseline, 20 failing runs listed, and no
    /// page (the command line's default is to write one).
    fn default() -> Self {
        CheckOptions {
            results: None,
            junit: None,
            max_lines: 20,
            baseline: None,
            folder: super::FolderOptions { no_report: true, ..super::FolderOptions::default() },
        }
    }
}

/// `forcesweep check`: exit 0 only when every run passes (or, with
/// `min_pass_rate`, when the Wilson lower bound of the pass rate exceeds it).
/// With `opts.baseline`, the gate is instead the comparison with the
/// baseline's results (no significant or too-large drop in pass rate).
pub fn check(study_path: Option<&Path>, opts: &CheckOptions) -> Result<CheckReport> {
    if let Some(path) = &opts.junit {
        results::check_output_file(path, "--junit", results::OutputKind::Junit, opts.folder.force, study_path)
            .map_err(refusal)?;
    }
    let (study, dir, rows) = judged_rows(study_path, opts)?;
    if let Some(b) = &opts.baseline {
        return baseline_check(&study, &dir, &rows, b, opts.max_lines, opts.junit.as_deref());
    }
    let plan = Plan::new(&study);
    let mut failures: Vec<Failure> = rows.iter().filter(|r| !r.pass).map(|r| Failure::of(&study, &plan, r)).collect();
    failures.sort_by(|a, b| b.severity().total_cmp(&a.severity()).then(a.run.cmp(&b.run)));

    let n = rows.len() as u64;
    let passed = n - failures.len() as u64;
    let conf = study.tolerance.confidence;
    let (lo, hi) = wilson(passed, n, conf);
    let verdict = study.tolerance.verdict(passed, n, (lo, hi));
    // The gate holds per gain set: each must clear it (with one gain set,
    // or with "every run must pass", the same as the pooled verdict).
    let per_gain: Vec<GainSetVerdict> = study
        .gains
        .iter()
        .enumerate()
        .map(|(gi, g)| {
            let mut counts = FailureCounts::default();
            for r in rows.iter().filter(|r| r.gain == gi) {
                counts.add(&study.tolerance, &r.outcome);
            }
            GainSetVerdict::new(&g.name, counts, &study.tolerance)
        })
        .collect();
    let ok = per_gain.iter().all(|v| v.verdict.holds);
    let mut text = String::new();
    // One line per gain set (as `run` prints them), then the pooled line.
    if study.gains.len() > 1 {
        let width = study.gains.iter().map(|g| g.name.len()).max().unwrap_or(0);
        text.extend(per_gain.iter().map(|v| v.lines(width)));
    }
    let bounds = study.tolerance.describe("≤", ", ");
    let _ = writeln!(
        text,
        "{}: {passed} of {n} runs pass ({}; not diverged); pass rate {:.4}, {:.0} % Wilson interval [{lo:.4}, {hi:.4}]",
        study.name,
        if bounds.is_empty() { "no bounds".to_string() } else { bounds },
        passed as f64 / n.max(1) as f64,
        conf * 100.0
    );
    fail_lines(&mut text, &failures, opts.max_lines, &dir, rows.len());
    match study.tolerance.min_pass_rate {
        Some(min) if study.gains.len() > 1 => {
            let failing: Vec<&str> = per_gain.iter().filter(|v| !v.verdict.holds).map(|v| v.name.as_str()).collect();
            let _ = writeln!(
                text,
                "gate: each gain set's lower {:.0} % Wilson bound must exceed min_pass_rate {min} → {}{}",
                conf * 100.0,
                if ok { "PASS" } else { "FAIL" },
                if failing.is_empty() { String::new() } else { format!(" (not: {})", failing.join(", ")) }
            );
        }
        _ => {
            let _ = writeln!(text, "gate: {}", verdict.line());
        }
    }
    if let Some(path) = &opts.junit {
        write_junit(path, &study.name, &junit_cases(&study, &plan, &dir, &rows, &failures))?;
    }
    if let Some(out) = check_report_dir(&study, &opts.folder) {
        let gate = text.lines().last().unwrap_or_default().to_string();
        let page = check_page(&study, &plan, &dir, &rows, &failures, &per_gain, gate);
        let index = crate::report::write_check_report(&dir, &out, &page)?;
        let _ = writeln!(text, "report: {}", index.display());
    }
    Ok(CheckReport { text, ok })
}

/// Where `check` writes its page: `--report-dir`, or `report/<study>-check`;
/// `None` with `--no-report`.
fn check_report_dir(study: &crate::study::Study, folder: &super::FolderOptions) -> Option<PathBuf> {
    (!folder.no_report).then(|| {
        folder
            .report_dir
            .clone()
            .unwrap_or_else(|| Path::new(crate::report::REPORT_ROOT).join(format!("{}-check", study.name)))
    })
}

/// Most passing runs the page lists per bound and requirement.
const CLOSEST: usize = 5;

/// The check page's content: the verdicts, the gate, the failing runs and,
/// per bound and requirement, the passing runs with the least margin.
fn check_page(
    study: &crate::study::Study,
    plan: &Plan,
    dir: &Path,
    rows: &[RunRow],
    failures: &[Failure],
    per_gain: &[GainSetVerdict],
    gate: String,
) -> crate::report::CheckPage {
    use crate::report::{CheckRun, Closest};
    let listed = |r: &RunRow, what: String| CheckRun {
        run: r.run,
        gain_set: study.gains[r.gain].name.clone(),
        params: varied(study, plan, r),
        what,
        reproduce: super::rerun_line(dir, r.run),
    };
    let by_run: std::collections::HashMap<u64, &RunRow> = rows.iter().map(|r| (r.run, r)).collect();
    let failing = failures.iter().map(|f| listed(by_run[&f.run], f.message())).collect();
    let closest_of = |margin: &dyn Fn(&RunRow) -> Option<f64>, say: &dyn Fn(f64, &RunRow) -> String| {
        let mut m: Vec<(f64, &RunRow)> =
            rows.iter().filter(|r| r.pass).filter_map(|r| margin(r).map(|x| (x, r))).collect();
        m.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.run.cmp(&b.1.run)));
        m.into_iter().take(CLOSEST).map(|(x, r)| listed(r, say(x, r))).collect::<Vec<_>>()
    };
    let mut closest = Vec::new();
    // A bound of 0 (no contact loss) leaves every passing run the same
    // margin, 0: nothing is closer than another.
    for (&m, &bound) in study.tolerance.bounds.iter().filter(|(_, b)| **b > 0.0) {
        let unit = crate::report::unit_suffix(m.unit());
        let runs = closest_of(&|r| r.outcome.metrics.get(m).map(|v| bound - v.abs()), &|margin, r| {
            let v = r.outcome.metrics.get(m).unwrap_or(f64::NAN);
            format!("|{m}| = {}{unit}: margin {}{unit}", crate::analysis::sig3(v.abs()), crate::analysis::sig3(margin))
        });
        closest.push(Closest { what: format!("`|{m}|` ≤ {}{unit}", crate::model::short(bound)), runs });
    }
    for (k, q) in study.tolerance.requirements.list().iter().enumerate() {
        let unit = q.unit();
        let runs = closest_of(&|r| r.outcome.requirements.get(k).copied().filter(|x| !x.is_nan()), &|rho, _| {
            format!("ρ = {} {unit} (ρ / scale = {})", crate::analysis::sig3(rho), crate::analysis::sig3(rho / q.scale))
        });
        closest.push(Closest { what: format!("requirement `{}`: `{}`", q.name, q.text), runs });
    }
    let verdicts = per_gain.iter().map(|v| format!("**{}**: {}", v.name, v.text())).collect();
    crate::report::CheckPage { verdicts, gate, failing, closest }
}

/// Run `r`'s varied parameters and their values.
fn varied(study: &crate::study::Study, plan: &Plan, r: &RunRow) -> Vec<(String, f64)> {
    let s = plan.scenario(r.point(study));
    study.vary.iter().map(|(n, _)| (n.clone(), s.get(n).expect("known"))).collect()
}

/// The rows `check` judges, with their study and folder: those of
/// `--results DIR` (judged against a given study file's tolerance, if it is
/// otherwise the folder's study), or of the study run into its folder.
fn judged_rows(study_path: Option<&Path>, opts: &CheckOptions) -> Result<(crate::study::Study, PathBuf, Vec<RunRow>)> {
    match &opts.results {
        Some(dir) => {
            let (study, manifest) = open_results(dir)?;
            // A given study file may judge the folder against its own
            // tolerance, but must otherwise be the study that made it.
            let study = match study_path {
                None => study,
                Some(p) => {
                    let given = load_study(p)?;
                    let mut same_plan = given.clone();
                    same_plan.tolerance = study.tolerance.clone();
                    if same_plan.hash() != manifest.study_hash {
                        return Err(input_err(format!(
                            "{}: holds the results of another study than {} (they differ in more than \
                             [tolerance]): run `forcesweep check {}` to simulate it, or check the folder alone",
                            dir.display(),
                            p.display(),
                            p.display()
                        )));
                    }
                    given
                }
            };
            // Judged against the study's tolerance, not the stored `pass`.
            let rows = read_rows(dir, &study)?;
            Ok((study, dir.clone(), rows))
        }
        None => {
            let path = study_path.ok_or_else(|| input_err("check: give a study file or --results DIR"))?;
            // The study's own report is not drawn: `check` writes its page.
            let ro = RunOptions {
                folder: super::FolderOptions { force: true, no_report: true, ..opts.folder.clone() },
                ..RunOptions::default()
            };
            if let Some(b) = &opts.baseline {
                super::compare::refuse_overwriting(b, path, opts.folder.out.as_deref())?;
            }
            // `check` re-runs its own study's folder freely, but replaces
            // another study's results only with --force, as `run` does.
            let study = load_study(path)?;
            let out = opts.folder.out_dir(&study, crate::output::kind::FolderKind::Run);
            let held = results::ResultsDir::new(&out).study_hash().map_err(refusal)?;
            if !opts.folder.force && held.as_ref().is_some_and(|h| *h != study.hash()) {
                return Err(input_err(format!(
                    "{}: holds the results of another study; pass --force to replace them",
                    out.display()
                )));
            }
            let r = run(path, &ro)?;
            let rows = read_rows(&r.dir, &r.study)?;
            Ok((r.study, r.dir, rows))
        }
    }
}

/// The `FAIL run` lines of the first `max_lines` failures (of `runs` runs),
/// each with the command that re-runs it from `dir`.
fn fail_lines(text: &mut String, failures: &[Failure], max_lines: usize, dir: &Path, runs: usize) {
    for f in failures.iter().take(max_lines) {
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
        let _ = writeln!(text, "     reproduce: {}", super::rerun_line(dir, f.run));
    }
    if failures.len() > max_lines {
        let _ = writeln!(
            text,
            "... and {} more failing runs ({} of {runs} fail in all)",
            failures.len() - max_lines,
            failures.len()
        );
    }
}

/// One JUnit test case per run, its failure (if any) with the command that
/// re-runs it from `dir`.
fn junit_cases(
    study: &crate::study::Study,
    plan: &Plan,
    dir: &Path,
    rows: &[RunRow],
    failures: &[Failure],
) -> Vec<JunitCase> {
    let by_run: std::collections::HashMap<u64, &Failure> = failures.iter().map(|f| (f.run, f)).collect();
    rows.iter()
        .map(|r| JunitCase {
            class: format!("{}.{}", study.name, study.gains[r.gain].name),
            name: junit_name(study, plan, r),
            failure: by_run.get(&r.run).map(|f| {
                let msg = f.message();
                let body = format!("{msg}\nreproduce: {}", super::rerun_line(dir, f.run));
                (msg, body)
            }),
        })
        .collect()
}

/// A run's JUnit test name: its gain set and varied parameters with their
/// units, then its run index (`unit-kp: wall_stiffness = 12,345 N/m,
/// stiffness_noise_std = 312.4 N/m (run 17)`).
fn junit_name(study: &crate::study::Study, plan: &Plan, r: &RunRow) -> String {
    let params: Vec<String> = varied(study, plan, r)
        .into_iter()
        .map(|(p, v)| {
            let u = crate::report::unit_suffix(crate::model::param_unit(&p));
            format!("{p} = {}{u}", crate::report::value_text(study, &p, v))
        })
        .collect();
    let gain = &study.gains[r.gain].name;
    if params.is_empty() {
        format!("{gain} (run {})", r.run)
    } else {
        format!("{gain}: {} (run {})", params.join(", "), r.run)
    }
}

/// Writes the JUnit report of `cases` (one suite, `suite`) to `path`.
pub(super) fn write_junit(path: &Path, suite: &str, cases: &[JunitCase]) -> Result<()> {
    let xml = junit_xml(suite, cases).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    write_text(path, &xml)
}
