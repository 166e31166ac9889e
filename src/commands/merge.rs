//! `forcesweep merge`: the shards of one study into its tables.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use anyhow::{Context, Result};

use super::{check_run_column, input_err, load_results_study, refusal};
use crate::output::chunks::assemble_runs;
use crate::output::kind::FolderKind;
use crate::output::manifest::Manifest;
use crate::output::results::{self, Transaction};
use crate::output::{runs_frame, summary_frame, write_parquet_file};
use crate::study::Shard;

/// `forcesweep merge`: under the folder's exclusive lock (refused while any
/// shard is still running), checks that the folder holds every shard of one
/// study exactly once, each table unchanged since its shard wrote it (content
/// hash) and holding exactly its run range, then commits `runs.parquet`,
/// `summary.parquet` and the manifest (last), and (unless `no_report`) draws
/// the report. On any error it writes nothing.
pub fn merge(dir: &Path, no_report: bool, report_dir: Option<&Path>) -> Result<PathBuf> {
    let mut tx = Transaction::reopen(dir, "merge").map_err(refusal)?;
    let study = load_results_study(dir)?;
    let hash = study.hash();
    let rdir = (!no_report).then(|| super::report_dir_for(report_dir, &study.name, FolderKind::Run));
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
    tx.clear_stale(None);
    let plan = crate::study::Plan::new(&study);
    crate::output::map_large_allocations();
    let (runs_tmp, (passed, diverged)) = tx.stage(results::RUNS_TABLE, |p| -> Result<_> {
        assemble_runs(&sources, p, || runs_frame(&study, &plan, &[]))?;
        Ok((p.to_path_buf(), crate::output::table_counts(p)?))
    })?;
    let mut summary = summary_frame(&runs_tmp, &study)?;
    tx.stage(results::SUMMARY_TABLE, |p| write_parquet_file(&mut summary, p))?;
    tx.stage_bytes(results::STUDY_FILE, study.resolved_toml().as_bytes()).map_err(refusal)?;
    let elapsed: f64 = shards.iter().map(|(_, m)| m.elapsed_s).sum();
    let mut manifest = Manifest::new(&study.name, &hash, total)
        .timed(SystemTime::now(), elapsed, total)
        .threads(shards.iter().map(|(_, m)| m.threads).sum())
        .counts(passed, diverged);
    // The merged table started with its first shard, on its shards' paths.
    manifest.started = shards.iter().map(|(_, m)| m.started.clone()).min().unwrap_or_default();
    manifest.simd = merged_simd(&shards);
    super::analyze::stage_analyses(&mut tx, &runs_tmp, &study)?;
    let done = tx.commit(manifest).map_err(refusal)?;
    results::ResultsDir::new(dir).remove_chunks(None);
    drop(done);
    if let Some(rdir) = rdir {
        super::report(dir, &rdir)?;
    }
    Ok(dir.join(results::RUNS_TABLE))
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
