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
use super::{parquet_writer, runs_frame, write_parquet_file};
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
    format!("runs-{:012}-{:012}.parquet", runs.start, runs.end)
}

fn record_name(runs: &Range<u64>) -> String {
    format!("runs-{:012}-{:012}.json", runs.start, runs.end)
}

/// Reads the record of the chunk `runs` in `chunks` and checks it: the
/// record parses, names this range and `study_hash`, and the chunk file has
/// the recorded length and content hash. `None` when any of it fails.
pub fn trusted_chunk(chunks: &Path, runs: &Range<u64>, study_hash: &str) -> Option<ChunkRecord> {
    let text = std::fs::read_to_string(chunks.join(record_name(runs))).ok()?;
    let rec: ChunkRecord = serde_json::from_str(&text).ok()?;
    let file = chunks.join(chunk_name(runs));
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
    let _ = std::fs::remove_file(chunks.join(record_name(runs)));
    let _ = std::fs::remove_file(chunks.join(chunk_name(runs)));
}

/// Removes every file in `chunks` that is not the file or record of one of
/// `keep` (chunks of another chunk size, split or study, and temporaries);
/// call it only under the folder's exclusive lock.
pub fn remove_chunks_except(chunks: &Path, keep: &[Range<u64>]) {
    let Ok(entries) = std::fs::read_dir(chunks) else { return };
    let names: std::collections::HashSet<String> = keep.iter().flat_map(|r| [chunk_name(r), record_name(r)]).collect();
    for e in entries.flatten() {
        if !names.contains(&*e.file_name().to_string_lossy()) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// A [`RowSink`] that commits every chunk it is handed into a chunks folder.
pub struct ChunkWriter<'a> {
    dir: PathBuf,
    study: &'a Study,
    plan: &'a Plan,
    study_hash: String,
    /// The records of the chunks written so far.
    pub records: Vec<ChunkRecord>,
}

impl<'a> ChunkWriter<'a> {
    /// A writer into `chunks` (created if missing) for the study with hash
    /// `study_hash`.
    pub fn new(chunks: &Path, study: &'a Study, plan: &'a Plan, study_hash: &str) -> Result<Self, ResultsError> {
        std::fs::create_dir_all(chunks).map_err(|error| ResultsError::Io { path: chunks.to_path_buf(), error })?;
        Ok(ChunkWriter {
            dir: chunks.to_path_buf(),
            study,
            plan,
            study_hash: study_hash.to_string(),
            records: Vec::new(),
        })
    }

    /// Commits `rows` (consecutive runs) as one chunk.
    pub fn write(&self, rows: &[RunRow]) -> Result<ChunkRecord, SinkError> {
        let (Some(first), Some(last)) = (rows.first(), rows.last()) else {
            return Err("an empty chunk".into());
        };
        let runs = first.run..last.run + 1;
        let path = self.dir.join(chunk_name(&runs));
        let tmp = temp_path(&path);
        let mut df = runs_frame(self.study, self.plan, rows)?;
        write_parquet_file(&mut df, &tmp).map_err(|e| full_disk_hint(&self.dir, e.to_string()))?;
        let rec = ChunkRecord {
            study_hash: self.study_hash.clone(),
            first_run: runs.start,
            runs: rows.len() as u64,
            bytes: std::fs::metadata(&tmp)?.len(),
            content_hash: file_hash(&tmp)?,
            passed: rows.iter().filter(|r| r.pass).count() as u64,
            diverged: rows.iter().filter(|r| r.outcome.diverged).count() as u64,
        };
        if let Err(e) = std::fs::rename(&tmp, &path) {
            let _ = std::fs::remove_file(&tmp);
            return Err(e.into());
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

impl RowSink for ChunkWriter<'_> {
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
    let n: u64 = sources.iter().map(|s| s.1).sum();
    if n == 0 {
        return write_parquet_file(&mut empty()?, out);
    }
    let result = (|| {
        // Offsets of every source in the whole table.
        let mut starts = Vec::with_capacity(sources.len());
        let mut at = 0usize;
        for s in sources {
            starts.push(at);
            at += s.1 as usize;
        }
        let mut writer = None;
        for group in row_groups(n as usize) {
            let mut df: Option<DataFrame> = None;
            for (i, (_, len, path)) in sources.iter().enumerate() {
                let (s, e) = (starts[i], starts[i] + *len as usize);
                let (a, b) = (group.start.max(s), group.end.min(e));
                if a >= b {
                    continue;
                }
                let part = read_slice(path, a - s..b - s)?;
                if part.height() != b - a {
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
            df.rechunk_mut();
            if writer.is_none() {
                writer = Some(parquet_writer(File::create(out)?, &df).batched(df.schema())?);
            }
            writer.as_mut().expect("set above").write_batch(&df)?;
        }
        writer.expect("at least one row group").finish()?;
        File::open(out)?.sync_all()?;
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
