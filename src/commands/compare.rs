//! `forcesweep compare BASE CANDIDATE` and the baseline gate of
//! `forcesweep check --baseline`: read two gain sets' runs, pair them by
//! sample point when they come from the same sample plan, and hand the
//! columns to [`crate::analysis::compare`].

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use serde::Serialize;

use super::check::{CheckReport, Failure, write_junit};
use super::{input_err, load_study, open_results, read_rows};
use crate::analysis::compare::{self as cmp, Arm, CompareSettings, Comparison, p_text, sig3, sig3_opt};
use crate::metrics::Metric;
use crate::output::junit::JunitCase;
use crate::study::{Plan, RunRow, Study, Tolerance};

/// Whether to pair runs by sample point.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Pairing {
    /// Pair when both sides have the same plan hash.
    #[default]
    Auto,
    /// Pair, and refuse (exit 2) when the plans differ.
    Require,
    /// Never pair.
    Never,
}

/// Options of `compare`.
#[derive(Clone, Debug)]
pub struct CompareOptions {
    /// Judge both sides by this study's (or result folder's) tolerance
    /// instead of the candidate's.
    pub tolerance_from: Option<PathBuf>,
    /// Significance level of the verdict.
    pub alpha: f64,
    /// Pairing.
    pub pairing: Pairing,
}

impl Default for CompareOptions {
    fn default() -> Self {
        CompareOptions { tolerance_from: None, alpha: 0.05, pairing: Pairing::Auto }
    }
}

/// The baseline of `check --baseline DIR[:gain_set]`.
#[derive(Clone, Debug)]
pub struct Baseline {
    /// `DIR` or `DIR:gain_set`.
    pub spec: String,
    /// One-sided significance level of "worse".
    pub alpha: f64,
    /// Largest allowed drop in pass rate (a fraction).
    pub max_drop: f64,
}

/// What `compare` found.
pub struct CompareReport {
    /// The text report.
    pub text: String,
    /// The same as one JSON object.
    pub json: String,
    /// The comparison itself.
    pub comparison: Comparison,
}

/// One side: a gain set of a result folder.
struct Side {
    dir: PathBuf,
    gain_set: String,
    study: Study,
    runs: Vec<RunRow>,
}

impl Side {
    fn label(&self) -> String {
        format!("{}:{}", self.dir.display(), self.gain_set)
    }

    /// Its runs as one arm judged by `tol`. The robustness of `tol`'s
    /// requirements is read from this side's columns of the same name and
    /// formula (in `tol`'s order); a requirement this side's study lacks is
    /// refused, since its runs hold no robustness for it.
    fn arm(&self, tol: &Tolerance) -> Result<Arm> {
        let own = self.study.tolerance.requirements.list();
        let mut cols = Vec::with_capacity(tol.requirements.len());
        for r in tol.requirements.list() {
            match own.iter().position(|o| o.name == r.name && o.text == r.text) {
                Some(j) => cols.push(j),
                None => {
                    return Err(input_err(format!(
                        "{}: its study has no requirement `{}` ({}), so its runs hold no robustness for it; run it \
                         again with a study that has it, or judge both by its own study (--tolerance-from)",
                        self.label(),
                        r.name,
                        r.text
                    )));
                }
            }
        }
        let rho =
            |r: &RunRow, j: usize| (!r.outcome.diverged()).then(|| r.outcome.requirements.get(j).copied()).flatten();
        let judged: Vec<bool> = self
            .runs
            .iter()
            .map(|r| {
                let mut o = r.outcome.clone();
                o.requirements = cols.iter().map(|&j| rho(r, j).unwrap_or(f64::NAN)).collect();
                tol.passes(&o)
            })
            .collect();
        Ok(Arm {
            point: self.runs.iter().map(|r| r.point(&self.study)).collect(),
            pass: judged,
            metrics: Metric::ALL
                .iter()
                .map(|&m| (m.name(), self.runs.iter().map(|r| r.outcome.metrics.get(m)).collect()))
                .collect(),
            requirements: tol
                .requirements
                .list()
                .iter()
                .zip(&cols)
                .map(|(r, &j)| (r.name.clone(), self.runs.iter().map(|row| rho(row, j)).collect()))
                .collect(),
        })
    }
}

