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
//! - **One transaction.** Every writing command goes through a
//!   [`Transaction`]: claim, lock, refuse the wrong kind of folder, clear
//!   stale temporaries, stage, commit with the manifest last.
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

mod commit;
mod folder;
mod lock;
mod output_file;
mod refusal;
mod report_dir;
mod temp;
mod transaction;

pub use commit::*;
pub use folder::*;
pub use lock::*;
pub use output_file::*;
pub use refusal::Refusal;
pub use report_dir::*;
pub use temp::*;
pub use transaction::*;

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
    Refused(Box<Refusal>),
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
        self.dir.join(crate::output::chunks::CHUNKS_DIR)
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
                n.ends_with(".json") && crate::output::chunks::is_chunk_name(&n)
            })
        })
    }

    /// Whether the folder holds the whole study's manifest.
    pub fn is_complete(&self) -> bool {
        self.file(MANIFEST).exists()
    }

    /// The chunks of `runs` and the trusted record of each one already on
    /// disk; others of those runs are removed (see
    /// [`crate::output::chunks::completed_chunks`]). Call it under the lock that owns
    /// `runs`.
    pub fn completed_chunks(
        &self,
        runs: std::ops::Range<u64>,
        study_hash: &str,
    ) -> Vec<(std::ops::Range<u64>, Option<crate::output::chunks::ChunkRecord>)> {
        crate::output::chunks::completed_chunks(&self.chunks(), runs, study_hash)
    }

    /// The path of the chunk holding `runs`.
    pub fn chunk_path(&self, runs: &std::ops::Range<u64>) -> PathBuf {
        self.chunks().join(crate::output::chunks::chunk_name(runs))
    }

    /// Removes the chunks of `runs` (under that shard's lock), or with
    /// `None` all of them and the chunks folder (under the exclusive lock).
    pub fn remove_chunks(&self, runs: Option<std::ops::Range<u64>>) {
        let chunks = self.chunks();
        match runs {
            None => crate::output::chunks::remove_chunks_dir(&chunks),
            Some(r) => {
                for c in crate::study::chunk_ranges(r, crate::output::chunks::CHUNK_RUNS) {
                    crate::output::chunks::remove_chunk(&chunks, &c);
                }
                // The folder stays: other shards may be writing into it.
            }
        }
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
