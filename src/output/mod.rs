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

/// How the rows of the runs table fall into the summary's rows: the group
/// of every row (4 bytes a run), and per group its gain set and its cell of
/// each `group_by` key.
struct Grouping {
    of_row: Vec<u32>,
    /// Per group: gain set index and, per key, the key's category.
    groups: Vec<(usize, Vec<u32>)>,
}

/// A `group_by` key of the summary: a `values` parameter is grouped by its
/// value, a continuous one in equal bins.
enum Key {
    /// The distinct values of the column (as in the table), ascending.
    Values { name: String, dtype: DataType, values: Vec<f64> },
    /// The bin edges (`group_bins + 1`).
    Bins { name: String, edges: Vec<f64> },
}

/// polars' grouping of float keys: `-0.0` is `0.0`, every NaN one NaN.
fn canonical(v: f64) -> u64 {
    if v.is_nan() { f64::NAN.to_bits() } else { (v + 0.0).to_bits() }
}

impl Grouping {
    /// One group per gain set: run `r` (row `r`) belongs to gain set
    /// `r % gains`.
    fn by_gain_set(rows: usize, gains: usize) -> Self {
        let of_row = (0..rows).map(|r| (r % gains) as u32).collect();
        let present = gains.min(rows);
        Grouping { of_row, groups: (0..present).map(|g| (g, Vec::new())).collect() }
    }

    /// One group per gain set and cell of `keys` that holds runs, in the
    /// order of (gain set, key categories): each key column is read alone.
    fn by_keys(path: &Path, rows: usize, gains: usize, keys: &mut [Key]) -> PolarsResult<Self> {
        // A mixed-radix code per row: gain set, then each key's category.
        let mut code: Vec<u64> = (0..rows).map(|r| (r % gains) as u64).collect();
        let mut radix = Vec::with_capacity(keys.len());
        for key in keys.iter_mut() {
            match key {
                Key::Values { name, values, .. } => {
                    // Each distinct value (the first row's, as polars keeps) and its category.
                    let mut seen: Vec<(u64, f64)> = Vec::new();
                    let mut index: std::collections::HashMap<u64, u32> = std::collections::HashMap::new();
                    let mut cat = Vec::with_capacity(rows);
                    let n = for_each_value(path, name, |_, v| {
                        let v = v.unwrap_or(f64::NAN);
                        let c = canonical(v);
                        let i = *index.entry(c).or_insert_with(|| {
                            seen.push((c, v));
                            (seen.len() - 1) as u32
                        });
                        cat.push(i);
                    })?;
                    check_rows(path, n, rows)?;
                    // Categories in ascending order of value.
                    let mut order: Vec<usize> = (0..seen.len()).collect();
                    order.sort_by(|&a, &b| crate::analysis::summary::total_order(&seen[a].1, &seen[b].1));
                    let mut rank = vec![0u64; seen.len()];
                    for (r, &i) in order.iter().enumerate() {
                        rank[i] = r as u64;
                    }
                    *values = order.iter().map(|&i| seen[i].1).collect();
                    for (c, k) in code.iter_mut().zip(&cat) {
                        *c = *c * seen.len() as u64 + rank[*k as usize];
                    }
                    radix.push(seen.len() as u64);
                }
                Key::Bins { name, edges } => {
                    let bins = (edges.len() - 1) as u64;
                    let n = for_each_value(path, name, |r, v| {
                        code[r] = code[r] * bins + crate::analysis::bins::bin_of(edges, v.unwrap_or(f64::NAN)) as u64;
                    })?;
                    check_rows(path, n, rows)?;
                    radix.push(bins);
                }
            }
        }
        let mut present: Vec<u64> = {
            let mut seen = std::collections::HashSet::new();
            code.iter().copied().filter(|c| seen.insert(*c)).collect()
        };
        present.sort_unstable();
        let number: std::collections::HashMap<u64, u32> =
            present.iter().enumerate().map(|(i, c)| (*c, i as u32)).collect();
        let of_row = code.iter().map(|c| number[c]).collect();
        drop(code);
        let groups = present
            .iter()
            .map(|&c| {
                let mut rest = c;
                let mut cats = vec![0u32; radix.len()];
                for (slot, r) in cats.iter_mut().zip(&radix).rev() {
                    *slot = (rest % r) as u32;
                    rest /= r;
                }
                (rest as usize, cats)
            })
            .collect();
        Ok(Grouping { of_row, groups })
    }

