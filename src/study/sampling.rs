//! Per-run seeds and the sampling of varied parameters.
//!
//! A study's runs are numbered point-major: run `i` is sample point
//! `i / G` under gain set `i % G` (`G` gain sets). A point's seed is a pure
//! function of (study seed, point): `splitmix64(splitmix64(seed) ^ point)`.
//! From it come two independent ChaCha8 streams: stream 0 draws the point's
//! parameters, stream 1 the sensor noise. All gain sets of a point therefore
//! meet the same wall and the same noise sequence (common random numbers),
//! which makes gain sets directly comparable run by run.
//!
//! The `sobol` sampler takes point `p`'s parameters from point `p` of an
//! Owen-scrambled Sobol' sequence (the study seed chooses the scrambling).
//! The `saltelli` sampler groups its points by base point: with `k` varied
//! parameters, point `p` is base point `j = p / (k + 3)` in role
//! `p % (k + 3)`: 0 = A (dimensions `0..k` of Sobol' point `j`), 1 = B
//! (dimensions `k..2k`), `2 + i` = AB_i (A with parameter `i` from B),
//! `k + 2` = AB_noise (A's parameters). The sensor noise is the factor
//! `noise`: A and every AB_i (i ≠ noise) draw the noise of the base point's
//! A seed (`point_seed` of its role-0 point), B and AB_noise that of its B
//! seed (role 1), so a parameter without effect gives identical A and AB_i
//! runs. Each point's seed ([`Plan::seed`]) is the one its noise comes from,
//! so `rerun` repeats any row exactly.

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{Dist, Sampler, Study};
use crate::model::Scenario;

/// SplitMix64's output function.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed of sample point `point` of a study seeded `study_seed`.
pub fn point_seed(study_seed: u64, point: u64) -> u64 {
    splitmix64(splitmix64(study_seed) ^ point)
}

/// Stream of the parameter draws.
pub const SAMPLING_STREAM: u64 = 0;
/// Stream of the sensor noise.
pub const NOISE_STREAM: u64 = 1;
/// Stream of the Latin-hypercube permutations.
const LHS_STREAM: u64 = 2;

