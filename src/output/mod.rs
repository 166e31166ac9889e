//! The Parquet tables: building, writing (atomically) and reading them
//! (polars is used here, in `analysis` and in `report`; `commands` reads a
//! few columns back for its summaries).
//!
//! `runs.parquet` has one row per run, ordered by `run`; its columns are
//! `run`, `seed`, `gain_set`, the study's scenario columns, the metrics,
//! `diverged` and `pass` (see [`runs_schema`]). `summary.parquet` aggregates
//! it per gain set (and per the study's `group_by`).

pub mod analyses;
pub mod chunks;
pub mod columns;
pub mod estimate;
pub mod junit;
pub mod kind;
pub mod manifest;
pub mod results;
pub mod rows;
pub mod sealed;
pub mod search;

use std::fs::File;
use std::path::Path;

use polars::prelude::*;

use crate::analysis::wilson;
use crate::metrics::{METRIC_NAMES, Metric};
use crate::model::{PARAMS, ParamKind, Scenario};
use crate::sim::TraceRow;
use crate::study::tolerance::{FailureCounts, RunFacts, Tolerance};
use crate::study::{Plan, RunRow, Study};
pub use results::temp_path;

/// `word` as a POSIX shell needs it to arrive as one argument: as it is when
/// it holds only characters no shell treats specially, else in single
/// quotes (a `'` inside becomes `'\''`; a space or newline stays literal).
pub fn shell_quote(word: &str) -> String {
    let plain = !word.is_empty() && word.chars().all(|c| c.is_ascii_alphanumeric() || "_@%+=:,./-".contains(c));
    if plain { word.to_string() } else { format!("'{}'", word.replace('\'', "'\\''")) }
}

/// A command line of `words`, each quoted for a POSIX shell.
pub fn shell_line<S: AsRef<str>>(words: &[S]) -> String {
    words.iter().map(|w| shell_quote(w.as_ref())).collect::<Vec<_>>().join(" ")
}

/// Hands memory freed by a finished phase back to the system (glibc keeps
/// freed memory of its arenas cached, so the resident size of a long study
/// would otherwise be the sum of its phases' peaks, not the largest).
pub fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns unused pages of the allocator's own
    // arenas to the system; it is safe to call at any time from any thread.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Has every allocation of 1 MiB or more mapped on its own, so that freeing
/// it hands it straight back to the system. glibc otherwise raises that
/// threshold each time such a block is freed (up to 32 MiB), after which the
/// columns of a phase come from the shared heap and what one phase frees
/// there stays resident, fragmented, into the next. Call it before the
/// phases after the simulation (assembling, summarising, regions).
pub fn map_large_allocations() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes the allocator's thresholds; it is safe to
    // call at any time.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
    }
}

/// Column names and types of `runs.parquet` for `study` (a stable interface).
pub fn runs_schema(study: &Study) -> Vec<(String, DataType)> {
    let mut cols = vec![
        (columns::RUN.to_string(), DataType::UInt64),
        (columns::SEED.into(), DataType::UInt64),
        (columns::GAIN_SET.into(), DataType::String),
    ];
    for name in param_columns(study) {
        let kind = PARAMS.iter().find(|p| name.starts_with(p.name)).map(|p| p.kind);
        cols.push((name, if kind == Some(ParamKind::Count) { DataType::UInt32 } else { DataType::Float64 }));
    }
    for &m in Metric::ALL {
        cols.push((m.name().to_string(), if m.is_count() { DataType::UInt32 } else { DataType::Float64 }));
    }
    for r in study.tolerance.requirements.list() {
        cols.push((r.column(), DataType::Float64));
    }
    cols.push((columns::DIVERGED.into(), DataType::Boolean));
    cols.push((columns::PASS.into(), DataType::Boolean));
    cols
}

/// Scenario column names (per-joint parameters such as `joint_damping` split
/// into `<name>_1..3`).
pub fn param_columns(study: &Study) -> Vec<String> {
    study
        .columns()
        .into_iter()
        .flat_map(|p| {
            if Scenario::default().joints(p).is_some() {
                (1..=3).map(|j| format!("{p}_{j}")).collect()
            } else {
                vec![p.to_string()]
            }
        })
        .collect()
}

