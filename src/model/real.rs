//! The scalar type the physics is written in.
//!
//! Every formula of the model is written once, generic over [`Real`], and
//! instantiated for plain `f64` (one run) and for SIMD lanes (four, eight or sixteen
//! runs advanced in lock-step, one per lane): [`Lanes`] arrays on any CPU,
//! AVX2 and AVX-512F registers (`model::x86`), and [`Twice`] any of these
//! (two registers per value), chosen at run time by `sim::SimdPath`. Only IEEE-754 basic operations
//! (`+ − × ÷`, comparisons, selection) are used, including inside
//! [`sin_cos`], so each lane of a batch computes exactly the bits the scalar
//! path computes for the same run: the batch path is bit-identical by
//! construction, not approximately equal. Fused multiply-add is never used,
//! so results do not depend on the CPU's instruction set either.

use super::counted::Part;
use std::ops::{Add, AddAssign, BitAnd, BitOr, Div, Mul, MulAssign, Neg, Not, Sub, SubAssign};

/// Most lanes a [`Real`] has (scratch arrays of per-lane values are this long).
pub const MAX_LANES: usize = 16;

/// A floating-point scalar or a bundle of SIMD lanes of `f64`.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    /// Per-lane truth values (`bool` for `f64`, an all-bits lane mask for SIMD).
    type Mask: Copy
        + std::fmt::Debug
        + BitAnd<Output = Self::Mask>
        + BitOr<Output = Self::Mask>
        + Not<Output = Self::Mask>;
    /// Number of lanes.
    const LANES: usize;
    /// The same value in every lane.
    fn splat(v: f64) -> Self;
    /// Lane `i` as `f64`.
    fn lane(self, i: usize) -> f64;
    /// Builds a value from its lanes (`v.len() == LANES`).
    fn from_lanes(v: &[f64]) -> Self;
    /// Writes the lanes into `out[..LANES]`.
    fn write_lanes(self, out: &mut [f64]);
    /// `self > o`, per lane.
    fn gt(self, o: Self) -> Self::Mask;
    /// `self < o`, per lane.
    fn lt(self, o: Self) -> Self::Mask;
    /// `self >= o`, per lane (false where either is NaN).
    fn ge(self, o: Self) -> Self::Mask;
    /// `self <= o`, per lane (false where either is NaN).
    fn le(self, o: Self) -> Self::Mask;
    /// `if m { a } else { b }`, per lane.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// Correctly rounded square root.
    fn sqrt(self) -> Self;
    /// `if self > o { self } else { o }`, per lane: `o` where the two are
    /// equal (`±0` included) or either is NaN, which is what x86's
    /// `MAXPD self, o` computes, in one instruction.
    fn larger(self, o: Self) -> Self;
    /// `if self < o { self } else { o }`, per lane: `o` where the two are
    /// equal or either is NaN (x86's `MINPD self, o`, one instruction).
    fn smaller(self, o: Self) -> Self;
    /// `|self|` with the sign bit cleared, per lane (`|−0| = +0`; a NaN
    /// stays a NaN).
    fn magnitude(self) -> Self;
    /// Whether bit `bit` (0: the lowest of the mantissa) of each lane's
    /// IEEE-754 representation is set.
    fn bit_set(self, bit: u32) -> Self::Mask;
    /// Whether lane `i` of a mask is set.
    fn mask_lane(m: Self::Mask, i: usize) -> bool;
    /// The mask as bits: bit `i` for lane `i`.
    fn mask_bits(m: Self::Mask) -> u32;
    /// Announces that the kernel enters `part`: a no-op (compiled away)
    /// except for [`Counted`](super::counted::Counted), which counts the
    /// operations that follow under that part.
    #[inline(always)]
    fn enter(_part: Part) {}
    /// Runs `work` in a function of its own (not inlined into the caller),
    /// compiled for this lane type's instruction set: for work the kernel
    /// does now and then (a tile of requirement operators every 32 grid
    /// points), whose loops then get the registers to themselves instead of
    /// sharing them with the kernel's. The same operations, so the same
    /// bits; the default (scalar and portable lanes) runs it in place.
    #[inline(always)]
    fn apart<W: Work>(work: W) -> W::Out {
        work.run()
    }
}

