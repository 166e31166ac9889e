//! The report of a worst-case search (`report/<study>-search/`): per gain
//! set, the worst point each method found with the command line that
//! repeats it, its re-simulated trace (checked bit for bit against the
//! table), and the worst objective against evaluations for both methods.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{Doc, ReportError, Result, Shown, figures, fmt_opt, register_font, slug};
use crate::output::results;
use crate::output::search::{SEARCH_MANIFEST, SEARCH_TABLE, SearchRecord, read_search};
use crate::search::{Method, SearchBox, simulate_command, violated, worst_of};
use crate::sim::simulate_scenario_robust;
use crate::study::Study;
use crate::study::sampling::{NOISE_STREAM, stream};

/// Writes the report of the search folder `dir` into `out` (replacing it
/// whole, as the study report does); returns its `index.html`.
pub fn write_search_report(dir: &Path, out: &Path) -> Result<PathBuf> {
    results::check_report_target(out)?;
    results::remove_stale_report_temps(out);
    let manifest = results::read_manifest(&dir.join(SEARCH_MANIFEST))?;
    results::verify_tables(dir, SEARCH_MANIFEST, &manifest, &[results::STUDY_FILE, SEARCH_TABLE])?;
    register_font();
    let study = Study::load(&dir.join(results::STUDY_FILE))?;
    let sbox = SearchBox::of(&study)?;
    let table = dir.join(SEARCH_TABLE);
    let records =
        read_search(&table, &sbox.names()).map_err(|source| ReportError::Table { path: table.clone(), source })?;

    super::build_pages(dir, out, |tmp| {
        let mut doc = Doc::new(
            format!("forcesweep: worst case of {}", study.name),
            format!("Worst case of study `{}`", study.name),
        );
        doc.paragraph(study.description.clone());
        section(&study, &sbox, &records, tmp, &mut doc)?;
        Ok(doc)
    })
}

/// What gives `outcome` its margin, in the metric's or requirement's units:
/// the bound or requirement whose margin is the largest (`|ss_error_max_abs|
/// = 0.623 N against ≤ 0.5 N`, `hold: ρ = −0.12 N`).
fn deciding(tol: &crate::study::Tolerance, outcome: &crate::sim::RunOutcome) -> String {
    use crate::study::tolerance::{margins, requirement_margins};
    if outcome.diverged() {
        return "diverged".into();
    }
    let sig = crate::analysis::sig3;
    let bounds = margins(tol, outcome).into_iter().map(|(m, margin)| {
        let u = super::unit_suffix(m.unit());
        let b = tol.bounds[&m];
        let text = match outcome.metrics.get(m) {
            Some(v) => format!("|{m}| = {}{u} against ≤ {}{u}", sig(v.abs()), crate::model::short(b)),
            None => format!("{m} never reached (bound {}{u})", crate::model::short(b)),
        };
        (margin, text)
    });
    let reqs =
        tol.requirements.list().iter().zip(requirement_margins(tol, outcome)).enumerate().map(|(k, (q, margin))| {
            let rho = outcome.requirements.get(k).copied().unwrap_or(f64::NAN);
            (margin, format!("{}: ρ = {} {}", q.name, sig(rho), q.unit()))
        });
    bounds
        .chain(reqs)
        .fold(None::<(f64, String)>, |best, (m, t)| match best {
            Some((b, _)) if b >= m => best,
            _ => Some((m, t)),
        })
        .map_or_else(|| "–".into(), |(_, t)| t)
}

/// The records of one gain set and method, in evaluation order.
fn of(records: &[SearchRecord], gain: &str, method: Method) -> Vec<SearchRecord> {
    let mut v: Vec<SearchRecord> =
        records.iter().filter(|r| r.gain_set == gain && r.method == method.name()).cloned().collect();
    v.sort_by_key(|r| r.evaluation);
    v
}

