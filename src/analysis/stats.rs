//! Shared statistics: the Wilson score interval of a pass rate, linear
//! quantiles of sorted data, and a deterministic percentile bootstrap.

use rand::Rng;
use rayon::prelude::*;

use crate::study::sampling::{normal_quantile, splitmix64, stream};

/// Wilson score interval of `k` successes in `n` trials at `confidence`
/// (two-sided); `(0, 1)` when `n = 0`.
pub fn wilson(k: u64, n: u64, confidence: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = normal_quantile(1.0 - (1.0 - confidence) / 2.0);
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let center = (p + z2 / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    ((center - half).max(0.0), (center + half).min(1.0))
}

/// The `q`-quantile (0 ≤ q ≤ 1) of ascending `sorted` data, linearly
/// interpolated between order statistics (type 7, as polars' `Linear` and
/// numpy's default); `None` for no data.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos - pos.floor());
    let lo = sorted[i];
    Some(if frac == 0.0 || i + 1 == sorted.len() { lo } else { lo + frac * (sorted[i + 1] - lo) })
}

/// Percentile bootstrap interval at `confidence` of a statistic of `n`
/// observations: `resamples` times, draw `n` indices in `0..n` with
/// replacement and evaluate `stat` on them; the interval is the
/// `(1 ± confidence)/2` quantiles of the finite values. Resample `r` draws
/// from its own stream seeded by `(seed, r)`, so the answer is the same for
/// any thread count. `None` when `n = 0` or no resample gives a finite value.
pub fn bootstrap_interval<F>(n: usize, resamples: usize, confidence: f64, seed: u64, stat: F) -> Option<(f64, f64)>
where
    F: Fn(&[usize]) -> f64 + Sync,
{
    if n == 0 {
        return None;
    }
    let mut values: Vec<f64> = (0..resamples as u64)
        .into_par_iter()
        .map(|r| {
            let mut rng = stream(splitmix64(seed ^ splitmix64(r)), 0);
            let idx: Vec<usize> = (0..n).map(|_| rng.random_range(0..n)).collect();
            stat(&idx)
        })
        .filter(|v| v.is_finite())
        .collect();
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let tail = (1.0 - confidence) / 2.0;
    Some((quantile_sorted(&values, tail)?, quantile_sorted(&values, 1.0 - tail)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_a_worked_example() {
        // 8 of 10 at 95 %: (0.4902, 0.9433).
        let (lo, hi) = wilson(8, 10, 0.95);
        assert!((lo - 0.4902).abs() < 1e-4 && (hi - 0.9433).abs() < 1e-4, "{lo} {hi}");
        let (lo, hi) = wilson(100, 100, 0.95);
        assert!(lo > 0.96 && hi == 1.0);
    }

    #[test]
    fn quantiles_interpolate_linearly() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile_sorted(&v, 0.0), Some(1.0));
        assert_eq!(quantile_sorted(&v, 1.0), Some(4.0));
        assert_eq!(quantile_sorted(&v, 0.5), Some(2.5));
        // numpy.quantile([1, 2, 3, 4], 0.9) = 3.7
        assert!((quantile_sorted(&v, 0.9).unwrap() - 3.7).abs() < 1e-12);
        assert_eq!(quantile_sorted(&[], 0.5), None);
    }

    #[test]
    fn bootstrap_of_a_mean_covers_it_and_is_thread_independent() {
        // 400 draws of a standard normal-like sequence: the 95 % interval of
        // the mean has half-width near 1.96/sqrt(400) ≈ 0.098.
        let mut rng = stream(7, 0);
        let x: Vec<f64> = (0..400).map(|_| rng.random_range(-1.0..1.0) * 3f64.sqrt()).collect();
        let mean = |idx: &[usize]| idx.iter().map(|&i| x[i]).sum::<f64>() / idx.len() as f64;
        let full = mean(&(0..x.len()).collect::<Vec<_>>());
        let (lo, hi) = bootstrap_interval(x.len(), 1000, 0.95, 3, mean).unwrap();
        assert!(lo < full && full < hi, "{lo} {full} {hi}");
        assert!((hi - lo) > 0.15 && (hi - lo) < 0.25, "width {}", hi - lo);
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let again = one.install(|| bootstrap_interval(x.len(), 1000, 0.95, 3, mean)).unwrap();
        assert_eq!((lo.to_bits(), hi.to_bits()), (again.0.to_bits(), again.1.to_bits()));
        assert_eq!(bootstrap_interval(0, 10, 0.95, 3, mean), None);
    }
}
