//! A results folder: whether the tool made it, who is writing it, and how
//! its tables are committed so that it is always complete or visibly
//! incomplete.
//!
//! - **Ownership.** A folder the tool writes carries the marker file
//!   [`RESULTS_MARKER`]; a report folder carries [`REPORT_MARKER`]. The tool
//!   writes only into a folder that is new, empty or marked as its own, and
//!   replaces a report folder only when it carries the report marker, so no
//!   flag ever deletes what the tool did not make.
//! - **Writers.** Every writer holds an advisory lock on the folder's
//!   [`LOCK_FILE`]: a whole-study `run` or a `merge` exclusively, each shard
//!   shared (plus an exclusive lock of its own shard). A second writer that
//!   cannot have its lock is refused at once, naming the folder and the
//!   holder. Locks die with their process, so a killed run never blocks the
//!   next one.
//! - **Temporary names** carry the host name, the process id and a random
//!   part ([`temp_path`]). A temporary file is removed only when it is
//!   provably stale: by the holder of the exclusive lock (no other writer can
//!   exist), or by a shard for its own files while it holds its shard's lock.
//! - **Commit.** New tables are written beside the old ones under temporary
//!   names; then the old manifest is removed (the folder is now visibly
//!   incomplete), the tables are renamed into place, and the new manifest,
//!   with the content hash of every table, is written last. A kill at any
//!   moment leaves either the old complete folder, or a folder without a
//!   manifest, which every reader refuses ([`verify_complete`]).

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use super::manifest::Manifest;

/// Marker file of a results folder made by this tool.
pub const RESULTS_MARKER: &str = ".forcesweep-results";
/// Marker file of a report folder made by this tool.
pub const REPORT_MARKER: &str = ".forcesweep-report";
/// The advisory lock file of a results folder (never deleted, so every
/// process locks the same file).
pub const LOCK_FILE: &str = ".forcesweep.lock";
/// The lock held while a shard compares or writes the folder's `study.toml`.
const CLAIM_LOCK_FILE: &str = ".forcesweep-claim.lock";
/// The complete folder's manifest.
pub const MANIFEST: &str = "manifest.json";
/// The resolved study of a results folder.
pub const STUDY_FILE: &str = "study.toml";
/// The runs table: one row per run.
pub const RUNS_TABLE: &str = "runs.parquet";
/// The summary table: one row per gain set (and `group_by` cell).
pub const SUMMARY_TABLE: &str = "summary.parquet";

/// Why a results folder cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    /// The folder is not usable as asked: someone else's folder, another
    /// study, a table that does not match its manifest, another writer.
    #[error("{0}")]
    Refused(String),
    /// Reading or writing a file failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error (in the message, not chained, so it is said once).
        error: io::Error,
    },
}

type Result<T> = std::result::Result<T, ResultsError>;

fn io_at(path: &Path) -> impl FnOnce(io::Error) -> ResultsError + '_ {
    move |error| ResultsError::Io { path: path.to_path_buf(), error }
}

fn refused(msg: impl Into<String>) -> ResultsError {
    ResultsError::Refused(msg.into())
}

/// This host's name, as used in temporary names and manifests.
pub fn host_name() -> String {
    let h = gethostname::gethostname().to_string_lossy().into_owned();
    let clean: String = h.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect();
    if clean.is_empty() { "host".into() } else { clean }
}

/// A tag unique across hosts, processes and calls: `host.pid.random`.
pub fn unique_tag() -> String {
    static CALLS: AtomicU64 = AtomicU64::new(0);
    let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
    let local = 0u8;
    let mut h = blake3::Hasher::new();
    h.update(&nanos.to_le_bytes());
    h.update(&std::process::id().to_le_bytes());
    h.update(&CALLS.fetch_add(1, Ordering::Relaxed).to_le_bytes());
    h.update(&(&local as *const u8 as usize).to_le_bytes());
    h.update(host_name().as_bytes());
    let random = &h.finalize().to_hex()[..12];
    format!("{}.{}.{random}", host_name(), std::process::id())
}

