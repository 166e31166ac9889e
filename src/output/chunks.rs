//! Rows on disk as they finish, and the final tables assembled from them.
//!
//! A run writes its rows in chunks of [`CHUNK_RUNS`] runs (cut at multiples
//! of it in absolute run indices, so a whole run, a shard and a resumed run
//! cut the same boundaries) into the folder's [`CHUNKS_DIR`]. Each chunk is
//! its own small Parquet file, committed like every table: written under a
//! temporary name and synced, renamed into place, then its record
//! (`runs-A-B.json`: the run range, the study hash, the file's length and
//! BLAKE3 content hash) is written atomically, last. A resume trusts a chunk
//! only when its record exists and its range, study hash, length and content
//! hash check out; any other chunk (cut by a power failure, a full disk,
//! edited) is removed and run again, never merged.
//!
//! The final table is then assembled by [`assemble_runs`] row group by row
//! group, with the same row-group boundaries polars' `ParquetWriter::finish`
//! gives a single frame of all rows, so the file is byte for byte the one a
//! single uninterrupted run writes, while at most one row group of rows
//! (under 2·512² rows) is in memory.

use std::fs::File;
use std::ops::Range;
use std::path::{Path, PathBuf};

use polars::prelude::*;
use serde::{Deserialize, Serialize};

use super::results::{self, ResultsError, file_hash, temp_path, write_atomic};
use super::{RunsBuilder, parquet_writer, write_parquet_file};
use crate::metrics::{Metric, Metrics};
use crate::sim::RunOutcome;
use crate::study::{Plan, RowSink, RunRow, SinkError, Study};

/// The folder (inside a results folder) that holds finished chunks.
pub const CHUNKS_DIR: &str = "chunks";
/// Runs per chunk.
pub const CHUNK_RUNS: u64 = 1 << 14;
/// Rows per row group of polars' Parquet writer when none is given.
const ROW_GROUP: usize = 512 * 512;

/// What a chunk's record says about it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChunkRecord {
    /// BLAKE3 of the study the chunk belongs to.
    pub study_hash: String,
    /// First run index.
    pub first_run: u64,
    /// Runs (rows) in the chunk.
    pub runs: u64,
    /// Length of the chunk's Parquet file in bytes.
    pub bytes: u64,
    /// BLAKE3 (hex) of the chunk's Parquet file.
    pub content_hash: String,
    /// Runs of the chunk that passed.
    pub passed: u64,
    /// Runs of the chunk that diverged.
    pub diverged: u64,
}

/// File name of the chunk holding `runs`.
pub fn chunk_name(runs: &Range<u64>) -> String {
    format!("runs-{:012}-{:012}.rows", runs.start, runs.end)
}

/// First bytes of a chunk file (the format's version is its last digit).
const CHUNK_MAGIC: &[u8; 8] = b"FSROWS1\n";
/// Zstd level of chunk files: the fastest, as a chunk lives only until the
/// table is assembled.
const CHUNK_ZSTD_LEVEL: i32 = 1;