/// Work for [`Real::apart`]: a struct, not a closure, because a closure may
/// be compiled out of line, without the instruction set of the function it
/// runs in (`run` must be `#[inline(always)]`).
pub trait Work {
    /// What it gives.
    type Out;
    /// Does it.
    fn run(self) -> Self::Out;
}

impl Real for f64 {
    type Mask = bool;
    const LANES: usize = 1;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn lane(self, _i: usize) -> f64 {
        self
    }
    #[inline(always)]
    fn from_lanes(v: &[f64]) -> Self {
        v[0]
    }
    #[inline(always)]
    fn write_lanes(self, out: &mut [f64]) {
        out[0] = self;
    }
    #[inline(always)]
    fn gt(self, o: Self) -> bool {
        self > o
    }
    #[inline(always)]
    fn lt(self, o: Self) -> bool {
        self < o
    }
    #[inline(always)]
    fn ge(self, o: Self) -> bool {
        self >= o
    }
    #[inline(always)]
    fn le(self, o: Self) -> bool {
        self <= o
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m { a } else { b }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn larger(self, o: Self) -> Self {
        if self > o { self } else { o }
    }
    #[inline(always)]
    fn smaller(self, o: Self) -> Self {
        if self < o { self } else { o }
    }
    #[inline(always)]
    fn magnitude(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn bit_set(self, bit: u32) -> bool {
        (self.to_bits() >> bit) & 1 != 0
    }
    #[inline(always)]
    fn mask_lane(m: bool, _i: usize) -> bool {
        m
    }
    #[inline(always)]
    fn mask_bits(m: bool) -> u32 {
        u32::from(m)
    }
}

/// Two values of `T` side by side: `2 · T::LANES` lanes, lanes
/// `0..T::LANES` in the first half. Every operation is done on each half
/// with `T`'s operation, so a lane computes exactly what it would in `T`;
/// the two halves are independent chains of the same work, which the CPU
/// overlaps where one chain alone would wait on latencies.
#[derive(Clone, Copy, Debug)]
pub struct Twice<T>(pub T, pub T);

macro_rules! twice_op {
    ($tr:ident, $f:ident, $atr:ident, $af:ident) => {
        impl<T: Real> std::ops::$tr for Twice<T> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                Twice(self.0.$f(o.0), self.1.$f(o.1))
            }
        }
        impl<T: Real> std::ops::$atr for Twice<T> {
            #[inline(always)]
            fn $af(&mut self, o: Self) {
                self.0.$af(o.0);
                self.1.$af(o.1);
            }
        }
    };
}
twice_op!(Add, add, AddAssign, add_assign);
twice_op!(Sub, sub, SubAssign, sub_assign);
twice_op!(Mul, mul, MulAssign, mul_assign);

impl<T: Real> Div for Twice<T> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        Twice(self.0 / o.0, self.1 / o.1)
    }
}

impl<T: Real> Neg for Twice<T> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Twice(-self.0, -self.1)
    }
}

/// The masks of a [`Twice`], one per half.
#[derive(Clone, Copy, Debug)]
pub struct TwiceMask<M>(pub M, pub M);

impl<M: BitAnd<Output = M>> BitAnd for TwiceMask<M> {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        TwiceMask(self.0 & o.0, self.1 & o.1)
    }
}

impl<M: BitOr<Output = M>> BitOr for TwiceMask<M> {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        TwiceMask(self.0 | o.0, self.1 | o.1)
    }
}

impl<M: Not<Output = M>> Not for TwiceMask<M> {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        TwiceMask(!self.0, !self.1)
    }
}