/// Splits `DIR[:gain_set]`; a path that is an existing folder is taken whole.
fn parse_spec(spec: &str) -> (PathBuf, Option<String>) {
    if Path::new(spec).is_dir() {
        return (PathBuf::from(spec), None);
    }
    match spec.rsplit_once(':') {
        Some((d, g)) if !d.is_empty() && !g.is_empty() => (PathBuf::from(d), Some(g.to_string())),
        _ => (PathBuf::from(spec), None),
    }
}

/// A complete result folder's study and every row of its runs table, both
/// verified against its manifest.
fn read_folder(dir: &Path) -> Result<(Study, Vec<RunRow>)> {
    let (study, _) = open_results(dir)?;
    let rows = read_rows(dir, &study)?;
    Ok((study, rows))
}

/// The gain set a side names, or the folder's only one.
fn pick_gain_set(dir: &Path, study: &Study, wanted: Option<&str>) -> Result<String> {
    let names: Vec<&str> = study.gains.iter().map(|g| g.name.as_str()).collect();
    match wanted {
        Some(g) if names.contains(&g) => Ok(g.to_string()),
        Some(g) => {
            Err(input_err(format!("{}: no gain set `{g}` in this study (it has: {})", dir.display(), names.join(", "))))
        }
        None if names.len() == 1 => Ok(names[0].to_string()),
        None => Err(input_err(format!(
            "{0}: the study has {1} gain sets ({2}); name one as {0}:GAIN_SET",
            dir.display(),
            names.len(),
            names.join(", ")
        ))),
    }
}

fn side_from_table(dir: PathBuf, study: Study, rows: &[RunRow], gain_set: String) -> Side {
    let runs = rows.iter().filter(|t| study.gains[t.gain].name == gain_set).cloned().collect();
    Side { dir, gain_set, study, runs }
}

fn load_side(spec: &str) -> Result<Side> {
    let (dir, wanted) = parse_spec(spec);
    let (study, rows) = read_folder(&dir)?;
    let gain_set = pick_gain_set(&dir, &study, wanted.as_deref())?;
    Ok(side_from_table(dir, study, &rows, gain_set))
}

/// Refuses a `check --baseline` whose run would write over the baseline
/// (the study's output folder is the baseline folder): the gate would then
/// compare the new results with themselves.
pub(super) fn refuse_overwriting(b: &Baseline, study_path: &Path, out: Option<&Path>) -> Result<()> {
    let (bdir, _) = parse_spec(&b.spec);
    let out = match out {
        Some(o) => o.to_path_buf(),
        None => Path::new("results").join(load_study(study_path)?.name),
    };
    let same = match (bdir.canonicalize(), out.canonicalize()) {
        (Ok(a), Ok(o)) => a == o,
        _ => bdir == out,
    };
    if same {
        return Err(input_err(format!(
            "--baseline {}: this is where the run writes its results ({}); keep the baseline elsewhere \
             (e.g. `forcesweep run STUDY --out baseline/NAME` on main)",
            b.spec,
            out.display()
        )));
    }
    Ok(())
}

/// Compares two sides judged by `tol`.
fn compare_sides(base: &Side, cand: &Side, tol: &Tolerance, pairing: Pairing, alpha: f64) -> Result<Comparison> {
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(input_err(format!("--alpha {alpha}: must be between 0 and 1")));
    }
    let (hb, hc) = (base.study.plan_hash(), cand.study.plan_hash());
    let paired = match pairing {
        Pairing::Auto => hb == hc,
        Pairing::Never => false,
        Pairing::Require if hb == hc => true,
        Pairing::Require => {
            return Err(input_err(format!(
                "cannot pair {} with {}: they come from different sample plans (plan hash {} vs {}: the \
                 sampler, seed, runs, varied parameters or scenario differ); compare them unpaired instead",
                base.label(),
                cand.label(),
                &hb[..12],
                &hc[..12]
            )));
        }
    };
    let settings = CompareSettings { alpha, confidence: tol.confidence, ..CompareSettings::default() };
    cmp::compare(&base.arm(tol)?, &cand.arm(tol)?, paired, &settings)
        .map_err(|e| input_err(format!("{} against {}: {e}", cand.label(), base.label())))
}

fn interval(iv: [f64; 2]) -> String {
    format!("[{}, {}]", sig3(iv[0]), sig3(iv[1]))
}

fn signed(x: f64) -> String {
    if x > 0.0 { format!("+{}", sig3(x)) } else { sig3(x) }
}