/// The "Worst case" section: a table and two figures per gain set.
pub(super) fn section(
    study: &Study,
    sbox: &SearchBox,
    records: &[SearchRecord],
    tmp: &Path,
    doc: &mut Doc,
) -> Result<()> {
    let tol = study.tolerance.describe("≤", ", ");
    let intro = format!(
        "Each gain set's box of {} varied parameters ({}) was searched for the point that maximizes the violation \
         margin of the tolerance ({}): per bound (|metric| − bound) / bound (a zero bound −1 while it holds, \
         its value when broken), the largest of them; positive fails. Every candidate ran on {} noise streams and the worst counts. \
         CMA-ES (IPOP restarts) and uniform random sampling had the same budget.",
        sbox.len(),
        sbox.names().join(", "),
        tol,
        study.search.noise_seeds
    );
    doc.heading(2, "Worst case");
    doc.paragraph(intro);
    let mut panels = Vec::new();
    for g in &study.gains {
        let by: Vec<(Method, Vec<SearchRecord>)> = Method::ALL.iter().map(|m| (*m, of(records, &g.name, *m))).collect();
        if by.iter().all(|(_, r)| r.is_empty()) {
            continue;
        }
        let s = slug(&g.name);
        doc.heading(3, format!("Gain set `{}`", g.name));
        let mut head: Vec<String> = [
            "method",
            "worst margin (× bound)",
            "what decides it, in its units",
            "violated",
            "evaluations to it",
            "first failure at",
        ]
        .map(String::from)
        .to_vec();
        head.extend(sbox.names().into_iter().map(|p| super::with_unit(&p, crate::model::param_unit(&p))));
        let mut rows = Vec::new();
        let mut shown = Vec::new();
        let mut scen = Vec::new();
        let mut commands = Vec::new();
        for (m, recs) in &by {
            let Some(w) = worst_of(recs) else { continue };
            let r = &w.record;
            let v = violated(&study.tolerance, &r.outcome);
            let mut cells = vec![
                m.name().to_string(),
                fmt_opt(Some(r.objective)),
                deciding(&study.tolerance, &r.outcome),
                if v.is_empty() { "none".into() } else { crate::study::tolerance::names(&v) },
                format!("{} of {}", w.evaluations, w.budget),
                w.first_failure.map_or_else(|| "–".into(), |n| n.to_string()),
            ];
            // With the digits the parameter's range needs (a3 1.00475, not 1.00).
            cells.extend(sbox.dims.iter().zip(&r.params).map(|(d, p)| super::value_text(study, &d.name, *p)));
            rows.push(cells);
            commands.push((m.name(), simulate_command(study, sbox, g, r)));

            // Re-simulate the point on its worst noise stream and check it.
            let mut sc = study.scenario.clone();
            for (d, p) in sbox.dims.iter().zip(&r.params) {
                sc.set(&d.name, *p);
            }
            let mut trace = Vec::new();
            let (again, robust) = simulate_scenario_robust(
                &sc,
                g,
                stream(r.seed, NOISE_STREAM),
                Some(&mut trace),
                &study.tolerance.requirements,
            );
            again.rerun_matches(&r.outcome).map_err(|d| ReportError::mismatch(r.evaluation, d))?;
            let label = match m {
                Method::Cmaes => "CMA-ES worst",
                Method::Random => "random worst",
            };
            shown.push(Shown {
                label: label.to_string(),
                tag: format!("eval. {}", r.evaluation + 1),
                value: r.outcome.metrics.ss_error_max_abs.unwrap_or(f64::NAN),
                trace,
                marks: super::marks(&study.tolerance.requirements, &robust, sc.duration),
            });
            scen.push(sc);
        }
        doc.table(head, rows);
        for (m, c) in commands {
            doc.paragraph(format!("{m}, to reproduce:"));
            doc.pre(c, "sh");
        }
        if !shown.is_empty() {
            let title = format!("gain set {}: the worst point of each method, re-simulated", g.name);
            let file = both!(
                tmp,
                format!("search-{s}-traces"),
                (1500, 400 * shown.len() as u32 + 60),
                figures::traces,
                &shown,
                &scen,
                &title,
                &figures::TraceContext::of(study)
            );
            doc.figure(file, "worst points");
        }
        panels.push((
            g.name.clone(),
            by.iter().map(|(m, r)| (m.name(), r.iter().map(|x| x.objective).collect())).collect::<Vec<_>>(),
        ));
    }
    if !panels.is_empty() {
        let rows = panels.len().div_ceil(2) as u32;
        let file = both!(tmp, "search-progress", (1500, 420 * rows + 60), figures::search_progress, &panels);
        doc.heading(3, "Worst margin against evaluations");
        doc.figure(file, "progress");
    }
    Ok(())
}