impl<T: Real> Real for Twice<T> {
    type Mask = TwiceMask<T::Mask>;
    const LANES: usize = 2 * T::LANES;
    #[inline(always)]
    fn apart<W: Work>(work: W) -> W::Out {
        T::apart(work)
    }
    #[inline(always)]
    fn splat(v: f64) -> Self {
        Twice(T::splat(v), T::splat(v))
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        if i < T::LANES { self.0.lane(i) } else { self.1.lane(i - T::LANES) }
    }
    #[inline(always)]
    fn from_lanes(v: &[f64]) -> Self {
        Twice(T::from_lanes(&v[..T::LANES]), T::from_lanes(&v[T::LANES..2 * T::LANES]))
    }
    #[inline(always)]
    fn write_lanes(self, out: &mut [f64]) {
        let (a, b) = out[..2 * T::LANES].split_at_mut(T::LANES);
        self.0.write_lanes(a);
        self.1.write_lanes(b);
    }
    #[inline(always)]
    fn gt(self, o: Self) -> Self::Mask {
        TwiceMask(self.0.gt(o.0), self.1.gt(o.1))
    }
    #[inline(always)]
    fn lt(self, o: Self) -> Self::Mask {
        TwiceMask(self.0.lt(o.0), self.1.lt(o.1))
    }
    #[inline(always)]
    fn ge(self, o: Self) -> Self::Mask {
        TwiceMask(self.0.ge(o.0), self.1.ge(o.1))
    }
    #[inline(always)]
    fn le(self, o: Self) -> Self::Mask {
        TwiceMask(self.0.le(o.0), self.1.le(o.1))
    }
    #[inline(always)]
    fn select(m: Self::Mask, a: Self, b: Self) -> Self {
        Twice(T::select(m.0, a.0, b.0), T::select(m.1, a.1, b.1))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Twice(self.0.sqrt(), self.1.sqrt())
    }
    #[inline(always)]
    fn larger(self, o: Self) -> Self {
        Twice(self.0.larger(o.0), self.1.larger(o.1))
    }
    #[inline(always)]
    fn smaller(self, o: Self) -> Self {
        Twice(self.0.smaller(o.0), self.1.smaller(o.1))
    }
    #[inline(always)]
    fn magnitude(self) -> Self {
        Twice(self.0.magnitude(), self.1.magnitude())
    }
    #[inline(always)]
    fn bit_set(self, bit: u32) -> Self::Mask {
        TwiceMask(self.0.bit_set(bit), self.1.bit_set(bit))
    }
    #[inline(always)]
    fn mask_lane(m: Self::Mask, i: usize) -> bool {
        if i < T::LANES { T::mask_lane(m.0, i) } else { T::mask_lane(m.1, i - T::LANES) }
    }
    #[inline(always)]
    fn mask_bits(m: Self::Mask) -> u32 {
        T::mask_bits(m.0) | (T::mask_bits(m.1) << T::LANES)
    }
}

/// `N` lanes of `f64`, one run per lane, as a plain array: the portable
/// path's lanes (and the reference the x86 lane types are tested against).
///
/// Every operation is written element by element with `#[inline(always)]`,
/// and LLVM vectorizes it for the baseline instruction set (two SSE2
/// operations per four lanes). Element-wise IEEE operations have one
/// correctly rounded result whatever the vector width, so every lane
/// computes the bits of the scalar path.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(transparent)]
pub struct Lanes<const N: usize>(pub [f64; N]);

/// Per-lane truth values of [`Lanes`]: all 64 bits set for true, none for
/// false (the form a vector compare produces), so masks have the lanes'
/// width and selection is bitwise, which keeps the vectorizer on one lane
/// width throughout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(transparent)]
pub struct LaneMask<const N: usize>(pub [u64; N]);

/// Four `f64` lanes.
pub type F64x4 = Lanes<4>;
/// Eight `f64` lanes.
pub type F64x8 = Lanes<8>;