    /// Rows in each group.
    fn sizes(&self) -> Vec<usize> {
        let mut n = vec![0usize; self.groups.len()];
        for &g in &self.of_row {
            n[g as usize] += 1;
        }
        n
    }
}

fn check_rows(path: &Path, n: usize, rows: usize) -> PolarsResult<()> {
    if n == rows {
        return Ok(());
    }
    Err(PolarsError::ComputeError(
        format!("{}: columns of different lengths ({n} and {rows} rows)", path.display()).into(),
    ))
}

/// The aggregates of the runs table at `path` per group of `grouping`: runs,
/// diverged, passed and the mean, quantiles and max of every metric, as
/// columns in that order.
///
/// Exact quantiles need every value of a group at once, so the metrics are
/// aggregated one at a time: a pass reads one metric column alone, hands
/// each group its non-null values and drops the column before the
/// aggregates are computed, so it holds one column (8 bytes a run), the
/// groups' values (at most 8 bytes a run) and the group numbers (4 bytes a
/// run): 40 MB at 2·10⁶ runs, and never the table's other columns.
fn aggregate(path: &Path, grouping: &Grouping, requirements: &[String]) -> PolarsResult<Vec<Column>> {
    use crate::analysis::summary::{QUANTILES, metric_stats};
    use rayon::prelude::*;
    let rows = grouping.of_row.len();
    let sizes = grouping.sizes();
    let mut cols = vec![Column::new(columns::RUNS.into(), sizes.iter().map(|&s| s as u64).collect::<Vec<u64>>())];
    for (name, out) in [("diverged", "diverged"), ("pass", "passed")] {
        let mut count = vec![0u64; sizes.len()];
        let n = for_each_value(path, name, |r, v| {
            count[grouping.of_row[r] as usize] += u64::from(v == Some(1.0));
        })?;
        check_rows(path, n, rows)?;
        cols.push(Column::new(out.into(), count));
    }
    // Column `name`'s statistics per group from its non-null values, and
    // (`with_min`) its least value per group.
    let column_stats =
        |name: &str, with_min: bool| -> PolarsResult<(Vec<crate::analysis::summary::MetricStats>, Vec<Option<f64>>)> {
            let mut values: Vec<Vec<f64>> = sizes.iter().map(|&s| Vec::with_capacity(s)).collect();
            let n = for_each_value(path, name, |r, v| {
                if let Some(v) = v {
                    values[grouping.of_row[r] as usize].push(v);
                }
            })?;
            check_rows(path, n, rows)?;
            let min =
                if with_min { values.iter().map(|v| v.iter().copied().reduce(f64::min)).collect() } else { Vec::new() };
            let stats = values.par_iter_mut().zip(&sizes).map(|(v, &len)| metric_stats(v, len)).collect();
            Ok((stats, min))
        };
    for m in METRIC_NAMES {
        let (stats, _) = column_stats(m, false)?;
        cols.push(Column::new(format!("{m}_mean").as_str().into(), stats.iter().map(|s| s.mean).collect::<Vec<_>>()));
        for (i, (_, tag)) in QUANTILES.iter().enumerate() {
            let v: Vec<Option<f64>> = stats.iter().map(|s| s.quantiles[i]).collect();
            cols.push(Column::new(format!("{m}_{tag}").as_str().into(), v));
        }
        cols.push(Column::new(format!("{m}_max").as_str().into(), stats.iter().map(|s| s.max).collect::<Vec<_>>()));
        release_free_memory();
    }
    // Each requirement's robustness: its least value, p5 and p50 (the runs
    // that did not complete have none).
    for name in requirements {
        let (stats, min) = column_stats(name, true)?;
        cols.push(Column::new(format!("{name}_min").as_str().into(), min));
        for (i, (_, tag)) in QUANTILES.iter().enumerate().take(2) {
            let v: Vec<Option<f64>> = stats.iter().map(|s| s.quantiles[i]).collect();
            cols.push(Column::new(format!("{name}_{tag}").as_str().into(), v));
        }
        release_free_memory();
    }
    Ok(cols)
}