/// A temporary name beside `path`: `.NAME.host.pid.random.tmp`, dot-prefixed
/// so it never looks like a finished table, and unique across hosts.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", unique_tag()))
}

/// The file a temporary name stands for (`.runs.parquet.h.1.ab.tmp` →
/// `runs.parquet`), if `name` is one of ours.
pub(crate) fn temp_target(name: &str) -> Option<&str> {
    let inner = name.strip_prefix('.')?.strip_suffix(".tmp")?;
    // inner = NAME.host.pid.random: drop the last three dot-separated parts.
    let mut cut = inner.len();
    for _ in 0..3 {
        cut = inner[..cut].rfind('.')?;
    }
    Some(&inner[..cut])
}

/// Removes the temporary files in `dir` that stand for one of `targets`
/// (every one of ours when `targets` is `None`). Call it only while holding
/// the lock that makes them stale: the exclusive folder lock for `None`, a
/// shard's lock for that shard's files.
pub fn remove_stale_temps(dir: &Path, targets: Option<&[&str]>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(target) = temp_target(&name) else { continue };
        if targets.is_none_or(|t| t.contains(&target)) {
            let p = e.path();
            // A link is removed itself, never followed.
            let dir = e.file_type().is_ok_and(|t| t.is_dir());
            let _ = if dir { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
        }
    }
}

/// Removes, when dropped (also while unwinding from a panic), the temporary
/// files this process left in a folder: those whose name carries this
/// host's name and this process's id. Committed files were renamed away from
/// those names, so after a commit it removes nothing; after a failure it
/// leaves no `.tmp` table behind.
pub struct OwnTemps(pub PathBuf);

impl Drop for OwnTemps {
    fn drop(&mut self) {
        let tag = format!(".{}.{}.", host_name(), std::process::id());
        let Ok(entries) = std::fs::read_dir(&self.0) else { return };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if temp_target(&name).is_some() && name.contains(&tag) && e.file_type().is_ok_and(|t| t.is_file()) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// Writes `bytes` to `path` atomically (temporary file, sync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temp_path(path);
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io_at(path))
}

/// BLAKE3 (hex) of a file's bytes.
pub fn file_hash(path: &Path) -> Result<String> {
    let mut h = blake3::Hasher::new();
    let f = File::open(path).map_err(io_at(path))?;
    h.update_reader(f).map_err(io_at(path))?;
    Ok(h.finalize().to_hex().to_string())
}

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

fn is_empty_dir(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|mut es| es.next().is_none())
}

/// Makes `dir` ready to hold results: creates it (with parents) and its
/// marker, or adopts an existing folder that is empty or already ours.
/// Refuses a file, and a non-empty folder the tool did not make (such as
/// `.` or a folder of documents), before anything is written into it.
pub fn prepare_results_dir(dir: &Path) -> Result<()> {
    if std::fs::symlink_metadata(dir).is_ok_and(|m| m.file_type().is_symlink()) && !dir.exists() {
        return Err(refused(format!(
            "--out {}: is a symbolic link to nothing; remove it or choose another folder",
            dir.display()
        )));
    }
    refuse_links_in(dir)?;
    if let Some(r) = enclosing(dir, REPORT_MARKER) {
        return Err(refused(format!(
            "--out {}: is inside the report folder {}, which the next report there would replace; \
             results need a folder of their own",
            dir.display(),
            r.display()
        )));
    }
    if let Some(r) = enclosing(dir, RESULTS_MARKER).filter(|r| std::fs::canonicalize(dir).ok().as_ref() != Some(r)) {
        return Err(refused(format!(
            "--out {}: is inside the results folder {}; results need a folder of their own",
            dir.display(),
            r.display()
        )));
    }
    if dir.exists() && !dir.is_dir() {
        return Err(refused(format!("--out {}: is a file, not a folder", dir.display())));
    }
    if dir.is_dir() && !is_empty_dir(dir) && !is_results_folder(dir) {
        if dir.join(REPORT_MARKER).is_file() {
            return Err(refused(format!(
                "--out {}: is a report folder; results need a folder of their own",
                dir.display()
            )));
        }
        return Err(refused(format!(
            "--out {}: exists and holds files that forcesweep did not write (no {RESULTS_MARKER}); \
             refusing to write into it: choose a new or empty folder",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir).map_err(io_at(dir))?;
    let marker = dir.join(RESULTS_MARKER);
    if !marker.is_file() {
        use std::io::Write as _;
        open_own(&marker)?.write_all(b"This folder holds forcesweep results.\n").map_err(io_at(&marker))?;
    }
    Ok(())
}

/// How a writer holds a results folder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LockMode {
    /// A whole-study run or a merge: no other writer at all.
    Exclusive,
    /// One shard among others of the same study.
    Shared,
}

/// An advisory lock on a results folder, released when dropped (or when the
/// process dies).
#[derive(Debug)]
pub struct FolderLock {
    file: File,
    mode: LockMode,
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        if self.mode == LockMode::Exclusive {
            let _ = self.file.set_len(0);
        }
        let _ = self.file.unlock();
    }
}

/// Opens (creating it if missing) one of the tool's own files in a folder
/// for reading and writing, never through a symbolic link: a lock, marker or
/// record that is a link is refused, not followed and truncated.
pub fn open_own(path: &Path) -> Result<File> {
    refuse_link(path)?;
    let mut o = OpenOptions::new();
    o.read(true).write(true).create(true).truncate(false);
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.custom_flags(libc::O_NOFOLLOW);
    }
    o.open(path).map_err(io_at(path))
}