/// The RNG of stream `stream` of seed `seed`.
pub fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// A uniform draw strictly inside (0, 1).
fn open_unit(rng: &mut ChaCha8Rng) -> f64 {
    ((rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// Dimension `dim` of point `index` of the Owen-scrambled Sobol' sequence
/// scrambled by `scramble` (Burley's hash-based scrambling, `sobol_burley`),
/// strictly inside (0, 1): the generator's 24-bit value moved to the middle
/// of its cell. `index < 2^16`, `dim < 256`.
pub fn sobol_unit(index: u32, dim: u32, scramble: u32) -> f64 {
    (sobol_burley::sample(index, dim, scramble) as f64) + 0.5 / (1u64 << 24) as f64
}

/// Standard normal CDF Φ, from the complementary error function (Numerical
/// Recipes' Chebyshev fit, fractional error < 1.2e-7: ample for truncating a
/// sampling distribution).
fn normal_cdf(x: f64) -> f64 {
    if x == f64::NEG_INFINITY {
        return 0.0;
    }
    if x == f64::INFINITY {
        return 1.0;
    }
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98 + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc = t * poly.exp();
    if x >= 0.0 { 1.0 - 0.5 * erfc } else { 0.5 * erfc }
}

/// Inverse standard normal CDF (Acklam's rational approximation, relative
/// error < 1.2e-9), for `0 < p < 1`.
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] =
        [-5.447609879822406e1, 1.615858368580409e2, -1.556989798598866e2, 6.680131188771972e1, -1.328068155288572e1];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// The `u`-quantile of the standard normal truncated to `[a, b]`, accurate
/// far into either tail. Φ(a) rounds to 1 for `a` above about 8.3, so an
/// interval in the upper tail is reflected into the lower one, where the
/// tail probabilities Φ(−x) are computed directly and stay accurate down to
/// about 1e-300. Beyond that (`a` above about 37) the tail is exponential to
/// within 1/a²: `a + Exp(a)`, truncated at `b`.
fn truncated_standard_normal_quantile(a: f64, b: f64, u: f64) -> f64 {
    // An interval narrower than 0.01 std: Φ's error (1.2e-7) would swamp
    // Φ(b) − Φ(a), so the density is taken as exponential across it (the
    // slope of ln φ at the midpoint; relative error below e^(w²/8) − 1 =
    // 1.3e-5), which is exact in its own terms for any std.
    let w = b - a;
    if w < 0.01 {
        let c = 0.5 * (a + b);
        let t = if (c * w).abs() < 1e-12 {
            u * w
        } else {
            let k = -(-c * w).exp_m1(); // 1 − e^(−c w)
            -(-u * k).ln_1p() / c
        };
        return (a + t).clamp(a, b);
    }
    if a > 0.0 {
        return -truncated_standard_normal_quantile(-b, -a, 1.0 - u);
    }
    // Now a <= 0: if b is far in the lower tail too, so is a.
    let (lo, hi) = (normal_cdf(a), normal_cdf(b));
    if hi > 0.0 && hi > lo {
        let p = (lo + u * (hi - lo)).clamp(f64::MIN_POSITIVE, 1.0 - 1e-16);
        return normal_quantile(p);
    }
    // Both ends beyond Φ's range, in the lower tail (b < -37): mirror of the
    // exponential upper tail, e^{-|b| (|b| - x)} on (a, b].
    let (t, w) = (-b, b - a);
    b + (-(1.0 - u) * (1.0 - (-t * w).exp())).ln_1p() / t
}

impl Dist {
    /// The value at quantile `u ∈ (0, 1)`.
    pub fn quantile(&self, u: f64) -> f64 {
        match self {
            Dist::Uniform([a, b]) => a + u * (b - a),
            Dist::LogUniform([a, b]) => (a.ln() + u * (b.ln() - a.ln())).exp(),
            Dist::Normal { mean, std, min, max } => {
                let a = min.map_or(f64::NEG_INFINITY, |m| (m - mean) / std);
                let b = max.map_or(f64::INFINITY, |m| (m - mean) / std);
                let v = mean + std * truncated_standard_normal_quantile(a, b, u);
                v.clamp(min.unwrap_or(f64::NEG_INFINITY), max.unwrap_or(f64::INFINITY))
            }
            Dist::Values(v) => v[((u * v.len() as f64) as usize).min(v.len() - 1)],
        }
    }
}

/// The seed of sample point `point` of `study`: what [`Plan::seed`] gives,
/// without preparing the plan (a reader checks every row against it).
pub fn seed_of(study: &Study, point: u64) -> u64 {
    match study.sampler {
        Sampler::Saltelli => {
            let stride = study.saltelli_stride();
            let (j, role) = (point / stride, SaltelliRole::of(point % stride, study.vary.len()));
            point_seed(study.seed, j * stride + u64::from(role.noise_of_b()))
        }
        _ => point_seed(study.seed, point),
    }
}

/// Everything needed to produce any point's parameters, prepared once.
#[derive(Clone, Debug)]
pub struct Plan {
    sampler: Sampler,
    seed: u64,
    points: u64,
    dists: Vec<(String, Dist)>,
    /// Latin-hypercube stratum of each point, per varied parameter.
    strata: Vec<Vec<u32>>,
    /// Owen scrambling of the Sobol' sequence (sobol and saltelli).
    scramble: u32,
    base: Scenario,
}

/// Role of a point within its saltelli base point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SaltelliRole {
    /// Row of matrix A.
    A,
    /// Row of matrix B.
    B,
    /// Row of AB_i for the varied parameter with this index.
    Ab(usize),
    /// Row of AB_noise: A's parameters with B's sensor noise.
    AbNoise,
}

impl SaltelliRole {
    /// The role of position `r` (0 ≤ r < k + 3) among `k` varied parameters.
    pub fn of(r: u64, k: usize) -> SaltelliRole {
        match r {
            0 => SaltelliRole::A,
            1 => SaltelliRole::B,
            r if (r as usize) < k + 2 => SaltelliRole::Ab(r as usize - 2),
            _ => SaltelliRole::AbNoise,
        }
    }

    /// Whether this row takes B's sensor noise.
    pub fn noise_of_b(self) -> bool {
        matches!(self, SaltelliRole::B | SaltelliRole::AbNoise)
    }
}

impl Plan {
    /// Prepares the sampling of `study` (for LHS, one shuffled stratum list
    /// per varied parameter, seeded from the study seed).
    pub fn new(study: &Study) -> Self {
        let strata = if study.sampler == Sampler::Lhs {
            (0..study.vary.len())
                .map(|j| {
                    let mut rng = stream(point_seed(study.seed, u64::MAX - j as u64), LHS_STREAM);
                    let mut perm: Vec<u32> = (0..study.points as u32).collect();
                    for i in (1..perm.len()).rev() {
                        let k = (rng.next_u64() % (i as u64 + 1)) as usize;
                        perm.swap(i, k);
                    }
                    perm
                })
                .collect()
        } else {
            Vec::new()
        };
        Plan {
            sampler: study.sampler,
            seed: study.seed,
            points: study.points,
            dists: study.vary.clone(),
            strata,
            scramble: splitmix64(study.seed ^ 0x5A17_E111_50B0_1000) as u32,
            base: study.scenario.clone(),
        }
    }

    /// Stride of a saltelli study: points per base point.
    fn stride(&self) -> u64 {
        self.dists.len() as u64 + 3
    }

    /// Seed of `point`: its sensor-noise stream (and, for random and LHS,
    /// its parameter draws). A saltelli point uses its base point's A or B
    /// seed, as its role says.
    pub fn seed(&self, point: u64) -> u64 {
        match self.sampler {
            Sampler::Saltelli => {
                let (j, role) = (point / self.stride(), SaltelliRole::of(point % self.stride(), self.dists.len()));
                point_seed(self.seed, j * self.stride() + u64::from(role.noise_of_b()))
            }
            _ => point_seed(self.seed, point),
        }
    }

    /// Sobol' coordinate `dim` of sequence point `index`.
    fn sobol(&self, index: u64, dim: usize) -> f64 {
        sobol_unit(index as u32, dim as u32, self.scramble)
    }

    /// Values of the varied parameters at `point`, in study order.
    pub fn values(&self, point: u64) -> Vec<f64> {
        let mut rng = stream(point_seed(self.seed, point), SAMPLING_STREAM);
        match self.sampler {
            Sampler::Random => self.dists.iter().map(|(_, d)| d.quantile(open_unit(&mut rng))).collect(),
            Sampler::Lhs => self
                .dists
                .iter()
                .zip(&self.strata)
                .map(|((_, d), perm)| {
                    d.quantile((perm[point as usize] as f64 + open_unit(&mut rng)) / self.points as f64)
                })
                .collect(),
            Sampler::Sobol => {
                self.dists.iter().enumerate().map(|(i, (_, d))| d.quantile(self.sobol(point, i))).collect()
            }
            Sampler::Saltelli => {
                let k = self.dists.len();
                let (j, role) = (point / self.stride(), SaltelliRole::of(point % self.stride(), k));
                let from_b = |i: usize| match role {
                    SaltelliRole::B => true,
                    SaltelliRole::Ab(c) => c == i,
                    SaltelliRole::A | SaltelliRole::AbNoise => false,
                };
                self.dists
                    .iter()
                    .enumerate()
                    .map(|(i, (_, d))| d.quantile(self.sobol(j, if from_b(i) { k + i } else { i })))
                    .collect()
            }
            Sampler::Grid => {
                // Mixed radix, the last varied parameter fastest.
                let mut rest = point;
                let mut out = vec![0.0; self.dists.len()];
                for (slot, (_, d)) in out.iter_mut().zip(&self.dists).rev() {
                    let Dist::Values(v) = d else { unreachable!("grid studies vary over values only") };
                    *slot = v[(rest % v.len() as u64) as usize];
                    rest /= v.len() as u64;
                }
                out
            }
        }
    }

    /// The scenario of `point`.
    pub fn scenario(&self, point: u64) -> Scenario {
        let mut s = self.base.clone();
        for ((name, _), v) in self.dists.iter().zip(self.values(point)) {
            s.set(name, v);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_quantile_inverts_the_cdf() {
        for p in [1e-6, 0.01, 0.2, 0.5, 0.8, 0.99, 1.0 - 1e-6] {
            assert!((normal_cdf(normal_quantile(p)) - p).abs() < 2e-7 * p.max(1e-3), "p = {p}");
        }
        assert!((normal_quantile(0.975) - 1.959_963_984_540_054).abs() < 1e-8);
    }

    #[test]
    fn seeds_differ_by_point_and_study() {
        assert_ne!(point_seed(1, 0), point_seed(1, 1));
        assert_ne!(point_seed(1, 0), point_seed(2, 0));
        assert_eq!(point_seed(7, 42), point_seed(7, 42));
    }

    #[test]
    fn far_tail_truncated_normals_have_their_closed_form_mean() {
        // E[X | a < X < b] = (φ(a) − φ(b)) / (Q(a) − Q(b)) for X ~ N(0, 1),
        // evaluated with Python's math.erfc (independent of this module).
        for (a, b, mean) in [
            (9.0, f64::INFINITY, 9.108523105002858),
            (9.0, 10.0, 9.108456288012398),
            (4.0, 4.5, 4.1680795895783085),
            (20.0, f64::INFINITY, 20.04975306852714),
        ] {
            let d = Dist::Normal { mean: 0.0, std: 1.0, min: Some(a), max: b.is_finite().then_some(b) };
            let n = 20_000;
            let vals: Vec<f64> = (0..n).map(|i| d.quantile((i as f64 + 0.5) / n as f64)).collect();
            let m = vals.iter().sum::<f64>() / n as f64;
            assert!((m - mean).abs() < 2e-3, "[{a}, {b}]: mean {m}, closed form {mean}");
            assert!(vals.windows(2).all(|w| w[0] <= w[1]), "the quantile function is monotone");
            let distinct = vals.windows(2).filter(|w| w[0] != w[1]).count();
            assert!(distinct > n / 2, "[{a}, {b}]: draws pile up on the bound");
            // The lower tail, mirrored.
            let d = Dist::Normal { mean: 0.0, std: 1.0, min: b.is_finite().then_some(-b), max: Some(-a) };
            let m = (0..n).map(|i| d.quantile((i as f64 + 0.5) / n as f64)).sum::<f64>() / n as f64;
            assert!((m + mean).abs() < 2e-3, "[-{b}, -{a}]: mean {m}");
        }
        // Beyond Φ's range the exponential tail takes over.
        let d = Dist::Normal { mean: 0.0, std: 1.0, min: Some(45.0), max: None };
        let vals: Vec<f64> = (0..1000).map(|i| d.quantile((i as f64 + 0.5) / 1000.0)).collect();
        let m = vals.iter().sum::<f64>() / 1000.0;
        assert!((m - (45.0 + 1.0 / 45.0)).abs() < 1e-3, "{m}");
        assert!(vals.windows(2).all(|w| w[0] < w[1]), "monotone in the exponential tail");
    }

    #[test]
    fn a_huge_std_samples_the_truncation_evenly() {
        // std = 1e10 and 1e15 on [6000, 60000]: uniform there, not piled on a bound.
        for std in [1e10, 1e15, 3e5] {
            let d = Dist::Normal { mean: 30000.0, std, min: Some(6000.0), max: Some(60000.0) };
            let n = 10_000;
            let xs: Vec<f64> = (0..n).map(|i| d.quantile((i as f64 + 0.5) / n as f64)).collect();
            assert!(xs.iter().all(|x| (6000.0..=60000.0).contains(x)));
            let mean = xs.iter().sum::<f64>() / n as f64;
            let below = xs.iter().filter(|x| **x < 33000.0).count() as f64 / n as f64;
            assert!((mean - 33000.0).abs() < 60.0, "std {std}: mean {mean}");
            assert!((below - 0.5).abs() < 0.01, "std {std}: {below} below the middle");
        }
        // Narrow intervals far in a tail keep their exponential shape.
        let tail = Dist::Normal { mean: 0.0, std: 1.0, min: Some(10.0), max: Some(10.005) };
        let median = tail.quantile(0.5);
        let exact = 10.0 - (0.5f64 * (1.0 + (-10.0025f64 * 0.005).exp())).ln() / 10.0025;
        assert!((median - exact).abs() < 1e-6, "{median} vs {exact}");
    }

    #[test]
    fn quantiles_stay_in_support() {
        let d = Dist::Normal { mean: 1.0, std: 2.0, min: Some(0.5), max: Some(1.5) };
        for i in 1..100 {
            let v = d.quantile(i as f64 / 100.0);
            assert!((0.5..=1.5).contains(&v));
        }
        assert_eq!(Dist::Values(vec![1.0, 2.0, 3.0]).quantile(0.999), 3.0);
        let l = Dist::LogUniform([10.0, 1000.0]);
        assert!((l.quantile(0.5) - 100.0).abs() < 1e-9);
    }

    fn saltelli(runs: u64) -> Study {
        Study::parse(
            &format!(
                r#"
[study]
name = "s"
seed = 3
runs = {runs}
sampler = "saltelli"
[vary.wall_stiffness]
uniform = [6000.0, 60000.0]
[vary.stiffness_noise_std]
values = [0.0, 100.0, 200.0, 300.0]
[vary.force_noise_std]
log_uniform = [0.01, 1.0]
"#
            ),
            "s.toml",
        )
        .unwrap()
    }

    #[test]
    fn saltelli_rows_swap_one_column_and_share_the_noise_of_a() {
        let study = saltelli(16);
        let plan = Plan::new(&study);
        assert!((0..study.points).all(|p| seed_of(&study, p) == plan.seed(p)));
        assert_eq!(study.points, 16 * 6);
        assert_eq!(study.base_points(), Some(16));
        let plan = Plan::new(&study);
        for j in 0..16u64 {
            let p = |r: u64| j * 6 + r;
            let (a, b) = (plan.values(p(0)), plan.values(p(1)));
            for i in 0..3 {
                if i != 1 {
                    // (the discrete parameter may draw the same value twice)
                    assert_ne!(a[i], b[i], "base {j} parameter {i}");
                }
                let ab = plan.values(p(2 + i as u64));
                for c in 0..3 {
                    assert_eq!(ab[c], if c == i { b[c] } else { a[c] });
                }
                assert_eq!(plan.seed(p(2 + i as u64)), plan.seed(p(0)));
            }
            assert_eq!(plan.values(p(5)), a);
            assert_eq!(plan.seed(p(5)), plan.seed(p(1)));
            assert_ne!(plan.seed(p(0)), plan.seed(p(1)));
            assert!(plan.values(p(0))[1] % 100.0 == 0.0);
        }
        // Different base points differ; the study seed changes the scrambling.
        assert_ne!(plan.values(0), plan.values(6));
        let other = Plan::new(&Study { seed: 4, ..study.clone() });
        assert_ne!(plan.values(0), other.values(0));
    }

    #[test]
    fn saltelli_a_columns_are_stratified_like_a_sobol_net() {
        // 16 base points: every parameter's A column has one value in each of
        // the 16 equal-probability strata (a (0, m, s)-net property of Sobol').
        let study = saltelli(16);
        let plan = Plan::new(&study);
        let mut seen = [false; 16];
        for j in 0..16 {
            let v = plan.values(j * 6)[0];
            seen[((v - 6000.0) / 54000.0 * 16.0) as usize] = true;
        }
        assert!(seen.iter().all(|s| *s));
    }

    #[test]
    fn saltelli_refuses_bad_runs_and_too_few_parameters() {
        let text =
            |runs: u64, vary: &str| format!("[study]\nname = \"s\"\nruns = {runs}\nsampler = \"saltelli\"\n{vary}");
        let two = "[vary.wall_stiffness]\nuniform = [6000.0, 60000.0]\n[vary.force_noise_std]\nuniform = [0.0, 1.0]\n";
        let e = Study::parse(&text(1000, two), "s.toml").unwrap_err();
        assert_eq!(e.key, "study.runs");
        assert!(e.reason.contains("512 or 1024"), "{}", e.reason);
        let one = "[vary.wall_stiffness]\nuniform = [6000.0, 60000.0]\n";
        assert_eq!(Study::parse(&text(1024, one), "s.toml").unwrap_err().key, "study.sampler");
        assert_eq!(Study::parse(&text(1 << 17, two), "s.toml").unwrap_err().key, "study.runs");
        let bad = format!("{}[sensitivity]\nmetrics = [\"ss_error_rms\", \"nope\"]\n", text(64, two));
        let e = Study::parse(&bad, "s.toml").unwrap_err();
        assert_eq!(e.key, "sensitivity.metrics[1]");
        let ok = Study::parse(&text(64, two), "s.toml").unwrap();
        assert_eq!(ok.sensitivity.metrics, vec!["pass".to_string()]);
        // The resolved study loads back to itself (runs stays N).
        assert_eq!(Study::parse(&ok.resolved_toml(), "s.toml").unwrap().points, ok.points);
    }

    #[test]
    fn sobol_points_are_quasi_random_and_seeded() {
        let text = "[study]\nname = \"s\"\nruns = 64\nsampler = \"sobol\"\n[vary.wall_stiffness]\nuniform = [1000.0, 2000.0]\n";
        let study = Study::parse(text, "s.toml").unwrap();
        let plan = Plan::new(&study);
        let mut v: Vec<f64> = (0..64).map(|p| plan.values(p)[0]).collect();
        v.sort_by(f64::total_cmp);
        for (i, x) in v.iter().enumerate() {
            assert!(((*x - 1000.0) / 1000.0 * 64.0).floor() as usize == i, "point {i}: {x}");
        }
    }
}
