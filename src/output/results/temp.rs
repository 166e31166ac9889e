//! Temporary names (host, process, random part), stale temporaries, atomic writes and content hashes.

use super::*;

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
#[derive(Debug)]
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
