//! An `f64` that counts the floating-point operations done on it, by part of
//! the kernel: how much work one run is, measured rather than guessed.
//!
//! [`Counted`] implements [`Real`] with one lane. Every operation the physics,
//! the controller, the metrics and the requirements do on it adds one to a
//! per-thread counter of its kind ([`Ops`]) under the part of the kernel that
//! is running ([`Part`], which the kernel announces with [`Real::enter`], a
//! no-op on every other lane type). The simulation kernel is generic over
//! [`Real`], so running it on [`Counted`] counts exactly the lane operations
//! each lane of a SIMD batch executes, one instruction each on the `avx2` and
//! `avx512` paths. What runs on plain `f64` outside the lanes (the per-run
//! Gaussian draws, the scalar event code at the rare grid points where a lane
//! has an event) is not counted.
//!
//! `sim::count_operations` runs one run this way.

use std::cell::{Cell, RefCell};
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

use super::real::Real;

/// A part of the simulation kernel, for [`Counts`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Part {
    /// Setting up a batch: gathering the runs' parameters into lanes, the
    /// controller's and the metrics' state.
    Setup,
    /// The plant's model at a state: pose, Jacobian rows, wall contact,
    /// `D`, `C`, `G`, damping and the 3×3 solve for `q̈` (once per RK4
    /// stage; the first stage at a control sample shares its terms with the
    /// controller).
    Dynamics,
    /// The RK4 combinations of the stages into the next state.
    Integrator,
    /// The force sensor's reading at a control sample (the noise draws
    /// themselves are scalar and not counted).
    Sensor,
    /// The control law and its shell at a control sample: delay line,
    /// filter, latch, approach, the law, the limits.
    Controller,
    /// The joint reference at a grid point (a table lookup, or the inverse
    /// kinematics of a reference a law moved).
    Reference,
    /// The metrics and the divergence test at a grid point, and their
    /// results at the end.
    Metrics,
    /// The requirements' signals at a grid point and their robustness at the
    /// end.
    Requirements,
}

impl Part {
    /// Every part, in the kernel's order.
    pub const ALL: [Part; 8] = [
        Part::Setup,
        Part::Dynamics,
        Part::Integrator,
        Part::Sensor,
        Part::Controller,
        Part::Reference,
        Part::Metrics,
        Part::Requirements,
    ];

    /// The part's name in a table.
    pub fn name(self) -> &'static str {
        match self {
            Part::Setup => "setup",
            Part::Dynamics => "dynamics",
            Part::Integrator => "integrator",
            Part::Sensor => "sensor",
            Part::Controller => "controller",
            Part::Reference => "reference",
            Part::Metrics => "metrics",
            Part::Requirements => "requirements",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Counts of floating-point operations by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Ops {
    /// Additions and subtractions.
    pub add: u64,
    /// Multiplications.
    pub mul: u64,
    /// Divisions.
    pub div: u64,
    /// Square roots.
    pub sqrt: u64,
    /// Ordered comparisons (`<`, `≤`, `>`, `≥`).
    pub cmp: u64,
    /// Everything else on a lane value: selections, `max`, `|x|`, negation,
    /// bit tests.
    pub other: u64,
}

impl Ops {
    /// The arithmetic operations (`+ − × ÷ √`), the "flops".
    pub fn arithmetic(&self) -> u64 {
        self.add + self.mul + self.div + self.sqrt
    }

    /// Every counted operation.
    pub fn total(&self) -> u64 {
        self.arithmetic() + self.cmp + self.other
    }
}

impl Add for Ops {
    type Output = Ops;
    fn add(self, o: Ops) -> Ops {
        Ops {
            add: self.add + o.add,
            mul: self.mul + o.mul,
            div: self.div + o.div,
            sqrt: self.sqrt + o.sqrt,
            cmp: self.cmp + o.cmp,
            other: self.other + o.other,
        }
    }
}

/// Operation counts of one run, by [`Part`].
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    parts: [Ops; Part::ALL.len()],
}

impl Counts {
    /// The counts of `part`.
    pub fn part(&self, part: Part) -> Ops {
        self.parts[part.index()]
    }

