//! The most double-precision operations per second a core can do on each
//! SIMD path: independent multiply and add chains, nothing else.
//!
//! [`arithmetic_chains`] runs as many independent multiply chains and add
//! chains side by side as the path's registers hold (eight of each in
//! `zmm` registers for `avx512`, seven in `ymm` for `avx2`, seven in `xmm`
//! for `portable`), compiled for the path's instruction set like the kernel.
//! Each chain waits only on itself, and that many in flight cover the
//! latency of the multiply and add units of the x86 cores in use (2–4
//! cycles, two units of each or two shared), so the loop runs at the CPU's
//! issue rate for separate multiplies and adds: the peak of a kernel that,
//! like this one, never fuses them. `benches/peak.rs` times it and sets the
//! kernel's operations per second against it.

use super::simd::SimdPath;
use crate::model::real::{Lanes, Real, array};

/// Independent chains of each kind on the `avx512` path (more leave LLVM
/// shuffling registers inside the loop).
pub const CHAINS_AVX512: usize = 8;
/// Independent chains of each kind on the `avx2` and `portable` paths (16
/// registers, two of which hold the factor and the step).
pub const CHAINS: usize = 7;

/// `rounds` rounds of one multiply and one add on each of [`CHAINS`]
/// ([`CHAINS_AVX512`]) independent chains per kind, on one register of
/// `path`'s lanes: the operations done (lane operations,
/// `2 · chains · lanes · rounds`) and a
/// checksum (of the first and the last lane) that keeps the work from being
/// optimised away.
///
/// # Panics
/// When the CPU cannot run `path`.
pub fn arithmetic_chains(path: SimdPath, rounds: u64) -> (u64, f64) {
    assert!(path.available(), "this CPU cannot run the {path} path");
    match path {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `path.available()` checked that the CPU has AVX-512F.
        SimdPath::Avx512 => unsafe { chains_avx512(rounds) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, AVX2.
        SimdPath::Avx2 => unsafe { chains_avx2(rounds) },
        _ => chains_portable(rounds),
    }
}

#[inline(always)]
fn chains<T: Real, const N: usize>(rounds: u64) -> (u64, f64) {
    // A factor and a step that keep every chain finite and normal for 10^12
    // rounds (the product grows by e^0.91, the sum by 10^-3), hidden from
    // the optimiser (a factor of exactly 1 would be folded away).
    let (m, a) = std::hint::black_box((1.0 + 2f64.powi(-40), 1e-15));
    let (m, a) = (T::splat(m), T::splat(a));
    let mut x: [T; N] = array(|i| T::splat(1.0 + i as f64 * 1e-3));
    let mut y: [T; N] = array(|i| T::splat(i as f64));
    for _ in 0..rounds {
        let mut i = 0;
        while i < N {
            x[i] *= m;
            y[i] += a;
            i += 1;
        }
    }
    let mut sum = 0.0;
    for i in 0..N {
        sum += x[i].lane(0) + y[i].lane(T::LANES - 1);
    }
    (2 * N as u64 * T::LANES as u64 * rounds, sum)
}

/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn chains_avx512(rounds: u64) -> (u64, f64) {
    chains::<crate::model::x86::Avx512x8, CHAINS_AVX512>(rounds)
}

/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn chains_avx2(rounds: u64) -> (u64, f64) {
    chains::<crate::model::x86::Avx2x4, CHAINS>(rounds)
}

#[inline(never)]
fn chains_portable(rounds: u64) -> (u64, f64) {
    chains::<Lanes<2>, CHAINS>(rounds)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_path_does_the_same_arithmetic() {
        // Each lane does the same chains, so the checksum (the first and
        // the last lane) is the scalar chains', on every path.
        for p in SimdPath::ALL.into_iter().filter(|p| p.available()) {
            let (ops, sum) = arithmetic_chains(p, 1000);
            let (ops1, one) =
                if p == SimdPath::Avx512 { chains::<f64, CHAINS_AVX512>(1000) } else { chains::<f64, CHAINS>(1000) };
            let lanes = ops / ops1;
            assert_eq!(ops % ops1, 0);
            assert!(matches!(lanes, 2 | 4 | 8), "{p}: {lanes} lanes");
            assert_eq!(sum, one, "{p}");
        }
    }
}