macro_rules! lanewise {
    ($tr:ident, $f:ident, $op:tt, $atr:ident, $af:ident, $aop:tt) => {
        impl<const N: usize> std::ops::$tr for Lanes<N> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                Lanes(std::array::from_fn(|i| self.0[i] $op o.0[i]))
            }
        }
        impl<const N: usize> std::ops::$atr for Lanes<N> {
            #[inline(always)]
            fn $af(&mut self, o: Self) {
                for (a, b) in self.0.iter_mut().zip(o.0) {
                    *a $aop b;
                }
            }
        }
    };
}
lanewise!(Add, add, +, AddAssign, add_assign, +=);
lanewise!(Sub, sub, -, SubAssign, sub_assign, -=);
lanewise!(Mul, mul, *, MulAssign, mul_assign, *=);

impl<const N: usize> Div for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        Lanes(std::array::from_fn(|i| self.0[i] / o.0[i]))
    }
}

impl<const N: usize> Neg for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        let mut r = self.0;
        for v in r.iter_mut() {
            *v = -*v;
        }
        Lanes(r)
    }
}

macro_rules! maskwise {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const N: usize> $tr for LaneMask<N> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                LaneMask(std::array::from_fn(|i| self.0[i] $op o.0[i]))
            }
        }
    };
}
maskwise!(BitAnd, bitand, &);
maskwise!(BitOr, bitor, |);

impl<const N: usize> Not for LaneMask<N> {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        LaneMask(self.0.map(|v| !v))
    }
}

impl<const N: usize> Real for Lanes<N> {
    type Mask = LaneMask<N>;
    const LANES: usize = N;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        Lanes([v; N])
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        self.0[i]
    }
    #[inline(always)]
    fn from_lanes(v: &[f64]) -> Self {
        let mut r = [0.0; N];
        r.copy_from_slice(&v[..N]);
        Lanes(r)
    }
    #[inline(always)]
    fn write_lanes(self, out: &mut [f64]) {
        out[..N].copy_from_slice(&self.0);
    }
    #[inline(always)]
    fn gt(self, o: Self) -> LaneMask<N> {
        LaneMask(std::array::from_fn(|i| if self.0[i] > o.0[i] { u64::MAX } else { 0 }))
    }
    #[inline(always)]
    fn lt(self, o: Self) -> LaneMask<N> {
        LaneMask(std::array::from_fn(|i| if self.0[i] < o.0[i] { u64::MAX } else { 0 }))
    }
    #[inline(always)]
    fn ge(self, o: Self) -> LaneMask<N> {
        LaneMask(std::array::from_fn(|i| if self.0[i] >= o.0[i] { u64::MAX } else { 0 }))
    }
    #[inline(always)]
    fn le(self, o: Self) -> LaneMask<N> {
        LaneMask(std::array::from_fn(|i| if self.0[i] <= o.0[i] { u64::MAX } else { 0 }))
    }
    #[inline(always)]
    fn select(m: LaneMask<N>, a: Self, b: Self) -> Self {
        Lanes(std::array::from_fn(|i| f64::from_bits((a.0[i].to_bits() & m.0[i]) | (b.0[i].to_bits() & !m.0[i]))))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let mut r = self.0;
        for v in r.iter_mut() {
            *v = v.sqrt();
        }
        Lanes(r)
    }
    #[inline(always)]
    fn larger(self, o: Self) -> Self {
        Lanes(std::array::from_fn(|i| if self.0[i] > o.0[i] { self.0[i] } else { o.0[i] }))
    }
    #[inline(always)]
    fn smaller(self, o: Self) -> Self {
        Lanes(std::array::from_fn(|i| if self.0[i] < o.0[i] { self.0[i] } else { o.0[i] }))
    }
    #[inline(always)]
    fn magnitude(self) -> Self {
        Lanes(self.0.map(f64::abs))
    }
    #[inline(always)]
    fn bit_set(self, bit: u32) -> LaneMask<N> {
        LaneMask(std::array::from_fn(|i| if (self.0[i].to_bits() >> bit) & 1 != 0 { u64::MAX } else { 0 }))
    }
    #[inline(always)]
    fn mask_lane(m: LaneMask<N>, i: usize) -> bool {
        m.0[i] != 0
    }
    #[inline(always)]
    fn mask_bits(m: LaneMask<N>) -> u32 {
        let mut bits = 0;
        let mut i = 0;
        while i < N {
            bits |= u32::from(m.0[i] != 0) << i;
            i += 1;
        }
        bits
    }
}

