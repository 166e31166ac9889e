//! `forcesweep merge`: the shards of one study into its tables.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use anyhow::{Context, Result};

use super::run::report_dir_of;
use super::{check_run_column, input_err, load_results_study, refusal};
use crate::output::chunks::assemble_runs;
use crate::output::manifest::Manifest;
use crate::output::results::{self, LockMode};
use crate::output::{runs_frame, summary_frame, write_parquet_file};
use crate::study::Shard;

/// `forcesweep merge`: under the folder's exclusive lock (refused while any
/// shard is still running), checks that the folder holds every shard of one
/// study exactly once, each table unchanged since its shard wrote it (content
/// hash) and holding exactly its run range, then commits `runs.parquet`,
/// `summary.parquet` and the manifest (last), and (unless `no_report`) draws
/// the report. On any error it writes nothing.
pub fn merge(dir: &Path, no_report: bool, report_dir: Option<&Path>) -> Result<PathBuf> {
    if !dir.join(results::RESULTS_MARKER).is_file() {
        return Err(input_err(format!(
            "{}: not a results folder written by forcesweep (no {}); merge writes only into the folder its shards made",
            dir.display(),
            results::RESULTS_MARKER
        )));
    }
    let _lock = results::lock_folder(dir, LockMode::Exclusive, "merge").map_err(refusal)?;
    let study = load_results_study(dir)?;
    let hash = study.hash();
    let rdir = (!no_report).then(|| report_dir_of(report_dir, &study));
    if let Some(r) = &rdir {
        results::check_report_target(r).map_err(refusal)?;
    }
    if results::folder_study_hash(dir).map_err(refusal)?.as_deref() != Some(hash.as_str()) {
        return Err(input_err(format!(
            "{}: study.toml is not in its resolved form; run the study again",
            dir.display()
        )));
    }
    let mut shards: Vec<(Shard, Manifest)> = Vec::new();
    let mut counts = std::collections::BTreeSet::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let name = e?.file_name().to_string_lossy().into_owned();
        let Some(mid) = name.strip_prefix("manifest-").and_then(|r| r.strip_suffix(".json")) else {
            continue;
        };
        let path = dir.join(&name);
        let m = results::read_manifest(&path).map_err(refusal)?;
        let Some(s) = m.shard else { return Err(input_err(format!("{}: not a shard manifest", path.display()))) };
        if s.suffix() != mid {
            return Err(input_err(format!("{}: names shard {mid} but holds shard {}", path.display(), s.suffix())));
        }
        if m.study_hash != hash {
            return Err(input_err(format!(
                "{}: shard of another study (hash {} ≠ {hash} of {}/study.toml)",
                path.display(),
                m.study_hash,
                dir.display()
            )));
        }
        counts.insert(s.count);
        shards.push((s, m));
    }
    if shards.is_empty() {
        return Err(input_err(format!("{}: no shard manifests (manifest-I-of-N.json) to merge", dir.display())));
    }
    if counts.len() > 1 {
        return Err(input_err(format!(
            "{}: shards of different splits ({:?} shards); keep one split",
            dir.display(),
            counts
        )));
    }
    let count = *counts.first().expect("one count");
    shards.sort_by_key(|(s, _)| s.index);
    let missing: Vec<String> =
        (0..count).filter(|i| !shards.iter().any(|(s, _)| s.index == *i)).map(|i| i.to_string()).collect();
    if !missing.is_empty() {
        return Err(input_err(format!(
            "{}: shard(s) {} of {count} missing or not finished (no manifest-I-of-{count}.json); rerun them with --shard I/{count}",
            dir.display(),
            missing.join(", ")
        )));
    }
    let total = study.total_runs();
    let mut sources: Vec<(u64, u64, PathBuf)> = Vec::new();
    for (s, m) in &shards {
        let range = s.range(total);
        let table = format!("runs-{}.parquet", s.suffix());
        let manifest_name = format!("manifest-{}.json", s.suffix());
        results::verify_tables(dir, &manifest_name, m, &[table.as_str()]).map_err(refusal)?;
        let path = dir.join(&table);
        if m.run_range() != range {
            return Err(input_err(format!(
                "{}: holds runs {}..{}, shard {} of {count} is runs {}..{}",
                path.display(),
                m.run_range().start,
                m.run_range().end,
                s.index,
                range.start,
                range.end
            )));
        }
        check_run_column(&path, &study, range.clone())?;
        sources.push((range.start, range.end - range.start, path));
    }
    // Every run of the study in exactly one shard, in order.
    let mut next = 0;
    for (first, n, path) in &sources {
        if *first != next {
            return Err(input_err(format!("{}: starts at run {first}, run {next} was expected", path.display())));
        }
        next = first + n;
    }
    if next != total {
        return Err(input_err(format!("{}: the shards hold runs 0..{next} of {total}", dir.display())));
    }
    results::remove_stale_temps(dir, None);
    let runs_path = dir.join(results::RUNS_TABLE);
    let runs_tmp = results::temp_path(&runs_path);
    let plan = crate::study::Plan::new(&study);
    crate::output::map_large_allocations();
    assemble_runs(&sources, &runs_tmp, || runs_frame(&study, &plan, &[]))?;
    let (passed, diverged) = crate::output::table_counts(&runs_tmp)?;
    let mut summary = summary_frame(&runs_tmp, &study)?;
    let summary_tmp = results::temp_path(&dir.join(results::SUMMARY_TABLE));
    write_parquet_file(&mut summary, &summary_tmp)?;
    let study_tmp = results::temp_path(&dir.join(results::STUDY_FILE));
    std::fs::write(&study_tmp, study.resolved_toml()).with_context(|| format!("writing {}", study_tmp.display()))?;
    let elapsed: f64 = shards.iter().map(|(_, m)| m.elapsed_s).sum();
    let mut manifest = Manifest::new(&study.name, &hash, total)
        .timed(SystemTime::now(), elapsed, total)
        .threads(shards.iter().map(|(_, m)| m.threads).sum())
        .counts(passed, diverged);
    // The merged table started with its first shard, on its shards' paths.
    manifest.started = shards.iter().map(|(_, m)| m.started.clone()).min().unwrap_or_default();
    manifest.simd = merged_simd(&shards);
    let mut files = vec![
        (results::RUNS_TABLE, runs_tmp.clone()),
        (results::SUMMARY_TABLE, summary_tmp),
        (results::STUDY_FILE, study_tmp),
    ];
    let mut obsolete = Vec::new();
    super::analyze::stage_analyses(dir, &runs_tmp, &study, &mut files, &mut obsolete)?;
    let rd = results::ResultsDir::new(dir);
    rd.commit(&files, &obsolete, results::MANIFEST, manifest).map_err(refusal)?;
    rd.remove_chunks(None);
    drop(_lock);
    if let Some(rdir) = rdir {
        super::report(dir, &rdir)?;
    }
    Ok(runs_path)
}

/// The distinct SIMD paths of the shards, in first-seen order, joined by `+`.
fn merged_simd(shards: &[(Shard, Manifest)]) -> String {
    let mut seen: Vec<&str> = Vec::new();
    for (_, m) in shards {
        if !m.simd.is_empty() && !seen.contains(&m.simd.as_str()) {
            seen.push(&m.simd);
        }
    }
    seen.join("+")
}
