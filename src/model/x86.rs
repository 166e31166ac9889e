//! SIMD lanes in x86-64 vector registers: [`Avx2x4`] (four `f64` in one
//! `ymm`) and [`Avx512x8`] (eight `f64` in one `zmm`, with `k`-register
//! masks).
//!
//! Each operation is one intrinsic of the IEEE-754 basic operations
//! (`vaddpd`, `vmulpd`, `vdivpd`, `vsqrtpd`, ordered compares, blends), each
//! correctly rounded per lane, so a lane computes the bits of the scalar
//! `f64` path. No multiply is ever fused with an add: the kernel is written
//! with separate `mul` and `add` intrinsics, which LLVM does not contract
//! (Rust never grants it that freedom), and the `no_fma_in_the_kernel_and_each_path_uses_its_registers` test (`tests/it/simd.rs`)
//! disassembles the binary to check.
//!
//! # Safety
//!
//! The methods are safe functions that call `unsafe` intrinsics: they are
//! sound only on a CPU with the instruction set (AVX2, resp. AVX-512F). The
//! types are private to the crate and are only ever built inside the batch
//! kernels of `sim::run`, which are entered through `sim::SimdPath` after
//! the CPU was checked with `is_x86_feature_detected!`. Every method is
//! `#[inline(always)]`, so inside those `#[target_feature]` kernels each
//! intrinsic compiles to its one instruction; anywhere else it would still be
//! correct, only slow (an out-of-line call per operation).

use std::arch::x86_64::*;
use std::ops::{Add, AddAssign, BitAnd, BitOr, Div, Mul, MulAssign, Neg, Not, Sub, SubAssign};

use super::real::{Real, Work};

/// Four `f64` lanes in one AVX2 register.
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct Avx2x4(__m256d);

/// Per-lane truth values of [`Avx2x4`]: all 64 bits of a lane set for true.
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct Avx2Mask(__m256d);

/// Eight `f64` lanes in one AVX-512 register.
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct Avx512x8(__m512d);

/// Per-lane truth values of [`Avx512x8`]: bit `i` for lane `i` (an AVX-512
/// `k` mask).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(transparent)]
pub struct Avx512Mask(u8);

/// Implements the arithmetic operators of a lane type with one intrinsic each.
macro_rules! arith {
    ($ty:ident, $add:ident, $sub:ident, $mul:ident, $div:ident) => {
        impl Add for $ty {
            type Output = Self;
            #[inline(always)]
            fn add(self, o: Self) -> Self {
                // SAFETY: see the module docs (built only on a CPU with the set).
                $ty(unsafe { $add(self.0, o.0) })
            }
        }
        impl Sub for $ty {
            type Output = Self;
            #[inline(always)]
            fn sub(self, o: Self) -> Self {
                // SAFETY: as for `add`.
                $ty(unsafe { $sub(self.0, o.0) })
            }
        }
        impl Mul for $ty {
            type Output = Self;
            #[inline(always)]
            fn mul(self, o: Self) -> Self {
                // SAFETY: as for `add`.
                $ty(unsafe { $mul(self.0, o.0) })
            }
        }
        impl Div for $ty {
            type Output = Self;
            #[inline(always)]
            fn div(self, o: Self) -> Self {
                // SAFETY: as for `add`.
                $ty(unsafe { $div(self.0, o.0) })
            }
        }
        impl AddAssign for $ty {
            #[inline(always)]
            fn add_assign(&mut self, o: Self) {
                *self = *self + o;
            }
        }
        impl SubAssign for $ty {
            #[inline(always)]
            fn sub_assign(&mut self, o: Self) {
                *self = *self - o;
            }
        }
        impl MulAssign for $ty {
            #[inline(always)]
            fn mul_assign(&mut self, o: Self) {
                *self = *self * o;
            }
        }
        impl Neg for $ty {
            type Output = Self;
            #[inline(always)]
            fn neg(self) -> Self {
                // Flips the sign bit, as scalar negation does (NaNs included).
                self.flip_sign()
            }
        }
    };
}

arith!(Avx2x4, _mm256_add_pd, _mm256_sub_pd, _mm256_mul_pd, _mm256_div_pd);
arith!(Avx512x8, _mm512_add_pd, _mm512_sub_pd, _mm512_mul_pd, _mm512_div_pd);

impl Avx2x4 {
    #[inline(always)]
    fn flip_sign(self) -> Self {
        // SAFETY: see the module docs.
        Avx2x4(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
    }
}

impl Avx512x8 {
    #[inline(always)]
    fn flip_sign(self) -> Self {
        // SAFETY: see the module docs. (AVX-512F has no `xor_pd`; the integer
        // xor on the same bits is the same operation.)
        Avx512x8(unsafe {
            _mm512_castsi512_pd(_mm512_xor_si512(_mm512_castpd_si512(self.0), _mm512_set1_epi64(i64::MIN)))
        })
    }
}

impl BitAnd for Avx2Mask {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        // SAFETY: see the module docs.
        Avx2Mask(unsafe { _mm256_and_pd(self.0, o.0) })
    }
}

