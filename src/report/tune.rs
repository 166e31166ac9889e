//! The report of a tune folder: the certificate in words first, then the
//! objective and each tuned gain against evaluations, the worst point of the
//! tuned gains re-simulated, and below them the validation study's own
//! report (the comparison of tuned against the start on fresh points).

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{Doc, ReportError, Result, Shown, figures, io_at, register_font};
use crate::output::read_parquet;
use crate::output::results;
use crate::sim::simulate_scenario_robust;
use crate::study::Study;
use crate::study::sampling::{NOISE_STREAM, stream};

/// Writes the report of the finished tune folder `dir` into `out`: the
/// validation study's report with the certificate in front.
pub fn write_tune_report(dir: &Path, out: &Path) -> Result<PathBuf> {
    super::write_report_with(dir, out, |tmp, doc| certificate(dir, tmp, doc))
}

/// The certificate section of tune folder `dir`, its figures drawn in `out`.
fn certificate(dir: &Path, out: &Path, doc: &mut Doc) -> Result<()> {
    register_font();
    let study = Study::load(&dir.join(results::STUDY_FILE))?;
    let json_path = dir.join("tune.json");
    let text = std::fs::read_to_string(&json_path).map_err(io_at(&json_path))?;
    let j: serde_json::Value =
        serde_json::from_str(&text).map_err(|source| ReportError::Json { path: json_path.clone(), source })?;
    let table = dir.join("tune.parquet");
    let df = read_parquet(&table).map_err(|source| ReportError::Table { path: table.clone(), source })?;
    let col = |n: &str| -> Vec<f64> {
        df.column(n)
            .ok()
            .and_then(|c| c.cast(&polars::prelude::DataType::Float64).ok())
            .map(|c| c.f64().map(|v| v.iter().map(|x| x.unwrap_or(f64::NAN)).collect()).unwrap_or_default())
            .unwrap_or_default()
    };
    let skip = ["evaluation", "generation", "objective", "train_passes", "train_points"];
    let gains: Vec<(String, Vec<f64>)> = df
        .get_column_names()
        .iter()
        .map(|n| n.to_string())
        .filter(|n| !skip.contains(&n.as_str()))
        .map(|n| {
            let v = col(&n);
            (n, v)
        })
        .collect();
    let objective = col("objective");

    // The worst point the search found for the tuned gains, re-simulated.
    let tuned_name = j["tuned"]["name"].as_str().unwrap_or("tuned").to_string();
    let tuned = study
        .gains
        .iter()
        .find(|g| g.name == tuned_name)
        .cloned()
        .ok_or_else(|| ReportError::NoGainSet { path: dir.join(results::STUDY_FILE), name: tuned_name.clone() })?;
    let mut sc = study.scenario.clone();
    if let Some(params) = j["worst"]["parameters"].as_object() {
        for (k, v) in params {
            if let Some(x) = v.as_f64() {
                sc.set(k, x);
            }
        }
    }
    let seed = j["worst"]["seed"].as_u64().unwrap_or(0);
    let mut trace = Vec::new();
    let reqs = &study.tolerance.requirements;
    let (o, robust) = simulate_scenario_robust(&sc, &tuned, stream(seed, NOISE_STREAM), Some(&mut trace), reqs);
    let shown = vec![Shown {
        label: "worst point".to_string(),
        tag: format!("margin {}", crate::analysis::sig3(j["worst"]["margin"].as_f64().unwrap_or(f64::NAN))),
        value: o.metrics.ss_error_max_abs.unwrap_or(f64::NAN),
        trace,
        marks: super::marks(reqs, &robust, sc.duration),
    }];
    let title = format!("`{tuned_name}`: the worst point the search found in the study's box, re-simulated");
    let progress = both!(
        out,
        "tune-progress",
        (1500, 360 * (1 + gains.len()).div_ceil(2) as u32 + 60),
        figures::tune_progress,
        &objective,
        &gains
    );
    let worst = both!(
        out,
        "tune-worst-trace",
        (1500, 460),
        figures::traces,
        &shown,
        std::slice::from_ref(&sc),
        &title,
        &figures::TraceContext::of(&study)
    );

    let cert = j["certificate"].as_str().unwrap_or_default().to_string();
    let start = j["start"]["name"].as_str().unwrap_or("start");
    let lead = format!(
        "The tuner started from `{start}` and searched {} candidates on the study's own training points; the best, `{tuned_name}`, \
         was then run with every gain set on fresh points nobody tuned on, and searched for its worst point.",
        objective.len()
    );
    doc.heading(2, "Tuned gains: the certificate");
    doc.paragraph(lead);
    let (head, rows) = certificate_table(&j, &study, start, &tuned_name);
    doc.table(head, rows);
    if let Some(command) = j["worst"]["command"].as_str() {
        doc.paragraph("The worst point found, to reproduce:");
        doc.pre(command, "sh");
    }
    let mut said = Doc::default();
    said.paragraph(cert);
    doc.details("The certificate as `tune` printed it", said);
    doc.heading(3, "Objective and each tuned gain against evaluations");
    doc.figure(progress, "tuning progress");
    doc.heading(3, "The worst point of the tuned gains");
    doc.figure(worst, "worst point");
    doc.paragraph(format!(
        "Below: the validation study (fresh points), with `{tuned_name}` against every gain set of the study."
    ));
    Ok(())
}

