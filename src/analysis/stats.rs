//! Shared statistics: the Wilson score interval of a pass rate, linear
//! quantiles of sorted data, a deterministic percentile bootstrap, and the
//! tests of a comparison of two pass rates: exact McNemar (binomial tail on
//! the discordant pairs) and Newcombe's interval for paired data, Fisher's
//! exact test and Newcombe's interval for independent samples.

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

/// `ln C(n, k)` for every `k` in `0..=n`, by the recurrence
/// `C(n, k+1) = C(n, k) (n - k) / (k + 1)` (no gamma function needed).
fn ln_binomial_row(n: u64) -> Vec<f64> {
    let mut row = Vec::with_capacity(n as usize + 1);
    let mut c = 0.0;
    row.push(c);
    for k in 0..n {
        c += ((n - k) as f64).ln() - ((k + 1) as f64).ln();
        row.push(c);
    }
    row
}

/// `ln(Σ exp(x))`, stable for large magnitudes; `-∞` for no terms.
fn ln_sum_exp(xs: impl Iterator<Item = f64> + Clone) -> f64 {
    let m = xs.clone().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return m;
    }
    m + xs.map(|x| (x - m).exp()).sum::<f64>().ln()
}

/// `P(X ≤ k)` for `X ~ Binomial(n, 1/2)`; 1 when `k ≥ n`.
pub fn binomial_half_cdf(k: u64, n: u64) -> f64 {
    if k >= n {
        return 1.0;
    }
    let row = ln_binomial_row(n);
    let ln_half_n = n as f64 * std::f64::consts::LN_2;
    (ln_sum_exp(row[..=k as usize].iter().copied()) - ln_half_n).exp().min(1.0)
}

/// `P(X ≥ k)` for `X ~ Binomial(n, p)` (scipy's `binom.sf(k − 1, n, p)`).
pub fn binomial_upper_tail(k: u64, n: u64, p: f64) -> f64 {
    if k == 0 || p >= 1.0 {
        return 1.0;
    }
    if k > n || p <= 0.0 {
        return 0.0;
    }
    let row = ln_binomial_row(n);
    let (lp, lq) = (p.ln(), (-p).ln_1p());
    ln_sum_exp((k..=n).map(|i| row[i as usize] + i as f64 * lp + (n - i) as f64 * lq)).exp().min(1.0)
}

/// Exact McNemar test of paired pass/fail outcomes, from the discordant
/// counts: `first_only` pairs where only the first passes, `second_only`
/// where only the second does. Under the null hypothesis each discordant
/// pair is a fair coin, so the two-sided p-value is the binomial tail
/// `min(1, 2 P(X ≤ min(b, c)))`, `X ~ Binomial(b + c, 1/2)` (1 with no
/// discordant pairs).
pub fn mcnemar_exact(first_only: u64, second_only: u64) -> f64 {
    let n = first_only + second_only;
    if n == 0 {
        return 1.0;
    }
    (2.0 * binomial_half_cdf(first_only.min(second_only), n)).min(1.0)
}

/// One-sided exact McNemar p-value for "the second is worse": the chance
/// of at least `first_only` of the `first_only + second_only` discordant
/// pairs favouring the first under the null, `P(X ≥ b) = P(X ≤ c)`.
pub fn mcnemar_exact_worse(first_only: u64, second_only: u64) -> f64 {
    binomial_half_cdf(second_only, first_only + second_only)
}

