//! The summary table: the runs table's rows grouped by gain set (and
//! `group_by` cell), aggregated column by column, with why the failing
//! runs fail, and read back as failure counts.

use super::*;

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

#[cfg(test)]
mod tests {
    use super::*;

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
