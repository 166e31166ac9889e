//! What kind of results folder a folder is, answered once for every
//! writing command: a run's (or a merge's), a search's, a tune's or an
//! estimate's, told by the files only that kind writes.

use std::path::Path;

use super::estimate::{ESTIMATE_CACHE, ESTIMATE_MANIFEST};
use super::results::MANIFEST;
use super::search::SEARCH_MANIFEST;

/// The validation study a tune writes beside its tables.
pub const TUNED_STUDY: &str = "tuned.toml";
/// Where a tune keeps the scores of finished generations until it commits.
pub const TUNE_CACHE: &str = "tune-cache";

/// The kind of a results folder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FolderKind {
    /// `forcesweep run`, `check` or `merge`: a study's tables (whole or shards).
    Run,
    /// `forcesweep search`.
    Search,
    /// `forcesweep tune`: the validation study's tables and the certificate.
    Tune,
    /// `forcesweep estimate`.
    Estimate,
}

impl FolderKind {
    /// The command that writes it.
    pub fn command(self) -> &'static str {
        match self {
            FolderKind::Run => "run",
            FolderKind::Search => "search",
            FolderKind::Tune => "tune",
            FolderKind::Estimate => "estimate",
        }
    }

    /// The manifest a finished folder of this kind carries (written last).
    pub fn manifest(self) -> &'static str {
        match self {
            FolderKind::Run | FolderKind::Tune => MANIFEST,
            FolderKind::Search => SEARCH_MANIFEST,
            FolderKind::Estimate => ESTIMATE_MANIFEST,
        }
    }

    /// The default folder's suffix after the study name.
    pub fn suffix(self) -> &'static str {
        match self {
            FolderKind::Run => "",
            FolderKind::Search => "-search",
            FolderKind::Tune => "-tune",
            FolderKind::Estimate => "-estimate",
        }
    }

    /// The kind of `dir` (finished or not), `None` for a folder that holds
    /// no results yet.
    pub fn of(dir: &Path) -> Option<FolderKind> {
        let has = |name: &str| dir.join(name).exists();
        if has(ESTIMATE_MANIFEST) || has(ESTIMATE_CACHE) {
            return Some(FolderKind::Estimate);
        }
        if has(SEARCH_MANIFEST) {
            return Some(FolderKind::Search);
        }
        if has(TUNED_STUDY) || has(TUNE_CACHE) {
            return Some(FolderKind::Tune);
        }
        let run_files = std::fs::read_dir(dir).is_ok_and(|mut es| {
            es.any(|e| {
                e.is_ok_and(|e| {
                    let n = e.file_name().to_string_lossy().into_owned();
                    n == MANIFEST || n == "chunks" || (n.starts_with("manifest-") && n.ends_with(".json"))
                })
            })
        });
        run_files.then_some(FolderKind::Run)
    }

    /// Whether a `self` command may write into a folder of kind `other`:
    /// the same kind, or a run and a tune replacing each other's folder
    /// (both hold a study's tables; the command's own checks and `--force`
    /// decide).
    pub fn may_replace(self, other: FolderKind) -> bool {
        use FolderKind::{Run, Tune};
        self == other || matches!((self, other), (Run, Tune) | (Tune, Run))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_is_told_by_its_own_files() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        assert_eq!(FolderKind::of(d), None);
        std::fs::create_dir(d.join("chunks")).unwrap();
        assert_eq!(FolderKind::of(d), Some(FolderKind::Run));
        std::fs::write(d.join(TUNED_STUDY), "").unwrap();
        assert_eq!(FolderKind::of(d), Some(FolderKind::Tune));
        for (file, kind) in [(SEARCH_MANIFEST, FolderKind::Search), (ESTIMATE_MANIFEST, FolderKind::Estimate)] {
            let e = tempfile::tempdir().unwrap();
            std::fs::write(e.path().join(file), "{}").unwrap();
            assert_eq!(FolderKind::of(e.path()), Some(kind));
        }
        assert!(FolderKind::Run.may_replace(FolderKind::Tune) && FolderKind::Tune.may_replace(FolderKind::Run));
        assert!(!FolderKind::Tune.may_replace(FolderKind::Estimate));
        assert!(!FolderKind::Estimate.may_replace(FolderKind::Run));
    }
}
