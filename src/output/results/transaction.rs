//! One write into a results folder, the same for every writing command
//! (`run` and its shards, `merge`, `analyze`, `search`, `tune`,
//! `estimate`): claim the folder, lock it, refuse the wrong kind of folder,
//! clear what a killed writer left, stage every file under a temporary
//! name, then commit them with the manifest last.
//!
//! Anything staged and not committed is removed when the transaction is
//! dropped (an error or a panic on the way), so no command leaves a `.tmp`
//! behind; the locks are held until the [`Committed`] folder is dropped, so
//! what a command does after its commit (removing spent chunks or caches)
//! is still done under them.

use super::*;
use crate::output::kind::FolderKind;

/// A write into a results folder in progress (see the module docs).
#[derive(Debug)]
pub struct Transaction {
    dir: PathBuf,
    kind: FolderKind,
    manifest: String,
    staged: Vec<(String, PathBuf)>,
    obsolete: Vec<String>,
    locks: Vec<FolderLock>,
    temps: Vec<OwnTemps>,
}

impl Transaction {
    /// Begins a `kind` write of the whole folder `dir` for `doing` (e.g.
    /// "run of study s"): makes the folder or adopts one the tool made
    /// (never another), takes its exclusive lock (refused at once while
    /// another writer holds it), and refuses a folder of a kind `kind` may
    /// not replace.
    pub fn begin(dir: &Path, kind: FolderKind, doing: &str) -> Result<Transaction> {
        prepare_results_dir(dir)?;
        let lock = lock_folder(dir, LockMode::Exclusive, doing)?;
        if let Some(k) = FolderKind::of(dir).filter(|k| !kind.may_replace(*k)) {
            return Err(Refusal::WrongKind { dir: dir.into(), held: k, writer: kind }.into());
        }
        Ok(Transaction::holding(dir, kind, kind.manifest(), vec![lock]))
    }

    /// Begins the write of one shard (`tag`, e.g. `0-of-4`) of `study`
    /// into `dir`: shares the folder's lock with the other shards, takes the
    /// shard's own, and claims the folder for the study (its `study.toml`).
    /// The shard commits `manifest-<tag>.json`.
    pub fn begin_shard(dir: &Path, doing: &str, tag: &str, resolved: &str, hash: &str) -> Result<Transaction> {
        prepare_results_dir(dir)?;
        let folder = lock_folder(dir, LockMode::Shared, doing)?;
        if let Some(k) = FolderKind::of(dir).filter(|k| !FolderKind::Run.may_replace(*k)) {
            return Err(Refusal::WrongKind { dir: dir.into(), held: k, writer: FolderKind::Run }.into());
        }
        let own = lock_shard(dir, tag)?;
        claim_study(dir, resolved, hash)?;
        Ok(Transaction::holding(dir, FolderKind::Run, &format!("manifest-{tag}.json"), vec![folder, own]))
    }

    /// Begins a write into the run folder `dir` the tool already made
    /// (`merge`, `analyze`), under its exclusive lock; a folder without the
    /// tool's marker is refused, never adopted.
    pub fn reopen(dir: &Path, doing: &str) -> Result<Transaction> {
        if !dir.join(RESULTS_MARKER).is_file() {
            return Err(Refusal::NotMadeByTool { dir: dir.into(), doing: doing.into() }.into());
        }
        let lock = lock_folder(dir, LockMode::Exclusive, doing)?;
        Ok(Transaction::holding(dir, FolderKind::Run, MANIFEST, vec![lock]))
    }

