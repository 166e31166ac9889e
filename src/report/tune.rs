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
         was then run with every gain set on fresh points nobody tuned on, and searched for its worst point. {cert}",
        objective.len()
    );
    doc.heading(2, "Tuned gains: the certificate");
    doc.paragraph(format!("**{lead}**"));
    doc.paragraph(format!("Tuned: {}", tuned.describe()));
    doc.heading(3, "Objective and each tuned gain against evaluations");
    doc.figure(progress, "tuning progress");
    doc.heading(3, "The worst point of the tuned gains");
    doc.figure(worst, "worst point");
    doc.paragraph(format!(
        "Below: the validation study (fresh points), with `{tuned_name}` against every gain set of the study."
    ));
    Ok(())
}