/// The text form of a comparison.
fn render(base: &Side, cand: &Side, c: &Comparison) -> String {
    let mut t = String::new();
    let conf = format!("{:.0} %", c.confidence * 100.0);
    let w = base.label().len().max(cand.label().len());
    for (role, side, k, n, r, iv) in [
        ("base", base, c.base_passes, c.base_runs, c.base_pass_rate, c.base_interval),
        ("candidate", cand, c.candidate_passes, c.candidate_runs, c.candidate_pass_rate, c.candidate_interval),
    ] {
        let _ = writeln!(
            t,
            "{role:<10} {:<w$}  {k} of {n} pass, pass rate {} {} ({conf} Wilson)",
            side.label(),
            sig3(r),
            interval(iv)
        );
    }
    if c.paired {
        let _ = writeln!(
            t,
            "paired by sample point: {} points (same sample plan {})",
            c.points.unwrap_or(0),
            &cand.study.plan_hash()[..12]
        );
        let _ = writeln!(
            t,
            "discordant points: base passes and candidate fails {}; candidate passes and base fails {}",
            c.base_only_pass.unwrap_or(0),
            c.candidate_only_pass.unwrap_or(0)
        );
        let _ = writeln!(
            t,
            "exact McNemar test: {} (two-sided), {} (one-sided, candidate worse)",
            p_text(c.p_value),
            p_text(c.p_value_worse)
        );
        let _ = writeln!(
            t,
            "difference in pass rate (candidate − base): {} {} ({conf} Newcombe, paired)",
            signed(c.difference),
            interval(c.difference_interval)
        );
    } else {
        let _ =
            writeln!(t, "unpaired: the two come from different sample plans, so runs cannot be matched point by point");
        let _ = writeln!(
            t,
            "Fisher's exact test: {} (two-sided), {} (one-sided, candidate worse)",
            p_text(c.p_value),
            p_text(c.p_value_worse)
        );
        let _ = writeln!(
            t,
            "difference in pass rate (candidate − base): {} {} ({conf} Newcombe, independent)",
            signed(c.difference),
            interval(c.difference_interval)
        );
    }
    if c.paired {
        let _ = writeln!(
            t,
            "\n{:<22} {:>6} {:>10} {:>10} {:>10} {:>22} {:>7} {:>7}",
            "metric |value|",
            "pairs",
            "base p50",
            "cand p50",
            "Δ p50",
            format!("{conf} bootstrap"),
            "better",
            "worse"
        );
    } else {
        let _ = writeln!(t, "\n{:<22} {:>10} {:>10} {:>10}", "metric |value|", "base p50", "cand p50", "Δ");
    }
    for m in &c.metrics {
        if m.pairs == 0 {
            continue;
        }
        if c.paired {
            let _ = writeln!(
                t,
                "{:<22} {:>6} {:>10} {:>10} {:>10} {:>22} {:>7} {:>7}",
                m.metric,
                m.pairs,
                sig3_opt(m.base_median),
                sig3_opt(m.candidate_median),
                m.median_difference.map_or_else(|| "–".into(), signed),
                m.interval.map_or_else(|| "–".into(), interval),
                m.better.unwrap_or(0),
                m.worse.unwrap_or(0)
            );
        } else {
            let _ = writeln!(
                t,
                "{:<22} {:>10} {:>10} {:>10}",
                m.metric,
                sig3_opt(m.base_median),
                sig3_opt(m.candidate_median),
                m.median_difference.map_or_else(|| "–".into(), signed)
            );
        }
    }
    requirement_table(&mut t, c);
    let _ = writeln!(
        t,
        "\nverdict: {} ({}, {} {} α = {})",
        match c.verdict {
            cmp::Verdict::Better => "candidate is better",
            cmp::Verdict::Worse => "candidate is worse",
            cmp::Verdict::NoSignificantDifference => "no significant difference",
        },
        if c.paired { "exact McNemar" } else { "Fisher's exact" },
        p_text(c.p_value),
        if c.p_value < c.alpha { "<" } else { "≥" },
        c.alpha
    );
    t
}

