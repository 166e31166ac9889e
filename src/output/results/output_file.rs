//! Output files of flags (`--trace`, `--junit`): what they may replace.

use super::*;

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
    if kind == OutputKind::Trace && crate::output::TraceFormat::of(path).is_none() {
        return Err(Refusal::TraceExtension { flag: flag.into(), path: path.into() }.into());
    }
    refuse_inside_results(path, flag)?;
    let meta = std::fs::symlink_metadata(path);
    if let Some(s) = study
        && path.exists()
        && std::fs::canonicalize(path).ok() == std::fs::canonicalize(s).ok()
    {
        return Err(Refusal::IsStudyFile { flag: flag.into(), path: path.into() }.into());
    }
    let Ok(meta) = meta else {
        let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if !parent.is_dir() {
            return Err(Refusal::NoParent { flag: flag.into(), path: path.into(), parent: parent.into() }.into());
        }
        return Ok(());
    };
    if meta.is_dir() {
        return Err(Refusal::OutputIsFolder { flag: flag.into(), path: path.into() }.into());
    }
    if meta.file_type().is_symlink() {
        return Err(Refusal::OutputIsLink { flag: flag.into(), path: path.into() }.into());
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
                let header = format!("{}\n", crate::output::TRACE_COLUMNS.join(","));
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
    Err(Refusal::NotOurFile { flag: flag.into(), path: path.into(), what, fix }.into())
}

/// Refuses `path` as an output file for a trace or JUnit report when it
/// would land inside a results folder (where it could replace a table).
pub fn refuse_inside_results(path: &Path, flag: &str) -> Result<()> {
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if is_results_folder(parent) {
        return Err(
            Refusal::OutputInsideResults { flag: flag.into(), path: path.into(), results: parent.into() }.into()
        );
    }
    Ok(())
}