/// A lane value from one `f64` per lane (at most 8, the widest lanes; lanes
/// past the end of `values` are 0).
#[inline(always)]
pub fn lanes<T: Real>(values: impl IntoIterator<Item = f64>) -> T {
    let mut v = [0.0; MAX_LANES];
    for (slot, x) in v.iter_mut().zip(values) {
        *slot = x;
    }
    T::from_lanes(&v[..T::LANES])
}

/// The mask whose lane `l` is the `l`-th of `values` (missing ones false).
#[inline(always)]
pub fn mask<T: Real>(values: impl IntoIterator<Item = bool>) -> T::Mask {
    lanes::<T>(values.into_iter().map(|b| if b { 1.0 } else { 0.0 })).gt(T::splat(0.5))
}

/// `[f(0), f(1), …, f(N − 1)]`.
///
/// The batch kernels use this instead of `std::array::from_fn` and
/// `<[T; N]>::map`, which the compiler may leave out of line: code that is
/// not inlined into a kernel is compiled without the kernel's instruction set,
/// so each lane operation in it would become a call.
#[inline(always)]
pub fn array<T: Real, const N: usize>(mut f: impl FnMut(usize) -> T) -> [T; N] {
    let mut out = [T::splat(0.0); N];
    let mut i = 0;
    while i < N {
        out[i] = f(i);
        i += 1;
    }
    out
}

/// `max(x, 0)` per lane (`+0.0` where `x ≤ 0` or `x` is NaN).
#[inline(always)]
pub fn pos<T: Real>(x: T) -> T {
    x.larger(T::splat(0.0))
}

/// `|x|` per lane (the sign bit cleared: `|−0| = +0`).
#[inline(always)]
pub fn abs<T: Real>(x: T) -> T {
    x.magnitude()
}

/// The larger of `a` and `b` per lane (`b` when they are equal or either is
/// NaN).
#[inline(always)]
pub fn max<T: Real>(a: T, b: T) -> T {
    a.larger(b)
}

/// Sine and cosine of `x` (radians), accurate to about one ulp for
/// `|x| < 1e5`, built from basic operations only.
///
/// Cody–Waite reduction by π/2 with fdlibm's three-part constant, then
/// fdlibm's minimax kernels on `[−π/4, π/4]`, then the quadrant rotation.
/// Angles of a run stay far below the bound (a run whose joint rates exceed
/// 1e3 rad/s is stopped as diverged).
#[inline(always)]
#[allow(clippy::excessive_precision)] // fdlibm's constants, digit for digit as published
pub fn sin_cos<T: Real>(x: T) -> (T, T) {
    const TWO_OVER_PI: f64 = std::f64::consts::FRAC_2_PI;
    const PIO2_1: f64 = 1.570_796_326_734_125_614_17; // first 33 bits of π/2
    const PIO2_2: f64 = 6.077_100_506_303_965_976_60e-11; // next 33 bits
    const PIO2_3: f64 = 2.022_266_248_711_166_455_80e-21; // next 33 bits
    const S1: f64 = -1.666_666_666_666_663_243_48e-01;
    const S2: f64 = 8.333_333_333_322_489_461_24e-03;
    const S3: f64 = -1.984_126_982_985_794_931_34e-04;
    const S4: f64 = 2.755_731_370_707_006_767_89e-06;
    const S5: f64 = -2.505_076_025_340_686_341_95e-08;
    const S6: f64 = 1.589_690_995_211_550_102_21e-10;
    const C1: f64 = 4.166_666_666_666_660_190_37e-02;
    const C2: f64 = -1.388_888_888_887_410_957_49e-03;
    const C3: f64 = 2.480_158_728_947_672_941_78e-05;
    const C4: f64 = -2.755_731_435_139_066_330_35e-07;
    const C5: f64 = 2.087_572_321_298_174_827_90e-09;
    const C6: f64 = -1.135_964_755_778_819_482_65e-11;
    let s = T::splat;

    // j = round(x · 2/π), ties to even, with two additions: `shifted` holds
    // 2^51 + j in its mantissa, so its two lowest bits are j mod 4.
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 · 2^52
    let shifted = x * s(TWO_OVER_PI) + s(MAGIC);
    let j = shifted - s(MAGIC);
    let r = ((x - j * s(PIO2_1)) - j * s(PIO2_2)) - j * s(PIO2_3);
    let z = r * r;
    let sin_r = r + r * z * (s(S1) + z * (s(S2) + z * (s(S3) + z * (s(S4) + z * (s(S5) + z * s(S6))))));
    let hz = s(0.5) * z;
    let w = s(1.0) - hz;
    let poly = z * z * (s(C1) + z * (s(C2) + z * (s(C3) + z * (s(C4) + z * (s(C5) + z * s(C6))))));
    // fdlibm's compensated form of 1 − z/2 + z²·P(z).
    let cos_r = w + (((s(1.0) - w) - hz) + poly);

    // Quadrant j mod 4 = 2·b1 + b0: odd quadrants swap sine and cosine, the
    // sine is negative in quadrants 2 and 3, the cosine in 1 and 2.
    let (b0, b1) = (shifted.bit_set(0), shifted.bit_set(1));
    let (sb, cb) = (T::select(b0, cos_r, sin_r), T::select(b0, sin_r, cos_r));
    let sin_neg = b1;
    let cos_neg = (b0 & !b1) | (!b0 & b1);
    (T::select(sin_neg, -sb, sb), T::select(cos_neg, -cb, cb))
}