/// Each requirement's rate of being met on both sides, its test and the
/// median change of its robustness (in its units; larger is better).
fn requirement_table(t: &mut String, c: &Comparison) {
    if c.requirements.is_empty() {
        return;
    }
    let w = c.requirements.iter().map(|r| r.requirement.len()).max().unwrap_or(0).max(11);
    let test = if c.paired { "McNemar" } else { "Fisher" };
    let _ = writeln!(
        t,
        "\n{:<w$} {:>9} {:>9} {:>9} {:>11} {:>10} {:>10} {:>10} {:>22}",
        "requirement",
        "base met",
        "cand met",
        "Δ rate",
        format!("{test} p"),
        "base ρ p50",
        "cand ρ p50",
        "Δ ρ p50",
        if c.paired { format!("{:.0} % bootstrap", c.confidence * 100.0) } else { String::new() }
    );
    for r in &c.requirements {
        let _ = writeln!(
            t,
            "{:<w$} {:>9} {:>9} {:>9} {:>11} {:>10} {:>10} {:>10} {:>22}  {}",
            r.requirement,
            sig3(r.base_pass_rate),
            sig3(r.candidate_pass_rate),
            signed(r.difference),
            sig3(r.p_value),
            sig3_opt(r.base_median),
            sig3_opt(r.candidate_median),
            r.median_difference.map_or_else(|| "–".into(), signed),
            r.interval.map_or_else(String::new, interval),
            r.verdict.text()
        );
    }
    let _ = writeln!(
        t,
        "(met: robustness ≥ 0; ρ of the completed runs, in the requirement's units, larger is better; each test \
         two-sided at α = {} on its own)",
        c.alpha
    );
}

/// The JSON object of `compare --json`: the sides, then every field of the
/// [`Comparison`].
#[derive(Serialize)]
struct JsonOut<'a> {
    base: String,
    base_gain_set: &'a str,
    candidate: String,
    candidate_gain_set: &'a str,
    #[serde(flatten)]
    comparison: &'a Comparison,
}

/// `forcesweep compare BASE CANDIDATE`: each side a result folder or
/// `folder:gain_set`; judged by the candidate's tolerance (or
/// `tolerance_from`).
pub fn compare(base: &str, candidate: &str, opts: &CompareOptions) -> Result<CompareReport> {
    let base = load_side(base)?;
    let cand = load_side(candidate)?;
    let tol = match &opts.tolerance_from {
        None => cand.study.tolerance.clone(),
        Some(p) if p.is_dir() => open_results(p)?.0.tolerance,
        Some(p) => load_study(p)?.tolerance,
    };
    let comparison = compare_sides(&base, &cand, &tol, opts.pairing, opts.alpha)?;
    let text = render(&base, &cand, &comparison);
    let json = serde_json::to_string_pretty(&JsonOut {
        base: base.dir.display().to_string(),
        base_gain_set: &base.gain_set,
        candidate: cand.dir.display().to_string(),
        candidate_gain_set: &cand.gain_set,
        comparison: &comparison,
    })?;
    Ok(CompareReport { text, json, comparison })
}

