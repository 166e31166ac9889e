//! Committing tables (old manifest out, tables renamed in, new manifest last) and verifying a folder is complete.

use super::*;

/// Commits finished files into `dir`: `files` are `(final name, temporary
/// path)` pairs already written and synced; the manifest `manifest_name`
/// is removed first, then the `obsolete` files (tables an earlier study left
/// that this one does not have), the files are renamed into place, and
/// `manifest` (with the content hash of every file filled in) is written
/// last.
pub(super) fn commit(
    dir: &Path,
    files: &[(&str, PathBuf)],
    obsolete: &[&str],
    manifest_name: &str,
    mut manifest: Manifest,
) -> Result<Manifest> {
    for name in obsolete {
        manifest.tables.remove(*name);
    }
    for (name, tmp) in files {
        manifest.tables.insert((*name).to_string(), file_hash(tmp)?);
    }
    manifest.host = host_name();
    manifest.pid = std::process::id();
    let manifest_path = dir.join(manifest_name);
    match std::fs::remove_file(&manifest_path) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(io_at(&manifest_path)(e)),
    }
    for name in obsolete {
        let _ = std::fs::remove_file(dir.join(name));
    }
    for (name, tmp) in files {
        let to = dir.join(name);
        std::fs::rename(tmp, &to).map_err(io_at(&to))?;
    }
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| io_at(&manifest_path)(io::Error::other(e)))?;
    write_atomic(&manifest_path, text.as_bytes())?;
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(manifest)
}

/// Reads a manifest file.
pub fn read_manifest(path: &Path) -> Result<Manifest> {
    let text = std::fs::read_to_string(path).map_err(io_at(path))?;
    serde_json::from_str(&text).map_err(|e| refused(format!("{}: not a forcesweep manifest ({e})", path.display())))
}

/// Checks that every file `manifest` vouches for is present in `dir` and
/// unchanged (content hash), and that it includes `required`.
pub fn verify_tables(dir: &Path, manifest_name: &str, manifest: &Manifest, required: &[&str]) -> Result<()> {
    verify_tables_except(dir, manifest_name, manifest, required, &[])
}

pub(super) fn verify_tables_except(
    dir: &Path,
    manifest_name: &str,
    manifest: &Manifest,
    required: &[&str],
    except: &[&str],
) -> Result<()> {
    if manifest.tables.is_empty() {
        return Err(refused(format!(
            "{}: lists no content hashes (written by an older forcesweep); run the study again",
            dir.join(manifest_name).display()
        )));
    }
    for r in required {
        if !manifest.tables.contains_key(*r) {
            return Err(refused(format!("{}: does not vouch for {r}", dir.join(manifest_name).display())));
        }
    }
    for (name, want) in manifest.tables.iter().filter(|(n, _)| !except.contains(&n.as_str())) {
        let path = dir.join(name);
        if !path.is_file() {
            return Err(refused(format!(
                "{}: is missing, though {manifest_name} lists it; the folder is incomplete: run the study again",
                path.display()
            )));
        }
        if file_hash(&path)? != *want {
            return Err(refused(format!(
                "{}: has been changed since forcesweep wrote it (its content hash differs from {manifest_name}); \
                 run the study again to get tables that can be trusted",
                path.display()
            )));
        }
    }
    Ok(())
}

/// Checks that `dir` holds a complete, unchanged set of results: a
/// `manifest.json` (written last), the `study.toml`, `runs.parquet` and
/// `summary.parquet` it vouches for with their content hashes, and a
/// `study.toml` whose hash is the manifest's study hash. Returns the
/// manifest. A folder that is interrupted, still being written, holds only
/// shards, or whose tables were edited is refused with the reason.
pub fn verify_complete(dir: &Path) -> Result<Manifest> {
    verify_complete_except(dir, &[])
}

/// The resolved study of results folder `dir` (its `study.toml`), refused
/// with the reason when there is none or it does not load.
pub fn load_folder_study(dir: &Path) -> Result<crate::study::Study> {
    let path = dir.join(STUDY_FILE);
    if !path.is_file() {
        return Err(refused(format!(
            "{}: no study.toml here; is this a result folder written by `forcesweep run`?",
            dir.display()
        )));
    }
    crate::study::Study::load(&path).map_err(|e| refused(e.to_string()))
}

/// A complete results folder, opened: its manifest and every file it vouches
/// for verified ([`verify_complete_except`], `derived` tables excepted), and
/// its `study.toml` loaded and checked to resolve to the study the manifest
/// records. The one way `run`'s readers (check, compare, rerun, analyze,
/// report) open a folder.
pub fn open_complete(dir: &Path, derived: &[&str]) -> Result<(crate::study::Study, Manifest)> {
    let manifest = verify_complete_except(dir, derived)?;
    let study = load_folder_study(dir)?;
    if study.hash() != manifest.study_hash {
        return Err(refused(format!(
            "{}: study.toml does not resolve to the study its manifest records; run the study again",
            dir.display()
        )));
    }
    Ok((study, manifest))
}

/// [`verify_complete`], but the files named in `derived` (tables computed
/// from the runs table, about to be recomputed) may be missing or changed.
pub fn verify_complete_except(dir: &Path, derived: &[&str]) -> Result<Manifest> {
    if !dir.is_dir() {
        return Err(refused(format!("{}: no such results folder", dir.display())));
    }
    let path = dir.join(MANIFEST);
    if !path.is_file() {
        let shards = std::fs::read_dir(dir)
            .is_ok_and(|es| es.flatten().any(|e| e.file_name().to_string_lossy().starts_with("manifest-")));
        if dir.join(crate::output::search::SEARCH_MANIFEST).is_file() {
            return Err(refused(format!(
                "{}: is a search folder (`forcesweep search`), not the results of a run: read its search.parquet \
                 and search.json, or open its report",
                dir.display()
            )));
        }
        let why = if shards {
            "it holds shards: run `forcesweep merge` on it first"
        } else if dir.join(STUDY_FILE).is_file() {
            "the run was interrupted or is still running"
        } else {
            "is it a folder written by `forcesweep run`?"
        };
        return Err(refused(format!("{}: incomplete results, no {MANIFEST} ({why})", dir.display())));
    }
    let manifest = read_manifest(&path)?;
    if manifest.shard.is_some() || manifest.first_run != 0 || manifest.runs != manifest.total_runs {
        return Err(refused(format!("{}: does not describe a whole study", path.display())));
    }
    verify_tables_except(dir, MANIFEST, &manifest, &[STUDY_FILE, RUNS_TABLE, SUMMARY_TABLE], derived)?;
    if manifest.tables[STUDY_FILE] != manifest.study_hash {
        return Err(refused(format!("{}: its study hash does not match {STUDY_FILE}", path.display())));
    }
    Ok(manifest)
}
