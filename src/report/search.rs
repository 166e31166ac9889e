//! The report of a worst-case search (`report/<study>-search/`): per gain
//! set, the worst point each method found with the command line that
//! repeats it, its re-simulated trace (checked bit for bit against the
//! table), and the worst objective against evaluations for both methods.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{ReportError, Result, Shown, figures, finish_pages, fmt_opt, html_escape, register_font, slug};
use crate::metrics::Metric;
use crate::output::results;
use crate::output::search::{SEARCH_MANIFEST, SEARCH_TABLE, SearchRecord, read_search};
use crate::search::{Method, SearchBox, simulate_command, violated, worst_of};
use crate::sim::simulate_scenario;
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

    let tmp = super::new_report_dir(out)?;
    let built = (|| {
        let mut html = String::new();
        let mut md = String::new();
        let _ = writeln!(
            html,
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>forcesweep: worst case of {0}</title>\n<style>\
body{{font-family:sans-serif;margin:2em;max-width:1500px}} table{{border-collapse:collapse;margin:1em 0}} \
td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}} th{{background:#eee}} td:first-child{{text-align:left}} \
img{{max-width:100%;border:1px solid #ddd;margin:0.5em 0}} code{{word-break:break-all}} pre{{background:#f6f6f6;padding:1em;overflow:auto}}</style></head><body>\n\
<h1>Worst case of study <code>{0}</code></h1>\n<p>{1}</p>",
            html_escape(&study.name),
            html_escape(&study.description)
        );
        let _ = writeln!(md, "# Worst case of study `{}`\n\n{}\n", study.name, study.description);
        section(&study, &sbox, &records, &tmp, &mut html, &mut md)?;
        finish_pages(dir, &tmp, html, md)?;
        results::replace_report_dir(&tmp, out).map_err(ReportError::from)
    })();
    if let Err(e) = built {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    Ok(out.join("index.html"))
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
    html: &mut String,
    md: &mut String,
) -> Result<()> {
    let tol: Vec<String> = study.tolerance.bounds.iter().map(|(m, b)| format!("|{m}| ≤ {b}")).collect();
    let intro = format!(
        "Each gain set's box of {} varied parameters ({}) was searched for the point that maximizes the violation \
         margin of the tolerance ({}): per bound (|metric| − bound) / bound (a zero bound −1 while it holds, \
         its value when broken), the largest of them; positive fails. Every candidate ran on {} noise streams and the worst counts. \
         CMA-ES (IPOP restarts) and uniform random sampling had the same budget.",
        sbox.len(),
        sbox.names().join(", "),
        tol.join(", "),
        study.search.noise_seeds
    );
    let _ = writeln!(html, "<h2>Worst case</h2>\n<p>{}</p>", html_escape(&intro));
    let _ = writeln!(md, "## Worst case\n\n{intro}\n");
    let mut panels = Vec::new();
    for g in &study.gains {
        let by: Vec<(Method, Vec<SearchRecord>)> = Method::ALL.iter().map(|m| (*m, of(records, &g.name, *m))).collect();
        if by.iter().all(|(_, r)| r.is_empty()) {
            continue;
        }
        let s = slug(&g.name);
        let _ = writeln!(html, "<h3>Gain set <code>{}</code></h3>", html_escape(&g.name));
        let _ = writeln!(md, "### Gain set `{}`\n", g.name);
        let mut head = vec!["method", "worst margin", "violated", "evaluations to it", "first failure at"];
        let names = sbox.names();
        head.extend(names.iter().map(String::as_str));
        let _ = writeln!(
            html,
            "<table><tr>{}</tr>",
            head.iter().map(|h| format!("<th>{}</th>", html_escape(h))).collect::<String>()
        );
        let _ = writeln!(md, "| {} |\n|{}", head.join(" | "), "---|".repeat(head.len()));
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
                if v.is_empty() { "none".into() } else { crate::study::tolerance::names(&v) },
                format!("{} of {}", w.evaluations, w.budget),
                w.first_failure.map_or_else(|| "–".into(), |n| n.to_string()),
            ];
            cells.extend(r.params.iter().map(|p| fmt_opt(Some(*p))));
            let _ = writeln!(
                html,
                "<tr>{}</tr>",
                cells.iter().map(|c| format!("<td>{}</td>", html_escape(c))).collect::<String>()
            );
            let _ = writeln!(md, "| {} |", cells.join(" | "));
            commands.push((m.name(), simulate_command(study, sbox, g, r)));

            // Re-simulate the point on its worst noise stream and check it.
            let mut sc = study.scenario.clone();
            for (d, p) in sbox.dims.iter().zip(&r.params) {
                sc.set(&d.name, *p);
            }
            let mut trace = Vec::new();
            let again = simulate_scenario(&sc, g, stream(r.seed, NOISE_STREAM), Some(&mut trace));
            for &metric in Metric::ALL {
                let (a, b) = (again.metrics.get(metric), r.outcome.metrics.get(metric));
                if a.map(f64::to_bits) != b.map(f64::to_bits) {
                    return Err(ReportError::Mismatch { run: r.evaluation, metric: metric.name(), got: a, row: b });
                }
            }
            let label = match m {
                Method::Cmaes => "CMA-ES worst",
                Method::Random => "random worst",
            };
            shown.push(Shown {
                label,
                tag: format!("eval. {}", r.evaluation + 1),
                run: r.evaluation,
                value: r.outcome.metrics.ss_error_max_abs.unwrap_or(f64::NAN),
                trace,
            });
            scen.push(sc);
        }
        html.push_str("</table>\n");
        md.push('\n');
        for (m, c) in &commands {
            let _ = writeln!(html, "<p>{m}: <code>{}</code></p>", html_escape(c));
            let _ = writeln!(md, "{m}:\n\n```\n{c}\n```\n");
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
                &title
            );
            let svg = file.replace(".png", ".svg");
            let _ = writeln!(html, "<a href=\"{svg}\"><img src=\"{file}\" alt=\"worst points\"></a>");
            let _ = writeln!(md, "![worst points]({file})\n");
        }
        panels.push((
            g.name.clone(),
            by.iter().map(|(m, r)| (m.name(), r.iter().map(|x| x.objective).collect())).collect::<Vec<_>>(),
        ));
    }
    if !panels.is_empty() {
        let rows = panels.len().div_ceil(2) as u32;
        let file = both!(tmp, "search-progress", (1500, 420 * rows + 60), figures::search_progress, &panels);
        let svg = file.replace(".png", ".svg");
        let _ = writeln!(
            html,
            "<h3>Worst margin against evaluations</h3>\n<a href=\"{svg}\"><img src=\"{file}\" alt=\"progress\"></a>"
        );
        let _ = writeln!(md, "### Worst margin against evaluations\n\n![progress]({file})\n");
    }
    Ok(())
}
