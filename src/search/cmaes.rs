//! CMA-ES with IPOP restarts on the unit box `[0, 1]^d`, maximizing.
//!
//! The algorithm is Hansen's (2016 tutorial, "The CMA Evolution Strategy"),
//! with these choices:
//!
//! - **Bounds.** A sample outside the box is clamped onto it and the
//!   clamped point is the one evaluated *and* used in the update
//!   (Lamarckian repair), so an optimum on a face or a corner is reached
//!   exactly and the mean never leaves the box.
//! - **Restarts (IPOP).** A run ends when its step size is below
//!   [`TOL_X`] of the box, when its best value has not improved by more than
//!   [`TOL_FUN`] over `10 + ⌈30 d / λ⌉` generations (a flat region), or when
//!   its covariance is ill-conditioned; the next run starts at a uniform
//!   random point with twice the population. The budget is counted in
//!   evaluations; the last generation is cut short to fit it exactly.
//! - **Determinism.** Every random number comes from the ChaCha8 RNG handed
//!   in, each generation is asked for as one batch, and ties are broken by
//!   sample index, so a search is a pure function of (objective, seed).

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::objective::{Objective, ObjectiveError};

/// Step size (relative to the box) below which a run restarts.
pub const TOL_X: f64 = 1e-4;
/// Improvement of the best value below which a run has stagnated.
pub const TOL_FUN: f64 = 1e-12;
/// Initial step size of every run (relative to the box).
pub const SIGMA0: f64 = 0.3;

/// One evaluated point of a search.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluated {
    /// The point in `[0, 1]^d`.
    pub u: Vec<f64>,
    /// Its objective (larger is worse for the controller).
    pub value: f64,
}

/// Maximizes `f` over `[0, 1]^d` with IPOP-CMA-ES within `budget`
/// evaluations. `f` receives each generation as one batch and returns one
/// value per point (NaN counts as −∞), or an error, which ends the search.
/// Returns every evaluation in order.
pub fn maximize(
    d: usize,
    budget: usize,
    rng: &mut ChaCha8Rng,
    f: &mut dyn Objective<Point = Vec<f64>>,
) -> Result<Vec<Evaluated>, ObjectiveError> {
    maximize_from(d, budget, None, rng, f)
}

/// [`maximize`] with the first run's mean at `start` (clamped onto the box)
/// instead of the box's centre; restarts start at random points as before.
pub fn maximize_from(
    d: usize,
    budget: usize,
    start: Option<&[f64]>,
    rng: &mut ChaCha8Rng,
    f: &mut dyn Objective<Point = Vec<f64>>,
) -> Result<Vec<Evaluated>, ObjectiveError> {
    assert!(d >= 1, "at least one dimension");
    let first: Vec<f64> = start.map_or_else(|| vec![0.5; d], |s| s.iter().map(|x| x.clamp(0.0, 1.0)).collect());
    let mut out: Vec<Evaluated> = Vec::with_capacity(budget);
    let base_lambda = 4 + (3.0 * (d as f64).ln()).floor() as usize;
    let mut restart = 0u32;
    while out.len() < budget {
        let lambda = base_lambda << restart.min(20);
        let start: Vec<f64> = if restart == 0 { first.clone() } else { (0..d).map(|_| rng.random::<f64>()).collect() };
        let mut run = Run::new(d, lambda, start);
        loop {
            let left = budget - out.len();
            if left == 0 {
                break;
            }
            let (xs, ys) = run.ask(rng);
            let take = left.min(lambda);
            let values: Vec<f64> =
                f.evaluate(&xs[..take])?.into_iter().map(|v| if v.is_nan() { f64::NEG_INFINITY } else { v }).collect();
            assert_eq!(values.len(), take, "the objective returns one value per point");
            for (x, v) in xs.iter().zip(&values) {
                out.push(Evaluated { u: x.clone(), value: *v });
            }
            if take < lambda {
                break;
            }
            if !run.tell(&ys, &values) {
                break;
            }
        }
        restart += 1;
    }
    Ok(out)
}

/// One CMA-ES run (between restarts).
struct Run {
    n: usize,
    lambda: usize,
    weights: Vec<f64>,
    mu_eff: f64,
    c_sigma: f64,
    d_sigma: f64,
    c_c: f64,
    c_1: f64,
    c_mu: f64,
    chi_n: f64,
    mean: DVector<f64>,
    sigma: f64,
    c: DMatrix<f64>,
    b: DMatrix<f64>,
    diag: DVector<f64>,
    p_sigma: DVector<f64>,
    p_c: DVector<f64>,
    generation: u64,
    history: Vec<f64>,
}

