//! The page of `forcesweep check`: the gate's verdict first, then the
//! failing runs (worst first), then the passing runs closest to each bound
//! and requirement, and the traces of the worst failure and the closest
//! calls, re-simulated and checked against their rows.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{Doc, Model, Result, Shown, figures, marks, register_font};
use crate::output::results;

/// One run as the check page lists it.
#[derive(Clone, Debug)]
pub struct CheckRun {
    /// Run index.
    pub run: u64,
    /// Its gain set.
    pub gain_set: String,
    /// Its varied parameters and their values.
    pub params: Vec<(String, f64)>,
    /// What it breaks (a failing run) or how close it came (a passing one).
    pub what: String,
    /// The command that re-runs it.
    pub reproduce: String,
}

/// The passing runs closest to one bound or requirement.
#[derive(Clone, Debug)]
pub struct Closest {
    /// The bound (`|ss_error_max_abs| ≤ 0.5 N`) or requirement.
    pub what: String,
    /// Its runs, least margin first.
    pub runs: Vec<CheckRun>,
}

/// What the check page shows: the gate's lines and the runs it names.
#[derive(Clone, Debug)]
pub struct CheckPage {
    /// One verdict line per gain set, then the gate's line.
    pub verdicts: Vec<String>,
    /// The gate's line (`gate: PASS …`).
    pub gate: String,
    /// Every failing run, worst first.
    pub failing: Vec<CheckRun>,
    /// Per bound and requirement, the passing runs closest to it.
    pub closest: Vec<Closest>,
}

/// Most failing runs the page lists (the rest are counted).
const MAX_LISTED: usize = 200;

/// Writes the check page of the complete results folder `dir` into `out`.
pub fn write_check_report(dir: &Path, out: &Path, page: &CheckPage) -> Result<PathBuf> {
    results::check_report_target(out)?;
    results::remove_stale_report_temps(out);
    let model = Model::load(dir)?;
    register_font();
    super::build_pages(dir, out, |tmp| check_page(&model, page, tmp))
}

/// The table of `runs` (`what` is the column saying what each run did).
fn run_table(doc: &mut Doc, model: &Model, runs: &[CheckRun], what: &str) {
    let mut head = vec!["run".to_string(), "gain set".to_string()];
    head.extend(model.study.vary.iter().map(|(p, _)| super::with_unit(p, crate::model::param_unit(p))));
    head.extend([what.to_string(), "reproduce".to_string()]);
    let rows = runs
        .iter()
        .map(|r| {
            let mut cells = vec![r.run.to_string(), format!("`{}`", r.gain_set)];
            cells.extend(r.params.iter().map(|(p, v)| super::analyses::bound(&model.study, p, *v)));
            cells.extend([r.what.clone(), format!("`{}`", r.reproduce)]);
            cells
        })
        .collect();
    doc.table(head, rows);
}

fn check_page(model: &Model, page: &CheckPage, tmp: &Path) -> Result<Doc> {
    let study = &model.study;
    let mut doc = Doc::new(format!("forcesweep: check {}", study.name), format!("Check of study `{}`", study.name));
    doc.paragraph(study.description.clone());
    let tol = study.tolerance.describe("≤", ", ");
    let n = model.runs.run.len();
    doc.paragraph(format!(
        "{n} runs judged. A run passes when: {}.",
        if tol.is_empty() { "not diverged".to_string() } else { format!("not diverged, {tol}") }
    ));
    let mut lines = page.verdicts.clone();
    lines.push(format!("**{}**", page.gate));
    doc.list(lines, true);
    doc.contents();

    doc.heading(2, "Failing runs");
    if page.failing.is_empty() {
        doc.paragraph("No run fails.");
    } else {
        doc.paragraph(format!(
            "{} failing run{}, worst first (by how far past its bound, or how far below its requirement, each \
             run goes); each line's command re-runs it and prints its metrics.",
            page.failing.len(),
            if page.failing.len() == 1 { "" } else { "s" }
        ));
        run_table(&mut doc, model, &page.failing[..page.failing.len().min(MAX_LISTED)], "what it breaks");
        if page.failing.len() > MAX_LISTED {
            doc.paragraph(format!("… and {} more: `runs.parquet` has them all.", page.failing.len() - MAX_LISTED));
        }
    }

    doc.heading(2, "Closest calls");
    doc.paragraph(
        "The passing runs with the least margin on each bound and requirement: where the next change to the \
         controller or the plant would break the gate first.",
    );
    for c in &page.closest {
        doc.heading(3, c.what.clone());
        if c.runs.is_empty() {
            doc.paragraph("No passing run has a value for it.");
        } else {
            run_table(&mut doc, model, &c.runs, "margin");
        }
    }

    // The worst failure and the closest call of each bound, drawn.
    let mut picks: Vec<(String, u64)> =
        page.failing.first().map(|f| ("worst failing run".to_string(), f.run)).into_iter().collect();
    for c in &page.closest {
        if let Some(r) = c.runs.first()
            && !picks.iter().any(|p| p.1 == r.run)
            && picks.len() < 4
        {
            picks.push((format!("closest to {}", c.what), r.run));
        }
    }
    if !picks.is_empty() {
        let (mut shown, mut scen) = (Vec::new(), Vec::new());
        for (label, run) in picks {
            let Some(i) = model.runs.run.iter().position(|&r| r == run) else { continue };
            let (trace, robust) = model.resimulate(i)?;
            let s = model.plan.scenario(run / study.gains.len() as u64);
            let marks = marks(&study.tolerance.requirements, &robust, s.duration);
            let value = model.runs.metric(crate::metrics::Metric::SsErrorMaxAbs)[i].unwrap_or(f64::NAN);
            shown.push(Shown { label, tag: format!("run {run}, {}", model.runs.gain_set[i]), value, trace, marks });
            scen.push(s);
        }
        let height = 130 + 340 * shown.len() as u32;
        let file = both!(
            tmp,
            "check-traces",
            (1500, height),
            figures::traces,
            &shown,
            &scen,
            "the worst failing run and the closest calls",
            &figures::TraceContext::of(study)
        );
        let mut inner = Doc::default();
        inner.figure(file, "the worst failing run and the closest calls");
        doc.heading(2, "Traces");
        doc.details("The worst failing run and the closest calls, re-simulated", inner);
    }
    Ok(doc)
}
