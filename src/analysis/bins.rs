//! One binning for the summary's `group_by` cells and the report's heat map:
//! equal-width edges (log-spaced for a log-uniform parameter), and the rule
//! that puts a value in bin `b` when `edges[b] <= v < edges[b + 1]`, the last
//! bin closed and values outside clamped to the end bins.

use crate::study::Dist;

/// `bins + 1` edges from `lo` to `hi`, equal in `ln` when `log`.
pub fn equal_edges(lo: f64, hi: f64, bins: u32, log: bool) -> Vec<f64> {
    (0..=bins)
        .map(|i| {
            let f = i as f64 / bins as f64;
            if log { (lo.ln() + f * (hi.ln() - lo.ln())).exp() } else { lo + f * (hi - lo) }
        })
        .collect()
}

/// Edges over a continuous distribution's range (a normal without bounds
/// over mean ± 2 std); `None` for a `values` list, grouped by value.
pub fn dist_edges(d: &Dist, bins: u32) -> Option<Vec<f64>> {
    let (lo, hi, log) = match d {
        Dist::Uniform([a, b]) => (*a, *b, false),
        Dist::LogUniform([a, b]) => (*a, *b, true),
        Dist::Normal { mean, std, min, max } => {
            (min.unwrap_or(mean - 2.0 * std), max.unwrap_or(mean + 2.0 * std), false)
        }
        Dist::Values(_) => return None,
    };
    Some(equal_edges(lo, hi, bins, log))
}

/// Edges over the range of `values`; one bin of width `|v|` (at least 1)
/// around a constant.
pub fn data_edges(values: impl IntoIterator<Item = f64>, bins: u32) -> Vec<f64> {
    let (lo, hi) = values.into_iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if hi <= lo {
        return vec![lo - 0.5 * lo.abs().max(1.0), lo + 0.5 * lo.abs().max(1.0)];
    }
    equal_edges(lo, hi, bins, false)
}

/// The bin of `v` among `edges` (at least two).
pub fn bin_of(edges: &[f64], v: f64) -> usize {
    edges.partition_point(|x| *x <= v).saturating_sub(1).min(edges.len() - 2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edges_and_bins_follow_one_rule() {
        let e = equal_edges(0.0, 10.0, 4, false);
        assert_eq!(e, vec![0.0, 2.5, 5.0, 7.5, 10.0]);
        assert_eq!([bin_of(&e, 0.0), bin_of(&e, 2.5), bin_of(&e, 9.99), bin_of(&e, 10.0)], [0, 1, 3, 3]);
        assert_eq!((bin_of(&e, -1.0), bin_of(&e, 11.0)), (0, 3));
        let l = dist_edges(&Dist::LogUniform([1.0, 100.0]), 2).unwrap();
        assert!((l[1] - 10.0).abs() < 1e-12);
        assert_eq!(dist_edges(&Dist::Values(vec![1.0]), 3), None);
        let n = dist_edges(&Dist::Normal { mean: 5.0, std: 1.0, min: None, max: Some(6.0) }, 1).unwrap();
        assert_eq!(n, vec![3.0, 6.0]);
        assert_eq!(data_edges([3.0, 3.0], 5), vec![1.5, 4.5]);
        assert_eq!(data_edges([1.0, 3.0], 2), vec![1.0, 2.0, 3.0]);
    }
}