/// `check --baseline`: every gain set of the candidate study (its rows
/// `rows`, written in `dir`) against the baseline's gain set of the same
/// name (or the one named in the spec, or the baseline's only one). Fails
/// when one is significantly worse (one-sided exact McNemar, or Fisher when
/// unpaired, at α), drops its pass rate by more than `max_drop`, or (when the
/// study sets `min_pass_rate`) the Wilson lower bound of the pass rate is not
/// above it. Lists the points each newly fails, worst first, with the
/// command that re-runs them; `junit` gets one test case per gain set.
pub fn baseline_check(
    study: &Study,
    dir: &Path,
    rows: &[RunRow],
    baseline: &Baseline,
    max_lines: usize,
    junit: Option<&Path>,
) -> Result<CheckReport> {
    if !(baseline.max_drop >= 0.0 && baseline.max_drop <= 1.0) {
        return Err(input_err(format!("--max-drop {}: must be a fraction between 0 and 1", baseline.max_drop)));
    }
    let (bdir, wanted) = parse_spec(&baseline.spec);
    let (bstudy, brows) = read_folder(&bdir)?;
    let plan = Plan::new(study);
    let mut text = String::new();
    let mut ok = true;
    let mut failed: Vec<String> = Vec::new();
    // JUnit: one test case per gain set (its gate, the failure holding its
    // lines of the report) and one for `min_pass_rate`.
    let mut cases: Vec<JunitCase> = Vec::new();
    let mut case = |class: &str, name: &str, failure: Option<(String, String)>| {
        cases.push(JunitCase { class: class.to_string(), name: name.to_string(), failure });
    };
    let _ = writeln!(text, "{}: {} against baseline {}", study.name, dir.display(), bdir.display());
    for (gi, gains) in study.gains.iter().enumerate() {
        let bname = match (&wanted, bstudy.gains.len(), study.gains.len()) {
            (Some(w), _, _) => pick_gain_set(&bdir, &bstudy, Some(w))?,
            (None, 1, 1) => bstudy.gains[0].name.clone(),
            (None, _, _) => pick_gain_set(&bdir, &bstudy, Some(&gains.name))?,
        };
        let base = side_from_table(bdir.clone(), bstudy.clone(), &brows, bname);
        let cand = Side {
            dir: dir.to_path_buf(),
            gain_set: gains.name.clone(),
            study: study.clone(),
            runs: rows.iter().filter(|r| r.gain == gi).cloned().collect(),
        };
        let start = text.len();
        let c = compare_sides(&base, &cand, &study.tolerance, Pairing::Auto, baseline.alpha)?;
        let gate = c.gate(baseline.max_drop);
        ok &= gate.ok();
        if gate.significantly_worse {
            failed.push(format!(
                "{} is significantly worse than baseline {} (one-sided {} < α = {})",
                cand.gain_set,
                base.gain_set,
                p_text(c.p_value_worse),
                c.alpha
            ));
        }
        if gate.dropped_too_far {
            failed.push(format!(
                "{}'s pass rate drops by {} against baseline {} (more than max-drop {})",
                cand.gain_set,
                sig3(c.base_pass_rate - c.candidate_pass_rate),
                base.gain_set,
                baseline.max_drop
            ));
        }
        for name in &gate.requirements_worse {
            let r = c.requirements.iter().find(|r| &r.requirement == name).expect("a gated requirement is compared");
            failed.push(format!(
                "{} meets requirement {name} less often than baseline {} ({} against {}, one-sided {})",
                cand.gain_set,
                base.gain_set,
                sig3(r.candidate_pass_rate),
                sig3(r.base_pass_rate),
                p_text(r.p_value_worse)
            ));
        }
        let newly = newly_failing(study, &plan, &cand, &c);
        let ok_here = gate.ok();
        let judged = Judged { base: &base, cand: &cand, c, gate, newly };
        judged.write(&mut text, dir, baseline.max_drop, max_lines);
        let verdict = text.lines().last().unwrap_or_default().trim().to_string();
        let section = text[start..].to_string();
        case(
            &format!("{}.{}", study.name, cand.gain_set),
            &format!("no regression against {}", base.label()),
            (!ok_here).then_some((verdict, section)),
        );
    }
    if let Some(min) = study.tolerance.min_pass_rate {
        let n = rows.len() as u64;
        let passed = rows.iter().filter(|r| r.pass).count() as u64;
        let verdict =
            study.tolerance.verdict(passed, n, crate::analysis::wilson(passed, n, study.tolerance.confidence));
        ok &= verdict.holds;
        if !verdict.holds {
            failed.push(format!(
                "the lower {:.0} % Wilson bound of the pass rate, {}, is not above min_pass_rate {min}",
                study.tolerance.confidence * 100.0,
                sig3(verdict.interval.0)
            ));
        }
        let line = format!("min_pass_rate: {}", verdict.line());
        let _ = writeln!(text, "{line}");
        case(&study.name, "min_pass_rate", (!verdict.holds).then(|| (line.clone(), line)));
    }
    if ok {
        let _ = writeln!(text, "gate: no regression against the baseline → PASS");
    } else {
        let _ = writeln!(text, "gate: FAIL: {}", failed.join("; "));
    }
    if let Some(path) = junit {
        write_junit(path, &format!("{} against {}", study.name, bdir.display()), &cases)?;
    }
    Ok(CheckReport { text, ok })
}

/// One gain set of `check --baseline` judged against its baseline.
struct Judged<'a> {
    base: &'a Side,
    cand: &'a Side,
    c: Comparison,
    gate: cmp::GateOutcome,
    /// The runs at the points it newly fails, worst first.
    newly: Vec<Failure>,
}