/// Why the failing runs of each group of `grouping` fail, by the one rule of
/// [`RunFacts::failure`]: `never_touched`, `never_engaged`, `lost_contact`, `broke_<metric>`
/// per bound (each failing run counted once, in the first that applies, so
/// with `diverged` they add up to the failing runs), then
/// `engaged_before_contact` (runs, passing or not, whose force loop latched
/// before they touched the wall). The facts are gathered one column at a
/// time: 32 bytes a run while they are.
fn failure_columns(path: &Path, grouping: &Grouping, tol: &Tolerance) -> PolarsResult<Vec<Column>> {
    let rows = grouping.of_row.len();
    let mut facts = vec![RunFacts::default(); rows];
    let read = |name: &str, f: &mut dyn FnMut(usize, Option<f64>)| -> PolarsResult<()> {
        let n = for_each_value(path, name, f)?;
        check_rows(path, n, rows)
    };
    read("diverged", &mut |r, v| facts[r].completed = v != Some(1.0))?;
    read(Metric::ContactLosses.name(), &mut |r, v| facts[r].lost_contact = v.is_some_and(|n| n > 0.0))?;
    let mut engage = vec![None; rows];
    read(Metric::EngageTime.name(), &mut |r, v| engage[r] = v)?;
    read(Metric::ContactTime.name(), &mut |r, v| facts[r].times(engage[r], v))?;
    drop(engage);
    for (&m, &bound) in &tol.bounds {
        read(m.name(), &mut |r, v| facts[r].bound(m, bound, v))?;
    }
    for (i, req) in tol.requirements.list().iter().enumerate() {
        read(&req.column(), &mut |r, v| facts[r].requirement(i, v))?;
    }
    let mut counts = vec![FailureCounts::default(); grouping.groups.len()];
    for (f, &g) in facts.iter().zip(&grouping.of_row) {
        counts[g as usize].add_facts(tol, f);
    }
    drop(facts);
    let column = |name: &str, of: &dyn Fn(&FailureCounts) -> u64| {
        Column::new(name.into(), counts.iter().map(of).collect::<Vec<u64>>())
    };
    let mut cols = vec![
        column("never_touched", &|c| c.never_touched),
        column("never_engaged", &|c| c.never_engaged),
        column("lost_contact", &|c| c.lost_contact),
    ];
    for &m in tol.bounds.keys() {
        cols.push(column(&format!("broke_{m}"), &|c| c.broke.get(&m).copied().unwrap_or(0)));
    }
    for req in tol.requirements.list() {
        let name = &req.name;
        cols.push(column(&format!("broke_{}", req.column()), &|c| c.broke_requirement.get(name).copied().unwrap_or(0)));
    }
    cols.push(column("engaged_before_contact", &|c| c.engaged_before_contact));
    Ok(cols)
}

