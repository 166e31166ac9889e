//! The signal chain every design shares (MODEL.md, "What the controller
//! does not know", steps 2 to 4): a delay of whole control samples, a
//! first-order low-pass, the engagement latch on the result, and the torque
//! clamp after the law.
//!
//! Both run on [`Real`] lanes, one run per lane, each lane with its own delay
//! and time constant, and compute in each lane the bits of a one-lane (`f64`)
//! signal chain.

use crate::model::real::{Real, lanes, mask};

/// A delay of `n_d` control samples on a two-component reading
/// `(f̂_x, f̂_y)`, per lane (the lanes of a batch may have different delays).
/// Before `t = 0` the readings are exactly `(0, 0)`.
///
/// The line keeps the last `L` readings, `L` the longest delay of its lanes.
/// Each lane's output is one of them, or the reading itself, moved whole
/// (a selection per distinct delay), so a lane returns exactly the bits a
/// one-lane line would.
#[derive(Clone, Debug)]
pub struct DelayLine<T: Real> {
    /// The last `L` readings; `ring[head]` is the one of `L` samples ago.
    ring: Vec<[T; 2]>,
    head: usize,
    /// Each delay `1 ≤ d ≤ L` some lane has, with the mask of those lanes;
    /// `None` as the mask when every lane has that delay.
    taps: Vec<(usize, Option<T::Mask>)>,
}

impl<T: Real> DelayLine<T> {
    /// A delay of `samples[l]` control periods on lane `l` (0: none).
    #[inline(always)]
    pub fn new(samples: &[usize]) -> Self {
        assert_eq!(samples.len(), T::LANES, "one delay per lane");
        let longest = samples.iter().copied().max().unwrap_or(0);
        let mut taps = Vec::new();
        for d in 1..=longest {
            if samples.iter().all(|&x| x == d) {
                taps.push((d, None));
            } else if samples.contains(&d) {
                taps.push((d, Some(mask::<T>(samples.iter().map(|&x| x == d)))));
            }
        }
        DelayLine { ring: vec![[T::splat(0.0); 2]; longest], head: 0, taps }
    }

    /// Takes the reading of sample `n` and returns, per lane, the one of
    /// sample `n − n_d`.
    #[inline(always)]
    pub fn push(&mut self, reading: [T; 2]) -> [T; 2] {
        let len = self.ring.len();
        if len == 0 {
            return reading;
        }
        let mut out = reading;
        for &(d, mask) in &self.taps {
            let old = self.ring[(self.head + len - d) % len];
            out = match mask {
                None => old,
                Some(m) => [T::select(m, old[0], out[0]), T::select(m, old[1], out[1])],
            };
        }
        self.ring[self.head] = reading;
        self.head = if self.head + 1 == len { 0 } else { self.head + 1 };
        out
    }
}

/// The first-order low-pass `f̄_n = f̄_{n−1} + α (f_n − f̄_{n−1})`, `f̄_{−1} = 0`,
/// `α = 1 − exp(−T_c / τ_f)`, on both components, per lane. A lane with
/// `τ_f = 0` passes its readings through bit for bit (α = 1, no arithmetic).
#[derive(Clone, Debug)]
pub struct LowPass<T: Real> {
    alpha: T,
    /// Which lanes filter: `None` when none do, `Some(None)` when all do.
    filtered: Option<Option<T::Mask>>,
    state: [T; 2],
}

/// The smoothing factor of a filter of time constant `tau` (s) sampled every
/// `period` (s), or `None` for no filter (`tau = 0`).
fn smoothing(tau: f64, period: f64) -> Option<f64> {
    (tau > 0.0).then(|| 1.0 - (-period / tau).exp())
}

impl<T: Real> LowPass<T> {
    /// A filter of time constant `taus[l]` (s) on lane `l`, sampled every
    /// `period` (s).
    #[inline(always)]
    pub fn new(taus: &[f64], period: f64) -> Self {
        assert_eq!(taus.len(), T::LANES, "one time constant per lane");
        let alpha = taus.iter().map(|&tau| smoothing(tau, period));
        let filtered = if taus.iter().all(|&tau| tau > 0.0) {
            Some(None)
        } else if taus.iter().any(|&tau| tau > 0.0) {
            Some(Some(mask::<T>(taus.iter().map(|&tau| tau > 0.0))))
        } else {
            None
        };
        LowPass { alpha: lanes(alpha.map(|a| a.unwrap_or(1.0))), filtered, state: [T::splat(0.0); 2] }
    }

    /// The smoothing factor α of each lane (1 without a filter).
    pub fn alpha(&self) -> T {
        self.alpha
    }

    /// Filters one reading.
    #[inline(always)]
    pub fn push(&mut self, reading: [T; 2]) -> [T; 2] {
        let Some(lanes) = self.filtered else {
            return reading;
        };
        let a = self.alpha;
        for (s, r) in self.state.iter_mut().zip(reading) {
            let next = *s + a * (r - *s);
            *s = match lanes {
                None => next,
                Some(m) => T::select(m, next, r),
            };
        }
        self.state
    }
}

/// The engagement latch (MODEL.md, "Controller"): `|f̄_x|` above the
/// contact threshold on `n_engage` consecutive samples engages the force
/// loop, which then stays engaged. Per lane, each with its own threshold and
/// count.
#[derive(Clone, Copy, Debug)]
pub struct Latch<T: Real> {
    threshold: T,
    samples: T,
    /// Consecutive samples above the threshold (in `f64`, exact to 2^53).
    above: T,
    engaged: T::Mask,
}

