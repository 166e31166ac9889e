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
    serde_json::from_str(&text).map_err(|source| Refusal::NotManifest { path: path.into(), source }.into())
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
        return Err(Refusal::NoHashes { path: dir.join(manifest_name) }.into());
    }
    for r in required {
        if !manifest.tables.contains_key(*r) {
            return Err(Refusal::DoesNotVouch { path: dir.join(manifest_name), name: r.to_string() }.into());
        }
    }
    for (name, want) in manifest.tables.iter().filter(|(n, _)| !except.contains(&n.as_str())) {
        let path = dir.join(name);
        if !path.is_file() {
            return Err(Refusal::Missing { path, manifest: manifest_name.into() }.into());
        }
        if file_hash(&path)? != *want {
            return Err(Refusal::Changed { path, manifest: manifest_name.into() }.into());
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
        return Err(Refusal::NoStudy { dir: dir.into() }.into());
    }
    crate::study::Study::load(&path).map_err(|e| Refusal::from(e).into())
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
        return Err(Refusal::StudyMismatch { dir: dir.into() }.into());
    }
    Ok((study, manifest))
}

/// [`verify_complete`], but the files named in `derived` (tables computed
/// from the runs table, about to be recomputed) may be missing or changed.
pub fn verify_complete_except(dir: &Path, derived: &[&str]) -> Result<Manifest> {
    if !dir.is_dir() {
        return Err(Refusal::NoSuchFolder { dir: dir.into() }.into());
    }
    let path = dir.join(MANIFEST);
    if !path.is_file() {
        let shards = std::fs::read_dir(dir)
            .is_ok_and(|es| es.flatten().any(|e| e.file_name().to_string_lossy().starts_with("manifest-")));
        if dir.join(crate::output::search::SEARCH_MANIFEST).is_file() {
            return Err(Refusal::SearchFolder { dir: dir.into() }.into());
        }
        let why = if shards {
            "it holds shards: run `forcesweep merge` on it first"
        } else if dir.join(STUDY_FILE).is_file() {
            "the run was interrupted or is still running"
        } else {
            "is it a folder written by `forcesweep run`?"
        };
        return Err(Refusal::Incomplete { dir: dir.into(), why }.into());
    }
    let manifest = read_manifest(&path)?;
    if manifest.shard.is_some() || manifest.first_run != 0 || manifest.runs != manifest.total_runs {
        return Err(Refusal::NotWhole { path }.into());
    }
    verify_tables_except(dir, MANIFEST, &manifest, &[STUDY_FILE, RUNS_TABLE, SUMMARY_TABLE], derived)?;
    if manifest.tables[STUDY_FILE] != manifest.study_hash {
        return Err(Refusal::StudyHashMismatch { path }.into());
    }
    Ok(manifest)
}
