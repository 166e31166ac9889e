//! Variance-based (Sobol') sensitivity indices from a Saltelli design.
//!
//! The design has `N` base points; at each, the output is known at the row
//! of matrix A, the row of matrix B and, for every factor `i`, the row of
//! `AB_i` (A with column `i` taken from B). With `V` the variance of the
//! pooled A and B outputs:
//!
//! - first order (Saltelli et al. 2010, eq. (b)):
//!   `S1_i = mean_j( f(B)_j · (f(AB_i)_j − f(A)_j) ) / V`;
//! - total order (Jansen 1999):
//!   `ST_i = mean_j( (f(A)_j − f(AB_i)_j)² ) / (2 V)`.
//!
//! Both are exactly zero for a factor the output ignores (then
//! `f(AB_i) = f(A)` row by row). Confidence intervals are percentile
//! bootstraps over the base points ([`bootstrap_interval`]): a resample
//! draws whole (A, B, AB_·) tuples, so the pairing the estimators need is
//! kept.

use super::stats::bootstrap_interval;

/// The indices of one factor, with their bootstrap intervals (NaN where the
/// output has no variance, so the share of nothing is undefined).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SobolIndex {
    /// First-order index: the share of the variance the factor explains alone.
    pub s1: f64,
    /// Lower end of the interval of `s1`.
    pub s1_lo: f64,
    /// Upper end of the interval of `s1`.
    pub s1_hi: f64,
    /// Total-order index: the share including all its interactions.
    pub st: f64,
    /// Lower end of the interval of `st`.
    pub st_lo: f64,
    /// Upper end of the interval of `st`.
    pub st_hi: f64,
}

/// Bootstrap settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bootstrap {
    /// Number of resamples (0: no intervals, they are NaN).
    pub resamples: usize,
    /// Two-sided confidence level of the intervals, in (0, 1).
    pub confidence: f64,
    /// Seed of the resampling.
    pub seed: u64,
}

/// Outputs of a Saltelli design at complete base points: `a[j]`, `b[j]` and
/// `ab[i][j]` for factor `i` at base point `j`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Design {
    /// f(A), one per base point.
    pub a: Vec<f64>,
    /// f(B), one per base point.
    pub b: Vec<f64>,
    /// f(AB_i), one vector per factor.
    pub ab: Vec<Vec<f64>>,
}

impl Design {
    /// Keeps the base points whose whole tuple is known (every value present
    /// and finite); returns the design and the number of base points dropped.
    /// `ab[i]`, `a` and `b` must have the same length.
    pub fn complete(a: &[Option<f64>], b: &[Option<f64>], ab: &[Vec<Option<f64>>]) -> (Design, usize) {
        let ok = |v: &Option<f64>| v.is_some_and(f64::is_finite);
        let keep: Vec<usize> =
            (0..a.len()).filter(|&j| ok(&a[j]) && ok(&b[j]) && ab.iter().all(|col| ok(&col[j]))).collect();
        let take = |v: &[Option<f64>]| keep.iter().map(|&j| v[j].expect("checked")).collect::<Vec<f64>>();
        let d = Design { a: take(a), b: take(b), ab: ab.iter().map(|c| take(c)).collect() };
        (d, a.len() - keep.len())
    }

    /// Number of base points.
    pub fn len(&self) -> usize {
        self.a.len()
    }

    /// Whether there are no base points.
    pub fn is_empty(&self) -> bool {
        self.a.is_empty()
    }

    /// Variance of the pooled A and B outputs at base points `idx`.
    fn variance(&self, idx: &[usize]) -> f64 {
        let n = 2.0 * idx.len() as f64;
        let mean = idx.iter().map(|&j| self.a[j] + self.b[j]).sum::<f64>() / n;
        idx.iter().map(|&j| (self.a[j] - mean).powi(2) + (self.b[j] - mean).powi(2)).sum::<f64>() / n
    }

    /// Saltelli-2010 first-order index of factor `i` over base points `idx`.
    pub fn s1(&self, i: usize, idx: &[usize]) -> f64 {
        let ab = &self.ab[i];
        let num = idx.iter().map(|&j| self.b[j] * (ab[j] - self.a[j])).sum::<f64>() / idx.len() as f64;
        ratio(num, self.variance(idx))
    }

    /// Jansen total-order index of factor `i` over base points `idx`.
    pub fn st(&self, i: usize, idx: &[usize]) -> f64 {
        let ab = &self.ab[i];
        let num = idx.iter().map(|&j| (self.a[j] - ab[j]).powi(2)).sum::<f64>() / (2.0 * idx.len() as f64);
        ratio(num, self.variance(idx))
    }

    /// S1 and ST of every factor, with bootstrap intervals.
    pub fn indices(&self, boot: Bootstrap) -> Vec<SobolIndex> {
        let all: Vec<usize> = (0..self.len()).collect();
        let interval = |f: &(dyn Fn(&[usize]) -> f64 + Sync)| {
            if self.is_empty() || boot.resamples == 0 {
                return (f64::NAN, f64::NAN);
            }
            bootstrap_interval(self.len(), boot.resamples, boot.confidence, boot.seed, f)
                .unwrap_or((f64::NAN, f64::NAN))
        };
        (0..self.ab.len())
            .map(|i| {
                let (s1, st) =
                    if self.is_empty() { (f64::NAN, f64::NAN) } else { (self.s1(i, &all), self.st(i, &all)) };
                let (s1_lo, s1_hi) = interval(&|idx| self.s1(i, idx));
                let (st_lo, st_hi) = interval(&|idx| self.st(i, idx));
                SobolIndex { s1, s1_lo, s1_hi, st, st_lo, st_hi }
            })
            .collect()
    }
}

