//! Which SIMD path runs the batch kernel, chosen at run time.
//!
//! The binary is built for baseline x86-64 (no `target-cpu` flag), and the
//! batch kernel ([`super::run`]'s `run_lanes`, generic over
//! [`Real`](crate::model::real::Real)) is instantiated three times:
//!
//! - [`SimdPath::Avx512`]: sixteen lanes, two `zmm` registers per value
//!   ([`Twice`](crate::model::real::Twice) of `model::x86::Avx512x8`, AVX-512F
//!   intrinsics, `k`-register masks), inside a function compiled with
//!   `#[target_feature(enable = "avx512f")]` (and an eight-lane one for
//!   partial batches of five to eight runs);
//! - [`SimdPath::Avx2`]: eight lanes, two `ymm` registers per value
//!   ([`Twice`](crate::model::real::Twice) of `model::x86::Avx2x4`), inside
//!   an `avx2` function (and a four-lane one for partial batches of four
//!   runs or fewer);
//! - [`SimdPath::Portable`]: four lanes as a plain array
//!   ([`Lanes<4>`](crate::model::real::Lanes)) at the baseline instruction set
//!   (SSE2 on x86-64), for any CPU.
//!
//! Every lane operation is `#[inline(always)]`, so the whole kernel compiles
//! into its one `#[target_feature]` function and each operation is one
//! instruction (a test disassembles the kernels and fails on any lane
//! operation left out of line).
//!
//! The fastest path the CPU has is chosen once, at first use, with
//! `is_x86_feature_detected!`; the environment variable
//! [`SIMD_ENV`] (`avx512`, `avx2` or `portable`) forces one.
//!
//! Every path computes the same bits. Each lane does the same element-wise
//! IEEE-754 operations (`+ − × ÷ √`, ordered comparisons, selection), which
//! have one correctly rounded result whatever the vector width, and no path
//! ever fuses a multiply and an add: Rust never allows LLVM to contract
//! `a * b + c` into an FMA, and the kernel calls no `mul_add`. (AVX-512F
//! implies the FMA instructions exist; the `no_fma_in_the_kernel` test
//! disassembles the kernels and fails on any `vfmadd`.) The elementary
//! functions outside the kernel (`exp`, `ln`, ...) come from the libm crate,
//! not from glibc's CPU-dependent builds (`model::libm`). So a study's tables
//! are byte-identical whichever path, and whichever x86-64 CPU, ran.

use std::sync::OnceLock;

/// The environment variable that forces a SIMD path: `avx512`, `avx2` or
/// `portable`.
pub const SIMD_ENV: &str = "FORCESWEEP_SIMD";

/// One instantiation of the batch kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SimdPath {
    /// Sixteen `f64` lanes on AVX-512F (x86-64-v4).
    Avx512,
    /// Eight `f64` lanes on AVX2 (x86-64-v3).
    Avx2,
    /// Four `f64` lanes at the baseline instruction set.
    Portable,
}

/// Why a SIMD path cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SimError {
    /// [`SIMD_ENV`] names no path.
    #[error("{SIMD_ENV}={0:?}: expected one of avx512, avx2, portable")]
    UnknownPath(String),
    /// [`SIMD_ENV`] names a path this CPU cannot run (it would die on an
    /// illegal instruction).
    #[error("{SIMD_ENV}={}: this CPU has no {} (the fastest it has is {})", path.name(), path.name(), fastest.name())]
    PathUnavailable {
        /// The path asked for.
        path: SimdPath,
        /// The fastest this CPU has.
        fastest: SimdPath,
    },
}

impl SimdPath {
    /// Every path, fastest first.
    pub const ALL: [SimdPath; 3] = [SimdPath::Avx512, SimdPath::Avx2, SimdPath::Portable];