fn open_lock(path: &Path) -> Result<File> {
    open_own(path)
}

/// Refuses `path` when it is a symbolic link (the tool's own files are
/// never links; following one could write or delete outside the folder).
pub fn refuse_link(path: &Path) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => Err(refused(format!(
            "{}: is a symbolic link where forcesweep keeps its own file; refusing to follow it \
             (remove the link, or choose another folder)",
            path.display()
        ))),
        _ => Ok(()),
    }
}

/// Whether `name` is one of the files or folders the tool keeps in a results,
/// search or tune folder.
fn is_own_name(name: &str) -> bool {
    const OWN: [&str; 13] = [
        LOCK_FILE,
        CLAIM_LOCK_FILE,
        RESULTS_MARKER,
        REPORT_MARKER,
        MANIFEST,
        STUDY_FILE,
        super::chunks::CHUNKS_DIR,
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

/// Takes the folder's lock in `mode` for `doing` (e.g. "run of study s"),
/// or refuses at once, naming the folder and the process that holds it.
pub fn lock_folder(dir: &Path, mode: LockMode, doing: &str) -> Result<FolderLock> {
    refuse_links_in(dir)?;
    let chunks = dir.join(super::chunks::CHUNKS_DIR);
    if std::fs::symlink_metadata(&chunks).is_ok_and(|m| !m.is_dir()) {
        return Err(refused(format!(
            "{}: is not a folder (forcesweep keeps the chunks of unfinished runs there); move it away",
            chunks.display()
        )));
    }
    let path = dir.join(LOCK_FILE);
    let mut file = open_lock(&path)?;
    let got = match mode {
        LockMode::Exclusive => file.try_lock(),
        LockMode::Shared => file.try_lock_shared(),
    };
    match got {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let holder = std::fs::read_to_string(&path).unwrap_or_default();
            let holder = holder.trim();
            let who = if holder.is_empty() {
                "shards of a study are running in it".to_string()
            } else {
                format!("{holder} holds it")
            };
            return Err(refused(format!(
                "{}: another forcesweep process is writing this folder ({who}); wait for it to finish or choose another --out",
                dir.display()
            )));
        }
        Err(TryLockError::Error(e)) => return Err(io_at(&path)(e)),
    }
    if mode == LockMode::Exclusive {
        let info = format!("pid {} on host {} ({doing})", std::process::id(), host_name());
        let _ = file.set_len(0);
        let _ = file.write_all(info.as_bytes());
    }
    Ok(FolderLock { file, mode })
}

/// Takes the exclusive lock of one shard's files (`.forcesweep-I-of-N.lock`),
/// or refuses when that shard is already running.
pub fn lock_shard(dir: &Path, tag: &str) -> Result<FolderLock> {
    let path = dir.join(format!(".forcesweep-{tag}.lock"));
    let mut file = open_lock(&path)?;
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let holder = std::fs::read_to_string(&path).unwrap_or_default();
            return Err(refused(format!(
                "{}: shard {tag} is already being run here ({}); wait for it to finish",
                dir.display(),
                holder.trim()
            )));
        }
        Err(TryLockError::Error(e)) => return Err(io_at(&path)(e)),
    }
    let _ = file.set_len(0);
    let _ = file.write_all(format!("pid {} on host {}", std::process::id(), host_name()).as_bytes());
    Ok(FolderLock { file, mode: LockMode::Exclusive })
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
            Some(h) => Err(refused(format!(
                "{}: holds results of another study (study.toml hash {} ≠ {}); shards join only a folder of \
                 their own study: choose another --out, or run the whole study with --force to replace it",
                dir.display(),
                &h[..12],
                &hash[..12]
            ))),
            None => write_atomic(&dir.join(STUDY_FILE), resolved.as_bytes()),
        }
    })();
    let _ = file.unlock();
    result
}