/// Every row of the summary table `summary` read back as the failure
/// counts of its runs (the inverse of [`failure_columns`]; a summary
/// written before a category existed counts 0 in it). The first
/// `study.gains.len()` rows are the gain sets'.
pub fn summary_failure_counts(summary: &DataFrame, study: &Study) -> PolarsResult<Vec<FailureCounts>> {
    let h = summary.height();
    let counts = |name: &str, optional: bool| -> PolarsResult<Vec<u64>> {
        let c = match summary.column(name) {
            Ok(c) => c.cast(&DataType::UInt64)?,
            Err(_) if optional => return Ok(vec![0; h]),
            Err(e) => return Err(e),
        };
        Ok(c.u64()?.iter().map(|v| v.unwrap_or(0)).collect())
    };
    let (runs, passed, diverged) = (counts("runs", false)?, counts("passed", false)?, counts("diverged", false)?);
    let (touched, engaged) = (counts("never_touched", false)?, counts("never_engaged", true)?);
    let (lost, early) = (counts("lost_contact", false)?, counts("engaged_before_contact", true)?);
    let tol = &study.tolerance;
    let mut broke = Vec::new();
    for &m in tol.bounds.keys() {
        broke.push((m, counts(&format!("broke_{m}"), false)?));
    }
    let mut broke_req = Vec::new();
    for r in tol.requirements.list() {
        broke_req.push((r.name.clone(), counts(&format!("broke_{}", r.column()), false)?));
    }
    Ok((0..h)
        .map(|i| FailureCounts {
            runs: runs[i],
            failing: runs[i] - passed[i].min(runs[i]),
            diverged: diverged[i],
            never_touched: touched[i],
            never_engaged: engaged[i],
            lost_contact: lost[i],
            broke: broke.iter().filter(|(_, v)| v[i] > 0).map(|(m, v)| (*m, v[i])).collect(),
            broke_requirement: broke_req.iter().filter(|(_, v)| v[i] > 0).map(|(n, v)| (n.clone(), v[i])).collect(),
            engaged_before_contact: early[i],
        })
        .collect())
}

/// The key columns of the summary rows of `grouping` (`None`: the
/// per-gain-set rows, where every key is null).
fn key_columns(keys: &[Key], grouping: &Grouping, per_gain_set: bool) -> PolarsResult<Vec<Column>> {
    let h = grouping.groups.len();
    let mut cols = Vec::new();
    for (i, key) in keys.iter().enumerate() {
        match key {
            Key::Values { name, dtype, values } => {
                let c = if per_gain_set {
                    Column::full_null(name.as_str().into(), h, dtype)
                } else {
                    let v: Vec<f64> = grouping.groups.iter().map(|(_, cats)| values[cats[i] as usize]).collect();
                    Column::new(name.as_str().into(), v).cast(dtype)?
                };
                cols.push(c);
            }
            Key::Bins { name, edges } => {
                for (side, at) in [("lo", 0usize), ("hi", 1)] {
                    let col_name = format!("{name}_bin_{side}");
                    cols.push(if per_gain_set {
                        Column::full_null(col_name.as_str().into(), h, &DataType::Float64)
                    } else {
                        let v: Vec<f64> =
                            grouping.groups.iter().map(|(_, cats)| edges[cats[i] as usize + at]).collect();
                        Column::new(col_name.as_str().into(), v)
                    });
                }
            }
        }
    }
    Ok(cols)
}

