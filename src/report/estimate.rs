//! The report of a rare-failure estimate (`report/<study>-estimate/`): per
//! gain set, the estimate with its interval against the runs plain Monte
//! Carlo would need, each level's threshold, acceptance and chain
//! correlation, the failing samples of the last level on the two factors
//! that separate them most, and the most probable failure with the command
//! that repeats it.

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde_json::Value;

use super::{Doc, ReportError, Result, figures, register_font, slug};
use crate::output::estimate::{ESTIMATE_MANIFEST, ESTIMATE_SUMMARY, ESTIMATE_TABLE, EstimateRow, read_estimate};
use crate::output::results;
use crate::search::estimate::EstimateSpace;
use crate::study::Study;

/// A JSON value for a table cell (`–` when missing or null).
fn shown(v: Option<&Value>) -> String {
    match v {
        Some(Value::Number(n)) if n.is_u64() || n.is_i64() => n.to_string(),
        Some(Value::Number(n)) => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e5) { format!("{x:.3e}") } else { crate::analysis::sig3(x) }
        }
        Some(Value::Bool(b)) => b.to_string(),
        Some(Value::String(s)) => s.clone(),
        _ => "–".into(),
    }
}

/// Field `key` of JSON object `v` for a table cell.
fn cell(v: &Value, key: &str) -> String {
    shown(v.get(key))
}

/// Writes the report of the estimate folder `dir` into `out` (replacing it
/// whole); returns its `index.html`.
pub fn write_estimate_report(dir: &Path, out: &Path) -> Result<PathBuf> {
    results::check_report_target(out)?;
    results::remove_stale_report_temps(out);
    let manifest = results::read_manifest(&dir.join(ESTIMATE_MANIFEST))?;
    results::verify_tables(
        dir,
        ESTIMATE_MANIFEST,
        &manifest,
        &[results::STUDY_FILE, ESTIMATE_TABLE, ESTIMATE_SUMMARY],
    )?;
    register_font();
    let study = Study::load(&dir.join(results::STUDY_FILE))?;
    let space = EstimateSpace::of(&study)?;
    let table = dir.join(ESTIMATE_TABLE);
    let rows =
        read_estimate(&table, &space.columns()).map_err(|source| ReportError::Table { path: table.clone(), source })?;
    let jpath = dir.join(ESTIMATE_SUMMARY);
    let io = |error: std::io::Error| ReportError::Io { path: jpath.clone(), error };
    let text = std::fs::read_to_string(&jpath).map_err(io)?;
    let json: Value = serde_json::from_str(&text).map_err(|e| io(std::io::Error::other(e)))?;
    super::build_pages(dir, out, |tmp| {
        let mut doc = Doc::new(
            format!("forcesweep: how rare a failure is in {}", study.name),
            format!("Failure probability of study `{}`", study.name),
        );
        doc.paragraph(study.description.clone());
        // The answer first: every gain set's failure probability on one screen.
        let empty = Vec::new();
        let gain_sets = json["gain_sets"].as_array().unwrap_or(&empty);
        doc.table(ESTIMATE_HEAD.map(String::from).to_vec(), gain_sets.iter().map(estimate_row).collect());
        doc.paragraph(format!(
            "Subset simulation (Au & Beck, 2001) over the standard-normal image of the study's {} continuous \
             varied parameters ({}){}: {} samples per level, each level conditioned on the {} % of the previous \
             one with the largest margin (component-wise modified Metropolis chains, {} burn-in steps each). \
             A run fails when its margin is positive: {}{}.",
            space.dims.len(),
            space.names().join(", "),
            if space.strata.len() > 1 {
                format!(
                    ", each of the {} combinations of the `values` parameters a stratum of its own",
                    space.strata.len()
                )
            } else {
                String::new()
            },
            cell(&json["settings"], "per_level"),
            json["settings"]["level_probability"]
                .as_f64()
                .map_or_else(|| "–".into(), |p| crate::analysis::sig3(100.0 * p)),
            crate::search::subset::BURN_IN,
            study.tolerance.describe("≤", ", "),
            if study.tolerance.requirements.list().is_empty() { "" } else { ", and every requirement holds" },
        ));
        for g in gain_sets {
            gain_section(&study, &space, g, &rows, tmp, &mut doc)?;
        }
        Ok(doc)
    })
}

/// The columns of a gain set's estimate.
const ESTIMATE_HEAD: [&str; 7] = [
    "gain set",
    "failure probability",
    "CoV",
    "95 % interval",
    "runs",
    "plain Monte Carlo for the same CoV",
    "stopped at",
];

/// A gain set's estimate as a table row under [`ESTIMATE_HEAD`].
fn estimate_row(g: &Value) -> Vec<String> {
    let interval = g["interval"].as_array().map(|a| format!("{} … {}", shown(a.first()), shown(a.get(1))));
    let estimate =
        if g["cov"].is_null() { format!("below {} at 95 % (no run failed)", cell(g, "bound")) } else { cell(g, "p_f") };
    vec![
        cell(g, "gain_set"),
        estimate,
        cell(g, "cov"),
        interval.unwrap_or_else(|| "–".into()),
        cell(g, "runs"),
        cell(g, "monte_carlo_runs_for_same_cov"),
        cell(g, "stop").replace('_', " "),
    ]
}