impl<T: Real> Latch<T> {
    /// A latch of `(threshold, n_engage)` per lane, not engaged.
    #[inline(always)]
    pub fn new(lanes_of: &[(f64, u32)]) -> Self {
        let z = T::splat(0.0);
        Latch {
            threshold: lanes(lanes_of.iter().map(|l| l.0)),
            samples: lanes(lanes_of.iter().map(|l| f64::from(l.1))),
            above: z,
            engaged: z.gt(z),
        }
    }

    /// Takes this sample's `f̄_x`; returns the lanes that engaged at it
    /// (bit `l` for lane `l`).
    #[inline(always)]
    pub fn update(&mut self, fbar_x: T) -> u32 {
        let zero = T::splat(0.0);
        let waiting = !self.engaged;
        let above = T::select(crate::model::real::abs(fbar_x).gt(self.threshold), self.above + T::splat(1.0), zero);
        self.above = T::select(waiting, above, self.above);
        let before = T::mask_bits(self.engaged);
        self.engaged = self.engaged | (waiting & self.above.ge(self.samples));
        T::mask_bits(self.engaged) & !before
    }

    /// The engaged lanes.
    #[inline(always)]
    pub fn engaged(&self) -> T::Mask {
        self.engaged
    }
}

/// `u` clamped to `±max` per joint and lane (after the full law, MODEL.md
/// step 4).
#[inline(always)]
pub fn clamp<T: Real>(u: [T; 3], max: &[T; 3]) -> [T; 3] {
    crate::model::real::array(|i| {
        let (hi, lo) = (max[i], -max[i]);
        T::select(u[i].gt(hi), hi, T::select(u[i].lt(lo), lo, u[i]))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_returns_the_reading_of_n_d_samples_ago_and_zero_before_start() {
        let mut d = DelayLine::<f64>::new(&[3]);
        let out: Vec<f64> = (1..=7).map(|n| d.push([n as f64, -(n as f64)])[0]).collect();
        assert_eq!(out, [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0]);
        let mut none = DelayLine::<f64>::new(&[0]);
        assert_eq!(none.push([0.1, 0.2]), [0.1, 0.2]);
        let mut one = DelayLine::<f64>::new(&[1]);
        assert_eq!(one.push([5.0, 6.0]), [0.0, 0.0]);
        assert_eq!(one.push([7.0, 8.0]), [5.0, 6.0]);
    }

    #[test]
    fn low_pass_step_response_is_the_sampled_exponential() {
        // A unit step from f̄_{−1} = 0: f̄_n = 1 − (1 − α)^(n+1) = 1 − e^(−(n+1) T_c / τ).
        let (tau, tc) = (0.02, 0.001);
        let mut f = LowPass::<f64>::new(&[tau], tc);
        for n in 0..100 {
            let y = f.push([1.0, 2.0]);
            let exact = 1.0 - (-((n + 1) as f64) * tc / tau).exp();
            assert!((y[0] - exact).abs() < 1e-12, "n = {n}: {} vs {exact}", y[0]);
            assert!((y[1] - 2.0 * exact).abs() < 1e-12);
        }
        let mut off = LowPass::<f64>::new(&[0.0], tc);
        assert_eq!(off.alpha(), 1.0);
        let x = [0.1 + 0.2, -3.7e-5];
        assert_eq!(off.push(x), x);
    }

    /// Runs a reading sequence through lanes of `delays` and `taus` and
    /// through one-lane chains of each, and compares the bits.
    fn lanes_match_one_lane_chains<T: Real>(delays: &[usize], taus: &[f64]) {
        let tc = 0.001;
        let mut delay = DelayLine::<T>::new(delays);
        let mut filter = LowPass::<T>::new(taus, tc);
        let mut one: Vec<(DelayLine<f64>, LowPass<f64>)> =
            (0..T::LANES).map(|l| (DelayLine::new(&[delays[l]]), LowPass::new(&[taus[l]], tc))).collect();
        for n in 0..60 {
            let reading = |l: usize| [(n * (l + 3)) as f64 * 0.37 - 5.0, 0.1 * (n % 7) as f64 - 0.01 * l as f64];
            let raw =
                [lanes::<T>((0..T::LANES).map(|l| reading(l)[0])), lanes::<T>((0..T::LANES).map(|l| reading(l)[1]))];
            let out = filter.push(delay.push(raw));
            for (l, (d, f)) in one.iter_mut().enumerate() {
                let want = f.push(d.push(reading(l)));
                for c in 0..2 {
                    assert_eq!(out[c].lane(l).to_bits(), want[c].to_bits(), "sample {n}, lane {l}, component {c}");
                }
            }
        }
    }

    #[test]
    fn each_lane_has_its_own_delay_and_filter() {
        use crate::model::real::{F64x4, F64x8};
        lanes_match_one_lane_chains::<F64x8>(
            &[0, 1, 3, 3, 2, 0, 5, 1],
            &[0.0, 0.005, 0.0, 0.02, 0.001, 0.0, 0.0, 0.01],
        );
        lanes_match_one_lane_chains::<F64x8>(&[2; 8], &[0.004; 8]);
        lanes_match_one_lane_chains::<F64x4>(&[0; 4], &[0.0; 4]);
        lanes_match_one_lane_chains::<F64x4>(&[0, 0, 4, 0], &[0.0, 0.0, 0.0, 0.003]);
    }
}