/// The bytes of `rows` in a chunk file: [`CHUNK_MAGIC`], then Zstd of each
/// row in turn: run, seed (u64), gain set (u32), flags (u8: 1 diverged, 2
/// pass, 4 requirements recorded), a u16 mask of the metrics present (bit
/// `i` for `Metric::ALL[i]`), then each present metric (f64, a count u32),
/// then, with flag 4, the number of requirements (u16) and each one's
/// robustness (f64), all little-endian. Every value of a row is kept exactly (bit for bit), so the
/// assembled table is the one the rows give.
pub fn encode_rows(rows: &[RunRow]) -> std::io::Result<Vec<u8>> {
    let mut raw = Vec::with_capacity(rows.len() * 96);
    for r in rows {
        raw.extend_from_slice(&r.run.to_le_bytes());
        raw.extend_from_slice(&r.seed.to_le_bytes());
        raw.extend_from_slice(&(r.gain as u32).to_le_bytes());
        let reqs = &r.outcome.requirements;
        raw.push(u8::from(r.outcome.diverged()) | (u8::from(r.pass) << 1) | (u8::from(!reqs.is_empty()) << 2));
        let m = &r.outcome.metrics;
        let mut mask = 0u16;
        for &metric in Metric::ALL {
            if m.get(metric).is_some() {
                mask |= 1 << metric.index();
            }
        }
        raw.extend_from_slice(&mask.to_le_bytes());
        for &metric in Metric::ALL {
            match m.get(metric) {
                // A count is a `u32`, so the conversion back is exact.
                Some(v) if metric.is_count() => raw.extend_from_slice(&(v as u32).to_le_bytes()),
                Some(v) => raw.extend_from_slice(&v.to_le_bytes()),
                None => {}
            }
        }
        if !reqs.is_empty() {
            raw.extend_from_slice(&(reqs.len() as u16).to_le_bytes());
            for v in reqs {
                raw.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    let mut out = CHUNK_MAGIC.to_vec();
    out.extend(zstd::bulk::compress(&raw, CHUNK_ZSTD_LEVEL)?);
    Ok(out)
}

/// Why a chunk file's bytes are not the rows they should hold.
#[derive(Debug, thiserror::Error)]
pub enum ChunkError {
    /// It does not start with [`CHUNK_MAGIC`].
    #[error("not a forcesweep chunk file")]
    NotAChunk,
    /// Its Zstd body does not decompress.
    #[error("cannot decompress: {0}")]
    Decompress(std::io::Error),
    /// It ends inside a row.
    #[error("cut short")]
    CutShort,
    /// It holds bytes after the rows it records.
    #[error("holds more rows than recorded")]
    TooLong,
}

/// The rows of a chunk file's bytes (see [`encode_rows`]); `runs` rows are
/// expected.
pub fn decode_rows(bytes: &[u8], runs: usize) -> Result<Vec<RunRow>, ChunkError> {
    let body = bytes.strip_prefix(CHUNK_MAGIC.as_slice()).ok_or(ChunkError::NotAChunk)?;
    // Rows with requirements are longer than those without: the buffer
    // grows as the frame decodes.
    let raw = zstd::stream::decode_all(body).map_err(ChunkError::Decompress)?;
    let mut at = 0usize;
    let mut take = |n: usize| -> Result<&[u8], ChunkError> {
        let s = raw.get(at..at + n).ok_or(ChunkError::CutShort)?;
        at += n;
        Ok(s)
    };
    let u64_of = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
    let mut rows = Vec::with_capacity(runs);
    for _ in 0..runs {
        let run = u64_of(take(8)?);
        let seed = u64_of(take(8)?);
        let gain = u32::from_le_bytes(take(4)?.try_into().expect("4 bytes")) as usize;
        let flags = take(1)?[0];
        let mask = u16::from_le_bytes(take(2)?.try_into().expect("2 bytes"));
        let mut m = Metrics::default();
        for &metric in Metric::ALL {
            if mask & (1 << metric.index()) == 0 {
                continue;
            }
            let v = if metric.is_count() {
                f64::from(u32::from_le_bytes(take(4)?.try_into().expect("4 bytes")))
            } else {
                f64::from_bits(u64_of(take(8)?))
            };
            m.set(metric, Some(v));
        }
        let mut reqs = Vec::new();
        if flags & 4 != 0 {
            let n = u16::from_le_bytes(take(2)?.try_into().expect("2 bytes"));
            for _ in 0..n {
                reqs.push(f64::from_bits(u64_of(take(8)?)));
            }
        }
        let outcome = RunOutcome::read_back_with(m, flags & 1 != 0, reqs);
        rows.push(RunRow { run, seed, gain, outcome, pass: flags & 2 != 0 });
    }
    if at != raw.len() {
        return Err(ChunkError::TooLong);
    }
    Ok(rows)
}

fn record_name(runs: &Range<u64>) -> String {
    format!("runs-{:012}-{:012}.json", runs.start, runs.end)
}

/// Whether `name` is one this tool gives a chunk file, a chunk record or a
/// temporary copy of either (`runs-000000000000-000000016384.rows`, `.json`):
/// the only names a chunks folder is ever cleaned of.
pub fn is_chunk_name(name: &str) -> bool {
    let own = |n: &str| {
        let Some(rest) = n.strip_prefix("runs-") else { return false };
        let Some(stem) = rest.strip_suffix(".rows").or_else(|| rest.strip_suffix(".json")) else { return false };
        let parts: Vec<&str> = stem.split('-').collect();
        parts.len() == 2 && parts.iter().all(|p| p.len() == 12 && p.bytes().all(|b| b.is_ascii_digit()))
    };
    own(name) || results::temp_target(name).is_some_and(own)
}

/// Whether `path` is a regular file (not a link, a FIFO or a folder): the
/// only kind of file a resume reads or removes.
fn regular(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_file())
}

/// Reads the record of the chunk `runs` in `chunks` and checks it: the
/// record parses, names this range and `study_hash`, and the chunk file has
/// the recorded length and content hash. `None` when any of it fails.
pub fn trusted_chunk(chunks: &Path, runs: &Range<u64>, study_hash: &str) -> Option<ChunkRecord> {
    let record = chunks.join(record_name(runs));
    let file = chunks.join(chunk_name(runs));
    if !regular(&record) || !regular(&file) {
        return None;
    }
    let text = std::fs::read_to_string(record).ok()?;
    let rec: ChunkRecord = serde_json::from_str(&text).ok()?;
    let ok = rec.study_hash == study_hash
        && rec.first_run == runs.start
        && rec.runs == runs.end - runs.start
        && std::fs::metadata(&file).is_ok_and(|m| m.len() == rec.bytes)
        && file_hash(&file).is_ok_and(|h| h == rec.content_hash);
    ok.then_some(rec)
}

/// Removes the chunk `runs` (its file and record) from `chunks`; call it only
/// under the lock that owns those runs.
pub fn remove_chunk(chunks: &Path, runs: &Range<u64>) {
    if !own_folder(chunks) {
        return;
    }
    for name in [record_name(runs), chunk_name(runs)] {
        let p = chunks.join(name);
        if std::fs::symlink_metadata(&p).is_ok_and(|m| !m.is_dir()) {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Whether `chunks` is a real folder (not a link to one elsewhere).
fn own_folder(chunks: &Path) -> bool {
    std::fs::symlink_metadata(chunks).is_ok_and(|m| m.file_type().is_dir())
}

/// Removes the chunks folder: every file in it with one of the tool's chunk
/// names, then the folder if nothing else is left (anything else someone
/// put there stays, and so does the folder). Call it only under the
/// folder's exclusive lock.
pub fn remove_chunks_dir(chunks: &Path) {
    remove_chunks_except(chunks, &[]);
    let _ = std::fs::remove_dir(chunks);
}

/// Removes every file in `chunks` that is not the file or record of one of
/// `keep` (chunks of another chunk size, split or study, and temporaries);
/// call it only under the folder's exclusive lock.
pub fn remove_chunks_except(chunks: &Path, keep: &[Range<u64>]) {
    if !own_folder(chunks) {
        return;
    }
    let Ok(entries) = std::fs::read_dir(chunks) else { return };
    let names: std::collections::HashSet<String> = keep.iter().flat_map(|r| [chunk_name(r), record_name(r)]).collect();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let is_file = e.file_type().is_ok_and(|t| !t.is_dir());
        if is_file && is_chunk_name(&name) && !names.contains(&name) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// A [`RowSink`] that commits every chunk it is handed into a chunks folder.
pub struct ChunkWriter {
    dir: PathBuf,
    study_hash: String,
    /// The records of the chunks written so far.
    pub records: Vec<ChunkRecord>,
}

impl ChunkWriter {
    /// A writer into `chunks` (created if missing) for the study with hash
    /// `study_hash`.
    pub fn new(chunks: &Path, study_hash: &str) -> Result<Self, ResultsError> {
        std::fs::create_dir_all(chunks).map_err(|error| ResultsError::Io { path: chunks.to_path_buf(), error })?;
        Ok(ChunkWriter { dir: chunks.to_path_buf(), study_hash: study_hash.to_string(), records: Vec::new() })
    }

    /// Commits `rows` (consecutive runs) as one chunk.
    pub fn write(&self, rows: &[RunRow]) -> Result<ChunkRecord, SinkError> {
        let (Some(first), Some(last)) = (rows.first(), rows.last()) else {
            return Err("an empty chunk".into());
        };
        let runs = first.run..last.run + 1;
        let path = self.dir.join(chunk_name(&runs));
        let tmp = temp_path(&path);
        let bytes = encode_rows(rows)?;
        let written = (|| {
            let mut f = File::create(&tmp)?;
            std::io::Write::write_all(&mut f, &bytes)?;
            f.sync_all()
        })();
        if let Err(e) = written {
            let _ = std::fs::remove_file(&tmp);
            return Err(full_disk_hint(&self.dir, format!("{}: {e}", tmp.display())));
        }
        let rec = ChunkRecord {
            study_hash: self.study_hash.clone(),
            first_run: runs.start,
            runs: rows.len() as u64,
            bytes: bytes.len() as u64,
            content_hash: blake3::hash(&bytes).to_hex().to_string(),
            passed: rows.iter().filter(|r| r.pass).count() as u64,
            diverged: rows.iter().filter(|r| r.outcome.diverged()).count() as u64,
        };
        if let Err(e) = std::fs::rename(&tmp, &path) {
            let _ = std::fs::remove_file(&tmp);
            return Err(full_disk_hint(&self.dir, format!("{}: {e}", path.display())));
        }
        let text = serde_json::to_string(&rec)?;
        write_atomic(&self.dir.join(record_name(&runs)), text.as_bytes())
            .map_err(|e| full_disk_hint(&self.dir, e.to_string()))?;
        Ok(rec)
    }
}

/// A write error, with the folder named and, for a full disk, what to do.
fn full_disk_hint(dir: &Path, msg: String) -> SinkError {
    let full = msg.contains("No space left") || msg.contains("os error 28") || msg.contains("quota");
    if full {
        format!(
            "{}: the disk is full ({msg}); the chunks written so far are kept: free space and run the same \
             command again to resume",
            dir.display()
        )
        .into()
    } else {
        msg.into()
    }
}

impl RowSink for ChunkWriter {
    fn accept(&mut self, rows: Vec<RunRow>) -> Result<(), SinkError> {
        let rec = self.write(&rows)?;
        self.records.push(rec);
        Ok(())
    }
}

/// The row groups polars' `ParquetWriter::finish` cuts a single-chunk frame
/// of `n` rows into (its default row-group size, `chunk_df_for_writing`
/// then `split_df`): one group below 2·512² rows, otherwise `n / 512²`
/// groups of `n / k` rows, the last taking the remainder.
pub fn row_groups(n: usize) -> Vec<Range<usize>> {
    let k = n / ROW_GROUP;
    if k <= 1 {
        return std::iter::once(0..n).collect();
    }
    let size = n / k;
    let mut out: Vec<Range<usize>> = (0..k - 1).map(|i| i * size..(i + 1) * size).collect();
    out.push((k - 1) * size..n);
    out
}

/// Reads rows `rows` (indices within the file) of the Parquet file `path`.
fn read_slice(path: &Path, rows: Range<usize>) -> PolarsResult<DataFrame> {
    let p = path.to_string_lossy().into_owned();
    LazyFrame::scan_parquet(PlRefPath::new(p.as_str()), ScanArgsParquet::default())?
        .slice(rows.start as i64, (rows.end - rows.start) as IdxSize)
        .collect()
}

/// Writes the runs table at `out` (a temporary name; synced) from `sources`:
/// consecutive Parquet files, each `(first run, runs, path)`, in run order.
/// At most one row group of rows is in memory at a time, and the file is
/// byte for byte what [`write_parquet_file`] writes for one frame of all the
/// rows. `empty` gives the (empty) frame of a table with no rows.
pub fn assemble_runs(
    sources: &[(u64, u64, PathBuf)],
    out: &Path,
    empty: impl FnOnce() -> PolarsResult<DataFrame>,
) -> PolarsResult<()> {
    assemble(sources, out, empty, |group, parts| {
        let mut df: Option<DataFrame> = None;
        for (path, rows, _) in parts {
            let part = read_slice(path, rows.clone())?;
            if part.height() != rows.len() {
                return Err(PolarsError::ComputeError(
                    format!("{}: holds fewer rows than recorded", path.display()).into(),
                ));
            }
            match &mut df {
                None => df = Some(part),
                Some(d) => {
                    d.vstack_mut(&part)?;
                }
            }
        }
        let mut df = df.expect("every row group has rows");
        debug_assert_eq!(df.height(), group.len());
        df.rechunk_mut();
        Ok(df)
    })
}

/// Writes the runs table of `study` at `out` (a temporary name; synced)
/// from chunk files (see [`encode_rows`]), each `(first run, runs, path)`,
/// in run order: the rows of one row group are decoded a chunk at a time
/// into its columns, so at most one row group's columns and one chunk's rows
/// are in memory, and the file is byte for byte what [`write_parquet_file`]
/// writes for the frame of all the rows.
pub fn assemble_chunks(sources: &[(u64, u64, PathBuf)], out: &Path, study: &Study, plan: &Plan) -> PolarsResult<()> {
    let empty = || RunsBuilder::new(study, plan, 0).finish();
    assemble(sources, out, empty, |group, parts| {
        let mut b = RunsBuilder::new(study, plan, group.len());
        for (path, rows, len) in parts {
            let bytes = std::fs::read(path)?;
            let all = decode_rows(&bytes, *len)
                .map_err(|e| PolarsError::ComputeError(format!("{}: {e}", path.display()).into()))?;
            let Some(part) = all.get(rows.clone()) else {
                return Err(PolarsError::ComputeError(
                    format!("{}: holds fewer rows than recorded", path.display()).into(),
                ));
            };
            b.extend(part);
        }
        b.finish()
    })
}

/// The row groups of the table of `sources`, each written from the frame
/// `group_frame` gives for its rows: the group's range, and the parts of the
/// sources it takes (path, rows within that source, and that source's
/// length).
fn assemble(
    sources: &[(u64, u64, PathBuf)],
    out: &Path,
    empty: impl FnOnce() -> PolarsResult<DataFrame>,
    mut group_frame: impl FnMut(Range<usize>, &[(&Path, Range<usize>, usize)]) -> PolarsResult<DataFrame>,
) -> PolarsResult<()> {
    let n: u64 = sources.iter().map(|s| s.1).sum();
    if n == 0 {
        return write_parquet_file(&mut empty()?, out);
    }
    let result = (|| -> PolarsResult<()> {
        // Offsets of every source in the whole table.
        let mut starts = Vec::with_capacity(sources.len());
        let mut at = 0usize;
        for s in sources {
            starts.push(at);
            at += s.1 as usize;
        }
        let mut file = std::io::BufWriter::new(File::create(out)?);
        let mut writer = None;
        for group in row_groups(n as usize) {
            let mut parts: Vec<(&Path, Range<usize>, usize)> = Vec::new();
            for (i, (_, len, path)) in sources.iter().enumerate() {
                let (s, e) = (starts[i], starts[i] + *len as usize);
                let (a, b) = (group.start.max(s), group.end.min(e));
                if a < b {
                    parts.push((path.as_path(), a - s..b - s, *len as usize));
                }
            }
            let df = group_frame(group, &parts)?;
            if writer.is_none() {
                writer = Some(parquet_writer(&mut file, &df).batched(df.schema())?);
            }
            writer.as_mut().expect("set above").write_batch(&df)?;
            drop(df);
            super::release_free_memory();
        }
        writer.expect("at least one row group").finish()?;
        file.into_inner().map_err(std::io::IntoInnerError::into_error)?.sync_all()?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(out);
    }
    result.map_err(|e| PolarsError::ComputeError(format!("{}: {e}", out.display()).into()))
}

/// The chunks of `runs`, and which of them `chunks` already holds, trusted
/// (see [`trusted_chunk`]); untrusted leftovers of those runs are removed.
/// Call it only under the lock that owns `runs`.
pub fn completed_chunks(chunks: &Path, runs: Range<u64>, study_hash: &str) -> Vec<(Range<u64>, Option<ChunkRecord>)> {
    let mine: Vec<Range<u64>> = crate::study::chunk_ranges(runs, CHUNK_RUNS);
    let names: Vec<String> = mine.iter().map(chunk_name).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let recs: Vec<String> = mine.iter().map(record_name).collect();
    let rec_refs: Vec<&str> = recs.iter().map(String::as_str).collect();
    results::remove_stale_temps(chunks, Some(&[refs.as_slice(), rec_refs.as_slice()].concat()));
    mine.into_iter()
        .map(|r| {
            let rec = trusted_chunk(chunks, &r, study_hash);
            if rec.is_none() {
                remove_chunk(chunks, &r);
            }
            (r, rec)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_groups_follow_polars() {
        assert_eq!(row_groups(10), std::iter::once(0..10).collect::<Vec<_>>());
        assert_eq!(row_groups(2 * ROW_GROUP - 1).len(), 1);
        assert_eq!(row_groups(1_000_000), vec![0..333_333, 333_333..666_666, 666_666..1_000_000]);
    }
}