impl BitOr for Avx2Mask {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        // SAFETY: see the module docs.
        Avx2Mask(unsafe { _mm256_or_pd(self.0, o.0) })
    }
}

impl Not for Avx2Mask {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        // SAFETY: see the module docs.
        Avx2Mask(unsafe { _mm256_xor_pd(self.0, _mm256_castsi256_pd(_mm256_set1_epi64x(-1))) })
    }
}

impl BitAnd for Avx512Mask {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        Avx512Mask(self.0 & o.0)
    }
}

impl BitOr for Avx512Mask {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        Avx512Mask(self.0 | o.0)
    }
}

impl Not for Avx512Mask {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        // Eight lanes, eight bits: no bit outside a lane.
        Avx512Mask(!self.0)
    }
}

/// `work.run()` in a function compiled for AVX2 (see [`Real::apart`]).
///
/// # Safety
/// The CPU must have AVX2: only reached from work on [`Avx2x4`] lanes,
/// which exist only on such a CPU (see the module docs).
#[target_feature(enable = "avx2")]
#[inline(never)]
unsafe fn apart_avx2<W: Work>(work: W) -> W::Out {
    work.run()
}

/// `work.run()` in a function compiled for AVX-512F (see [`Real::apart`]).
///
/// # Safety
/// The CPU must have AVX-512F, as for [`apart_avx2`].
#[target_feature(enable = "avx512f")]
#[inline(never)]
unsafe fn apart_avx512<W: Work>(work: W) -> W::Out {
    work.run()
}