/// The summary of the runs table at `runs_path` (the whole study's runs in
/// run order): one row per gain set, then (if the study names `group_by`)
/// one row per gain set and group cell, each with runs, diverged, passed,
/// the pass rate with its Wilson interval, why the failing runs fail (see
/// [`failure_columns`]), and mean, p5, p50, p95 and max of every metric. Group columns are null on the per-gain-set rows;
/// continuous parameters are grouped in `group_bins` equal bins
/// (`<param>_bin_lo`, `<param>_bin_hi`).
///
/// Run `r` is row `r`, so its gain set is `r % gains` and no string column
/// is read; the tables are the same bit for bit as polars' group-by on the
/// gain set and keys gave (see [`crate::analysis::summary`]).
pub fn summary_frame(runs_path: &Path, study: &Study) -> PolarsResult<DataFrame> {
    let rows = for_each_value(runs_path, "pass", |_, _| {})?;
    if rows as u64 != study.total_runs() {
        return Err(PolarsError::ComputeError(
            format!("{}: holds {rows} rows, not the study's {} runs", runs_path.display(), study.total_runs()).into(),
        ));
    }
    let gains = study.gains.len();
    let schema: std::collections::HashMap<String, DataType> = runs_schema(study).into_iter().collect();
    let mut keys: Vec<Key> = Vec::new();
    for name in &study.group_by {
        let (_, d) = study.vary.iter().find(|(n, _)| n == name).expect("validated group_by");
        keys.push(match crate::analysis::bins::dist_edges(d, study.group_bins) {
            None => Key::Values {
                name: name.clone(),
                dtype: schema.get(name).cloned().unwrap_or(DataType::Float64),
                values: Vec::new(),
            },
            Some(edges) => Key::Bins { name: name.clone(), edges },
        });
    }
    let frame = |grouping: &Grouping, keys: &[Key], per_gain_set: bool| -> PolarsResult<DataFrame> {
        let names: Vec<&str> = grouping.groups.iter().map(|(g, _)| study.gains[*g].name.as_str()).collect();
        let mut cols = vec![Column::new(columns::GAIN_SET.into(), names)];
        cols.extend(key_columns(keys, grouping, per_gain_set)?);
        let reqs: Vec<String> = study.tolerance.requirements.list().iter().map(|r| r.column()).collect();
        let mut agg = aggregate(runs_path, grouping, &reqs)?;
        // After runs, diverged and passed (the pass rate goes between).
        let metrics = agg.split_off(3);
        cols.extend(agg);
        cols.extend(failure_columns(runs_path, grouping, &study.tolerance)?);
        cols.extend(metrics);
        DataFrame::new(grouping.groups.len(), cols)
    };
    let mut df = frame(&Grouping::by_gain_set(rows, gains), &keys, true)?;
    release_free_memory();
    if !keys.is_empty() {
        let grouping = Grouping::by_keys(runs_path, rows, gains, &mut keys)?;
        let grouped = frame(&grouping, &keys, false)?;
        drop(grouping);
        df.vstack_mut(&grouped)?;
        release_free_memory();
    }
    let runs = df.column(columns::RUNS)?.u64()?.clone();
    let passed = df.column(columns::PASSED)?.u64()?.clone();
    let (mut rate, mut lo, mut hi) = (Vec::new(), Vec::new(), Vec::new());
    for (n, k) in runs.iter().zip(passed.iter()) {
        let (n, k) = (n.unwrap_or(0), k.unwrap_or(0));
        let (l, h) = wilson(k, n, study.tolerance.confidence);
        rate.push(if n > 0 { k as f64 / n as f64 } else { f64::NAN });
        lo.push(l);
        hi.push(h);
    }
    let at = df.get_column_index("passed").expect("aggregated") + 1;
    df.insert_column(at, Column::new(columns::PASS_RATE.into(), rate))?;
    df.insert_column(at + 1, Column::new(columns::PASS_RATE_LO.into(), lo))?;
    df.insert_column(at + 2, Column::new(columns::PASS_RATE_HI.into(), hi))?;
    df.rechunk_mut();
    Ok(df)
}

/// The file formats a trace is written in, named by the file's extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TraceFormat {
    /// `.parquet`.
    Parquet,
    /// `.csv`: a header line, then one line per sample, every number at
    /// full precision (it reads back to the same bits).
    Csv,
}

impl TraceFormat {
    /// The format `path`'s extension names (case-insensitive), if any.
    pub fn of(path: &Path) -> Option<TraceFormat> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "parquet" => Some(TraceFormat::Parquet),
            "csv" => Some(TraceFormat::Csv),
            _ => None,
        }
    }
}

/// The trace's columns, in order.
pub const TRACE_COLUMNS: [&str; 19] = [
    "t",
    "theta1",
    "d2",
    "theta3",
    "theta1_dot",
    "d2_dot",
    "theta3_dot",
    "theta1_ref",
    "d2_ref",
    "theta3_ref",
    "f_n",
    "fhat_x",
    "engaged",
    "fhat",
    "pen",
    "v",
    "u1",
    "u2",
    "u3",
];

/// One sample's values in [`TRACE_COLUMNS`] order (`engaged` as 1 or 0).
fn trace_values(r: &TraceRow) -> [f64; 19] {
    [
        r.t,
        r.q[0],
        r.q[1],
        r.q[2],
        r.qd[0],
        r.qd[1],
        r.qd[2],
        r.q_ref[0],
        r.q_ref[1],
        r.q_ref[2],
        r.f_n,
        r.fhat_x,
        f64::from(u8::from(r.engaged)),
        r.fhat,
        r.pen * 1e3,
        r.v * 1e3,
        r.u[0],
        r.u[1],
        r.u[2],
    ]
}