impl Judged<'_> {
    /// Writes its section: how it was paired, the pass rates and their
    /// difference, the test, the points it newly fails (at most `max_lines`,
    /// each with the command that re-runs it from `dir`) and its gate line
    /// (the section's last line).
    fn write(&self, text: &mut String, dir: &Path, max_drop: f64, max_lines: usize) {
        let (base, cand, c, gate, newly) = (self.base, self.cand, &self.c, &self.gate, &self.newly);
        let _ = writeln!(
            text,
            "gain set {} against baseline {}: {}",
            cand.gain_set,
            base.gain_set,
            if c.paired {
                format!("paired on {} points", c.points.unwrap_or(0))
            } else {
                "unpaired (different sample plans)".to_string()
            }
        );
        let _ = writeln!(
            text,
            "  pass rate {} {} against {} {}; difference {} {}",
            sig3(c.candidate_pass_rate),
            interval(c.candidate_interval),
            sig3(c.base_pass_rate),
            interval(c.base_interval),
            signed(c.difference),
            interval(c.difference_interval)
        );
        if c.paired {
            let _ = writeln!(
                text,
                "  newly failing points {}, newly passing {}; one-sided exact McNemar {}",
                c.base_only_pass.unwrap_or(0),
                c.candidate_only_pass.unwrap_or(0),
                p_text(c.p_value_worse)
            );
        } else {
            let _ = writeln!(text, "  one-sided Fisher's exact {}", p_text(c.p_value_worse));
        }
        for f in newly.iter().take(max_lines) {
            let params: Vec<String> = f.params.iter().map(|(k, v)| format!("{k}={v}")).collect();
            let _ = writeln!(
                text,
                "  NEW FAIL run {} (point {}, seed {}{}{}): {}",
                f.run,
                f.run / cand.study.gains.len() as u64,
                f.seed,
                if params.is_empty() { "" } else { ", " },
                params.join(", "),
                f.message()
            );
            let _ = writeln!(text, "       reproduce: {}", super::rerun_line(dir, f.run));
        }
        if newly.len() > max_lines {
            let _ = writeln!(text, "  ... and {} more newly failing points", newly.len() - max_lines);
        }
        for r in &c.requirements {
            let worse = r.regressed(c.alpha, max_drop);
            let _ = writeln!(
                text,
                "  requirement {}: met {} {} against {} {}{}; one-sided {} → {}",
                r.requirement,
                sig3(r.candidate_pass_rate),
                interval(r.candidate_interval),
                sig3(r.base_pass_rate),
                interval(r.base_interval),
                match (r.base_only_pass, r.candidate_only_pass) {
                    (Some(b), Some(n)) => format!(", newly missed at {b} points, newly met at {n}"),
                    _ => String::new(),
                },
                p_text(r.p_value_worse),
                if worse { "WORSE" } else { "ok" }
            );
        }
        let _ = writeln!(
            text,
            "  gate: {} (one-sided {} {} α = {}); pass-rate drop {} {} max-drop {}{} → {}",
            if gate.significantly_worse { "significantly worse" } else { "not significantly worse" },
            p_text(c.p_value_worse),
            if gate.significantly_worse { "<" } else { "≥" },
            c.alpha,
            sig3(c.base_pass_rate - c.candidate_pass_rate),
            if gate.dropped_too_far { ">" } else { "≤" },
            max_drop,
            match gate.requirements_worse.len() {
                0 if c.requirements.is_empty() => String::new(),
                0 => "; no requirement met less often".to_string(),
                _ => format!("; met less often: {}", gate.requirements_worse.join(", ")),
            },
            if gate.ok() { "PASS" } else { "FAIL" }
        );
    }
}

/// The runs of `cand` at the points the comparison `c` found it newly
/// failing, worst first.
fn newly_failing(study: &Study, plan: &Plan, cand: &Side, c: &Comparison) -> Vec<Failure> {
    let by_point: std::collections::HashMap<u64, &RunRow> =
        cand.runs.iter().map(|r| (r.point(&cand.study), r)).collect();
    let mut newly: Vec<Failure> =
        c.newly_failing.iter().filter_map(|p| by_point.get(p)).map(|r| Failure::of(study, plan, r)).collect();
    newly.sort_by(|a, b| b.severity().total_cmp(&a.severity()).then(a.run.cmp(&b.run)));
    newly
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_split_on_the_last_colon_unless_the_whole_is_a_folder() {
        assert_eq!(parse_spec("results/x:seed"), (PathBuf::from("results/x"), Some("seed".into())));
        assert_eq!(parse_spec("a:b:unit-kp"), (PathBuf::from("a:b"), Some("unit-kp".into())));
        assert_eq!(parse_spec("results/x"), (PathBuf::from("results/x"), None));
        let dir = tempfile::tempdir().unwrap();
        let odd = dir.path().join("with:colon");
        std::fs::create_dir(&odd).unwrap();
        assert_eq!(parse_spec(odd.to_str().unwrap()), (odd.clone(), None));
    }
}
