//! Whose folder this is: the results marker, empty folders, links, and the study a folder belongs to.

use super::*;

/// Whether `dir` holds files this tool made as results: its marker, or
/// (folders written before the marker existed) a `study.toml` beside a
/// manifest.
pub fn is_results_folder(dir: &Path) -> bool {
    if dir.join(RESULTS_MARKER).is_file() {
        return true;
    }
    let has_manifest = std::fs::read_dir(dir).is_ok_and(|es| {
        es.flatten().any(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            n.starts_with("manifest") && n.ends_with(".json")
        })
    });
    dir.join(STUDY_FILE).is_file() && has_manifest
}

pub(super) fn is_empty_dir(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|mut es| es.next().is_none())
}

/// Makes `dir` ready to hold results: creates it (with parents) and its
/// marker, or adopts an existing folder that is empty or already ours.
/// Refuses a file, and a non-empty folder the tool did not make (such as
/// `.` or a folder of documents), before anything is written into it.
pub fn prepare_results_dir(dir: &Path) -> Result<()> {
    if std::fs::symlink_metadata(dir).is_ok_and(|m| m.file_type().is_symlink()) && !dir.exists() {
        return Err(Refusal::OutDangling { dir: dir.into() }.into());
    }
    refuse_links_in(dir)?;
    if let Some(r) = enclosing(dir, REPORT_MARKER) {
        return Err(Refusal::OutInsideReport { dir: dir.into(), report: r }.into());
    }
    if let Some(r) = enclosing(dir, RESULTS_MARKER).filter(|r| std::fs::canonicalize(dir).ok().as_ref() != Some(r)) {
        return Err(Refusal::OutInsideResults { dir: dir.into(), results: r }.into());
    }
    if dir.exists() && !dir.is_dir() {
        return Err(Refusal::OutIsFile { dir: dir.into() }.into());
    }
    if dir.is_dir() && !is_empty_dir(dir) && !is_results_folder(dir) {
        if dir.join(REPORT_MARKER).is_file() {
            return Err(Refusal::OutIsReport { dir: dir.into() }.into());
        }
        return Err(Refusal::NotOurs { dir: dir.into() }.into());
    }
    std::fs::create_dir_all(dir).map_err(io_at(dir))?;
    let marker = dir.join(RESULTS_MARKER);
    if !marker.is_file() {
        use std::io::Write as _;
        open_own(&marker)?.write_all(b"This folder holds forcesweep results.\n").map_err(io_at(&marker))?;
    }
    Ok(())
}

/// Refuses `path` when it is a symbolic link (the tool's own files are
/// never links; following one could write or delete outside the folder).
pub fn refuse_link(path: &Path) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => Err(Refusal::OwnFileIsLink { path: path.into() }.into()),
        _ => Ok(()),
    }
}

/// Whether `name` is one of the files or folders the tool keeps in a results,
/// search or tune folder.
pub(super) fn is_own_name(name: &str) -> bool {
    const OWN: [&str; 13] = [
        LOCK_FILE,
        CLAIM_LOCK_FILE,
        RESULTS_MARKER,
        REPORT_MARKER,
        MANIFEST,
        STUDY_FILE,
        crate::output::chunks::CHUNKS_DIR,
        RUNS_TABLE,
        SUMMARY_TABLE,
        "sensitivity.parquet",
        "regions.parquet",
        "search.parquet",
        "search.json",
    ];
    OWN.contains(&name)
        || name == "search-manifest.json"
        || (name.starts_with("manifest-") && name.ends_with(".json"))
        || (name.starts_with("runs-") && name.ends_with(".parquet"))
        || (name.starts_with(".forcesweep-") && name.ends_with(".lock"))
}

/// Refuses a folder in which any of the tool's own files or folders (lock,
/// marker, manifest, study file, tables, `chunks/`) is a symbolic link.
pub fn refuse_links_in(dir: &Path) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Ok(()) };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if is_own_name(&name) && e.file_type().is_ok_and(|t| t.is_symlink()) {
            return refuse_link(&e.path());
        }
    }
    Ok(())
}

/// The study hash of the folder's `study.toml`, if it has one.
pub fn folder_study_hash(dir: &Path) -> Result<Option<String>> {
    let path = dir.join(STUDY_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    file_hash(&path).map(Some)
}

/// For a shard: under a short exclusive claim lock, checks that the folder
/// holds no other study (refusing it with its hash) and writes `resolved`
/// as its `study.toml` if it has none. Stale temporary copies of
/// `study.toml` are removed under the same lock.
pub fn claim_study(dir: &Path, resolved: &str, hash: &str) -> Result<()> {
    let path = dir.join(CLAIM_LOCK_FILE);
    let file = open_lock(&path)?;
    file.lock().map_err(io_at(&path))?;
    let result = (|| {
        remove_stale_temps(dir, Some(&[STUDY_FILE]));
        match folder_study_hash(dir)? {
            Some(h) if h == hash => Ok(()),
            Some(h) => Err(Refusal::ShardOfAnotherStudy {
                dir: dir.into(),
                held: h[..12].to_string(),
                want: hash[..12].to_string(),
            }
            .into()),
            None => write_atomic(&dir.join(STUDY_FILE), resolved.as_bytes()),
        }
    })();
    let _ = file.unlock();
    result
}
