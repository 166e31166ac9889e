//! Report folders: what may be replaced, and swapping a new report into place.

use super::*;

/// Checks that `out` may be written as a report folder: it does not exist
/// yet, or it is a report folder this tool made (it carries
/// [`REPORT_MARKER`]). A results folder, `.`, or any folder of someone
/// else's files is refused, so a report never replaces what the tool did not
/// make.
pub fn check_report_target(out: &Path) -> Result<()> {
    if std::fs::symlink_metadata(out).is_ok_and(|m| m.file_type().is_symlink()) {
        return Err(Refusal::ReportIsLink { out: out.into() }.into());
    }
    if let Some(r) = enclosing(out, RESULTS_MARKER) {
        return Err(Refusal::ReportInsideResults { out: out.into(), results: r }.into());
    }
    if let Some(r) = enclosing(out, REPORT_MARKER).filter(|r| std::fs::canonicalize(out).ok().as_ref() != Some(r)) {
        return Err(Refusal::ReportInsideReport { out: out.into(), report: r }.into());
    }
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(Refusal::ReportIsFile { out: out.into() }.into());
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
            return Err(Refusal::ReportHoldsForeign { out: out.into(), entries: foreign }.into());
        }
        return Ok(());
    }
    Err(Refusal::ReportNotOurs { out: out.into(), results: is_results_folder(out) }.into())
}

/// Whether `name` (a regular file when `file`) is one a report writes.
pub(super) fn is_report_file(name: &str, file: bool) -> bool {
    file && (name == REPORT_MARKER
        || name == "index.html"
        || name == "report.md"
        || name == "page.json"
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