/// A gain or objective at four significant figures (`0.8213`, `12,350`).
fn sig4(x: f64) -> String {
    if !x.is_finite() || x == 0.0 {
        return format!("{x}");
    }
    let mag = x.abs().log10().floor() as i32;
    let decimals = (3 - mag).clamp(0, 12) as usize;
    if x.abs() >= 1e4 && x > 0.0 {
        return crate::model::thousands(x.round() as u64);
    }
    let s = format!("{x:.decimals$}");
    // 50, not 50.00; 0.5, not 0.5000.
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
}

/// The certificate as a table: start and tuned gains side by side, the
/// objective, the training and validation pass rates with their interval,
/// the paired comparison on the fresh points and the worst point found, from
/// `tune.json` (`j`).
fn certificate_table(
    j: &serde_json::Value,
    study: &Study,
    start: &str,
    tuned: &str,
) -> (Vec<String>, Vec<Vec<String>>) {
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    let pct = |v: f64| format!("{} %", crate::analysis::percent(v));
    let head = vec![String::new(), format!("start `{start}`"), format!("tuned `{tuned}`")];
    let mut rows = Vec::new();
    if let (Some(a), Some(b)) = (j["start"]["gains"].as_object(), j["tuned"]["gains"].as_object()) {
        for (k, v) in a {
            let w = &b[k];
            let cell = |v: &serde_json::Value| v.as_f64().map_or_else(|| v.as_str().unwrap_or("").to_string(), sig4);
            let (x, y) = (cell(v), cell(w));
            // An unchanged gain reads the same on both sides.
            rows.push(vec![format!("`{k}`"), x.clone(), if x == y { format!("{y} (unchanged)") } else { y }]);
        }
    }
    let label = j["objective_label"].as_str().unwrap_or("objective");
    rows.push(vec![
        format!("objective ({label}, training points; lower is better)"),
        crate::analysis::sig3(f(&j["objective"]["start"])),
        crate::analysis::sig3(f(&j["objective"]["tuned"])),
    ]);
    let train = j["train_points"].as_u64().map_or(String::new(), |n| format!(" of {}", crate::model::thousands(n)));
    rows.push(vec![
        format!("training pass rate{train} (what it was tuned on)"),
        if j["start_train_pass_rate"].is_null() { "–".into() } else { pct(f(&j["start_train_pass_rate"])) },
        pct(f(&j["train_pass_rate"])),
    ]);
    let interval = |k: &str| {
        let v = &j[k];
        format!("[{}, {}]", crate::analysis::percent(f(&v[0])), crate::analysis::percent(f(&v[1])))
    };
    let fresh = j["validate_points"]
        .as_u64()
        .map_or(String::new(), |n| format!(" on {} fresh points", crate::model::thousands(n)));
    rows.push(vec![
        format!("validation pass rate{fresh} [Wilson interval]"),
        format!("{} {}", pct(f(&j["start_validate_pass_rate"])), interval("start_validate_interval")),
        format!("{} {}", pct(f(&j["validate_pass_rate"])), interval("validate_interval")),
    ]);
    let (better, worse) = (j["better"].as_u64().unwrap_or(0), j["worse"].as_u64().unwrap_or(0));
    rows.push(vec![
        "paired on the fresh points".into(),
        String::new(),
        format!(
            "passes {better} the start fails, fails {worse} it passes (exact McNemar {})",
            crate::analysis::p_text(f(&j["p_value"]))
        ),
    ]);
    if let Some(params) = j["worst"]["parameters"].as_object() {
        // With the digits each parameter's range needs.
        let at: Vec<String> =
            params.iter().map(|(k, v)| format!("{k} = {}", super::value_text(study, k, f(v)))).collect();
        rows.push(vec![
            "worst point found (its margin; > 0 fails)".into(),
            String::new(),
            format!("{} at {}", crate::analysis::sig3(f(&j["worst"]["margin"])), at.join(", ")),
        ]);
    }
    (head, rows)
}