/// The runs table of `rows` (rows in run order).
pub fn runs_frame(study: &Study, plan: &Plan, rows: &[RunRow]) -> PolarsResult<DataFrame> {
    let mut b = RunsBuilder::new(study, plan, rows.len());
    b.extend(rows);
    b.finish()
}

/// Builds the runs table from rows handed over a few at a time (in run
/// order), so a caller never holds more than the table's own columns: the
/// frame is the one [`runs_frame`] gives for all the rows at once.
pub struct RunsBuilder<'a> {
    study: &'a Study,
    plan: &'a Plan,
    run: Vec<u64>,
    seed: Vec<u64>,
    gain: Vec<u32>,
    values: Vec<Vec<f64>>,
    /// Per metric its values (0 where null) and whether each is set.
    metrics: Vec<(Vec<f64>, Vec<bool>)>,
    /// Per requirement its robustness (0 where null) and whether each is set.
    requirements: Vec<(Vec<f64>, Vec<bool>)>,
    diverged: Vec<bool>,
    pass: Vec<bool>,
    last: Option<(u64, Scenario)>,
}

impl<'a> RunsBuilder<'a> {
    /// An empty table of `study`, with room for `capacity` rows.
    pub fn new(study: &'a Study, plan: &'a Plan, capacity: usize) -> Self {
        let n_cols = param_columns(study).len();
        RunsBuilder {
            study,
            plan,
            run: Vec::with_capacity(capacity),
            seed: Vec::with_capacity(capacity),
            gain: Vec::with_capacity(capacity),
            values: (0..n_cols).map(|_| Vec::with_capacity(capacity)).collect(),
            metrics: Metric::ALL.iter().map(|_| (Vec::with_capacity(capacity), Vec::with_capacity(capacity))).collect(),
            requirements: study
                .tolerance
                .requirements
                .list()
                .iter()
                .map(|_| (Vec::with_capacity(capacity), Vec::with_capacity(capacity)))
                .collect(),
            diverged: Vec::with_capacity(capacity),
            pass: Vec::with_capacity(capacity),
            last: None,
        }
    }

    /// Appends `rows` (following the rows appended so far).
    pub fn extend(&mut self, rows: &[RunRow]) {
        let g = self.study.gains.len() as u64;
        let names = self.study.columns();
        for r in rows {
            self.run.push(r.run);
            self.seed.push(r.seed);
            self.gain.push(r.gain as u32);
            // Scenario values, recomputed per point from the plan.
            let point = r.run / g;
            if self.last.as_ref().is_none_or(|(p, _)| *p != point) {
                self.last = Some((point, self.plan.scenario(point)));
            }
            let s = &self.last.as_ref().expect("set above").1;
            let mut i = 0;
            for name in &names {
                if let Some(per_joint) = s.joints(name) {
                    for b in per_joint {
                        self.values[i].push(b);
                        i += 1;
                    }
                } else {
                    self.values[i].push(s.get(name).expect("known parameter"));
                    i += 1;
                }
            }
            for (&m, (values, set)) in Metric::ALL.iter().zip(&mut self.metrics) {
                let v = r.outcome.metrics.get(m);
                values.push(v.unwrap_or(0.0));
                set.push(v.is_some());
            }
            for (i, (values, set)) in self.requirements.iter_mut().enumerate() {
                let v = r.outcome.requirements.get(i).copied().filter(|_| !r.outcome.diverged());
                values.push(v.unwrap_or(0.0));
                set.push(v.is_some());
            }
            self.diverged.push(r.outcome.diverged());
            self.pass.push(r.pass);
        }
    }

    /// Rows appended so far.
    pub fn len(&self) -> usize {
        self.run.len()
    }

    /// Whether no row was appended.
    pub fn is_empty(&self) -> bool {
        self.run.is_empty()
    }

