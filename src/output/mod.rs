//! The Parquet tables: building, writing (atomically) and reading them
//! (the only module besides `report` that touches polars).
//!
//! `runs.parquet` has one row per run, ordered by `run`; its columns are
//! `run`, `seed`, `gain_set`, the study's scenario columns, the metrics,
//! `diverged` and `pass` (see [`runs_schema`]). `summary.parquet` aggregates
//! it per gain set (and per the study's `group_by`).

pub mod analyses;
pub mod chunks;
pub mod manifest;
pub mod results;
pub mod search;

use std::fs::File;
use std::path::Path;

use polars::prelude::*;

use crate::analysis::wilson;
use crate::metrics::METRIC_NAMES;
use crate::model::{PARAMS, ParamKind, Scenario};
use crate::sim::TraceRow;
use crate::study::{Dist, Plan, RunRow, Study};
pub use results::temp_path;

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

/// Column names and types of `runs.parquet` for `study` (a stable interface).
pub fn runs_schema(study: &Study) -> Vec<(String, DataType)> {
    let mut cols = vec![
        ("run".to_string(), DataType::UInt64),
        ("seed".into(), DataType::UInt64),
        ("gain_set".into(), DataType::String),
    ];
    for name in param_columns(study) {
        let kind = PARAMS.iter().find(|p| name.starts_with(p.name)).map(|p| p.kind);
        cols.push((name, if kind == Some(ParamKind::Count) { DataType::UInt32 } else { DataType::Float64 }));
    }
    for m in METRIC_NAMES {
        cols.push((m.to_string(), if m == "contact_losses" { DataType::UInt32 } else { DataType::Float64 }));
    }
    cols.push(("diverged".into(), DataType::Boolean));
    cols.push(("pass".into(), DataType::Boolean));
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
    metrics: Vec<Vec<Option<f64>>>,
    losses: Vec<Option<u32>>,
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
            metrics: (0..METRIC_NAMES.len() - 1).map(|_| Vec::with_capacity(capacity)).collect(),
            losses: Vec::with_capacity(capacity),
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
            let mut i = 0;
            for m in METRIC_NAMES {
                if m == "contact_losses" {
                    self.losses.push(r.outcome.metrics.contact_losses);
                } else {
                    self.metrics[i].push(r.outcome.metrics.get(m));
                    i += 1;
                }
            }
            self.diverged.push(r.outcome.diverged);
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

    /// The table of the rows appended.
    pub fn finish(self) -> PolarsResult<DataFrame> {
        let n = self.run.len();
        let study = self.study;
        let gains: Vec<&str> = self.gain.iter().map(|&g| study.gains[g as usize].name.as_str()).collect();
        let mut cols: Vec<Column> = vec![
            Column::new("run".into(), self.run),
            Column::new("seed".into(), self.seed),
            Column::new("gain_set".into(), gains),
        ];
        let n_cols = self.values.len();
        for ((name, dtype), v) in runs_schema(study).into_iter().skip(3).take(n_cols).zip(self.values) {
            if dtype == DataType::UInt32 {
                cols.push(Column::new(name.into(), v.iter().map(|x| *x as u32).collect::<Vec<u32>>()));
            } else {
                cols.push(Column::new(name.into(), v));
            }
        }
        let mut metrics = self.metrics.into_iter();
        let mut losses = self.losses;
        for m in METRIC_NAMES {
            if m == "contact_losses" {
                cols.push(Column::new(m.into(), std::mem::take(&mut losses)));
            } else {
                cols.push(Column::new(m.into(), metrics.next().expect("one per metric")));
            }
        }
        cols.push(Column::new("diverged".into(), self.diverged));
        cols.push(Column::new("pass".into(), self.pass));
        DataFrame::new(n, cols)
    }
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
/// the Arrow schema hint of `df`).
pub(crate) fn parquet_writer(file: File, df: &DataFrame) -> ParquetWriter<File> {
    ParquetWriter::new(file)
        .with_compression(ParquetCompression::Zstd(None))
        .with_statistics(StatisticsOptions::default())
        .with_key_value_metadata(Some(arrow_schema_hint(df)))
}

/// Writes `df` as Parquet to exactly `path` and syncs it (the caller gives a
/// temporary name and renames it into place; see [`results::commit`]).
pub fn write_parquet_file(df: &mut DataFrame, path: &Path) -> PolarsResult<()> {
    write_unnamed(df, path).map_err(|e| at_path(path, e))
}

fn write_unnamed(df: &mut DataFrame, path: &Path) -> PolarsResult<()> {
    let result = (|| {
        let file = File::create(path)?;
        parquet_writer(file, df).finish(df)?;
        File::open(path)?.sync_all()?;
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

/// Reads only the columns `names` of a Parquet table.
pub fn read_columns(path: &Path, names: &[&str]) -> PolarsResult<DataFrame> {
    let p = path.to_string_lossy().into_owned();
    LazyFrame::scan_parquet(PlRefPath::new(p.as_str()), ScanArgsParquet::default())?
        .select(names.iter().map(|n| col(*n)).collect::<Vec<_>>())
        .collect()
        .map_err(|e| at_path(path, e))
}

/// Aggregates `lf` (a scan of the runs table at `runs_path`) per `keys`:
/// runs, diverged, passed and the quantiles of every metric, in the order of
/// `keys`.
///
/// Exact quantiles need every value of a group at once, so the metrics are
/// aggregated one at a time, and the keys are grouped only once: the first
/// pass (keys, `diverged`, `pass`) also gives the rows of every group, as a
/// group number per row (4 bytes a run). Each metric is then read alone from
/// the file and grouped by that number, so a pass holds one metric column
/// and the group numbers (about 13 bytes a run, 26 MB at 2·10⁶ runs) and
/// never the key columns (strings) or the rest of the table. The groups hold
/// the same rows in the same (ascending) order as a group by on the keys,
/// so every aggregate is the same bit for bit.
fn aggregate(lf: LazyFrame, runs_path: &Path, keys: &[&str]) -> PolarsResult<DataFrame> {
    let order: Vec<PlSmallStr> = keys.iter().map(|k| (*k).into()).collect();
    let by = || keys.iter().map(|k| col(*k)).collect::<Vec<_>>();
    let mut df = lf
        .with_row_index("__row", None)
        .group_by(by())
        .agg([
            len().cast(DataType::UInt64).alias("runs"),
            col("diverged").cast(DataType::UInt64).sum().alias("diverged"),
            col("pass").cast(DataType::UInt64).sum().alias("passed"),
            col("__row"),
        ])
        .sort(order, SortMultipleOptions::default().with_maintain_order(true))
        .collect()?;
    let rows: u64 = df.column("runs")?.u64()?.into_no_null_iter().sum();
    let mut group = vec![0u32; rows as usize];
    let lists = df.column("__row")?.list()?;
    for g in 0..lists.len() {
        let members = lists.get_as_series(g).expect("every group has rows");
        for r in members.idx()?.into_no_null_iter() {
            group[r as usize] = g as u32;
        }
    }
    df = df.drop("__row")?;
    let group = Column::new("__group".into(), group);
    for m in METRIC_NAMES {
        let values = read_columns(runs_path, &[m])?;
        let part = DataFrame::new(group.len(), vec![group.clone(), values.columns()[0].clone()])?;
        drop(values);
        let c = || col(m).cast(DataType::Float64);
        let mut aggs = vec![c().mean().alias(format!("{m}_mean").as_str())];
        for (q, tag) in [(0.05, "p5"), (0.5, "p50"), (0.95, "p95")] {
            aggs.push(c().quantile(lit(q), QuantileMethod::Linear).alias(format!("{m}_{tag}").as_str()));
        }
        aggs.push(c().max().alias(format!("{m}_max").as_str()));
        let part = part
            .lazy()
            .group_by([col("__group")])
            .agg(aggs)
            .sort(["__group"], SortMultipleOptions::default())
            .collect()?;
        let cols: Vec<Column> = part.columns()[1..].to_vec();
        df.hstack_mut(&cols)?;
        release_free_memory();
    }
    Ok(df)
}

/// The summary of the runs table at `runs_path`: one row per gain set, then
/// (if the study names `group_by`) one row per gain set and group cell, each
/// with runs, diverged, passed, the pass rate with its Wilson interval, and
/// mean, p5, p50, p95 and max of every metric. Group columns are null on
/// the per-gain-set rows; continuous parameters are grouped in
/// `group_bins` equal bins (`<param>_bin_lo`, `<param>_bin_hi`).
pub fn summary_frame(runs_path: &Path, study: &Study) -> PolarsResult<DataFrame> {
    let path = runs_path.to_string_lossy().into_owned();
    let scan = LazyFrame::scan_parquet(PlRefPath::new(path.as_str()), ScanArgsParquet::default())?;
    // Gain sets in study order, not alphabetical.
    let mut index = lit(0u32);
    for (i, g) in study.gains.iter().enumerate().rev() {
        index = when(col("gain_set").eq(lit(g.name.as_str()))).then(lit(i as u32)).otherwise(index);
    }
    let mut lf = scan.with_column(index.alias("gain_index"));
    let mut keys = Vec::new();
    for name in &study.group_by {
        let (_, d) = study.vary.iter().find(|(n, _)| n == name).expect("validated group_by");
        if matches!(d, Dist::Values(_)) {
            keys.push(name.clone());
            continue;
        }
        let edges = crate::analysis::bins::dist_edges(d, study.group_bins).expect("values are grouped by value");
        let bins = edges.len() - 1;
        let (mut lo, mut hi) = (lit(edges[bins - 1]), lit(edges[bins]));
        for b in (0..bins - 1).rev() {
            let cond = col(name.as_str()).lt(lit(edges[b + 1]));
            lo = when(cond.clone()).then(lit(edges[b])).otherwise(lo);
            hi = when(cond).then(lit(edges[b + 1])).otherwise(hi);
        }
        let (lo_name, hi_name) = (format!("{name}_bin_lo"), format!("{name}_bin_hi"));
        lf = lf.with_columns([lo.alias(lo_name.as_str()), hi.alias(hi_name.as_str())]);
        keys.push(lo_name);
        keys.push(hi_name);
    }
    let mut df = aggregate(lf.clone(), runs_path, &["gain_index", "gain_set"])?;
    if !keys.is_empty() {
        let all: Vec<&str> = ["gain_index", "gain_set"].into_iter().chain(keys.iter().map(String::as_str)).collect();
        let grouped = aggregate(lf.clone(), runs_path, &all)?;
        let schema = lf.collect_schema()?;
        for (i, k) in keys.iter().enumerate() {
            let dtype = schema.get(k.as_str()).cloned().unwrap_or(DataType::Float64);
            df.insert_column(2 + i, Column::full_null(k.as_str().into(), df.height(), &dtype))?;
        }
        df.vstack_mut(&grouped)?;
    }
    let mut df = df.drop("gain_index")?;
    let runs = df.column("runs")?.u64()?.clone();
    let passed = df.column("passed")?.u64()?.clone();
    let (mut rate, mut lo, mut hi) = (Vec::new(), Vec::new(), Vec::new());
    for (n, k) in runs.iter().zip(passed.iter()) {
        let (n, k) = (n.unwrap_or(0), k.unwrap_or(0));
        let (l, h) = wilson(k, n, study.tolerance.confidence);
        rate.push(if n > 0 { k as f64 / n as f64 } else { f64::NAN });
        lo.push(l);
        hi.push(h);
    }
    let at = df.get_column_index("passed").expect("aggregated") + 1;
    df.insert_column(at, Column::new("pass_rate".into(), rate))?;
    df.insert_column(at + 1, Column::new("pass_rate_lo".into(), lo))?;
    df.insert_column(at + 2, Column::new("pass_rate_hi".into(), hi))?;
    df.rechunk_mut();
    Ok(df)
}

/// Writes a recorded time series to Parquet: `t`, `theta1`, `d2`, `theta3`,
/// their rates `*_dot`, references `*_ref`, `f_n`, `fhat_x`, `engaged`.
pub fn write_trace(rows: &[TraceRow], path: &Path) -> PolarsResult<()> {
    let f = |g: &dyn Fn(&TraceRow) -> f64| rows.iter().map(g).collect::<Vec<f64>>();
    let names = ["theta1", "d2", "theta3"];
    let mut cols = vec![Column::new("t".into(), f(&|r| r.t))];
    for (i, n) in names.iter().enumerate() {
        cols.push(Column::new((*n).into(), f(&|r| r.q[i])));
    }
    for (i, n) in names.iter().enumerate() {
        cols.push(Column::new(format!("{n}_dot").as_str().into(), f(&|r| r.qd[i])));
    }
    for (i, n) in names.iter().enumerate() {
        cols.push(Column::new(format!("{n}_ref").as_str().into(), f(&|r| r.q_ref[i])));
    }
    cols.push(Column::new("f_n".into(), f(&|r| r.f_n)));
    cols.push(Column::new("fhat_x".into(), f(&|r| r.fhat_x)));
    cols.push(Column::new("engaged".into(), rows.iter().map(|r| r.engaged).collect::<Vec<bool>>()));
    let mut df = DataFrame::new(rows.len(), cols)?;
    write_parquet(&mut df, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The aggregation as one pass over all columns (what `summary.parquet`
    /// was computed with before the metrics were aggregated one by one).
    fn aggregate_at_once(lf: LazyFrame, keys: &[&str]) -> PolarsResult<DataFrame> {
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

    #[test]
    fn metrics_aggregated_one_by_one_equal_one_pass_bit_for_bit() {
        let n = 5000usize;
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut cols = vec![
            Column::new("g".into(), (0..n).map(|i| ["b", "a", "c"][i % 3]).collect::<Vec<_>>()),
            Column::new("k".into(), (0..n).map(|_| (next() % 4) as u32).collect::<Vec<u32>>()),
            Column::new("diverged".into(), (0..n).map(|_| next() % 7 == 0).collect::<Vec<bool>>()),
            Column::new("pass".into(), (0..n).map(|_| next() % 2 == 0).collect::<Vec<bool>>()),
        ];
        for m in METRIC_NAMES {
            let v: Vec<Option<f64>> = (0..n)
                .map(|_| {
                    let r = next();
                    (r % 11 != 0).then(|| (r >> 11) as f64 / (1u64 << 53) as f64 * 1e3 - 17.0)
                })
                .collect();
            cols.push(Column::new(m.into(), v));
        }
        let mut df = DataFrame::new(n, cols).unwrap();
        // Through a Parquet file of several row groups, as summaries are read.
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("t.parquet");
        ParquetWriter::new(File::create(&path).unwrap()).with_row_group_size(Some(777)).finish(&mut df).unwrap();
        let p = path.to_string_lossy().into_owned();
        let lf = LazyFrame::scan_parquet(PlRefPath::new(p.as_str()), ScanArgsParquet::default()).unwrap();
        for keys in [&["g"][..], &["g", "k"][..]] {
            let a = aggregate(lf.clone(), &path, keys).unwrap();
            let b = aggregate_at_once(lf.clone(), keys).unwrap();
            assert_eq!(a.get_column_names(), b.get_column_names());
            assert!(a.equals_missing(&b), "{keys:?}");
            for (x, y) in a.columns().iter().zip(b.columns()) {
                if let (Ok(x), Ok(y)) = (x.f64(), y.f64()) {
                    let bits = |c: &Float64Chunked| c.iter().map(|v| v.map(f64::to_bits)).collect::<Vec<_>>();
                    assert_eq!(bits(x), bits(y), "{}", x.name());
                }
            }
        }
    }
}
