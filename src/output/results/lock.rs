//! Writers: the advisory folder lock (exclusive or shared) and each shard's own lock.

use super::*;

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

pub(super) fn open_lock(path: &Path) -> Result<File> {
    open_own(path)
}

/// Takes the folder's lock in `mode` for `doing` (e.g. "run of study s"),
/// or refuses at once, naming the folder and the process that holds it.
pub fn lock_folder(dir: &Path, mode: LockMode, doing: &str) -> Result<FolderLock> {
    refuse_links_in(dir)?;
    let chunks = dir.join(crate::output::chunks::CHUNKS_DIR);
    if std::fs::symlink_metadata(&chunks).is_ok_and(|m| !m.is_dir()) {
        return Err(Refusal::ChunksNotFolder { path: chunks }.into());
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
            return Err(Refusal::Busy { dir: dir.into(), who }.into());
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
            return Err(Refusal::ShardBusy { dir: dir.into(), tag: tag.into(), holder: holder.trim().into() }.into());
        }
        Err(TryLockError::Error(e)) => return Err(io_at(&path)(e)),
    }
    let _ = file.set_len(0);
    let _ = file.write_all(format!("pid {} on host {}", std::process::id(), host_name()).as_bytes());
    Ok(FolderLock { file, mode: LockMode::Exclusive })
}