/// `num / var`, exactly zero when the numerator is zero and NaN when the
/// output does not vary.
fn ratio(num: f64, var: f64) -> f64 {
    if num == 0.0 && var > 0.0 {
        0.0
    } else if var > 0.0 {
        num / var
    } else {
        f64::NAN
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::sampling::sobol_unit;
    use std::f64::consts::PI;

    /// The design of `f` on the unit cube of dimension `k`: A from dimensions
    /// `0..k`, B from `k..2k` of a scrambled Sobol' sequence.
    fn design(n: u32, k: u32, scramble: u32, f: impl Fn(&[f64]) -> f64) -> Design {
        let row = |j: u32, off: u32| (0..k).map(|i| sobol_unit(j, off + i, scramble)).collect::<Vec<f64>>();
        let mut d = Design { ab: vec![Vec::new(); k as usize], ..Design::default() };
        for j in 0..n {
            let (a, b) = (row(j, 0), row(j, k));
            d.a.push(f(&a));
            d.b.push(f(&b));
            for i in 0..k as usize {
                let mut x = a.clone();
                x[i] = b[i];
                d.ab[i].push(f(&x));
            }
        }
        d
    }

    fn ishigami(u: &[f64]) -> f64 {
        let x: Vec<f64> = u.iter().map(|v| -PI + 2.0 * PI * v).collect();
        x[0].sin() + 7.0 * x[1].sin().powi(2) + 0.1 * x[2].powi(4) * x[0].sin()
    }

    // Analytic values for a = 7, b = 0.1 (Ishigami & Homma 1990; the values
    // SALib's tests use).
    const ISHIGAMI_S1: [f64; 3] = [0.3139, 0.4424, 0.0];
    const ISHIGAMI_ST: [f64; 3] = [0.5576, 0.4424, 0.2437];

    fn covers(ix: &[SobolIndex]) -> bool {
        ix.iter()
            .zip(ISHIGAMI_S1.iter().zip(ISHIGAMI_ST))
            .all(|(x, (s1, st))| x.s1_lo <= *s1 && *s1 <= x.s1_hi && x.st_lo <= st && st <= x.st_hi)
    }

    #[test]
    fn ishigami_indices_lie_in_their_intervals_at_4096() {
        let d = design(4096, 3, 11, ishigami);
        let ix = d.indices(Bootstrap { resamples: 500, confidence: 0.95, seed: 1 });
        for (i, x) in ix.iter().enumerate() {
            assert!((x.s1 - ISHIGAMI_S1[i]).abs() < 0.03, "S1[{i}] = {}", x.s1);
            assert!((x.st - ISHIGAMI_ST[i]).abs() < 0.03, "ST[{i}] = {}", x.st);
            assert!(x.s1_lo <= x.s1 && x.s1 <= x.s1_hi && x.st_lo <= x.st && x.st <= x.st_hi, "{x:?}");
        }
        assert!(covers(&ix), "{ix:?}");
    }

    #[test]
    fn ishigami_intervals_cover_the_truth_in_90_of_100_seeds() {
        let hits = (0..100u32)
            .filter(|&s| {
                covers(&design(1024, 3, s, ishigami).indices(Bootstrap {
                    resamples: 500,
                    confidence: 0.95,
                    seed: s as u64,
                }))
            })
            .count();
        assert!(hits >= 90, "{hits} of 100");
    }

    #[test]
    fn linear_function_has_the_shares_of_its_squared_coefficients() {
        // Y = X1 + 2 X2 + 3 X3, X uniform: Var = (1 + 4 + 9)/12, shares 1/14, 4/14, 9/14
        // for both S1 and ST (no interactions).
        let d = design(4096, 3, 5, |x| x[0] + 2.0 * x[1] + 3.0 * x[2]);
        let ix = d.indices(Bootstrap { resamples: 200, confidence: 0.95, seed: 2 });
        for (x, c2) in ix.iter().zip([1.0, 4.0, 9.0]) {
            let share = c2 / 14.0;
            assert!((x.s1 - share).abs() < 0.01 && (x.st - share).abs() < 0.01, "{x:?} vs {share}");
            assert!(x.s1_lo <= share && share <= x.s1_hi && x.st_lo <= share && share <= x.st_hi, "{x:?}");
        }
    }

    #[test]
    fn an_ignored_input_gets_exactly_zero() {
        let d = design(256, 3, 9, |x| (3.0 * x[0]).sin() * x[2] + x[2]);
        let ix = d.indices(Bootstrap { resamples: 100, confidence: 0.95, seed: 3 });
        let x = ix[1];
        assert_eq!((x.s1, x.s1_lo, x.s1_hi, x.st, x.st_lo, x.st_hi), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0));
        assert!(ix[0].st > 0.05 && ix[2].st > 0.05);
    }

    #[test]
    fn incomplete_tuples_are_dropped_whole_and_counted() {
        let a = [Some(1.0), None, Some(3.0), Some(4.0)];
        let b = [Some(2.0), Some(2.0), Some(f64::NAN), Some(5.0)];
        let ab = vec![vec![Some(1.5), Some(0.0), Some(0.0), None], vec![Some(1.0); 4]];
        let (d, dropped) = Design::complete(&a, &b, &ab);
        assert_eq!(dropped, 3);
        assert_eq!((d.a, d.b, d.ab), (vec![1.0], vec![2.0], vec![vec![1.5], vec![1.0]]));
    }

    #[test]
    fn a_constant_output_has_undefined_indices() {
        let d = design(64, 2, 1, |_| 1.0);
        let ix = d.indices(Bootstrap { resamples: 50, confidence: 0.95, seed: 3 });
        assert!(ix.iter().all(|x| x.s1.is_nan() && x.st.is_nan()));
    }
}