/// Writes a recorded time series in the format `path`'s extension names
/// ([`TraceFormat`]; the caller has checked it), via a temporary file and a
/// rename: `t`, `theta1`, `d2`, `theta3`, their rates `*_dot`, references
/// `*_ref`, `f_n`, `fhat_x` (the raw reading), `engaged`, then the
/// requirements' signals at the sample: `fhat` (N, the filtered reading
/// `−f̄_x`), `pen` (mm), `v` (mm/s), `u1 … u3`.
pub fn write_trace(rows: &[TraceRow], path: &Path) -> PolarsResult<()> {
    match TraceFormat::of(path) {
        Some(TraceFormat::Csv) => write_trace_csv(rows, path),
        _ => write_trace_parquet(rows, path),
    }
}

fn write_trace_csv(rows: &[TraceRow], path: &Path) -> PolarsResult<()> {
    use std::fmt::Write as _;
    let mut text = TRACE_COLUMNS.join(",");
    text.push('\n');
    for r in rows {
        for (i, x) in trace_values(r).iter().enumerate() {
            let sep = if i == 0 { "" } else { "," };
            let _ = if TRACE_COLUMNS[i] == "engaged" {
                write!(text, "{sep}{}", *x != 0.0)
            } else {
                write!(text, "{sep}{x:?}")
            };
        }
        text.push('\n');
    }
    results::write_atomic(path, text.as_bytes()).map_err(|e| PolarsError::ComputeError(e.to_string().into()))
}

