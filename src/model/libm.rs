//! The elementary functions every binary of this crate computes with: the
//! `libm` crate's (a port of musl's), instead of the C library's.
//!
//! glibc chooses its `exp`, `log`, `sin`, `cos`, … at load time from what the
//! CPU has (an FMA build on CPUs with FMA, an SSE2 build otherwise), and the
//! two differ in the last bit for some inputs. The sensor noise goes through
//! them (the ziggurat normal sampler calls `ln` in its tail and `exp` in its
//! wedges), as do the reference and the samplers, so a study's tables would
//! depend on the CPU it ran on, not only on the study. Defining these symbols
//! here makes every call in the process, `f64::ln` and the dependencies'
//! included, resolve to one implementation that is the same on every
//! x86-64 CPU: the tables are then a function of the study alone. (Tested by
//! running the binary on an emulated CPU without FMA or AVX:
//! `tests/it/simd.rs`.)
//!
//! The linker binds the program's references to a symbol the program defines
//! before looking in shared libraries; `tests/it/simd.rs` checks that no
//! binary still imports one of these from the C library.

/// Declares a C-ABI function `name` that computes `libm::name`.
macro_rules! same_everywhere {
    ($($name:ident($($arg:ident),*)),* $(,)?) => {$(
        #[doc = concat!("`", stringify!($name), "` of the C library, computed by `libm::", stringify!($name), "`.")]
        #[unsafe(no_mangle)]
        pub extern "C" fn $name($($arg: f64),*) -> f64 {
            libm::$name($($arg),*)
        }
    )*};
}

same_everywhere!(
    exp(x),
    exp2(x),
    expm1(x),
    log(x),
    log2(x),
    log10(x),
    log1p(x),
    pow(x, y),
    sin(x),
    cos(x),
    tan(x),
    asin(x),
    acos(x),
    atan(x),
    atan2(y, x),
    sinh(x),
    cosh(x),
    tanh(x),
    hypot(x, y),
    cbrt(x),
);

/// `sincos` of the C library (what `f64::sin_cos` may be lowered to),
/// computed by `libm::sincos`.
///
/// # Safety
/// `s` and `c` must be valid for writes, as the C library requires.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sincos(x: f64, s: *mut f64, c: *mut f64) {
    let (sv, cv) = libm::sincos(x);
    // SAFETY: the caller's contract (the C `sincos` signature).
    unsafe {
        *s = sv;
        *c = cv;
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn f64_methods_compute_the_libm_crates_bits() {
        // Values spread over the reduction ranges; the binding itself (no
        // reference to the C library's symbols left) is checked on the
        // binaries by `tests/it/simd.rs`.
        for i in 0..2000 {
            let x = -40.0 + 0.0401 * i as f64 + 1e-3 * (i as f64).sqrt();
            assert_eq!(x.exp().to_bits(), libm::exp(x).to_bits(), "exp({x})");
            assert_eq!(x.abs().ln().to_bits(), libm::log(x.abs()).to_bits(), "ln({x})");
            assert_eq!(x.sin().to_bits(), libm::sin(x).to_bits(), "sin({x})");
            assert_eq!(x.cos().to_bits(), libm::cos(x).to_bits(), "cos({x})");
            assert_eq!(x.sin_cos().1.to_bits(), libm::cos(x).to_bits(), "sin_cos({x})");
            assert_eq!(x.atan2(0.7).to_bits(), libm::atan2(x, 0.7).to_bits(), "atan2({x})");
            assert_eq!(x.abs().ln_1p().to_bits(), libm::log1p(x.abs()).to_bits(), "ln_1p({x})");
        }
    }
}
