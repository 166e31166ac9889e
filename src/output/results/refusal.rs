//! Why a folder or file cannot be used as asked: one variant per reason,
//! each naming the path and saying what to do.

use std::path::PathBuf;

use super::{MANIFEST, REPORT_MARKER, RESULTS_MARKER, STUDY_FILE};
use crate::output::kind::FolderKind;

/// Why a results folder, report folder or output file is refused.
#[derive(Debug, thiserror::Error)]
pub enum Refusal {
    /// `--out` is a link to nothing.
    #[error("--out {}: is a symbolic link to nothing; remove it or choose another folder", dir.display())]
    OutDangling {
        /// The folder.
        dir: PathBuf,
    },
    /// `--out` lies inside a report folder.
    #[error(
        "--out {}: is inside the report folder {}, which the next report there would replace; results need a \
         folder of their own",
        dir.display(),
        report.display()
    )]
    OutInsideReport {
        /// The folder.
        dir: PathBuf,
        /// The report folder around it.
        report: PathBuf,
    },
    /// `--out` lies inside another results folder.
    #[error("--out {}: is inside the results folder {}; results need a folder of their own", dir.display(), results.display())]
    OutInsideResults {
        /// The folder.
        dir: PathBuf,
        /// The results folder around it.
        results: PathBuf,
    },
    /// `--out` is a file.
    #[error("--out {}: is a file, not a folder", dir.display())]
    OutIsFile {
        /// The path.
        dir: PathBuf,
    },
    /// `--out` is a report folder.
    #[error("--out {}: is a report folder; results need a folder of their own", dir.display())]
    OutIsReport {
        /// The folder.
        dir: PathBuf,
    },
    /// `--out` holds files the tool did not write.
    #[error(
        "--out {}: exists and holds files that forcesweep did not write (no {RESULTS_MARKER}); refusing to write \
         into it: choose a new or empty folder",
        dir.display()
    )]
    NotOurs {
        /// The folder.
        dir: PathBuf,
    },
    /// `--out` holds another kind of command's results.
    #[error(
        "--out {}: holds the results of `forcesweep {}`; `forcesweep {}` needs a folder of its own (the default \
         is results/<name>{})",
        dir.display(),
        held.command(),
        writer.command(),
        writer.suffix()
    )]
    WrongKind {
        /// The folder.
        dir: PathBuf,
        /// The kind of folder it is.
        held: FolderKind,
        /// The kind the command writes.
        writer: FolderKind,
    },
    /// A folder `merge` or `analyze` would write into was not made by the tool.
    #[error(
        "{}: not a results folder written by forcesweep (no {RESULTS_MARKER}); {doing} writes only into a folder \
         the tool made",
        dir.display()
    )]
    NotMadeByTool {
        /// The folder.
        dir: PathBuf,
        /// The command (`merge`, `analyze`).
        doing: String,
    },
    /// The folder holds this kind's finished results and `--force` is not given.
    #[error(
        "{}: holds {}; pass --force to replace it",
        dir.display(),
        if *same_study { format!("the finished {command} of this study") } else { format!("the {command} of another study") }
    )]
    Finished {
        /// The folder.
        dir: PathBuf,
        /// The command whose results it holds.
        command: &'static str,
        /// Whether they are of the same study.
        same_study: bool,
    },
    /// One of the tool's own files is a link.
    #[error(
        "{}: is a symbolic link where forcesweep keeps its own file; refusing to follow it (remove the link, or \
         choose another folder)",
        path.display()
    )]
    OwnFileIsLink {
        /// The link.
        path: PathBuf,
    },
    /// A shard joins a folder of another study.
    #[error(
        "{}: holds results of another study (study.toml hash {held} ≠ {want}); shards join only a folder of their \
         own study: choose another --out, or run the whole study with --force to replace it",
        dir.display()
    )]
    ShardOfAnotherStudy {
        /// The folder.
        dir: PathBuf,
        /// The first 12 digits of the folder's study hash.
        held: String,
        /// The first 12 digits of the shard's.
        want: String,
    },
    /// `chunks` is not a folder.
    #[error("{}: is not a folder (forcesweep keeps the chunks of unfinished runs there); move it away", path.display())]
    ChunksNotFolder {
        /// The path.
        path: PathBuf,
    },
    /// Another process holds the folder's lock.
    #[error(
        "{}: another forcesweep process is writing this folder ({who}); wait for it to finish or choose another --out",
        dir.display()
    )]
    Busy {
        /// The folder.
        dir: PathBuf,
        /// Who holds it.
        who: String,
    },
    /// Another process runs the same shard.
    #[error("{}: shard {tag} is already being run here ({holder}); wait for it to finish", dir.display())]
    ShardBusy {
        /// The folder.
        dir: PathBuf,
        /// The shard (`I-of-N`).
        tag: String,
        /// Who runs it.
        holder: String,
    },
    /// A trace file's extension names no format.
    #[error("{flag} {}: the extension names the trace's format: .parquet or .csv", path.display())]
    TraceExtension {
        /// The flag.
        flag: String,
        /// The file.
        path: PathBuf,
    },
    /// An output file is the study file being read.
    #[error("{flag} {}: is the study file being read; write it elsewhere", path.display())]
    IsStudyFile {
        /// The flag.
        flag: String,
        /// The file.
        path: PathBuf,
    },
    /// An output file's folder does not exist.
    #[error("{flag} {}: its folder {} does not exist", path.display(), parent.display())]
    NoParent {
        /// The flag.
        flag: String,
        /// The file.
        path: PathBuf,
        /// Its folder.
        parent: PathBuf,
    },
    /// An output file is a folder.
    #[error("{flag} {}: is a folder; give a file name", path.display())]
    OutputIsFolder {
        /// The flag.
        flag: String,
        /// The path.
        path: PathBuf,
    },
    /// An output file is a link.
    #[error("{flag} {}: is a symbolic link; refusing to write through it", path.display())]
    OutputIsLink {
        /// The flag.
        flag: String,
        /// The link.
        path: PathBuf,
    },
    /// An output file exists and is not one the tool wrote.
    #[error("{flag} {}: exists and is not {what}; refusing to overwrite it: {fix}", path.display())]
    NotOurFile {
        /// The flag.
        flag: String,
        /// The file.
        path: PathBuf,
        /// What the tool would have written there.
        what: &'static str,
        /// What to do.
        fix: &'static str,
    },
    /// An output file would land inside a results folder.
    #[error("{flag} {}: is inside the results folder {}; write it elsewhere", path.display(), results.display())]
    OutputInsideResults {
        /// The flag.
        flag: String,
        /// The file.
        path: PathBuf,
        /// The results folder.
        results: PathBuf,
    },
    /// A report folder is a link.
    #[error(
        "report folder {}: is a symbolic link; refusing to replace it with a folder: give the real path",
        out.display()
    )]
    ReportIsLink {
        /// The folder.
        out: PathBuf,
    },
    /// A report folder lies inside a results folder.
    #[error(
        "report folder {}: is inside the results folder {}; a report needs a folder of its own",
        out.display(),
        results.display()
    )]
    ReportInsideResults {
        /// The folder.
        out: PathBuf,
        /// The results folder.
        results: PathBuf,
    },
    /// A report folder lies inside another report folder.
    #[error(
        "report folder {}: is inside the report folder {}, which the next report there would replace",
        out.display(),
        report.display()
    )]
    ReportInsideReport {
        /// The folder.
        out: PathBuf,
        /// The report folder around it.
        report: PathBuf,
    },
    /// A report folder is a file.
    #[error("report folder {}: is a file", out.display())]
    ReportIsFile {
        /// The path.
        out: PathBuf,
    },
    /// A report folder holds entries the tool did not write.
    #[error(
        "report folder {}: holds {} that forcesweep did not write ({}); a new report replaces the folder whole, \
         so move them out first, or choose another --out / --report-dir",
        out.display(),
        if entries.len() == 1 { "an entry" } else { "entries" },
        entries.join(", ")
    )]
    ReportHoldsForeign {
        /// The folder.
        out: PathBuf,
        /// The entries.
        entries: Vec<String>,
    },
    /// A folder the tool did not make as a report would be replaced.
    #[error(
        "report folder {}: {}; refusing to replace it: choose another --out / --report-dir",
        out.display(),
        if *results { "is a results folder".to_string() } else { format!("exists and was not written by forcesweep (no {REPORT_MARKER})") }
    )]
    ReportNotOurs {
        /// The folder.
        out: PathBuf,
        /// Whether it is a results folder.
        results: bool,
    },
    /// A manifest does not parse.
    #[error("{}: not a forcesweep manifest ({source})", path.display())]
    NotManifest {
        /// The manifest.
        path: PathBuf,
        /// What the parser said.
        source: serde_json::Error,
    },
    /// A manifest lists no content hashes.
    #[error("{}: lists no content hashes (written by an older forcesweep); run the study again", path.display())]
    NoHashes {
        /// The manifest.
        path: PathBuf,
    },
    /// A manifest does not vouch for a file it must.
    #[error("{}: does not vouch for {name}", path.display())]
    DoesNotVouch {
        /// The manifest.
        path: PathBuf,
        /// The file.
        name: String,
    },
    /// A file the manifest lists is missing.
    #[error(
        "{}: is missing, though {manifest} lists it; the folder is incomplete: run the study again",
        path.display()
    )]
    Missing {
        /// The file.
        path: PathBuf,
        /// The manifest.
        manifest: String,
    },
    /// A file changed since its manifest was written.
    #[error(
        "{}: has been changed since forcesweep wrote it (its content hash differs from {manifest}); run the study \
         again to get tables that can be trusted",
        path.display()
    )]
    Changed {
        /// The file.
        path: PathBuf,
        /// The manifest.
        manifest: String,
    },
    /// A results folder has no `study.toml`.
    #[error("{}: no study.toml here; is this a result folder written by `forcesweep run`?", dir.display())]
    NoStudy {
        /// The folder.
        dir: PathBuf,
    },
    /// A folder's `study.toml` does not load.
    #[error("{0}")]
    Study(#[from] crate::study::StudyError),
    /// A folder's `study.toml` is not the study its manifest records.
    #[error("{}: study.toml does not resolve to the study its manifest records; run the study again", dir.display())]
    StudyMismatch {
        /// The folder.
        dir: PathBuf,
    },
    /// No such results folder.
    #[error("{}: no such results folder", dir.display())]
    NoSuchFolder {
        /// The path.
        dir: PathBuf,
    },
    /// A search folder where a run's results are needed.
    #[error(
        "{}: is a search folder (`forcesweep search`), not the results of a run: read its search.parquet and \
         search.json, or open its report",
        dir.display()
    )]
    SearchFolder {
        /// The folder.
        dir: PathBuf,
    },
    /// A results folder without its manifest.
    #[error("{}: incomplete results, no {MANIFEST} ({why})", dir.display())]
    Incomplete {
        /// The folder.
        dir: PathBuf,
        /// Why, as far as can be told.
        why: &'static str,
    },
    /// A manifest that describes a shard or a part of a study.
    #[error("{}: does not describe a whole study", path.display())]
    NotWhole {
        /// The manifest.
        path: PathBuf,
    },
    /// A manifest whose study hash is not its `study.toml`'s.
    #[error("{}: its study hash does not match {STUDY_FILE}", path.display())]
    StudyHashMismatch {
        /// The manifest.
        path: PathBuf,
    },
}

impl From<Refusal> for super::ResultsError {
    fn from(r: Refusal) -> Self {
        super::ResultsError::Refused(Box::new(r))
    }
}
