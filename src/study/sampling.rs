//! Per-run seeds and the sampling of varied parameters.
//!
//! A study's runs are numbered point-major: run `i` is sample point
//! `i / G` under gain set `i % G` (`G` gain sets). A point's seed is a pure
//! function of (study seed, point): `splitmix64(splitmix64(seed) ^ point)`.
//! From it come two independent ChaCha8 streams: stream 0 draws the point's
//! parameters, stream 1 the sensor noise. All gain sets of a point therefore
//! meet the same wall and the same noise sequence (common random numbers),
//! which makes gain sets directly comparable run by run.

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

impl Dist {
    /// The value at quantile `u ∈ (0, 1)`.
    pub fn quantile(&self, u: f64) -> f64 {
        match self {
            Dist::Uniform([a, b]) => a + u * (b - a),
            Dist::LogUniform([a, b]) => (a.ln() + u * (b.ln() - a.ln())).exp(),
            Dist::Normal { mean, std, min, max } => {
                let lo = normal_cdf(min.map_or(f64::NEG_INFINITY, |m| (m - mean) / std));
                let hi = normal_cdf(max.map_or(f64::INFINITY, |m| (m - mean) / std));
                let p = (lo + u * (hi - lo)).clamp(1e-300, 1.0 - 1e-16);
                let v = mean + std * normal_quantile(p);
                v.clamp(min.unwrap_or(f64::NEG_INFINITY), max.unwrap_or(f64::INFINITY))
            }
            Dist::Values(v) => v[((u * v.len() as f64) as usize).min(v.len() - 1)],
        }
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
    base: Scenario,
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
            base: study.scenario.clone(),
        }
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
}