/// Commits finished files into `dir`: `files` are `(final name, temporary
/// path)` pairs already written and synced; the manifest `manifest_name`
/// is removed first, then the `obsolete` files (tables an earlier study left
/// that this one does not have), the files are renamed into place, and
/// `manifest` (with the content hash of every file filled in) is written
/// last.
pub fn commit(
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

fn verify_tables_except(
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
        if dir.join(super::search::SEARCH_MANIFEST).is_file() {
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

/// What kind of file an output flag writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputKind {
    /// A JUnit XML report (`check --junit`).
    Junit,
    /// A trace (`--trace`): Parquet or CSV, as its extension says.
    Trace,
}

/// Checks that `path` may be written by `flag`: not a folder, not inside a
/// results folder, never the study file `study` itself, and when it exists,
/// plainly a file of `kind` this tool wrote (a JUnit report of forcesweep's,
/// a trace Parquet file); anything else that exists (a TOML file, a
/// document) only with `force`.
pub fn check_output_file(path: &Path, flag: &str, kind: OutputKind, force: bool, study: Option<&Path>) -> Result<()> {
    if kind == OutputKind::Trace && super::TraceFormat::of(path).is_none() {
        return Err(refused(format!(
            "{flag} {}: the extension names the trace's format: .parquet or .csv",
            path.display()
        )));
    }
    refuse_inside_results(path, flag)?;
    let meta = std::fs::symlink_metadata(path);
    if let Some(s) = study
        && path.exists()
        && std::fs::canonicalize(path).ok() == std::fs::canonicalize(s).ok()
    {
        return Err(refused(format!("{flag} {}: is the study file being read; write it elsewhere", path.display())));
    }
    let Ok(meta) = meta else {
        let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if !parent.is_dir() {
            return Err(refused(format!("{flag} {}: its folder {} does not exist", path.display(), parent.display())));
        }
        return Ok(());
    };
    if meta.is_dir() {
        return Err(refused(format!("{flag} {}: is a folder; give a file name", path.display())));
    }
    if meta.file_type().is_symlink() {
        return Err(refused(format!("{flag} {}: is a symbolic link; refusing to write through it", path.display())));
    }
    let ours = {
        let head = std::fs::read(path).unwrap_or_default();
        match kind {
            OutputKind::Junit => {
                let text = String::from_utf8_lossy(&head[..head.len().min(4096)]).into_owned();
                text.trim_start().starts_with("<?xml") && text.contains("<testsuites name=\"forcesweep\"")
            }
            OutputKind::Trace => {
                let parquet =
                    head.starts_with(b"PAR1") && head.windows(6).any(|w| w == b"fhat_x") && head.ends_with(b"PAR1");
                let header = format!("{}\n", super::TRACE_COLUMNS.join(","));
                parquet || head.starts_with(header.as_bytes())
            }
        }
    };
    let toml = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml"));
    if ours && !toml {
        return Ok(());
    }
    if force && !toml {
        return Ok(());
    }
    let what = match kind {
        OutputKind::Junit => "a JUnit report written by forcesweep",
        OutputKind::Trace => "a trace written by forcesweep",
    };
    let fix = if toml { "write it elsewhere" } else { "pass --force to replace it, or write it elsewhere" };
    Err(refused(format!("{flag} {}: exists and is not {what}; refusing to overwrite it: {fix}", path.display())))
}

/// Refuses `path` as an output file for a trace or JUnit report when it
/// would land inside a results folder (where it could replace a table).
pub fn refuse_inside_results(path: &Path, flag: &str) -> Result<()> {
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if is_results_folder(parent) {
        return Err(refused(format!(
            "{flag} {}: is inside the results folder {}; write it elsewhere",
            path.display(),
            parent.display()
        )));
    }
    Ok(())
}

/// Checks that `out` may be written as a report folder: it does not exist
/// yet, or it is a report folder this tool made (it carries
/// [`REPORT_MARKER`]). A results folder, `.`, or any folder of someone
/// else's files is refused, so a report never replaces what the tool did not
/// make.
pub fn check_report_target(out: &Path) -> Result<()> {
    if std::fs::symlink_metadata(out).is_ok_and(|m| m.file_type().is_symlink()) {
        return Err(refused(format!(
            "report folder {}: is a symbolic link; refusing to replace it with a folder: give the real path",
            out.display()
        )));
    }
    if let Some(r) = enclosing(out, RESULTS_MARKER) {
        return Err(refused(format!(
            "report folder {}: is inside the results folder {}; a report needs a folder of its own",
            out.display(),
            r.display()
        )));
    }
    if let Some(r) = enclosing(out, REPORT_MARKER).filter(|r| std::fs::canonicalize(out).ok().as_ref() != Some(r)) {
        return Err(refused(format!(
            "report folder {}: is inside the report folder {}, which the next report there would replace",
            out.display(),
            r.display()
        )));
    }
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(refused(format!("report folder {}: is a file", out.display())));
    }
    if out.join(REPORT_MARKER).is_file() {
        let foreign: Vec<String> = std::fs::read_dir(out)
            .map(|es| {
                es.flatten()
                    .filter(|e| {
                        !is_report_file(&e.file_name().to_string_lossy(), e.file_type().is_ok_and(|t| t.is_file()))
                    })
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        if !foreign.is_empty() {
            return Err(refused(format!(
                "report folder {}: holds {} that forcesweep did not write ({}); a new report replaces the folder \
                 whole, so move them out first, or choose another --out / --report-dir",
                out.display(),
                if foreign.len() == 1 { "an entry" } else { "entries" },
                foreign.join(", ")
            )));
        }
        return Ok(());
    }
    let what = if is_results_folder(out) {
        "is a results folder".to_string()
    } else {
        format!("exists and was not written by forcesweep (no {REPORT_MARKER})")
    };
    Err(refused(format!(
        "report folder {}: {what}; refusing to replace it: choose another --out / --report-dir",
        out.display()
    )))
}

/// Whether `name` (a regular file when `file`) is one a report writes.
fn is_report_file(name: &str, file: bool) -> bool {
    file && (name == REPORT_MARKER
        || name == "index.html"
        || name == "report.md"
        || name.ends_with(".png")
        || name.ends_with(".svg"))
}

/// The nearest folder at or above `path` (as the path is written, then its
/// real ancestors) that carries `marker`.
pub fn enclosing(path: &Path, marker: &str) -> Option<PathBuf> {
    let start = match std::fs::canonicalize(path) {
        Ok(p) => p,
        Err(_) => {
            // Not there yet: look from its nearest existing ancestor.
            let mut p = path.parent()?.to_path_buf();
            if p.as_os_str().is_empty() {
                p = PathBuf::from(".");
            }
            while !p.exists() {
                p = p.parent()?.to_path_buf();
            }
            std::fs::canonicalize(&p).ok()?
        }
    };
    start.ancestors().find(|a| a.join(marker).is_file()).map(Path::to_path_buf)
}

/// Removes the temporary report folders a killed report left beside `out`:
/// those named for `out`, carrying the report marker, and made on this host
/// by a process that no longer runs.
pub fn remove_stale_report_temps(out: &Path) {
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let Some(name) = out.file_name().map(|n| n.to_string_lossy().into_owned()) else { return };
    let Ok(entries) = std::fs::read_dir(parent) else { return };
    let host = host_name();
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        if temp_target(&file) != Some(name.as_str()) || !e.file_type().is_ok_and(|t| t.is_dir()) {
            continue;
        }
        // `.NAME.host.pid.random.tmp`
        let inner = &file[1..file.len() - 4];
        let parts: Vec<&str> = inner.rsplitn(4, '.').collect();
        let (Some(pid), Some(h)) = (parts.get(1), parts.get(2)) else { continue };
        let alive = pid.parse::<u32>().is_ok_and(|p| Path::new(&format!("/proc/{p}")).exists());
        if *h == host && !alive && e.path().join(REPORT_MARKER).is_file() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Replaces the report folder `out` with the finished folder `built` (which
/// must already hold its [`REPORT_MARKER`]): refuses as
/// [`check_report_target`] does, then swaps the two with renames and removes
/// the old report.
pub fn replace_report_dir(built: &Path, out: &Path) -> Result<()> {
    check_report_target(out)?;
    if out.exists() {
        let old = temp_path(out);
        std::fs::rename(out, &old).map_err(io_at(out))?;
        std::fs::rename(built, out).map_err(io_at(out))?;
        let _ = std::fs::remove_dir_all(&old);
    } else {
        std::fs::rename(built, out).map_err(io_at(out))?;
    }
    Ok(())
}

/// A results folder: the one place that knows its paths (tables, manifest,
/// study file, temporary names, the chunks of an unfinished run) and the
/// guarantees above (ownership, locks, commit with the manifest last,
/// verification); the free functions of this module are its parts.
#[derive(Clone, Debug)]
pub struct ResultsDir {
    dir: PathBuf,
}

impl ResultsDir {
    /// The results folder at `dir` (nothing is touched yet).
    pub fn new(dir: &Path) -> Self {
        ResultsDir { dir: dir.to_path_buf() }
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// The path of the file `name` in the folder.
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// A fresh temporary name for the file `name` (see [`temp_path`]).
    pub fn temp(&self, name: &str) -> PathBuf {
        temp_path(&self.file(name))
    }

    /// The folder of finished chunks of an unfinished run.
    pub fn chunks(&self) -> PathBuf {
        self.dir.join(super::chunks::CHUNKS_DIR)
    }

    /// See [`prepare_results_dir`].
    pub fn prepare(&self) -> Result<()> {
        prepare_results_dir(&self.dir)
    }

    /// See [`lock_folder`].
    pub fn lock(&self, mode: LockMode, doing: &str) -> Result<FolderLock> {
        lock_folder(&self.dir, mode, doing)
    }

    /// See [`lock_shard`].
    pub fn lock_shard(&self, tag: &str) -> Result<FolderLock> {
        lock_shard(&self.dir, tag)
    }

    /// See [`folder_study_hash`].
    pub fn study_hash(&self) -> Result<Option<String>> {
        folder_study_hash(&self.dir)
    }

    /// See [`claim_study`].
    pub fn claim_study(&self, resolved: &str, hash: &str) -> Result<()> {
        claim_study(&self.dir, resolved, hash)
    }

    /// Whether the folder holds chunk records of an unfinished run.
    pub fn has_chunks(&self) -> bool {
        std::fs::read_dir(self.chunks()).is_ok_and(|es| {
            es.flatten().any(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                n.ends_with(".json") && super::chunks::is_chunk_name(&n)
            })
        })
    }

    /// Whether the folder holds the whole study's manifest.
    pub fn is_complete(&self) -> bool {
        self.file(MANIFEST).exists()
    }

    /// The chunks of `runs` and the trusted record of each one already on
    /// disk; others of those runs are removed (see
    /// [`super::chunks::completed_chunks`]). Call it under the lock that owns
    /// `runs`.
    pub fn completed_chunks(
        &self,
        runs: std::ops::Range<u64>,
        study_hash: &str,
    ) -> Vec<(std::ops::Range<u64>, Option<super::chunks::ChunkRecord>)> {
        super::chunks::completed_chunks(&self.chunks(), runs, study_hash)
    }

    /// The path of the chunk holding `runs`.
    pub fn chunk_path(&self, runs: &std::ops::Range<u64>) -> PathBuf {
        self.chunks().join(super::chunks::chunk_name(runs))
    }

    /// Removes the chunks of `runs` (under that shard's lock), or with
    /// `None` all of them and the chunks folder (under the exclusive lock).
    pub fn remove_chunks(&self, runs: Option<std::ops::Range<u64>>) {
        let chunks = self.chunks();
        match runs {
            None => super::chunks::remove_chunks_dir(&chunks),
            Some(r) => {
                for c in crate::study::chunk_ranges(r, super::chunks::CHUNK_RUNS) {
                    super::chunks::remove_chunk(&chunks, &c);
                }
                // The folder stays: other shards may be writing into it.
            }
        }
    }

    /// See [`commit`].
    pub fn commit(
        &self,
        files: &[(&str, PathBuf)],
        obsolete: &[&str],
        manifest_name: &str,
        manifest: Manifest,
    ) -> Result<Manifest> {
        commit(&self.dir, files, obsolete, manifest_name, manifest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporary_names_are_unique_and_map_back_to_their_file() {
        let a = temp_path(Path::new("d/runs-1-of-4.parquet"));
        let b = temp_path(Path::new("d/runs-1-of-4.parquet"));
        assert_ne!(a, b);
        let name = a.file_name().unwrap().to_string_lossy().into_owned();
        assert!(name.starts_with(".runs-1-of-4.parquet.") && name.ends_with(".tmp"), "{name}");
        assert!(name.contains(&format!(".{}.", std::process::id())), "{name}");
        assert_eq!(temp_target(&name), Some("runs-1-of-4.parquet"));
        assert_eq!(temp_target(".gitkeep"), None);
        assert_eq!(temp_target(".x.tmp"), None);
    }

    #[test]
    fn a_second_exclusive_writer_is_refused_and_shards_share() {
        let d = tempfile::tempdir().unwrap();
        let first = lock_folder(d.path(), LockMode::Exclusive, "run of a").unwrap();
        let e = lock_folder(d.path(), LockMode::Exclusive, "run of b").unwrap_err().to_string();
        assert!(e.contains("another forcesweep process") && e.contains("run of a"), "{e}");
        assert!(lock_folder(d.path(), LockMode::Shared, "shard").is_err());
        drop(first);
        let s1 = lock_folder(d.path(), LockMode::Shared, "shard 0").unwrap();
        let _s2 = lock_folder(d.path(), LockMode::Shared, "shard 1").unwrap();
        let e = lock_folder(d.path(), LockMode::Exclusive, "merge").unwrap_err().to_string();
        assert!(e.contains("shards of a study are running"), "{e}");
        drop(s1);
        let _k = lock_shard(d.path(), "0-of-2").unwrap();
        assert!(lock_shard(d.path(), "0-of-2").unwrap_err().to_string().contains("already being run"));
    }

    #[test]
    fn only_our_folders_are_written_or_replaced() {
        let d = tempfile::tempdir().unwrap();
        let docs = d.path().join("docs");
        std::fs::create_dir(&docs).unwrap();
        std::fs::write(docs.join("thesis.txt"), "mine").unwrap();
        assert!(prepare_results_dir(&docs).is_err());
        let file = d.path().join("f");
        std::fs::write(&file, "x").unwrap();
        assert!(prepare_results_dir(&file).unwrap_err().to_string().contains("is a file"));
        let fresh = d.path().join("a/b");
        prepare_results_dir(&fresh).unwrap();
        assert!(is_results_folder(&fresh));
        let built = d.path().join("built");
        std::fs::create_dir(&built).unwrap();
        assert!(replace_report_dir(&built, &docs).is_err());
        assert!(replace_report_dir(&built, &fresh).unwrap_err().to_string().contains("results folder"));
        assert_eq!(std::fs::read_to_string(docs.join("thesis.txt")).unwrap(), "mine");
    }
}