impl Real for Avx2x4 {
    type Mask = Avx2Mask;
    const LANES: usize = 4;
    #[inline(always)]
    fn apart<W: Work>(work: W) -> W::Out {
        // SAFETY: see the module docs.
        unsafe { apart_avx2(work) }
    }
    #[inline(always)]
    fn splat(v: f64) -> Self {
        // SAFETY: see the module docs.
        Avx2x4(unsafe { _mm256_set1_pd(v) })
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        let mut out = [0.0; 4];
        self.write_lanes(&mut out);
        out[i]
    }
    #[inline(always)]
    fn from_lanes(v: &[f64]) -> Self {
        let v = &v[..4];
        // SAFETY: `v` holds four f64 (bounds checked above); see the module docs.
        Avx2x4(unsafe { _mm256_loadu_pd(v.as_ptr()) })
    }
    #[inline(always)]
    fn write_lanes(self, out: &mut [f64]) {
        let out = &mut out[..4];
        // SAFETY: `out` holds four f64 (bounds checked above); see the module docs.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), self.0) }
    }
    #[inline(always)]
    fn gt(self, o: Self) -> Avx2Mask {
        // Ordered, quiet: false on NaN, like the scalar `>`.
        // SAFETY: see the module docs.
        Avx2Mask(unsafe { _mm256_cmp_pd::<_CMP_GT_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn lt(self, o: Self) -> Avx2Mask {
        // SAFETY: see the module docs.
        Avx2Mask(unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn ge(self, o: Self) -> Avx2Mask {
        // SAFETY: see the module docs.
        Avx2Mask(unsafe { _mm256_cmp_pd::<_CMP_GE_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn le(self, o: Self) -> Avx2Mask {
        // SAFETY: see the module docs.
        Avx2Mask(unsafe { _mm256_cmp_pd::<_CMP_LE_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn select(m: Avx2Mask, a: Self, b: Self) -> Self {
        // SAFETY: see the module docs. Lanes of `m` are all ones or all zeros.
        Avx2x4(unsafe { _mm256_blendv_pd(b.0, a.0, m.0) })
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        // SAFETY: see the module docs.
        Avx2x4(unsafe { _mm256_sqrt_pd(self.0) })
    }
    #[inline(always)]
    fn larger(self, o: Self) -> Self {
        // SAFETY: see the module docs. MAXPD returns its second operand
        // unless the first is greater.
        Avx2x4(unsafe { _mm256_max_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn smaller(self, o: Self) -> Self {
        // SAFETY: see the module docs. MINPD returns its second operand
        // unless the first is less.
        Avx2x4(unsafe { _mm256_min_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn magnitude(self) -> Self {
        // SAFETY: see the module docs.
        Avx2x4(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) })
    }
    #[inline(always)]
    fn bit_set(self, bit: u32) -> Avx2Mask {
        // SAFETY: see the module docs.
        Avx2Mask(unsafe {
            let m = _mm256_set1_epi64x(1 << bit);
            _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(_mm256_castpd_si256(self.0), m), m))
        })
    }
    #[inline(always)]
    fn mask_lane(m: Avx2Mask, i: usize) -> bool {
        (Self::mask_bits(m) >> i) & 1 != 0
    }
    #[inline(always)]
    fn mask_bits(m: Avx2Mask) -> u32 {
        // SAFETY: see the module docs.
        unsafe { _mm256_movemask_pd(m.0) as u32 }
    }
}

impl Real for Avx512x8 {
    type Mask = Avx512Mask;
    const LANES: usize = 8;
    #[inline(always)]
    fn apart<W: Work>(work: W) -> W::Out {
        // SAFETY: see the module docs.
        unsafe { apart_avx512(work) }
    }
    #[inline(always)]
    fn splat(v: f64) -> Self {
        // SAFETY: see the module docs.
        Avx512x8(unsafe { _mm512_set1_pd(v) })
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        let mut out = [0.0; 8];
        self.write_lanes(&mut out);
        out[i]
    }
    #[inline(always)]
    fn from_lanes(v: &[f64]) -> Self {
        let v = &v[..8];
        // SAFETY: `v` holds eight f64 (bounds checked above); see the module docs.
        Avx512x8(unsafe { _mm512_loadu_pd(v.as_ptr()) })
    }
    #[inline(always)]
    fn write_lanes(self, out: &mut [f64]) {
        let out = &mut out[..8];
        // SAFETY: `out` holds eight f64 (bounds checked above); see the module docs.
        unsafe { _mm512_storeu_pd(out.as_mut_ptr(), self.0) }
    }
    #[inline(always)]
    fn gt(self, o: Self) -> Avx512Mask {
        // Ordered, quiet: false on NaN, like the scalar `>`.
        // SAFETY: see the module docs.
        Avx512Mask(unsafe { _mm512_cmp_pd_mask::<_CMP_GT_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn lt(self, o: Self) -> Avx512Mask {
        // SAFETY: see the module docs.
        Avx512Mask(unsafe { _mm512_cmp_pd_mask::<_CMP_LT_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn ge(self, o: Self) -> Avx512Mask {
        // SAFETY: see the module docs.
        Avx512Mask(unsafe { _mm512_cmp_pd_mask::<_CMP_GE_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn le(self, o: Self) -> Avx512Mask {
        // SAFETY: see the module docs.
        Avx512Mask(unsafe { _mm512_cmp_pd_mask::<_CMP_LE_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn select(m: Avx512Mask, a: Self, b: Self) -> Self {
        // SAFETY: see the module docs. Takes `a` where the bit is set.
        Avx512x8(unsafe { _mm512_mask_blend_pd(m.0, b.0, a.0) })
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        // SAFETY: see the module docs.
        Avx512x8(unsafe { _mm512_sqrt_pd(self.0) })
    }
    #[inline(always)]
    fn larger(self, o: Self) -> Self {
        // SAFETY: see the module docs. MAXPD returns its second operand
        // unless the first is greater.
        Avx512x8(unsafe { _mm512_max_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn smaller(self, o: Self) -> Self {
        // SAFETY: see the module docs. MINPD returns its second operand
        // unless the first is less.
        Avx512x8(unsafe { _mm512_min_pd(self.0, o.0) })
    }
    #[inline(always)]
    fn magnitude(self) -> Self {
        // SAFETY: see the module docs.
        Avx512x8(unsafe { _mm512_abs_pd(self.0) })
    }
    #[inline(always)]
    fn bit_set(self, bit: u32) -> Avx512Mask {
        // SAFETY: see the module docs.
        Avx512Mask(unsafe { _mm512_test_epi64_mask(_mm512_castpd_si512(self.0), _mm512_set1_epi64(1 << bit)) })
    }
    #[inline(always)]
    fn mask_lane(m: Avx512Mask, i: usize) -> bool {
        (m.0 >> i) & 1 != 0
    }
    #[inline(always)]
    fn mask_bits(m: Avx512Mask) -> u32 {
        u32::from(m.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::real::{abs, max, pos, sin_cos};

    /// Values that exercise signs, zeros, NaN, infinities and subnormals.
    const XS: [f64; 8] = [-3.7, 0.2, 1.9e3, -0.0, f64::NAN, f64::INFINITY, 1e-310, -2.0e4];

    /// Lane `i` of every operation on `T` against the scalar `f64` result.
    /// (Called outside a `#[target_feature]` kernel the intrinsics are not
    /// inlined, which changes their speed, not their results.)
    fn check_ops<T: Real>(name: &str) {
        let n = T::LANES;
        let a = T::from_lanes(&XS[..n]);
        let mut ys = XS;
        ys.rotate_left(3);
        let b = T::from_lanes(&ys[..n]);
        let same = |what: &str, v: T, f: &dyn Fn(f64, f64) -> f64| {
            for i in 0..n {
                let (got, want) = (v.lane(i), f(XS[i], ys[i]));
                // A NaN's payload depends on operand order, which the
                // compiler may swap in commutative operations; a NaN never
                // reaches a table (the run is stopped as diverged), so only
                // NaN-ness must agree.
                let same = if want.is_nan() { got.is_nan() } else { got.to_bits() == want.to_bits() };
                assert!(same, "{name} {what} lane {i}: {got:e} vs {want:e}");
            }
        };
        same("+", a + b, &|x, y| x + y);
        same("-", a - b, &|x, y| x - y);
        same("*", a * b, &|x, y| x * y);
        same("/", a / b, &|x, y| x / y);
        same("neg", -a, &|x, _| -x);
        same("sqrt", a.sqrt(), &|x, _| x.sqrt());
        same("pos", pos(a), &|x, _| if x > 0.0 { x } else { 0.0 });
        same("abs", abs(a), &|x, _| f64::from_bits(x.to_bits() & !(1 << 63)));
        same("max", max(a, b), &|x, y| if x > y { x } else { y });
        same("max ±0", max(T::splat(-0.0), T::splat(0.0)), &|_, _| 0.0);
        same("max ∓0", max(T::splat(0.0), T::splat(-0.0)), &|_, _| -0.0);
        same("min", a.smaller(b), &|x, y| if x < y { x } else { y });
        same("min ±0", T::splat(-0.0).smaller(T::splat(0.0)), &|_, _| 0.0);
        same("min ∓0", T::splat(0.0).smaller(T::splat(-0.0)), &|_, _| -0.0);
        same("min NaN", T::splat(1.0).smaller(T::splat(f64::NAN)), &|_, _| f64::NAN);
        same("NaN min", T::splat(f64::NAN).smaller(T::splat(1.0)), &|_, _| 1.0);
        same("sin", sin_cos(a).0, &|x, _| sin_cos(x).0);
        same("cos", sin_cos(a).1, &|x, _| sin_cos(x).1);
        let (gt, lt, ge, le) = (a.gt(b), a.lt(b), a.ge(b), a.le(b));
        for bit in [0, 1, 2, 51, 62, 63] {
            for (i, x) in XS.iter().enumerate().take(n) {
                let want = (x.to_bits() >> bit) & 1 == 1;
                assert_eq!(T::mask_lane(a.bit_set(bit), i), want, "{name} bit_set({bit}) lane {i}");
            }
        }
        for i in 0..n {
            let (g, l) = (XS[i] > ys[i], XS[i] < ys[i]);
            assert_eq!(T::mask_lane(gt, i), g, "{name} gt lane {i}");
            assert_eq!(T::mask_lane(lt, i), l, "{name} lt lane {i}");
            assert_eq!(T::mask_lane(ge, i), XS[i] >= ys[i], "{name} ge lane {i}");
            assert_eq!(T::mask_lane(le, i), XS[i] <= ys[i], "{name} le lane {i}");
            assert_eq!((T::mask_bits(gt) >> i) & 1 == 1, g, "{name} mask_bits lane {i}");
            assert_eq!(T::mask_lane(!gt, i), !g, "{name} !gt lane {i}");
            assert_eq!(T::mask_lane(gt | lt, i), g || l, "{name} | lane {i}");
            assert_eq!(T::mask_lane(!gt & !lt, i), !g && !l, "{name} & lane {i}");
            let sel = T::select(gt, a, b).lane(i);
            assert_eq!(sel.to_bits(), if g { XS[i] } else { ys[i] }.to_bits(), "{name} select lane {i}");
        }
        assert_eq!(T::mask_bits(!gt & !lt) >> n, 0, "{name} mask_bits: no bit past the lanes");
        let mut out = [0.0; 8];
        a.write_lanes(&mut out);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&out[..n]), bits(&XS[..n]), "{name} write_lanes");
        assert_eq!(T::splat(-0.0).lane(n - 1).to_bits(), (-0.0f64).to_bits(), "{name} splat");
    }

    #[test]
    fn avx2_lanes_compute_the_scalar_bits() {
        if !is_x86_feature_detected!("avx2") {
            eprintln!("avx2_lanes_compute_the_scalar_bits: skipped, this CPU has no AVX2");
            return;
        }
        check_ops::<Avx2x4>("avx2");
    }

    #[test]
    fn avx512_lanes_compute_the_scalar_bits() {
        if !is_x86_feature_detected!("avx512f") {
            eprintln!("avx512_lanes_compute_the_scalar_bits: skipped, this CPU has no AVX-512F");
            return;
        }
        check_ops::<Avx512x8>("avx512");
    }
}
