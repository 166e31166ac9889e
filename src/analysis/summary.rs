//! The summary's aggregates of one metric over one group of runs: mean, the
//! 5 %, 50 % and 95 % quantiles (linear interpolation) and the maximum,
//! computed in plain Rust the way polars' group-by computes them, so that
//! `summary.parquet` is the same bit for bit as when polars aggregated it:
//!
//! - **mean**: a Kahan sum of the non-null values in row order divided by
//!   their count; a group of one row is its value;
//! - **quantile** `q` of the `n` non-null values among `len` rows (`len − n`
//!   nulls, which polars sorts first): the position `x = (n − 1) q + nulls`
//!   of the sorted rows, its floor `i`; the value at `i`, or, when `x` is not
//!   whole, `(x − i)(upper − lower) + lower` with the next value (unless the
//!   two are equal);
//! - **max**: `f64::max` folded over the non-null values in row order
//!   (NaN ignored unless every value is NaN).
//!
//! polars sorts with NaN above every number and `-0.0` equal to `0.0`; the
//! order statistics here are found by selection under the same order, so
//! they are the same values. (Where one group holds both `-0.0` and `0.0`
//! at a chosen position, the sign of that zero may differ, as it may between
//! two polars versions; no metric produces `-0.0`.)
//!
//! A group's values are held only while it is aggregated: the summary reads
//! one metric column at a time and hands each group its non-null values.

use std::cmp::Ordering;

/// The quantiles of the summary, with their column tags.
pub const QUANTILES: [(f64, &str); 3] = [(0.05, "p5"), (0.5, "p50"), (0.95, "p95")];

/// The aggregates of one metric over one group; `None` where the group has
/// no value (every row null).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MetricStats {
    /// Mean of the values.
    pub mean: Option<f64>,
    /// The [`QUANTILES`] of the values, in that order.
    pub quantiles: [Option<f64>; 3],
    /// Largest value.
    pub max: Option<f64>,
}

/// The total order of polars (`TotalOrd`): NaN equal to NaN and above
/// every number, `-0.0 == 0.0`.
pub fn total_order(a: &f64, b: &f64) -> Ordering {
    match (a.is_nan(), b.is_nan()) {
        (true, true) => Ordering::Equal,
        (true, false) => Ordering::Greater,
        (false, true) => Ordering::Less,
        (false, false) => a.partial_cmp(b).expect("neither is NaN"),
    }
}

/// polars' `KahanSum` of `values` in order, from zero.
fn kahan_sum(values: &[f64]) -> f64 {
    let (mut sum, mut err) = (0.0f64, 0.0f64);
    for &v in values {
        let y = v - err;
        let new_sum = sum + y;
        let new_err = (new_sum - sum) - y;
        sum = new_sum;
        if new_err.is_finite() {
            err = new_err;
        }
    }
    sum
}

/// Where quantile `q` falls among `len` sorted rows of which `nulls` are
/// null (and sorted first): the row index, the fractional position and the
/// index above it (polars' `quantile_idx` for linear interpolation).
fn quantile_position(q: f64, len: usize, nulls: usize) -> (usize, f64, usize) {
    let non_null = (len - nulls) as f64;
    let x = (non_null - 1.0) * q + nulls as f64;
    let base = (x as usize).clamp(0, len - 1);
    (base, x, x.ceil() as usize)
}

/// The aggregates of a group of `len` rows whose non-null values are
/// `values` (in row order; reordered on return).
pub fn metric_stats(values: &mut [f64], len: usize) -> MetricStats {
    let n = values.len();
    debug_assert!(n <= len);
    if n == 0 {
        return MetricStats::default();
    }
    if len == 1 {
        let v = Some(values[0]);
        return MetricStats { mean: v, quantiles: [v; 3], max: v };
    }
    let mean = Some(kahan_sum(values) / n as f64);
    let max = values.iter().copied().reduce(f64::max);
    let nulls = len - n;
    let positions = QUANTILES.map(|(q, _)| quantile_position(q, len, nulls));
    // The order statistics needed (sorted row index → index among the
    // values), found by selection in ascending order.
    let mut wanted: Vec<usize> = Vec::with_capacity(6);
    for &(i, _, top) in &positions {
        wanted.push(i - nulls);
        if top != i {
            wanted.push(i + 1 - nulls);
        }
    }
    wanted.sort_unstable();
    wanted.dedup();
    let mut from = 0;
    for &k in &wanted {
        if k >= from {
            values[from..].select_nth_unstable_by(k - from, total_order);
            from = k + 1;
        }
    }
    let quantiles = positions.map(|(i, x, top)| {
        let lower = values[i - nulls];
        if top == i {
            return Some(lower);
        }
        let upper = values[i + 1 - nulls];
        Some(if lower == upper { lower } else { (x - i as f64) * (upper - lower) + lower })
    });
    MetricStats { mean, quantiles, max }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_between_sorted_values_after_the_nulls() {
        let mut v = vec![4.0, 1.0, 3.0, 2.0, 5.0];
        let s = metric_stats(&mut v, 5);
        assert_eq!(s.mean, Some(3.0));
        assert_eq!(s.max, Some(5.0));
        assert_eq!(s.quantiles, [Some(1.2), Some(3.0), Some(4.8)]);
        // Nulls move the position by their count, not the values.
        let mut v = vec![10.0, 20.0];
        let s = metric_stats(&mut v, 4);
        assert_eq!(s.mean, Some(15.0));
        assert_eq!(s.quantiles[1], Some(15.0));
        assert_eq!(metric_stats(&mut [], 3), MetricStats::default());
        let mut one = vec![7.5];
        assert_eq!(metric_stats(&mut one, 1).quantiles, [Some(7.5); 3]);
        // NaN sorts above every number and is skipped by max.
        let mut v = vec![f64::NAN, 1.0, 2.0];
        let s = metric_stats(&mut v, 3);
        assert_eq!(s.max, Some(2.0));
        assert_eq!(s.quantiles[0], Some(1.1));
        assert!(s.quantiles[2].unwrap().is_nan());
    }
}