    fn holding(dir: &Path, kind: FolderKind, manifest: &str, locks: Vec<FolderLock>) -> Transaction {
        Transaction {
            dir: dir.to_path_buf(),
            kind,
            manifest: manifest.to_string(),
            staged: Vec::new(),
            obsolete: Vec::new(),
            locks,
            temps: vec![OwnTemps(dir.to_path_buf())],
        }
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The path of the file `name` in the folder (as committed).
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The manifest this transaction commits.
    pub fn manifest_name(&self) -> &str {
        &self.manifest
    }

    /// Refuses, unless `force`, a folder that already holds this kind's
    /// finished results (of the study `hash` or of another one).
    pub fn refuse_finished(&self, hash: &str, force: bool) -> Result<()> {
        let path = self.file(&self.manifest);
        if force || !path.exists() {
            return Ok(());
        }
        let same_study = read_manifest(&path).is_ok_and(|m| m.study_hash == hash);
        Err(Refusal::Finished { dir: self.dir.clone(), command: self.kind.command(), same_study }.into())
    }

    /// Removes the temporary files killed writers left in the folder: all
    /// of them under the exclusive lock, or with `targets` only those of
    /// the named files (a shard's own, under its shard lock).
    pub fn clear_stale(&self, targets: Option<&[&str]>) {
        remove_stale_temps(&self.dir, targets);
    }

    /// The folder `name` inside this one where the command keeps what it
    /// must survive a kill (chunks, caches): made if missing (never through
    /// a link), with the stale temporary files in it removed, and this
    /// process's own removed again if the transaction is dropped.
    pub fn cache(&mut self, name: &str) -> Result<PathBuf> {
        let path = self.dir.join(name);
        refuse_link(&path)?;
        std::fs::create_dir_all(&path).map_err(io_at(&path))?;
        remove_stale_temps(&path, None);
        self.temps.push(OwnTemps(path.clone()));
        Ok(path)
    }

    /// Removes this process's temporary files in `dir` (a folder the command
    /// writes besides this one's files, e.g. its chunks) too if the
    /// transaction is dropped before its commit.
    pub fn own_temps_in(&mut self, dir: &Path) {
        self.temps.push(OwnTemps(dir.to_path_buf()));
    }

    /// Stages the file `name`: `write` writes it at the temporary path it
    /// is given; on success the file is committed with the others, on an
    /// error the temporary file is removed and the error returned.
    pub fn stage<T, E>(
        &mut self,
        name: &str,
        write: impl FnOnce(&Path) -> std::result::Result<T, E>,
    ) -> std::result::Result<T, E> {
        let tmp = temp_path(&self.dir.join(name));
        match write(&tmp) {
            Ok(v) => {
                self.staged.retain(|(n, _)| n != name);
                self.staged.push((name.to_string(), tmp));
                Ok(v)
            }
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                Err(e)
            }
        }
    }

    /// Stages the file `name` with the content `bytes`.
    pub fn stage_bytes(&mut self, name: &str, bytes: &[u8]) -> Result<()> {
        self.stage(name, |tmp| std::fs::write(tmp, bytes).map_err(io_at(tmp)))
    }

    /// Where the staged file `name` is until the commit (`None` if it is
    /// not staged), for a staged table another one is computed from.
    pub fn staged(&self, name: &str) -> Option<&Path> {
        self.staged.iter().find(|(n, _)| n == name).map(|(_, p)| p.as_path())
    }

    /// Marks `name` as a file an earlier write left that this one replaces
    /// with nothing: it is removed, and dropped from the manifest, at the
    /// commit.
    pub fn obsolete(&mut self, name: &str) {
        if !self.obsolete.iter().any(|n| n == name) {
            self.obsolete.push(name.to_string());
        }
    }

    /// Commits the staged files (see [`commit`]): the old manifest out, the
    /// obsolete files removed, the staged files renamed into place, and
    /// `manifest`, with the content hash of every file, written last.
    pub fn commit(mut self, manifest: Manifest) -> Result<Committed> {
        let files: Vec<(&str, PathBuf)> = self.staged.iter().map(|(n, p)| (n.as_str(), p.clone())).collect();
        let obsolete: Vec<&str> = self.obsolete.iter().map(String::as_str).collect();
        let manifest = commit(&self.dir, &files, &obsolete, &self.manifest, manifest)?;
        self.staged.clear();
        Ok(Committed { manifest, dir: std::mem::take(&mut self.dir), _locks: std::mem::take(&mut self.locks) })
    }
}