fn write_trace_parquet(rows: &[TraceRow], path: &Path) -> PolarsResult<()> {
    let values: Vec<[f64; 19]> = rows.iter().map(trace_values).collect();
    let cols: Vec<Column> = TRACE_COLUMNS
        .iter()
        .enumerate()
        .map(|(i, name)| {
            if *name == "engaged" {
                Column::new((*name).into(), rows.iter().map(|r| r.engaged).collect::<Vec<bool>>())
            } else {
                Column::new((*name).into(), values.iter().map(|v| v[i]).collect::<Vec<f64>>())
            }
        })
        .collect();
    let mut df = DataFrame::new(rows.len(), cols)?;
    write_parquet(&mut df, path)
}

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

    /// The aggregation as polars' one pass over all columns (what
    /// `summary.parquet` was computed with before the summary was
    /// aggregated in Rust).
    fn aggregate_by_polars(lf: LazyFrame, keys: &[&str]) -> PolarsResult<DataFrame> {
        let mut aggs = vec![
            len().cast(DataType::UInt64).alias("runs"),
            col("diverged").cast(DataType::UInt64).sum().alias("diverged"),
            col("pass").cast(DataType::UInt64).sum().alias("passed"),
        ];
        for m in METRIC_NAMES {
            let c = || col(m).cast(DataType::Float64);
            aggs.push(c().mean().alias(format!("{m}_mean").as_str()));
            for (q, tag) in [(0.05, "p5"), (0.5, "p50"), (0.95, "p95")] {
                aggs.push(c().quantile(lit(q), QuantileMethod::Linear).alias(format!("{m}_{tag}").as_str()));
            }
            aggs.push(c().max().alias(format!("{m}_max").as_str()));
        }
        let order: Vec<PlSmallStr> = keys.iter().map(|k| (*k).into()).collect();
        lf.group_by(keys.iter().map(|k| col(*k)).collect::<Vec<_>>())
            .agg(aggs)
            .sort(order, SortMultipleOptions::default().with_maintain_order(true))
            .collect()
    }

    fn bits(c: &Column) -> Vec<Option<u64>> {
        let c = c.cast(&DataType::Float64).unwrap();
        c.f64().unwrap().iter().map(|v| v.map(f64::to_bits)).collect()
    }

    #[test]
    fn summary_aggregates_equal_polars_group_by_bit_for_bit() {
        let n = 5000usize;
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let gains = 3usize;
        let edges = vec![0.0, 2.5, 5.0, 7.5, 10.0];
        let mut cols = vec![
            Column::new("g".into(), (0..n).map(|i| (i % gains) as u32).collect::<Vec<u32>>()),
            Column::new("k".into(), (0..n).map(|_| [3u32, 0, 7, 1][(next() % 4) as usize]).collect::<Vec<u32>>()),
            Column::new("x".into(), (0..n).map(|_| (next() % 1200) as f64 / 100.0 - 1.0).collect::<Vec<f64>>()),
            Column::new("diverged".into(), (0..n).map(|_| next() % 7 == 0).collect::<Vec<bool>>()),
            Column::new("pass".into(), (0..n).map(|_| next() % 2 == 0).collect::<Vec<bool>>()),
        ];
        for (mi, m) in METRIC_NAMES.iter().enumerate() {
            let v: Vec<Option<f64>> = (0..n)
                .map(|i| {
                    let r = next();
                    // One metric without nulls, one null in one cell, ties, repeats.
                    let null = mi != 0 && (r % 11 == 0 || (mi == 1 && i % gains == 2));
                    (!null).then(|| {
                        if mi == 2 { (r % 5) as f64 } else { (r >> 11) as f64 / (1u64 << 53) as f64 * 1e3 - 17.0 }
                    })
                })
                .collect();
            if Metric::ALL[mi].is_count() {
                let v: Vec<Option<u32>> = v.iter().map(|v| v.map(|f| f.abs() as u32)).collect();
                cols.push(Column::new((*m).into(), v));
            } else {
                cols.push(Column::new((*m).into(), v));
            }
        }
        let mut df = DataFrame::new(n, cols).unwrap();
        // Through a Parquet file of several row groups, as summaries are read.
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("t.parquet");
        ParquetWriter::new(File::create(&path).unwrap()).with_row_group_size(Some(777)).finish(&mut df).unwrap();
        let p = path.to_string_lossy().into_owned();
        let lf = LazyFrame::scan_parquet(PlRefPath::new(p.as_str()), ScanArgsParquet::default()).unwrap();
        // The summary's bin rule, as the polars expression it replaces.
        let (mut lo, mut hi) = (lit(edges[3]), lit(edges[4]));
        for b in (0..3).rev() {
            let cond = col("x").lt(lit(edges[b + 1]));
            lo = when(cond.clone()).then(lit(edges[b])).otherwise(lo);
            hi = when(cond).then(lit(edges[b + 1])).otherwise(hi);
        }
        let lf = lf.with_columns([lo.alias("x_bin_lo"), hi.alias("x_bin_hi")]);

        let check = |grouping: &Grouping, keys: &[Key], by: &[&str]| {
            let want = aggregate_by_polars(lf.clone(), by).unwrap();
            let mut got = key_columns(keys, grouping, false).unwrap();
            got.extend(aggregate(&path, grouping, &[]).unwrap());
            assert_eq!(grouping.groups.iter().map(|(g, _)| *g as u32).collect::<Vec<_>>(), {
                let g = want.column("g").unwrap().u32().unwrap();
                g.into_no_null_iter().collect::<Vec<_>>()
            });
            assert_eq!(got.len(), want.width() - 1, "{by:?}");
            for (a, b) in got.iter().zip(&want.columns()[1..]) {
                assert_eq!(a.name(), b.name());
                assert_eq!(a.dtype(), b.dtype(), "{}", a.name());
                assert_eq!(bits(a), bits(b), "{by:?}: {}", a.name());
            }
        };
        check(&Grouping::by_gain_set(n, gains), &[], &["g"]);
        let mut keys = vec![
            Key::Values { name: "k".into(), dtype: DataType::UInt32, values: Vec::new() },
            Key::Bins { name: "x".into(), edges: edges.clone() },
        ];
        let grouping = Grouping::by_keys(&path, n, gains, &mut keys).unwrap();
        check(&grouping, &keys, &["g", "k", "x_bin_lo", "x_bin_hi"]);
    }
}
