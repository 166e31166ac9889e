//! Classic fixed-step fourth-order Runge–Kutta.

use crate::model::real::{Real, array};

/// A right-hand side `ẋ = f(x)` that also returns a side value (e.g. the
/// wall penetration it computed).
///
/// Closures are systems. The simulation kernel passes a struct whose
/// [`System::deriv`] is `#[inline(always)]`: unlike a closure's body, it is
/// then compiled inside each per-target instantiation of the kernel (a
/// closure called three times may be left out of line, compiled for the
/// baseline instruction set).
pub trait System<T: Real, const N: usize> {
    /// The side value.
    type Aux;
    /// `(ẋ, side value)` at `x`.
    fn deriv(&mut self, x: &[T; N]) -> ([T; N], Self::Aux);
}

impl<T: Real, A, const N: usize, F: FnMut(&[T; N]) -> ([T; N], A)> System<T, N> for F {
    type Aux = A;
    #[inline(always)]
    fn deriv(&mut self, x: &[T; N]) -> ([T; N], A) {
        self(x)
    }
}

/// One RK4 step of `ẋ = f(x)` from `x` with step `h`.
///
/// `f` returns the derivative and a side value; the side value of the first
/// stage, which is evaluated at `x` itself, is returned with the new state so
/// that callers observe the grid point without evaluating the model again.
/// `first` may supply that first stage when it is already known.
#[inline(always)]
pub fn step<T: Real, const N: usize, S: System<T, N>>(
    x: &[T; N],
    h: T,
    first: ([T; N], S::Aux),
    mut f: S,
) -> ([T; N], S::Aux) {
    let half = T::splat(0.5) * h;
    let (k1, aux) = first;
    let x2: [T; N] = array(|i| x[i] + half * k1[i]);
    let (k2, _) = f.deriv(&x2);
    let x3: [T; N] = array(|i| x[i] + half * k2[i]);
    let (k3, _) = f.deriv(&x3);
    let x4: [T; N] = array(|i| x[i] + h * k3[i]);
    let (k4, _) = f.deriv(&x4);
    let sixth = h / T::splat(6.0);
    let two = T::splat(2.0);
    (array(|i| x[i] + sixth * (k1[i] + two * (k2[i] + k3[i]) + k4[i])), aux)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Error at t = 2 of the oscillator ẍ = −ω² x (known solution cos ωt).
    fn oscillator_error(steps: usize) -> f64 {
        let w = 3.0;
        let h = 2.0 / steps as f64;
        let f = |x: &[f64; 2]| ([x[1], -w * w * x[0]], ());
        let mut x = [1.0, 0.0];
        for _ in 0..steps {
            x = step(&x, h, f(&x), f).0;
        }
        ((x[0] - (2.0 * w).cos()).powi(2) + (x[1] + w * (2.0 * w).sin()).powi(2)).sqrt()
    }

    #[test]
    fn converges_at_fourth_order() {
        let errs: Vec<f64> = [50, 100, 200, 400].iter().map(|&n| oscillator_error(n)).collect();
        for w in errs.windows(2) {
            let order = (w[0] / w[1]).log2();
            assert!((order - 4.0).abs() < 0.15, "observed order {order} from {errs:?}");
        }
    }

    #[test]
    fn is_exact_for_cubic_time_polynomials() {
        // ẋ = 3 t² with t as a state: RK4 integrates polynomials up to degree 3 exactly.
        let f = |x: &[f64; 2]| ([3.0 * x[1] * x[1], 1.0], ());
        let mut x = [0.0, 0.0];
        for _ in 0..7 {
            x = step(&x, 0.3, f(&x), f).0;
        }
        assert!((x[0] - 2.1f64.powi(3)).abs() < 1e-12);
    }
}