impl Drop for Transaction {
    fn drop(&mut self) {
        for (_, tmp) in &self.staged {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// A committed write: the manifest written, the folder's locks still held
/// until this is dropped.
#[derive(Debug)]
pub struct Committed {
    /// The manifest committed, with every file's content hash.
    pub manifest: Manifest,
    dir: PathBuf,
    _locks: Vec<FolderLock>,
}

impl Committed {
    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Removes the files of the spent cache `name` that `ours` recognises
    /// as the tool's own, then the cache folder if that left it empty.
    pub fn remove_cache(&self, name: &str, ours: impl Fn(&std::fs::DirEntry) -> bool) {
        let path = self.dir.join(name);
        if let Ok(es) = std::fs::read_dir(&path) {
            for e in es.flatten().filter(|e| ours(e)) {
                let _ = std::fs::remove_file(e.path());
            }
        }
        let _ = std::fs::remove_dir(&path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest() -> Manifest {
        Manifest::new("s", "h", 1)
    }

    #[test]
    fn a_dropped_transaction_leaves_no_temporary_file_and_commits_nothing() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("r");
        {
            let mut tx = Transaction::begin(&dir, FolderKind::Search, "search of study s").unwrap();
            tx.stage_bytes("a.json", b"{}").unwrap();
            let failed: std::result::Result<(), &str> = tx.stage("b.json", |p| {
                std::fs::write(p, "half").unwrap();
                Err("disk full")
            });
            assert_eq!(failed, Err("disk full"));
            assert!(tx.staged("a.json").is_some() && tx.staged("b.json").is_none());
            // A second writer is refused while the transaction holds the folder.
            let e = Transaction::begin(&dir, FolderKind::Search, "search of study t").unwrap_err().to_string();
            assert!(e.contains("another forcesweep process"), "{e}");
        }
        let left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp") || n.ends_with(".json"))
            .collect();
        assert!(left.is_empty(), "{left:?}");
    }

    #[test]
    fn a_commit_writes_the_staged_files_and_the_manifest_last_and_removes_the_obsolete() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("r");
        let mut tx = Transaction::begin(&dir, FolderKind::Estimate, "estimate of study s").unwrap();
        tx.stage_bytes("estimate.json", b"1").unwrap();
        std::fs::write(dir.join("old.parquet"), "old").unwrap();
        tx.obsolete("old.parquet");
        let cache = tx.cache("estimate-cache").unwrap();
        std::fs::write(cache.join("batch-0.json"), "x").unwrap();
        let done = tx.commit(manifest()).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("estimate.json")).unwrap(), "1");
        assert!(!dir.join("old.parquet").exists());
        let m = read_manifest(&dir.join(crate::output::estimate::ESTIMATE_MANIFEST)).unwrap();
        assert_eq!(m.tables.keys().collect::<Vec<_>>(), ["estimate.json"]);
        assert_eq!(done.manifest.tables, m.tables);
        // The lock is held until the committed folder is dropped.
        assert!(lock_folder(&dir, LockMode::Exclusive, "x").is_err());
        done.remove_cache("estimate-cache", |e| e.file_name().to_string_lossy().starts_with("batch-"));
        assert!(!cache.exists());
        drop(done);
        assert!(lock_folder(&dir, LockMode::Exclusive, "x").is_ok());
    }

    #[test]
    fn another_kind_of_folder_and_a_folder_the_tool_did_not_make_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("r");
        let mut tx = Transaction::begin(&dir, FolderKind::Search, "search").unwrap();
        tx.stage_bytes("search.json", b"{}").unwrap();
        drop(tx.commit(manifest()).unwrap());
        let e = Transaction::begin(&dir, FolderKind::Estimate, "estimate").unwrap_err().to_string();
        assert!(e.contains("holds the results of `forcesweep search`"), "{e}");
        let e = Transaction::begin(&dir, FolderKind::Run, "run").unwrap_err().to_string();
        assert!(e.contains("`forcesweep run` needs a folder of its own"), "{e}");
        let mine = d.path().join("mine");
        std::fs::create_dir(&mine).unwrap();
        std::fs::write(mine.join("notes.txt"), "keep").unwrap();
        assert!(Transaction::begin(&mine, FolderKind::Run, "run").is_err());
        assert!(Transaction::reopen(&mine, "merge").unwrap_err().to_string().contains("merge writes only"));
        assert_eq!(std::fs::read_to_string(mine.join("notes.txt")).unwrap(), "keep");
    }
}