/// Newcombe's interval (method 10 of Newcombe 1998, *Statistics in
/// Medicine* 17:2635) for the difference `p1 − p2` of two proportions
/// measured on the same `n` subjects, built from the Wilson intervals of
/// each. The 2×2 table: `both` pass on both, `first_only` pass on the first
/// only, `second_only` on the second only, `neither`; `p1 = (both +
/// first_only)/n`, `p2 = (both + second_only)/n`. The correlation `φ` is
/// continuity-corrected as in the paper. `(-1, 1)` for no subjects.
pub fn newcombe_paired(both: u64, first_only: u64, second_only: u64, neither: u64, confidence: f64) -> (f64, f64) {
    let n = both + first_only + second_only + neither;
    if n == 0 {
        return (-1.0, 1.0);
    }
    let (k1, k2) = (both + first_only, both + second_only);
    let (p1, p2) = (k1 as f64 / n as f64, k2 as f64 / n as f64);
    let (l1, u1) = wilson(k1, n, confidence);
    let (l2, u2) = wilson(k2, n, confidence);
    let (a, b, c, d) = (both as f64, first_only as f64, second_only as f64, neither as f64);
    let denom = ((a + b) * (c + d) * (a + c) * (b + d)).sqrt();
    let phi = if denom == 0.0 {
        0.0
    } else if a * d > b * c {
        (a * d - b * c - n as f64 / 2.0).max(0.0) / denom
    } else {
        (a * d - b * c) / denom
    };
    let lower = ((p1 - l1).powi(2) - 2.0 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2).powi(2)).max(0.0).sqrt();
    let upper = ((u1 - p1).powi(2) - 2.0 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2).powi(2)).max(0.0).sqrt();
    ((p1 - p2 - lower).max(-1.0), (p1 - p2 + upper).min(1.0))
}

/// Newcombe's hybrid score interval (method 10 of Newcombe 1998,
/// *Statistics in Medicine* 17:873) for `k1/n1 − k2/n2` from two
/// independent samples, built from their Wilson intervals.
pub fn newcombe_unpaired(k1: u64, n1: u64, k2: u64, n2: u64, confidence: f64) -> (f64, f64) {
    let rate = |k: u64, n: u64| if n == 0 { 0.5 } else { k as f64 / n as f64 };
    let (p1, p2) = (rate(k1, n1), rate(k2, n2));
    let (l1, u1) = wilson(k1, n1, confidence);
    let (l2, u2) = wilson(k2, n2, confidence);
    let lower = ((p1 - l1).powi(2) + (u2 - p2).powi(2)).sqrt();
    let upper = ((u1 - p1).powi(2) + (p2 - l2).powi(2)).sqrt();
    ((p1 - p2 - lower).max(-1.0), (p1 - p2 + upper).min(1.0))
}