    /// The table of the rows appended. Its columns take over the builder's
    /// buffers (no copy of the values), so a row group costs its columns
    /// once: about 9 bytes a row per metric.
    pub fn finish(self) -> PolarsResult<DataFrame> {
        let n = self.run.len();
        let study = self.study;
        let names = self.gain.iter().map(|&g| study.gains[g as usize].name.as_str());
        let gains = StringChunked::from_iter_values(columns::GAIN_SET.into(), names);
        drop(self.gain);
        let mut cols: Vec<Column> = vec![
            Column::new(columns::RUN.into(), self.run),
            Column::new(columns::SEED.into(), self.seed),
            gains.into_column(),
        ];
        let n_cols = self.values.len();
        for ((name, dtype), v) in runs_schema(study).into_iter().skip(3).take(n_cols).zip(self.values) {
            if dtype == DataType::UInt32 {
                cols.push(Column::new(name.into(), v.iter().map(|x| *x as u32).collect::<Vec<u32>>()));
            } else {
                cols.push(Column::new(name.into(), v));
            }
        }
        for (&m, (v, set)) in Metric::ALL.iter().zip(self.metrics) {
            if m.is_count() {
                // Counts are u32, so the conversion back is exact.
                let v = v.into_iter().map(|x| x as u32).collect();
                cols.push(nullable::<UInt32Type>(m.name(), v, set));
            } else {
                cols.push(nullable::<Float64Type>(m.name(), v, set));
            }
        }
        for (r, (v, set)) in study.tolerance.requirements.list().iter().zip(self.requirements) {
            cols.push(nullable::<Float64Type>(&r.column(), v, set));
        }
        cols.push(Column::new(columns::DIVERGED.into(), self.diverged));
        cols.push(Column::new(columns::PASS.into(), self.pass));
        DataFrame::new(n, cols)
    }
}

/// The column of metric `m` holding `values` (a count as `u32`, converted
/// exactly).
pub(crate) fn metric_column(m: Metric, values: impl Iterator<Item = Option<f64>>) -> Column {
    if m.is_count() {
        Column::new(m.name().into(), values.map(|v| v.map(|x| x as u32)).collect::<Vec<Option<u32>>>())
    } else {
        Column::new(m.name().into(), values.collect::<Vec<Option<f64>>>())
    }
}

/// A column of `values` that is null where `set` is false, taking over the
/// buffer of `values` (the flags become a bitmap, 1 bit a value).
fn nullable<T: PolarsNumericType>(name: &str, values: Vec<T::Native>, set: Vec<bool>) -> Column {
    let valid = if set.iter().all(|s| *s) {
        None
    } else {
        let mask = BooleanChunked::from_slice("".into(), &set);
        drop(set);
        mask.downcast_iter().next().map(|a| a.values().clone())
    };
    ChunkedArray::<T>::from_vec_validity(name.into(), values, valid).into_column()
}

/// The Arrow schema stored in the file's metadata, at the oldest Arrow
/// compatibility level: strings as `large_string` rather than the
/// `string_view` polars writes by default, which some pyarrow kernels (sort,
/// group by) reject. The Parquet data itself is the same either way.
fn arrow_schema_hint(df: &DataFrame) -> KeyValueMetadata {
    let kv = polars_parquet::write::schema_to_metadata_key(&df.schema().to_arrow(CompatLevel::oldest()));
    KeyValueMetadata::from_static(vec![(kv.key, kv.value.unwrap_or_default())])
}

/// The one Parquet writer configuration of every table (Zstd, statistics,
/// the Arrow schema hint of `df`), writing to `out`: a buffered file (the
/// writer emits its page headers a few bytes at a time, which unbuffered
/// were thousands of `write` calls per table), flushed and synced by the
/// caller.
pub(crate) fn parquet_writer<W: std::io::Write>(out: W, df: &DataFrame) -> ParquetWriter<W> {
    ParquetWriter::new(out)
        .with_compression(ParquetCompression::Zstd(None))
        .with_statistics(StatisticsOptions::default())
        .with_key_value_metadata(Some(arrow_schema_hint(df)))
}

/// Writes `df` as Parquet to exactly `path` and syncs it (the caller gives a
/// temporary name and renames it into place; see [`results::Transaction`]).
pub fn write_parquet_file(df: &mut DataFrame, path: &Path) -> PolarsResult<()> {
    write_unnamed(df, path).map_err(|e| at_path(path, e))
}

