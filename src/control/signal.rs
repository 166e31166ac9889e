//! What happens to a force reading between the sensor and the control law
//! (MODEL.md, "What the controller does not know", steps 2 and 3): a delay of
//! whole control samples, then a first-order low-pass.

/// A delay of `n_d` control samples on a two-component reading
/// `(f̂_x, f̂_y)`. Before `t = 0` the readings are exactly `(0, 0)`.
#[derive(Clone, Debug)]
pub struct DelayLine {
    buffer: Vec<[f64; 2]>,
    head: usize,
}

impl DelayLine {
    /// A delay of `samples` control periods (0: none).
    pub fn new(samples: usize) -> Self {
        DelayLine { buffer: vec![[0.0; 2]; samples], head: 0 }
    }

    /// Takes the reading of sample `n` and returns the one of sample `n − n_d`.
    #[inline]
    pub fn push(&mut self, reading: [f64; 2]) -> [f64; 2] {
        if self.buffer.is_empty() {
            return reading;
        }
        let out = std::mem::replace(&mut self.buffer[self.head], reading);
        self.head = if self.head + 1 == self.buffer.len() { 0 } else { self.head + 1 };
        out
    }
}

/// The first-order low-pass `f̄_n = f̄_{n−1} + α (f_n − f̄_{n−1})`, `f̄_{−1} = 0`,
/// `α = 1 − exp(−T_c / τ_f)`, on both components. With `τ_f = 0` it is the
/// identity (`α = 1`), passing readings through bit for bit.
#[derive(Clone, Debug)]
pub struct LowPass {
    alpha: Option<f64>,
    state: [f64; 2],
}

impl LowPass {
    /// A filter of time constant `tau` (s) sampled every `period` (s).
    pub fn new(tau: f64, period: f64) -> Self {
        let alpha = (tau > 0.0).then(|| 1.0 - (-period / tau).exp());
        LowPass { alpha, state: [0.0; 2] }
    }

    /// The smoothing factor α (1 without a filter).
    pub fn alpha(&self) -> f64 {
        self.alpha.unwrap_or(1.0)
    }

    /// Filters one reading.
    #[inline]
    pub fn push(&mut self, reading: [f64; 2]) -> [f64; 2] {
        let Some(a) = self.alpha else {
            return reading;
        };
        for (s, r) in self.state.iter_mut().zip(reading) {
            *s += a * (r - *s);
        }
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_returns_the_reading_of_n_d_samples_ago_and_zero_before_start() {
        let mut d = DelayLine::new(3);
        let out: Vec<f64> = (1..=7).map(|n| d.push([n as f64, -(n as f64)])[0]).collect();
        assert_eq!(out, [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0]);
        let mut none = DelayLine::new(0);
        assert_eq!(none.push([0.1, 0.2]), [0.1, 0.2]);
        let mut one = DelayLine::new(1);
        assert_eq!(one.push([5.0, 6.0]), [0.0, 0.0]);
        assert_eq!(one.push([7.0, 8.0]), [5.0, 6.0]);
    }

    #[test]
    fn low_pass_step_response_is_the_sampled_exponential() {
        // A unit step from f̄_{−1} = 0: f̄_n = 1 − (1 − α)^(n+1) = 1 − e^(−(n+1) T_c / τ).
        let (tau, tc) = (0.02, 0.001);
        let mut f = LowPass::new(tau, tc);
        for n in 0..100 {
            let y = f.push([1.0, 2.0]);
            let exact = 1.0 - (-((n + 1) as f64) * tc / tau).exp();
            assert!((y[0] - exact).abs() < 1e-12, "n = {n}: {} vs {exact}", y[0]);
            assert!((y[1] - 2.0 * exact).abs() < 1e-12);
        }
        let mut off = LowPass::new(0.0, tc);
        assert_eq!(off.alpha(), 1.0);
        let x = [0.1 + 0.2, -3.7e-5];
        assert_eq!(off.push(x), x);
    }
}