/// One gain set's section.
fn gain_section(
    study: &Study,
    space: &EstimateSpace,
    g: &Value,
    rows: &[EstimateRow],
    tmp: &Path,
    doc: &mut Doc,
) -> Result<()> {
    let name = g["gain_set"].as_str().unwrap_or("");
    doc.heading(2, format!("Gain set `{name}`"));
    doc.table(ESTIMATE_HEAD[1..].iter().map(|h| h.to_string()).collect(), vec![estimate_row(g)[1..].to_vec()]);
    if g["monte_carlo"].as_bool() == Some(true) {
        doc.paragraph("Failures are common enough that level 0, plain Monte Carlo, decided the estimate.");
    }
    let mut lrows = Vec::new();
    let empty = Vec::new();
    for l in g["levels"].as_array().unwrap_or(&empty) {
        lrows.push(vec![
            cell(l, "stratum"),
            cell(l, "repetition"),
            cell(l, "level"),
            if l["condition"].is_null() { "all".into() } else { format!("margin ≥ {}", cell(l, "condition")) },
            cell(l, "probability"),
            cell(l, "acceptance"),
            cell(l, "spread"),
            cell(l, "gamma"),
            cell(l, "runs"),
        ]);
    }
    doc.heading(3, "Levels");
    doc.paragraph(
        "Each level's samples, the region they were conditioned on, the fraction of them in the next region \
         (the last level: failing), the chains' acceptance rate and proposal spread, and γ, the chains' \
         correlation that widens the coefficient of variation.",
    );
    doc.table(
        ["stratum", "repetition", "level", "conditioned on", "P", "acceptance", "spread", "γ", "runs"]
            .map(String::from)
            .to_vec(),
        lrows,
    );
    if let Some(view) = view(space, g, name, rows) {
        let file = both!(tmp, format!("estimate-{}", slug(name)), (1500, 620), figures::estimate_samples, &view);
        doc.figure(file, "failing samples");
    }
    if let Some(m) = g.get("most_probable_failure").filter(|m| !m.is_null()) {
        let params: Vec<String> = m["parameters"]
            .as_object()
            .map(|o| o.iter().map(|(k, v)| format!("{k} = {}", shown(Some(v)))).collect())
            .unwrap_or_default();
        doc.paragraph(format!(
            "The most probable failure (the failing sample nearest the origin of the standard-normal space): {}, \
             margin {}. To reproduce it:",
            params.join(", "),
            cell(m, "margin")
        ));
        doc.pre(m["command"].as_str().unwrap_or("").to_string(), "sh");
    }
    let _ = study;
    Ok(())
}

/// The figure's data: the stratum with the most failing samples, its level
/// 0 and its last level; the two continuous factors whose failing values
/// stand furthest from level 0's (in level 0's standard deviations).
fn view<'a>(
    space: &'a EstimateSpace,
    g: &Value,
    name: &'a str,
    rows: &[EstimateRow],
) -> Option<figures::EstimateView<'a>> {
    let mine: Vec<&EstimateRow> = rows.iter().filter(|r| r.gain_set == name && r.repetition == 0).collect();
    let strata = space.strata.len() as u32;
    let stratum = (0..strata).max_by_key(|s| mine.iter().filter(|r| r.stratum == *s && r.margin > 0.0).count())?;
    let mine: Vec<&EstimateRow> = mine.into_iter().filter(|r| r.stratum == stratum).collect();
    let last = mine.iter().map(|r| r.level).max()?;
    let shown: Vec<&EstimateRow> = mine.into_iter().filter(|r| r.level == 0 || (r.level == last && r.state)).collect();
    let kind: Vec<u8> = shown
        .iter()
        .map(|r| {
            if r.margin > 0.0 {
                2
            } else if r.level == 0 {
                0
            } else {
                1
            }
        })
        .collect();
    let names = space.columns();
    let d = space.dims.len();
    let separation = |j: usize| {
        let zero: Vec<f64> = shown.iter().filter(|r| r.level == 0).map(|r| r.params[j]).collect();
        let fail: Vec<f64> = shown.iter().filter(|r| r.margin > 0.0).map(|r| r.params[j]).collect();
        if fail.is_empty() || zero.len() < 2 {
            return 0.0;
        }
        let m0 = zero.iter().sum::<f64>() / zero.len() as f64;
        let sd = (zero.iter().map(|x| (x - m0).powi(2)).sum::<f64>() / (zero.len() - 1) as f64).sqrt();
        let mf = fail.iter().sum::<f64>() / fail.len() as f64;
        if sd > 0.0 { (mf - m0).abs() / sd } else { 0.0 }
    };
    let mut order: Vec<usize> = (0..d).collect();
    order.sort_by(|&a, &b| separation(b).total_cmp(&separation(a)).then(a.cmp(&b)));
    let x = *order.first()?;
    let y = order.get(1).copied();
    let levels = g["levels"]
        .as_array()?
        .iter()
        .filter(|l| l["stratum"].as_u64() == Some(u64::from(stratum)) && l["repetition"].as_u64() == Some(0))
        .scan(1.0, |acc, l| {
            *acc *= l["probability"].as_f64().unwrap_or(0.0);
            Some((l["level"].as_u64().unwrap_or(0) as u32, *acc))
        })
        .collect();
    Some(figures::EstimateView {
        gain: name,
        x: (names[x].clone(), shown.iter().map(|r| r.params[x]).collect()),
        y: match y {
            Some(y) => (names[y].clone(), shown.iter().map(|r| r.params[y]).collect()),
            None => ("margin".to_string(), shown.iter().map(|r| r.margin).collect()),
        },
        kind,
        levels,
    })
}