/// Fisher's exact test of two independent pass counts (`k1` of `n1`
/// against `k2` of `n2`): `(two_sided, less)`, where `less` is the
/// one-sided p-value for "the first rate is lower" and the two-sided one
/// sums every table at most as likely as the observed (relative tolerance
/// 1e-7, as scipy's `fisher_exact`). The hypergeometric probabilities come
/// from the ratio of neighbouring terms, normalised, so no factorials
/// overflow.
pub fn fisher_exact(k1: u64, n1: u64, k2: u64, n2: u64) -> (f64, f64) {
    // Margins: x = passes in the first sample, given k = k1 + k2 passes.
    let k = k1 + k2;
    let lo = k.saturating_sub(n2);
    let hi = k.min(n1);
    if lo == hi {
        return (1.0, 1.0);
    }
    // ln of unnormalised pmf; ratio p(x+1)/p(x) = (k-x)(n1-x) / ((x+1)(n2-k+x+1)).
    let mut ln_p = Vec::with_capacity((hi - lo + 1) as usize);
    let mut v = 0.0;
    ln_p.push(v);
    for x in lo..hi {
        v += ((k - x) as f64).ln() + ((n1 - x) as f64).ln() - ((x + 1) as f64).ln() - ((n2 + x + 1 - k) as f64).ln();
        ln_p.push(v);
    }
    let total = ln_sum_exp(ln_p.iter().copied());
    let pmf: Vec<f64> = ln_p.iter().map(|l| (l - total).exp()).collect();
    let obs = (k1 - lo) as usize;
    let less: f64 = pmf[..=obs].iter().sum();
    let cut = pmf[obs] * (1.0 + 1e-7);
    let two: f64 = pmf.iter().filter(|&&p| p <= cut).sum();
    (two.min(1.0), less.min(1.0))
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
    fn the_binomial_upper_tail_matches_scipy() {
        // scipy.stats.binom.sf(6, 10, 0.3) = 0.010592078, sf(49, 100, 0.5) = 0.5397946.
        assert!((binomial_upper_tail(7, 10, 0.3) - 0.010592078).abs() < 1e-8);
        assert!((binomial_upper_tail(50, 100, 0.5) - 0.539794618).abs() < 1e-8);
        assert_eq!((binomial_upper_tail(0, 5, 0.2), binomial_upper_tail(6, 5, 0.2)), (1.0, 0.0));
        assert_eq!((binomial_upper_tail(3, 5, 0.0), binomial_upper_tail(3, 5, 1.0)), (0.0, 1.0));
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

    #[test]
    fn exact_mcnemar_matches_scipy_binomtest() {
        // scipy 1.17.1: binomtest(k, n, 0.5).pvalue, and with alternative='greater'.
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
        assert!(close(mcnemar_exact(2, 12), 0.012939453125));
        assert!(close(mcnemar_exact(12, 2), 0.012939453125));
        assert!(close(mcnemar_exact(30, 25), 0.5900533317766354));
        assert!(close(mcnemar_exact(0, 5), 0.0625));
        assert!(close(mcnemar_exact(7, 0), 0.015625));
        assert!(close(mcnemar_exact(480, 520), 0.2174482932041415));
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        assert_eq!(mcnemar_exact(4, 4), 1.0);
        // One-sided "second worse" = binomtest(first_only, n, 0.5, 'greater').
        assert!(close(mcnemar_exact_worse(7, 0), 0.0078125));
        assert!(close(mcnemar_exact_worse(30, 25), 0.2950266658883177));
        assert!(close(mcnemar_exact_worse(2, 12), 0.99908447265625));
        assert!(close(mcnemar_exact_worse(480, 520), 0.9026168357691174));
        assert_eq!(mcnemar_exact_worse(0, 0), 1.0);
    }

    #[test]
    fn newcombe_intervals_match_the_papers_examples() {
        let close = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9;
        // Independent samples, Newcombe (1998) Stat Med 17:873, 56/70 vs 48/80:
        // method 10 gives 0.0524 to 0.3339; to more digits from scipy's Wilson
        // limits (binomtest(...).proportion_ci(method='wilson')) combined by hand.
        let r = newcombe_unpaired(56, 70, 48, 80, 0.95);
        assert!(close(r, (0.052431472402364815, 0.3338726540369059)), "{r:?}");
        // Paired, Newcombe (1998) Stat Med 17:2635, table (a, b, c, d) = (36, 12, 2, 0):
        // method 10 gives 0.0569 to 0.3404; (8, 5, 4, 24): -0.1245 to 0.1719. Digits as above.
        let r = newcombe_paired(36, 12, 2, 0, 0.95);
        assert!(close(r, (0.05692958400323875, 0.3404276029749408)), "{r:?}");
        let r = newcombe_paired(8, 5, 4, 24, 0.95);
        assert!(close(r, (-0.1244649805343741, 0.1719307091743577)), "{r:?}");
        let r = newcombe_paired(100, 3, 9, 888, 0.95);
        assert!(close(r, (-0.013835127696327333, 0.0014840852059568683)), "{r:?}");
        // Identical outcomes: difference 0, interval symmetric about it.
        let r = newcombe_paired(5, 0, 0, 0, 0.95);
        assert!(close(r, (-0.43448246478317487, 0.43448246478317487)), "{r:?}");
    }

    #[test]
    fn fisher_exact_matches_scipy() {
        // scipy 1.17.1: fisher_exact([[k1, n1-k1], [k2, n2-k2]]).pvalue, and alternative='less'.
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-10 * (1.0 + b.abs());
        let cases = [
            ((56, 70, 48, 80), 0.012521129749209154, 0.9978752684504457),
            ((3, 4, 1, 4), 0.48571428571428565, 0.9857142857142858),
            ((10, 10, 2, 10), 0.0007144558228149558, 1.0),
            ((900, 1000, 880, 1000), 0.17440710410433716, 0.9333648487815597),
            // The reverse of the first: 'less' is scipy's 'greater' there.
            ((48, 80, 56, 70), 0.012521129749209154, 0.006324711129898369),
        ];
        for ((k1, n1, k2, n2), two, less) in cases {
            let (t, l) = fisher_exact(k1, n1, k2, n2);
            assert!(close(t, two) && close(l, less), "{k1}/{n1} vs {k2}/{n2}: {t} {l}");
        }
        assert_eq!(fisher_exact(0, 0, 3, 5), (1.0, 1.0));
    }
}