impl Run {
    fn new(n: usize, lambda: usize, start: Vec<f64>) -> Run {
        let nf = n as f64;
        let mu = lambda / 2;
        let raw: Vec<f64> = (0..mu).map(|i| (mu as f64 + 0.5).ln() - ((i + 1) as f64).ln()).collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu = (1.0 - c_1).min(2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff)).max(0.0);
        Run {
            n,
            lambda,
            weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n: nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf)),
            mean: DVector::from_vec(start),
            sigma: SIGMA0,
            c: DMatrix::identity(n, n),
            b: DMatrix::identity(n, n),
            diag: DVector::from_element(n, 1.0),
            p_sigma: DVector::zeros(n),
            p_c: DVector::zeros(n),
            generation: 0,
            history: Vec::new(),
        }
    }

    /// λ points (clamped into the box) and their steps `y = (x − m) / σ`.
    fn ask(&self, rng: &mut ChaCha8Rng) -> (Vec<Vec<f64>>, Vec<DVector<f64>>) {
        let mut xs = Vec::with_capacity(self.lambda);
        let mut ys = Vec::with_capacity(self.lambda);
        for _ in 0..self.lambda {
            let z = DVector::from_fn(self.n, |_, _| rng.sample::<f64, _>(StandardNormal));
            let y = &self.b * z.component_mul(&self.diag);
            let x: Vec<f64> = (0..self.n).map(|i| (self.mean[i] + self.sigma * y[i]).clamp(0.0, 1.0)).collect();
            let y_repaired = DVector::from_fn(self.n, |i, _| (x[i] - self.mean[i]) / self.sigma);
            xs.push(x);
            ys.push(y_repaired);
        }
        (xs, ys)
    }

    /// Updates the distribution from one full generation; false when the run
    /// should end (converged, stagnated or ill-conditioned).
    fn tell(&mut self, ys: &[DVector<f64>], values: &[f64]) -> bool {
        let n = self.n as f64;
        let mut order: Vec<usize> = (0..values.len()).collect();
        order.sort_by(|&a, &b| values[b].total_cmp(&values[a]).then(a.cmp(&b)));
        let mu = self.weights.len();
        let mut y_w = DVector::zeros(self.n);
        for (w, &i) in self.weights.iter().zip(&order[..mu]) {
            y_w += &ys[i] * *w;
        }
        self.mean += &y_w * self.sigma;
        for i in 0..self.n {
            self.mean[i] = self.mean[i].clamp(0.0, 1.0);
        }
        // C^{-1/2} y_w = B D^{-1} Bᵀ y_w.
        let inv_sqrt = &self.b * (self.b.transpose() * &y_w).component_div(&self.diag);
        self.p_sigma = &self.p_sigma * (1.0 - self.c_sigma)
            + inv_sqrt * (self.c_sigma * (2.0 - self.c_sigma) * self.mu_eff).sqrt();
        self.generation += 1;
        let norm = self.p_sigma.norm();
        let denom = (1.0 - (1.0 - self.c_sigma).powi(2 * self.generation.min(1 << 20) as i32)).sqrt();
        let h_sigma = if norm / denom < (1.4 + 2.0 / (n + 1.0)) * self.chi_n { 1.0 } else { 0.0 };
        self.p_c = &self.p_c * (1.0 - self.c_c) + &y_w * (h_sigma * (self.c_c * (2.0 - self.c_c) * self.mu_eff).sqrt());
        let mut rank_mu = DMatrix::zeros(self.n, self.n);
        for (w, &i) in self.weights.iter().zip(&order[..mu]) {
            rank_mu += &ys[i] * ys[i].transpose() * *w;
        }
        let rank_one = &self.p_c * self.p_c.transpose();
        let keep = 1.0 - self.c_1 - self.c_mu + (1.0 - h_sigma) * self.c_1 * self.c_c * (2.0 - self.c_c);
        self.c = &self.c * keep + rank_one * self.c_1 + rank_mu * self.c_mu;
        self.c = (&self.c + self.c.transpose()) * 0.5;
        self.sigma *= ((self.c_sigma / self.d_sigma) * (norm / self.chi_n - 1.0)).exp();
        self.sigma = self.sigma.min(1.0);
        let eig = SymmetricEigen::new(self.c.clone());
        self.b = eig.eigenvectors;
        self.diag = eig.eigenvalues.map(|l| l.max(1e-30).sqrt());

        // Stopping criteria.
        self.history.push(values[order[0]]);
        let max_d = self.diag.max();
        let min_d = self.diag.min();
        if self.sigma * (0..self.n).map(|i| self.c[(i, i)].sqrt()).fold(0.0, f64::max) < TOL_X {
            return false;
        }
        if (max_d / min_d).powi(2) > 1e14 || !self.sigma.is_finite() {
            return false;
        }
        let window = 10 + (30.0 * n / self.lambda as f64).ceil() as usize;
        if self.history.len() > window {
            let recent = &self.history[self.history.len() - window..];
            let (lo, hi) = recent.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(*v), h.max(*v)));
            let spread = values.iter().fold(0.0f64, |m, v| m.max((v - values[order[0]]).abs()));
            if (hi - lo) <= TOL_FUN && spread <= TOL_FUN {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::objective::Batch;
    use rand::SeedableRng;

    fn best(evals: &[Evaluated]) -> &Evaluated {
        evals.iter().fold(&evals[0], |b, e| if e.value > b.value { e } else { b })
    }

    #[test]
    fn from_a_start_point_it_finds_an_interior_and_a_corner_minimum() {
        use rand::SeedableRng;
        // Tuning minimizes: maximize the negated objective, from the start gains' point.
        for (opt, start) in [([0.62, 0.31, 0.77], [0.1, 0.9, 0.2]), ([1.0, 0.0, 1.0], [0.5, 0.5, 0.5])] {
            let f = |xs: &[Vec<f64>]| -> Vec<f64> {
                xs.iter()
                    .map(|x| -x.iter().zip(opt).map(|(v, o)| (v - o) * (v - o) + 0.1 * (v - o).abs()).sum::<f64>())
                    .collect()
            };
            let evals =
                maximize_from(3, 300, Some(&start), &mut ChaCha8Rng::seed_from_u64(4), &mut Batch { dims: 3, f })
                    .unwrap();
            assert_eq!(evals.len(), 300);
            assert_eq!(evals[0].u.len(), 3);
            let b = best(&evals);
            assert!(b.u.iter().zip(opt).all(|(v, o)| (v - o).abs() < 0.01), "{:?} vs {opt:?}", b.u);
        }
    }

    #[test]
    fn the_budget_is_spent_exactly_and_deterministically() {
        let f = |xs: &[Vec<f64>]| xs.iter().map(|x| -x.iter().map(|v| (v - 0.3).powi(2)).sum::<f64>()).collect();
        let a = maximize(3, 157, &mut ChaCha8Rng::seed_from_u64(4), &mut Batch { dims: 3, f }).unwrap();
        let b = maximize(3, 157, &mut ChaCha8Rng::seed_from_u64(4), &mut Batch { dims: 3, f }).unwrap();
        assert_eq!(a.len(), 157);
        assert_eq!(a, b);
        assert!(a.iter().all(|e| e.u.iter().all(|v| (0.0..=1.0).contains(v))));
    }

    #[test]
    fn a_sphere_converges_to_its_centre() {
        let c = [0.21, 0.83];
        let f = |xs: &[Vec<f64>]| xs.iter().map(|x| -((x[0] - c[0]).powi(2) + (x[1] - c[1]).powi(2))).collect();
        let evals = maximize(2, 400, &mut ChaCha8Rng::seed_from_u64(1), &mut Batch { dims: 2, f }).unwrap();
        let b = best(&evals);
        assert!((b.u[0] - c[0]).abs() < 1e-3 && (b.u[1] - c[1]).abs() < 1e-3, "{:?}", b.u);
    }

    #[test]
    fn a_flat_objective_restarts_with_larger_populations() {
        let mut sizes = Vec::new();
        let f = |xs: &[Vec<f64>]| {
            sizes.push(xs.len());
            vec![0.0; xs.len()]
        };
        let evals = maximize(2, 600, &mut ChaCha8Rng::seed_from_u64(2), &mut Batch { dims: 2, f }).unwrap();
        assert_eq!(evals.len(), 600);
        assert!(sizes.contains(&12) && sizes.contains(&24), "{sizes:?}");
    }
}
