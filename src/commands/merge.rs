//! `forcesweep merge`: the shards of one study into its tables.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use anyhow::{Context, Result, bail};

use super::{load_results_study, remove_stale_temps, write_text};
use crate::output::manifest::{Manifest, utc_iso};
use crate::output::{read_parquet, summary_frame, write_parquet};
use crate::report;
use crate::study::Shard;

/// `forcesweep merge`: checks that the folder holds every shard of one study
/// exactly once, then writes `runs.parquet`, `summary.parquet`, the manifest
/// and (unless `no_report`) the report.
pub fn merge(dir: &Path, no_report: bool, report_dir: Option<&Path>) -> Result<PathBuf> {
    let study = load_results_study(dir)?;
    let hash = study.hash();
    let mut shards: Vec<(Shard, Manifest)> = Vec::new();
    let mut counts = std::collections::BTreeSet::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let name = e?.file_name().to_string_lossy().into_owned();
        let Some(mid) = name.strip_prefix("manifest-").and_then(|r| r.strip_suffix(".json")) else {
            continue;
        };
        let path = dir.join(&name);
        let m: Manifest = serde_json::from_str(&std::fs::read_to_string(&path)?)
            .with_context(|| format!("reading {}", path.display()))?;
        let Some(s) = m.shard else { bail!("{}: not a shard manifest", path.display()) };
        if format!("{}-of-{}", s.index, s.count) != mid {
            bail!("{}: names shard {mid} but holds shard {}-of-{}", path.display(), s.index, s.count);
        }
        if m.study_hash != hash {
            bail!(
                "{}: shard of another study (hash {} ≠ {hash} of {}/study.toml)",
                path.display(),
                m.study_hash,
                dir.display()
            );
        }
        counts.insert(s.count);
        shards.push((s, m));
    }
    if shards.is_empty() {
        bail!("{}: no shard manifests (manifest-I-of-N.json) to merge", dir.display());
    }
    if counts.len() > 1 {
        bail!("{}: shards of different splits ({:?} shards); keep one split", dir.display(), counts);
    }
    let count = *counts.first().expect("one count");
    shards.sort_by_key(|(s, _)| s.index);
    let missing: Vec<String> =
        (0..count).filter(|i| !shards.iter().any(|(s, _)| s.index == *i)).map(|i| i.to_string()).collect();
    if !missing.is_empty() {
        bail!(
            "{}: shard(s) {} of {count} missing or not finished (no manifest-I-of-{count}.json); rerun them with --shard I/{count}",
            dir.display(),
            missing.join(", ")
        );
    }
    let total = study.total_runs();
    let mut frames = Vec::new();
    for (s, m) in &shards {
        let range = s.range(total);
        let path = dir.join(format!("runs-{}.parquet", s.suffix()));
        let df =
            read_parquet(&path).with_context(|| format!("shard {} of {count}: reading {}", s.index, path.display()))?;
        if df.height() as u64 != range.end - range.start || m.first_run != range.start {
            bail!(
                "{}: holds {} rows from run {}, expected runs {}..{}",
                path.display(),
                df.height(),
                m.first_run,
                range.start,
                range.end
            );
        }
        frames.push(df);
    }
    let mut all = frames.remove(0);
    for f in &frames {
        all.vstack_mut(f)?;
    }
    all.rechunk_mut();
    remove_stale_temps(dir);
    let _ = std::fs::remove_file(dir.join("manifest.json"));
    let runs_path = dir.join("runs.parquet");
    write_parquet(&mut all, &runs_path)?;
    let mut summary = summary_frame(&runs_path, &study)?;
    write_parquet(&mut summary, &dir.join("summary.parquet"))?;
    super::analyze_tables(dir, &study)?;
    let elapsed: f64 = shards.iter().map(|(_, m)| m.elapsed_s).sum();
    let manifest = Manifest {
        tool: "forcesweep".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        study: study.name.clone(),
        study_hash: hash,
        runs: total,
        first_run: 0,
        total_runs: total,
        shard: None,
        started: shards.iter().map(|(_, m)| m.started.clone()).min().unwrap_or_default(),
        finished: utc_iso(SystemTime::now()),
        elapsed_s: elapsed,
        threads: shards.iter().map(|(_, m)| m.threads).sum(),
        runs_per_s: total as f64 / elapsed.max(1e-9),
        diverged: shards.iter().map(|(_, m)| m.diverged).sum(),
        passed: shards.iter().map(|(_, m)| m.passed).sum(),
    };
    write_text(&dir.join("manifest.json"), &serde_json::to_string_pretty(&manifest)?)?;
    if !no_report {
        let rdir = report_dir.map(Path::to_path_buf).unwrap_or_else(|| Path::new("report").join(&study.name));
        report::write_report(dir, &rdir)?;
    }
    Ok(runs_path)
}