    /// The name used by [`SIMD_ENV`] and recorded in manifests.
    pub fn name(self) -> &'static str {
        match self {
            SimdPath::Avx512 => "avx512",
            SimdPath::Avx2 => "avx2",
            SimdPath::Portable => "portable",
        }
    }

    /// The path called `name` (see [`SimdPath::name`]).
    pub fn parse(name: &str) -> Option<SimdPath> {
        SimdPath::ALL.into_iter().find(|p| p.name() == name.trim().to_ascii_lowercase())
    }

    /// Runs advanced in lock-step by one kernel call.
    pub fn lanes(self) -> usize {
        match self {
            SimdPath::Avx512 => 16,
            SimdPath::Avx2 => 8,
            SimdPath::Portable => 4,
        }
    }

    /// Whether this CPU (and its operating system) can run the path.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            SimdPath::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            SimdPath::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(not(target_arch = "x86_64"))]
            SimdPath::Avx512 | SimdPath::Avx2 => false,
            SimdPath::Portable => true,
        }
    }

    /// The fastest path this CPU can run.
    pub fn detect() -> SimdPath {
        SimdPath::ALL.into_iter().find(|p| p.available()).unwrap_or(SimdPath::Portable)
    }

    /// The path named by `forced` (the value of [`SIMD_ENV`]), or the fastest
    /// the CPU has when it is `None` or empty. Errs on an unknown name and on
    /// a path this CPU cannot run (it would die on an illegal instruction).
    pub fn choose(forced: Option<&str>) -> Result<SimdPath, SimError> {
        match forced.map(str::trim).filter(|s| !s.is_empty()) {
            None => Ok(SimdPath::detect()),
            Some(name) => {
                let path = SimdPath::parse(name).ok_or_else(|| SimError::UnknownPath(name.to_string()))?;
                if path.available() {
                    Ok(path)
                } else {
                    Err(SimError::PathUnavailable { path, fastest: SimdPath::detect() })
                }
            }
        }
    }

    /// The path of [`SIMD_ENV`] (or the fastest), read once per process.
    pub fn from_env() -> Result<SimdPath, SimError> {
        static CHOSEN: OnceLock<Result<SimdPath, SimError>> = OnceLock::new();
        CHOSEN.get_or_init(|| SimdPath::choose(std::env::var(SIMD_ENV).ok().as_deref())).clone()
    }

    /// The path batches run on: [`SimdPath::from_env`].
    ///
    /// # Panics
    /// When [`SIMD_ENV`] names an unknown path or one this CPU lacks; the
    /// command line checks [`SimdPath::from_env`] first and reports the error.
    pub fn active() -> SimdPath {
        SimdPath::from_env().unwrap_or_else(|e| panic!("{e}"))
    }
}

impl std::fmt::Display for SimdPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_refused() {
        for p in SimdPath::ALL {
            assert_eq!(SimdPath::parse(p.name()), Some(p));
        }
        assert_eq!(SimdPath::parse(" AVX2 "), Some(SimdPath::Avx2));
        assert!(SimdPath::choose(Some("sse9")).unwrap_err().to_string().contains("expected one of"));
    }

    #[test]
    fn the_default_is_the_fastest_available_and_portable_always_runs() {
        let best = SimdPath::choose(None).unwrap();
        assert!(best.available());
        assert_eq!(SimdPath::choose(Some("")).unwrap(), best);
        assert_eq!(SimdPath::choose(Some("portable")).unwrap(), SimdPath::Portable);
        // Nothing faster than the choice is available.
        for p in SimdPath::ALL.into_iter().take_while(|&p| p != best) {
            assert!(!p.available());
        }
        #[cfg(target_arch = "x86_64")]
        {
            assert_eq!(SimdPath::Avx512.available(), std::arch::is_x86_feature_detected!("avx512f"));
            assert_eq!(SimdPath::Avx2.available(), std::arch::is_x86_feature_detected!("avx2"));
        }
    }

    #[test]
    fn forcing_a_missing_path_is_an_error_not_an_illegal_instruction() {
        for p in SimdPath::ALL {
            let r = SimdPath::choose(Some(p.name()));
            assert_eq!(r.is_ok(), p.available(), "{p}: {r:?}");
            if let Err(e) = r {
                assert!(e.to_string().contains("this CPU has no"), "{e}");
            }
        }
    }
}