    /// The counts of every part together.
    pub fn total(&self) -> Ops {
        self.parts.iter().fold(Ops::default(), |a, &b| a + b)
    }
}

thread_local! {
    static COUNTS: RefCell<Counts> = RefCell::new(Counts::default());
    static PART: Cell<Part> = const { Cell::new(Part::Setup) };
}

/// Runs `f` and returns what it returned with the operations it did on
/// [`Counted`] values on this thread.
pub fn count<R>(f: impl FnOnce() -> R) -> (R, Counts) {
    COUNTS.with(|c| *c.borrow_mut() = Counts::default());
    PART.with(|p| p.set(Part::Setup));
    let r = f();
    (r, COUNTS.with(|c| c.borrow().clone()))
}

#[inline]
fn tally(kind: impl FnOnce(&mut Ops) -> &mut u64) {
    let part = PART.with(Cell::get);
    COUNTS.with(|c| *kind(&mut c.borrow_mut().parts[part.index()]) += 1);
}

/// One `f64` lane whose operations are counted (see the module's doc).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Counted(pub f64);

macro_rules! counted_op {
    ($tr:ident, $f:ident, $atr:ident, $af:ident, $op:tt, $kind:ident) => {
        impl $tr for Counted {
            type Output = Counted;
            fn $f(self, o: Counted) -> Counted {
                tally(|c| &mut c.$kind);
                Counted(self.0 $op o.0)
            }
        }
        impl $atr for Counted {
            fn $af(&mut self, o: Counted) {
                *self = $tr::$f(*self, o);
            }
        }
    };
}
counted_op!(Add, add, AddAssign, add_assign, +, add);
counted_op!(Sub, sub, SubAssign, sub_assign, -, add);
counted_op!(Mul, mul, MulAssign, mul_assign, *, mul);

impl Div for Counted {
    type Output = Counted;
    fn div(self, o: Counted) -> Counted {
        tally(|c| &mut c.div);
        Counted(self.0 / o.0)
    }
}

impl Neg for Counted {
    type Output = Counted;
    fn neg(self) -> Counted {
        tally(|c| &mut c.other);
        Counted(-self.0)
    }
}

impl Real for Counted {
    type Mask = bool;
    const LANES: usize = 1;
    fn splat(v: f64) -> Self {
        Counted(v)
    }
    fn lane(self, _i: usize) -> f64 {
        self.0
    }
    fn from_lanes(v: &[f64]) -> Self {
        Counted(v[0])
    }
    fn write_lanes(self, out: &mut [f64]) {
        out[0] = self.0;
    }
    fn gt(self, o: Self) -> bool {
        tally(|c| &mut c.cmp);
        self.0 > o.0
    }
    fn lt(self, o: Self) -> bool {
        tally(|c| &mut c.cmp);
        self.0 < o.0
    }
    fn ge(self, o: Self) -> bool {
        tally(|c| &mut c.cmp);
        self.0 >= o.0
    }
    fn le(self, o: Self) -> bool {
        tally(|c| &mut c.cmp);
        self.0 <= o.0
    }
    fn select(m: bool, a: Self, b: Self) -> Self {
        tally(|c| &mut c.other);
        if m { a } else { b }
    }
    fn sqrt(self) -> Self {
        tally(|c| &mut c.sqrt);
        Counted(self.0.sqrt())
    }
    fn larger(self, o: Self) -> Self {
        tally(|c| &mut c.other);
        Counted(self.0.larger(o.0))
    }
    fn smaller(self, o: Self) -> Self {
        tally(|c| &mut c.other);
        Counted(self.0.smaller(o.0))
    }
    fn magnitude(self) -> Self {
        tally(|c| &mut c.other);
        Counted(self.0.abs())
    }
    fn bit_set(self, bit: u32) -> bool {
        tally(|c| &mut c.other);
        self.0.bit_set(bit)
    }
    fn mask_lane(m: bool, _i: usize) -> bool {
        m
    }
    fn mask_bits(m: bool) -> u32 {
        u32::from(m)
    }
    fn enter(part: Part) {
        PART.with(|p| p.set(part));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::real::sin_cos;

    #[test]
    fn counts_each_kind_under_the_part_entered() {
        let ((), c) = count(|| {
            let (a, b) = (Counted(2.0), Counted(3.0));
            let _ = a + b - a * b / b;
            Counted::enter(Part::Metrics);
            let _ = (a.sqrt(), a.lt(b), Counted::select(true, a, b), -a);
        });
        assert_eq!(c.part(Part::Setup), Ops { add: 2, mul: 1, div: 1, ..Ops::default() });
        assert_eq!(c.part(Part::Metrics), Ops { sqrt: 1, cmp: 1, other: 2, ..Ops::default() });
        assert_eq!(c.total().total(), 8);
    }

    #[test]
    fn a_sine_and_cosine_is_what_its_code_says() {
        // sin_cos: 3 to round the argument, 6 to reduce it, 1 to square it,
        // 13 for the sine's polynomial, 18 for the cosine's compensated one;
        // 2 bit tests, 4 selections and 2 negations for the quadrant.
        let (_, c) = count(|| sin_cos(Counted(0.7)));
        let ops = c.part(Part::Setup);
        assert_eq!((ops.add + ops.mul, ops.div, ops.sqrt, ops.cmp), (41, 0, 0, 0), "{ops:?}");
        assert_eq!(ops.other, 2 + 4 + 2);
    }
}