fn write_unnamed(df: &mut DataFrame, path: &Path) -> PolarsResult<()> {
    let result = (|| {
        let mut out = std::io::BufWriter::new(File::create(path)?);
        parquet_writer(&mut out, df).finish(df)?;
        out.into_inner().map_err(std::io::IntoInnerError::into_error)?.sync_all()?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(path);
    }
    result
}

/// Writes `df` to `path` via a temporary file and a rename, so `path` is
/// either the previous complete table or the new complete one.
pub fn write_parquet(df: &mut DataFrame, path: &Path) -> PolarsResult<()> {
    let tmp = temp_path(path);
    write_unnamed(df, &tmp).map_err(|e| at_path(path, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        at_path(path, e.into())
    })
}

/// `e` with the file it concerns named first.
fn at_path(path: &Path, e: PolarsError) -> PolarsError {
    PolarsError::ComputeError(format!("{}: {e}", path.display()).into())
}

/// Reads a whole Parquet table.
pub fn read_parquet(path: &Path) -> PolarsResult<DataFrame> {
    let file = File::open(path).map_err(|e| at_path(path, e.into()))?;
    ParquetReader::new(file).finish().map_err(|e| at_path(path, e))
}

/// Reads only the columns `names` of a Parquet table, in that order.
///
/// Polars' eager reader, not a lazy scan: the summary reads a table one
/// column at a time (dozens of reads), and each lazy scan starts the
/// streaming engine (about 3 ms), which was most of a small study's time
/// after its runs.
pub fn read_columns(path: &Path, names: &[&str]) -> PolarsResult<DataFrame> {
    let file = File::open(path).map_err(|e| at_path(path, e.into()))?;
    ParquetReader::new(file)
        .with_columns(Some(names.iter().map(|n| n.to_string()).collect()))
        .finish()
        .and_then(|df| df.select(names.iter().copied()))
        .map_err(|e| at_path(path, e))
}

/// The values of column `name` of the Parquet table at `path` as `f64`
/// (booleans as 0/1), handed to `f` in row order with the row index: only
/// that column is read, and it is dropped before returning.
pub(crate) fn for_each_value(path: &Path, name: &str, mut f: impl FnMut(usize, Option<f64>)) -> PolarsResult<usize> {
    let df = read_columns(path, &[name])?;
    let s = df.columns()[0].as_materialized_series();
    if let Ok(b) = s.bool() {
        for (r, v) in b.iter().enumerate() {
            f(r, v.map(f64::from));
        }
        return Ok(b.len());
    }
    let s = s.cast(&DataType::Float64)?;
    drop(df);
    let ca = s.f64()?;
    for (r, v) in ca.iter().enumerate() {
        f(r, v);
    }
    Ok(ca.len())
}

/// The runs of the table at `path` that passed and that diverged, counted
/// from its rows (never taken from a record that only claims them).
pub fn table_counts(path: &Path) -> PolarsResult<(u64, u64)> {
    let mut counts = [0u64; 2];
    for (i, name) in ["pass", "diverged"].into_iter().enumerate() {
        for_each_value(path, name, |_, v| counts[i] += u64::from(v == Some(1.0)))?;
    }
    Ok((counts[0], counts[1]))
}

mod summary;
mod trace;

pub use summary::{summary_failure_counts, summary_frame};
pub use trace::{TRACE_COLUMNS, TraceFormat, write_trace};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_quoting_keeps_each_word_one_argument() {
        assert_eq!(shell_quote("results/ci-gate_1.x"), "results/ci-gate_1.x");
        assert_eq!(shell_quote("my results"), "'my results'");
        assert_eq!(shell_quote("a\nb"), "'a\nb'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
        assert_eq!(shell_quote("$HOME;rm -rf *"), "'$HOME;rm -rf *'");
        assert_eq!(shell_line(&["forcesweep", "rerun", "my dir", "--run", "25"]), "forcesweep rerun 'my dir' --run 25");
    }
}