/// `atan2(y, x)` (radians, in `[−π, π]`), accurate to one or two ulp, built
/// from basic operations only, so every lane computes the bits of the
/// scalar path.
///
/// The ratio `t = min(|x|, |y|) / max(|x|, |y|) ∈ [0, 1]` goes through
/// fdlibm's `atan` (its reduction at 7/16 and 11/16 and its minimax
/// polynomial, digit for digit), then the octant and quadrant are restored.
/// `atan2(0, 0) = 0`.
#[inline(always)]
#[allow(clippy::excessive_precision)] // fdlibm's constants, digit for digit as published
pub fn atan2<T: Real>(y: T, x: T) -> T {
    // fdlibm's atanhi[1], 7.85398163397448278999e-01, is π/4 to the last bit.
    const ATANHI: [f64; 2] = [4.636_476_090_008_060_935_15e-01, std::f64::consts::FRAC_PI_4];
    const ATANLO: [f64; 2] = [2.269_877_745_296_168_709_24e-17, 3.061_616_997_868_383_017_93e-17];
    const AT: [f64; 11] = [
        3.333_333_333_333_293_180_27e-01,
        -1.999_999_999_987_648_324_76e-01,
        1.428_571_427_250_346_637_11e-01,
        -1.111_111_040_546_235_578_80e-01,
        9.090_887_133_436_506_561_96e-02,
        -7.691_876_205_044_829_994_95e-02,
        6.661_073_137_387_531_206_69e-02,
        -5.833_570_133_790_573_486_45e-02,
        4.976_877_994_615_932_360_17e-02,
        -3.653_157_274_421_691_552_70e-02,
        1.628_582_011_536_578_236_23e-02,
    ];
    let s = T::splat;
    let (ax, ay) = (abs(x), abs(y));
    let steep = ay.gt(ax);
    let (small, big) = (T::select(steep, ax, ay), T::select(steep, ay, ax));
    let t = T::select(big.gt(s(0.0)), small / big, s(0.0));
    // fdlibm's atan on t ∈ [0, 1]: t itself below 7/16, (2t − 1)/(2 + t)
    // (about atan(1/2)) below 11/16, (t − 1)/(t + 1) (about π/4) above.
    let (m0, m1) = (t.ge(s(0.4375)), t.ge(s(0.6875)));
    let num = T::select(m1, t - s(1.0), T::select(m0, s(2.0) * t - s(1.0), t));
    let den = T::select(m1, t + s(1.0), T::select(m0, s(2.0) + t, s(1.0)));
    let hi = T::select(m1, s(ATANHI[1]), T::select(m0, s(ATANHI[0]), s(0.0)));
    let lo = T::select(m1, s(ATANLO[1]), T::select(m0, s(ATANLO[0]), s(0.0)));
    let r = num / den;
    let z = r * r;
    let w = z * z;
    let s1 = z * (s(AT[0]) + w * (s(AT[2]) + w * (s(AT[4]) + w * (s(AT[6]) + w * (s(AT[8]) + w * s(AT[10]))))));
    let s2 = w * (s(AT[1]) + w * (s(AT[3]) + w * (s(AT[5]) + w * (s(AT[7]) + w * s(AT[9])))));
    let a = hi - ((r * (s1 + s2) - lo) - r);
    let a = T::select(steep, s(std::f64::consts::FRAC_PI_2) - a, a);
    let a = T::select(x.lt(s(0.0)), s(std::f64::consts::PI) - a, a);
    T::select(y.lt(s(0.0)), -a, a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_matches_libm_to_an_ulp_or_two() {
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for i in 0..=n {
            let x = -40.0 + 80.0 * i as f64 / n as f64;
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < 4.5e-16, "worst abs error {worst:e}");
        // Exact at the quadrant points that matter for the identities.
        assert_eq!(sin_cos(0.0f64), (0.0, 1.0));
    }

    #[test]
    fn atan2_matches_libm_to_an_ulp_or_two_in_every_quadrant() {
        let mut worst: f64 = 0.0;
        let n = 400;
        for i in 0..=n {
            for j in 0..=n {
                let (y, x) = (-3.0 + 6.0 * i as f64 / n as f64, -2.5 + 5.0 * j as f64 / n as f64);
                let (got, want) = (atan2(y, x), y.atan2(x));
                worst = worst.max((got - want).abs() / want.abs().max(1e-300));
            }
        }
        assert!(worst < 5e-16, "worst relative error {worst:e}");
        assert_eq!(atan2(0.0, 0.0), 0.0);
        assert_eq!(atan2(0.0, -1.0), std::f64::consts::PI);
        assert_eq!(atan2(1e-30, 1.0), 1e-30);
        let (ys, xs) = ([0.3, -0.7, 1e-9, -2.0], [-1.1, 0.2, -3.0, -0.5]);
        let got = atan2(F64x4::from_lanes(&ys), F64x4::from_lanes(&xs));
        for l in 0..4 {
            assert_eq!(got.lane(l).to_bits(), atan2(ys[l], xs[l]).to_bits(), "lane {l}");
        }
    }

    #[test]
    fn lanes_compute_the_scalar_bits() {
        let xs = [-3.7, 0.2, 1.9e3, -std::f64::consts::FRAC_PI_4, 7.5, -0.0, 1e-300, 2.0e4];
        let (s4, c4) = sin_cos(F64x4::from_lanes(&xs[..4]));
        let (s8, c8) = sin_cos(F64x8::from_lanes(&xs));
        for (i, &x) in xs.iter().enumerate() {
            let (s, c) = sin_cos(x);
            if i < 4 {
                assert_eq!(s4.lane(i).to_bits(), s.to_bits());
                assert_eq!(c4.lane(i).to_bits(), c.to_bits());
            }
            assert_eq!(s8.lane(i).to_bits(), s.to_bits());
            assert_eq!(c8.lane(i).to_bits(), c.to_bits());
        }
    }

    #[test]
    fn masks_select_per_lane() {
        let a = F64x4::from_lanes(&[1.0, -2.0, 0.0, 4.0]);
        let p = pos(a);
        assert_eq!(p.0, [1.0, 0.0, 0.0, 4.0]);
        assert_eq!(abs(a).0, [1.0, 2.0, 0.0, 4.0]);
        let m = a.gt(F64x4::splat(0.5));
        assert!(F64x4::mask_lane(m, 0) && !F64x4::mask_lane(m, 1) && F64x4::mask_lane(m, 3));
    }
}
