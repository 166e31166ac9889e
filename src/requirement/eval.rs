//! The quantitative semantics of REQUIREMENTS.md on the integrator grid.
//!
//! A [`Program`] is every requirement of a study compiled once: its atoms
//! (each `l < r` as the stack code of its robustness `r − l`, the same atom
//! shared between requirements), and the operator nodes above them in
//! post-order. The batch kernel evaluates the atoms in its lanes at every
//! grid point ([`super::Recorder`]) and hands them, a tile of points at a
//! time, to a [`super::monitor::Monitor`], which applies the operators to
//! every lane at once, in the lanes, as the values arrive;
//! [`Program::evaluate_lanes`] pushes a whole recorded run through the same
//! monitor ([`Program::evaluate`] is its one-lane form):
//!
//! - `not`: `−ρ`; `and` / `or`: `min` / `max`; `φ -> ψ`: `max(−ρ(φ), ρ(ψ))`;
//! - `always[a, b]` / `eventually[a, b]`: the `min` / `max` of the operand
//!   over `j = i + ⌈a/h⌉ … min(i + ⌊b/h⌋, N)`, `+∞` / `−∞` on an empty
//!   window, by van Herk / Gil-Werman: the padded signal cut into blocks of
//!   the window's length, a running `min` forward and backward in each
//!   block, and each window the `min` of one backward and one forward value
//!   (three comparisons per sample, whatever the window's length, no branch
//!   on the data);
//! - `rose(φ)`: `min(ρ(φ, i), −ρ(φ, i − 1))`, `ρ(φ, −1) = −∞`.
//!
//! The requirement's robustness is `ρ(φ, 0)`; [`Robustness::at`] is the
//! grid time of the earliest sample attaining the outermost temporal
//! operator's `min` / `max` (through `not`, `and`, `or`, `->`: the deciding
//! operand's, the left one on a tie). [`naive`] evaluates a formula straight
//! from the definitions, for the tests.

use super::monitor::Monitor;
pub use super::monitor::Scratch;
use super::parse::{Cmp, Expr, Formula, Interval};
use super::{N_SIGNALS, Signal};
use crate::model::real::{Real, abs};

/// One instruction of an atom's stack code.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Op {
    /// Push a signal.
    Sig(usize),
    /// Push a number.
    Num(f64),
    /// `a + b`.
    Add,
    /// `a − b`.
    Sub,
    /// `a × b`.
    Mul,
    /// `a ÷ b`.
    Div,
    /// `−a`.
    Neg,
    /// `|a|`.
    Abs,
}

/// A window in grid indices: `lo = ⌈a/h⌉ … hi = ⌊b/h⌋` (`usize::MAX`: no end).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Win {
    a: f64,
    b: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Node {
    Atom(usize),
    Not(usize),
    And(usize, usize),
    Or(usize, usize),
    Implies(usize, usize),
    Always(Win, usize),
    Eventually(Win, usize),
    Rose(usize),
}

impl Node {
    /// Its operands (none for an atom).
    pub(super) fn operands(self) -> impl Iterator<Item = usize> {
        let (a, b) = match self {
            Node::Atom(_) => (None, None),
            Node::Not(a) | Node::Rose(a) | Node::Always(_, a) | Node::Eventually(_, a) => (Some(a), None),
            Node::And(a, b) | Node::Or(a, b) | Node::Implies(a, b) => (Some(a), Some(b)),
        };
        a.into_iter().chain(b)
    }

    /// The window of `always` / `eventually`.
    pub(super) fn window(self) -> Option<Win> {
        match self {
            Node::Always(w, _) | Node::Eventually(w, _) => Some(w),
            _ => None,
        }
    }
}

/// Every requirement of a study, compiled (see the module doc).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Program {
    atoms: Vec<Vec<Op>>,
    needs: [bool; N_SIGNALS],
    nodes: Vec<Node>,
    roots: Vec<usize>,
    depth: usize,
}

/// A requirement's robustness at `i = 0` and the time (s) of the sample
/// that decides it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Robustness {
    /// `ρ(φ, 0)` in the atoms' units (`±∞` where the semantics give it; a
    /// zero is `+0`).
    pub rho: f64,
    /// The grid time (s) of the deciding sample.
    pub at: f64,
}

/// `⌈x⌉`, a value within `1e-9` of an integer taken as that integer.
fn ceil_index(x: f64) -> usize {
    let r = x.round();
    (if (x - r).abs() <= 1e-9 { r } else { x.ceil() }) as usize
}

/// `⌊x⌋`, a value within `1e-9` of an integer taken as that integer.
fn floor_index(x: f64) -> usize {
    let r = x.round();
    (if (x - r).abs() <= 1e-9 { r } else { x.floor() }) as usize
}

impl Win {
    fn of(w: Option<Interval>) -> Win {
        w.map_or(Win { a: 0.0, b: f64::INFINITY }, |w| Win { a: w.a, b: w.b })
    }

    /// `(⌈a/h⌉, ⌊b/h⌋)`.
    pub(super) fn indices(self, h: f64) -> (usize, usize) {
        let hi = if self.b.is_finite() { floor_index(self.b / h) } else { usize::MAX };
        (ceil_index(self.a / h), hi)
    }
}

/// The lanes of grid index `i` of lane-interleaved values `x` (a function,
/// not a closure, so that it is always inlined into the kernel).
#[inline(always)]
pub(super) fn ld<T: Real>(x: &[f64], i: usize) -> T {
    T::from_lanes(&x[i * T::LANES..(i + 1) * T::LANES])
}

/// `min(a, b)` as the semantics take it: `b` where `b < a`, else `a` (one
/// `MINPD`).
#[inline(always)]
pub(super) fn mn<T: Real>(a: T, b: T) -> T {
    b.smaller(a)
}

/// `max(a, b)`: `b` where `b > a`, else `a` (one `MAXPD`).
#[inline(always)]
pub(super) fn mx<T: Real>(a: T, b: T) -> T {
    b.larger(a)
}

/// `v` where it beats `acc` (`MIN`: is lower, else higher), else `acc` (a
/// NaN `v` never does): a window's or a fold's step. (A plain function, not
/// a closure, which may be compiled out of line without the kernel's
/// instruction set.)
#[inline(always)]
pub(super) fn op<T: Real, const MIN: bool>(acc: T, v: T) -> T {
    if MIN { mn(acc, v) } else { mx(acc, v) }
}

/// Stack code of `e`, appended to `ops`.
fn emit(e: &Expr, ops: &mut Vec<Op>) {
    match e {
        Expr::Num(x) => ops.push(Op::Num(*x)),
        Expr::Sig(s) => ops.push(Op::Sig(s.index())),
        Expr::Abs(a) => {
            emit(a, ops);
            ops.push(Op::Abs);
        }
        Expr::Neg(a) => {
            emit(a, ops);
            ops.push(Op::Neg);
        }
        Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) => {
            emit(a, ops);
            emit(b, ops);
            ops.push(match e {
                Expr::Add(..) => Op::Add,
                Expr::Sub(..) => Op::Sub,
                Expr::Mul(..) => Op::Mul,
                _ => Op::Div,
            });
        }
    }
}

/// The deepest stack `ops` needs.
fn depth(ops: &[Op]) -> usize {
    let (mut sp, mut most) = (0usize, 0usize);
    for op in ops {
        match op {
            Op::Sig(_) | Op::Num(_) => sp += 1,
            Op::Add | Op::Sub | Op::Mul | Op::Div => sp -= 1,
            Op::Neg | Op::Abs => {}
        }
        most = most.max(sp);
    }
    most
}

/// The value of an atom's stack code on the signals `sig`, in lanes.
#[inline(always)]
pub fn atom_value<T: Real>(ops: &[Op], sig: &[T; N_SIGNALS], stack: &mut [T]) -> T {
    let mut sp = 0usize;
    for op in ops {
        match *op {
            Op::Sig(i) => {
                stack[sp] = sig[i];
                sp += 1;
            }
            Op::Num(x) => {
                stack[sp] = T::splat(x);
                sp += 1;
            }
            Op::Neg => stack[sp - 1] = -stack[sp - 1],
            Op::Abs => stack[sp - 1] = abs(stack[sp - 1]),
            Op::Add | Op::Sub | Op::Mul | Op::Div => {
                sp -= 1;
                let (a, b) = (stack[sp - 1], stack[sp]);
                stack[sp - 1] = match *op {
                    Op::Add => a + b,
                    Op::Sub => a - b,
                    Op::Mul => a * b,
                    _ => a / b,
                };
            }
        }
    }
    stack[0]
}

/// Where a value of an atom's stack code is while [`atom_tile`] computes a
/// tile: a signal's row of the tile, a number, or a stack slot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Loc {
    /// Row `j` of the tile (the signal in place `j` of the recorder).
    Tile(usize),
    /// A number.
    Num(f64),
    /// Stack slot `d` (slot 0 is the output).
    Stack(usize),
}

/// An operand of one pass of [`atom_tile`] over a tile: a point's value
/// from the point's lanes of the destination (`own`) or of the operand's
/// row (`row`, one of [`Get::rows`]).
trait Get: Copy {
    /// The operand's row, a point's lanes at a time (an operand without a
    /// row: empty slices).
    fn rows<'a>(self, lanes: usize) -> impl Iterator<Item = &'a [f64]>
    where
        Self: 'a;
    /// The operand at a point.
    fn get<T: Real>(self, own: &[f64], row: &[f64]) -> T;
}

/// The destination's own value (an operation in place).
#[derive(Clone, Copy)]
struct InPlace;

impl Get for InPlace {
    fn rows<'a>(self, _: usize) -> impl Iterator<Item = &'a [f64]> {
        std::iter::repeat(&[][..])
    }
    #[inline(always)]
    fn get<T: Real>(self, own: &[f64], _: &[f64]) -> T {
        ld::<T>(own, 0)
    }
}

/// Values elsewhere: a row of the tile or the slot above.
#[derive(Clone, Copy)]
struct Row<'a>(&'a [f64]);

impl<'r> Get for Row<'r> {
    fn rows<'a>(self, lanes: usize) -> impl Iterator<Item = &'a [f64]>
    where
        Self: 'a,
    {
        self.0.chunks_exact(lanes)
    }
    #[inline(always)]
    fn get<T: Real>(self, _: &[f64], row: &[f64]) -> T {
        ld::<T>(row, 0)
    }
}

/// A number.
#[derive(Clone, Copy)]
struct Splat(f64);

impl Get for Splat {
    fn rows<'a>(self, _: usize) -> impl Iterator<Item = &'a [f64]> {
        std::iter::repeat(&[][..])
    }
    #[inline(always)]
    fn get<T: Real>(self, _: &[f64], _: &[f64]) -> T {
        T::splat(self.0)
    }
}

/// `dst[k] = op(a[k])` or `op(a[k], b[k])` for the `m` points of a tile.
#[inline(always)]
fn pass<T: Real, A: Get, B: Get>(op: Op, dst: &mut [f64], a: A, b: B, m: usize) {
    // The operation chosen once, then a loop of it (a `match` inside the
    // loop stays there: a jump through a table at every point), over exact
    // chunks (no bounds check per point).
    let lanes = T::LANES;
    macro_rules! each {
        (|$x:ident, $d:ident, $rb:ident| $e:expr) => {
            for (($d, ra), $rb) in dst[..m * lanes].chunks_exact_mut(lanes).zip(a.rows(lanes)).zip(b.rows(lanes)) {
                let $x: T = a.get($d, ra);
                let r: T = $e;
                r.write_lanes($d);
            }
        };
    }
    match op {
        Op::Neg => each!(|x, d, _rb| -x),
        Op::Abs => each!(|x, d, _rb| abs(x)),
        Op::Add => each!(|x, d, rb| x + b.get(d, rb)),
        Op::Sub => each!(|x, d, rb| x - b.get(d, rb)),
        Op::Mul => each!(|x, d, rb| x * b.get(d, rb)),
        _ => each!(|x, d, rb| x / b.get(d, rb)),
    }
}

/// The values of an atom's stack code at `m` consecutive grid points at
/// once, in lanes: the same operations in the same order as [`atom_value`]
/// at each point, one pass over the points per operation (the dispatch
/// is paid once per tile, not per point). `tile` holds the signals the
/// program reads, signal `i` at `tile[slot[i] * width ..]` (`m × LANES`
/// values, point-major); `stack` is at least `depth × width` values; the
/// result goes to `out` (`m × LANES` values), which is the stack's slot 0.
/// A signal or a number is read where it is, never copied onto the stack
/// (`locs` is working memory).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn atom_tile<T: Real>(
    ops: &[Op],
    tile: &[f64],
    slot: &[usize; N_SIGNALS],
    width: usize,
    m: usize,
    stack: &mut [f64],
    locs: &mut Vec<Loc>,
    out: &mut [f64],
) {
    let len = m * T::LANES;
    locs.clear();
    for &op in ops {
        let b = match op {
            Op::Sig(i) => {
                locs.push(Loc::Tile(slot[i]));
                continue;
            }
            Op::Num(x) => {
                locs.push(Loc::Num(x));
                continue;
            }
            Op::Neg | Op::Abs => None,
            Op::Add | Op::Sub | Op::Mul | Op::Div => locs.pop(),
        };
        let a = locs.pop().expect("stack code leaves an operand");
        let d = locs.len();
        // Slot d is the result (slot 0 is `out`, slot s > 0 is
        // stack[(s − 1) · width ..]); a slot above it is `b`'s.
        let (dst, above): (&mut [f64], &[f64]) = if d == 0 {
            (&mut out[..len], &stack[..])
        } else {
            let (lower, upper) = stack.split_at_mut(d * width);
            (&mut lower[(d - 1) * width..(d - 1) * width + len], upper)
        };
        let row = |l: Loc| match l {
            Loc::Tile(j) => &tile[j * width..j * width + len],
            _ => &above[..len],
        };
        match (a, b) {
            (Loc::Stack(_), None) => pass::<T, _, _>(op, dst, InPlace, Splat(0.0), m),
            (Loc::Num(x), None) => pass::<T, _, _>(op, dst, Splat(x), Splat(0.0), m),
            (l, None) => pass::<T, _, _>(op, dst, Row(row(l)), Splat(0.0), m),
            (Loc::Stack(_), Some(Loc::Num(y))) => pass::<T, _, _>(op, dst, InPlace, Splat(y), m),
            (Loc::Stack(_), Some(l)) => pass::<T, _, _>(op, dst, InPlace, Row(row(l)), m),
            (Loc::Num(x), Some(Loc::Num(y))) => pass::<T, _, _>(op, dst, Splat(x), Splat(y), m),
            (Loc::Num(x), Some(l)) => pass::<T, _, _>(op, dst, Splat(x), Row(row(l)), m),
            (la, Some(Loc::Num(y))) => pass::<T, _, _>(op, dst, Row(row(la)), Splat(y), m),
            (la, Some(lb)) => pass::<T, _, _>(op, dst, Row(row(la)), Row(row(lb)), m),
        }
        locs.push(Loc::Stack(d));
    }
    // An atom that is a bare signal or number (no operation) still fills
    // `out`.
    match locs.pop() {
        Some(Loc::Tile(j)) => out[..len].copy_from_slice(&tile[j * width..j * width + len]),
        Some(Loc::Num(x)) => out[..len].fill(x),
        _ => {}
    }
}

impl Program {
    /// Compiles `formulas` (one root each, in order).
    pub fn compile<'a>(formulas: impl IntoIterator<Item = &'a Formula>) -> Program {
        let mut p = Program::default();
        for f in formulas {
            let root = p.node(f);
            p.roots.push(root);
        }
        p.depth = p.atoms.iter().map(|a| depth(a)).max().unwrap_or(0);
        p
    }

    fn push(&mut self, n: Node) -> usize {
        self.nodes.push(n);
        self.nodes.len() - 1
    }

    fn node(&mut self, f: &Formula) -> usize {
        match f {
            Formula::Atom(l, cmp, r) => {
                let mut ops = Vec::new();
                let (a, b) = match cmp {
                    Cmp::Lt | Cmp::Le => (r, l),
                    Cmp::Gt | Cmp::Ge => (l, r),
                };
                emit(a, &mut ops);
                emit(b, &mut ops);
                ops.push(Op::Sub);
                for op in &ops {
                    if let Op::Sig(i) = op {
                        self.needs[*i] = true;
                    }
                }
                let k = match self.atoms.iter().position(|o| *o == ops) {
                    Some(k) => k,
                    None => {
                        self.atoms.push(ops);
                        self.atoms.len() - 1
                    }
                };
                self.push(Node::Atom(k))
            }
            Formula::Not(a) => {
                let a = self.node(a);
                self.push(Node::Not(a))
            }
            Formula::Rose(a) => {
                let a = self.node(a);
                self.push(Node::Rose(a))
            }
            Formula::And(a, b) | Formula::Or(a, b) | Formula::Implies(a, b) => {
                let (a, b) = (self.node(a), self.node(b));
                self.push(match f {
                    Formula::And(..) => Node::And(a, b),
                    Formula::Or(..) => Node::Or(a, b),
                    _ => Node::Implies(a, b),
                })
            }
            Formula::Always(w, a) => {
                let a = self.node(a);
                self.push(Node::Always(Win::of(*w), a))
            }
            Formula::Eventually(w, a) => {
                let a = self.node(a);
                self.push(Node::Eventually(Win::of(*w), a))
            }
        }
    }

    /// Whether there is nothing to evaluate.
    pub fn is_empty(&self) -> bool {
        self.roots.is_empty()
    }

    /// The distinct atoms' stack code.
    pub fn atoms(&self) -> &[Vec<Op>] {
        &self.atoms
    }

    /// The deepest stack an atom needs.
    pub fn stack_depth(&self) -> usize {
        self.depth
    }

    /// Whether some atom reads `s`.
    #[inline(always)]
    pub fn needs(&self, s: Signal) -> bool {
        self.needs[s.index()]
    }

    /// Each requirement's robustness from one run's atom values
    /// (`atoms[k][i]`: atom `k` at grid index `i = 0 … N`) on a grid of
    /// step `h` (s).
    pub fn evaluate(&self, atoms: &[Vec<f64>], h: f64) -> Vec<Robustness> {
        let refs: Vec<&[f64]> = atoms.iter().map(Vec::as_slice).collect();
        self.evaluate_in(&refs, h, &mut Scratch::default())
    }

    /// [`Program::evaluate`] with the working memory of `scratch` (kept
    /// between calls, so that runs allocate it once).
    pub fn evaluate_in(&self, atoms: &[&[f64]], h: f64, scratch: &mut Scratch) -> Vec<Robustness> {
        self.evaluate_lanes::<f64>(atoms, h, scratch).pop().expect("one lane")
    }

    /// The operator nodes in post-order (operands first).
    pub(super) fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// The root node of each requirement.
    pub(super) fn roots(&self) -> &[usize] {
        &self.roots
    }

    /// The index range (`lo ..= hi`; `lo > hi`: none) at which each node
    /// must be computed for the roots at `i = 0`, on a grid of step `h`
    /// whose last index is `last`: an operand of `always[a, b]` needed at
    /// `lo … hi` over `lo + ⌈a/h⌉ … min(hi + ⌊b/h⌋, N)`.
    pub(super) fn need(&self, h: f64, last: usize) -> Vec<(usize, usize)> {
        let mut need = vec![(usize::MAX, 0usize); self.nodes.len()];
        for &r in &self.roots {
            need[r] = (0, 0);
        }
        let widen = |need: &mut Vec<(usize, usize)>, k: usize, lo: usize, hi: usize| {
            let hi = hi.min(last);
            if lo <= hi {
                need[k] = (need[k].0.min(lo), need[k].1.max(hi));
            }
        };
        for k in (0..self.nodes.len()).rev() {
            let (lo, hi) = need[k];
            if lo > hi {
                continue;
            }
            match self.nodes[k] {
                Node::Atom(_) => {}
                Node::Not(a) => widen(&mut need, a, lo, hi),
                Node::And(a, b) | Node::Or(a, b) | Node::Implies(a, b) => {
                    widen(&mut need, a, lo, hi);
                    widen(&mut need, b, lo, hi);
                }
                Node::Rose(a) => widen(&mut need, a, lo.saturating_sub(1), hi),
                Node::Always(w, a) | Node::Eventually(w, a) => {
                    let (wa, wb) = w.indices(h);
                    if wa <= wb {
                        widen(&mut need, a, lo.saturating_add(wa), hi.saturating_add(wb));
                    }
                }
            }
        }
        need
    }

    /// Each lane's robustness of every requirement, from the atom values of
    /// `T::LANES` runs interleaved lane by lane (`atoms[k][i · LANES + l]`:
    /// atom `k` of lane `l` at grid index `i = 0 … N`), the operators applied
    /// to all lanes at once with `T`'s operations by a [`Monitor`] (so a lane
    /// computes the bits one lane alone computes, and the bits the batch
    /// kernel computes as the values arrive).
    #[inline(always)]
    pub fn evaluate_lanes<T: Real>(&self, atoms: &[&[f64]], h: f64, scratch: &mut Scratch) -> Vec<Vec<Robustness>> {
        let n = atoms.first().map_or(1, |a| a.len() / T::LANES);
        let mut m = Monitor::new(self, n, h, T::LANES, scratch);
        m.push::<T>(atoms, n);
        let out = m.finish::<T>();
        m.recycle(scratch);
        out
    }
}

/// `out[i] = min` (or `max`) of `x[j]` over `j = i + a … min(i + b, N)`
/// (`N = x.len() − 1`), the identity (`±∞`) where that is empty, by van
/// Herk / Gil-Werman.
pub fn sliding(x: &[f64], a: usize, b: usize, is_min: bool) -> Vec<f64> {
    let mut out = vec![0.0; x.len()];
    if is_min {
        sliding_into::<f64, true>((x, 0), x.len() - 1, a, b, (0, x.len() - 1), (&mut out, 0));
    } else {
        sliding_into::<f64, false>((x, 0), x.len() - 1, a, b, (0, x.len() - 1), (&mut out, 0));
    }
    out
}

/// [`sliding`] (`MIN`: the min, else the max) on the lanes of `T` at once,
/// for `i = lo … hi` only: `x.0[(j − x.1) · LANES + l]` is lane `l` at grid
/// index `j` (only the indices the windows reach need be there, `last` the
/// grid's last), and window `i` goes to `out.0[(i − out.1) · LANES ..]`
/// (which is also its working memory). A NaN is never taken, as `f64::min`
/// ignores it: the result is the window's extremum however the indices
/// are cut into blocks (the sign of a zero aside).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn sliding_into<T: Real, const MIN: bool>(
    (x, xb): (&[f64], usize),
    last: usize,
    a: usize,
    b: usize,
    (lo, hi): (usize, usize),
    (out, ob): (&mut [f64], usize),
) {
    let lanes = T::LANES;
    let id = if MIN { f64::INFINITY } else { f64::NEG_INFINITY };
    let op = op::<T, MIN>;
    // The loads go through plain functions, not closures: a closure is
    // compiled without the kernel's instruction set, and the vector loads
    // it made were calls. (`at` does no vector work.)
    let at = |i: usize| (i - ob) * lanes;
    let b = b.min(last);
    // Windows are non-empty for i + a <= N (and a <= b).
    if a > b || a > last || lo > last - a {
        out[at(lo)..at(hi + 1)].fill(id);
        return;
    }
    let top = hi.min(last - a);
    out[at(top + 1)..at(hi + 1)].fill(id);
    let count = top - lo + 1;
    let w = b - a + 1;
    // A few windows, or windows of one sample: directly.
    if w == 1 || count * w <= 4 * (count + w) {
        for i in lo..=top {
            let end = (i + b).min(last);
            let mut acc = T::splat(id);
            for j in i + a..=end {
                acc = op(acc, ld::<T>(x, j - xb));
            }
            acc.write_lanes(&mut out[at(i)..]);
        }
        return;
    }
    // Over y[k] = x[lo + a + k] (the identity past `to`) cut into blocks of
    // `w`: bwd[k] is the min from k to the end of its block, and the window
    // of `lo + k` is min(bwd[k], the min from the start of the block of
    // k + w − 1 to k + w − 1), which a running value gives as k grows. Block
    // by block: the block's `bwd` (one block long), then its windows, whose
    // forward pass reads the next block, which its `bwd` reads again while
    // it is still in cache (two passes over all the values before kept
    // neither them nor a whole-chunk `bwd` in cache).
    let from = lo + a;
    let to = (top + b).min(last);
    // y[k] is the operand for k < `valid` (at least `count`), the identity
    // beyond, which changes no running value: those steps are skipped
    // rather than tested for at every sample.
    let valid = to + 1 - from;
    // The first window's block starts at 0: its prefix up to w − 2 first.
    let mut fwd = T::splat(id);
    for j in 0..(w - 1).min(valid) {
        fwd = op(fwd, ld::<T>(x, from + j - xb));
    }
    for block in (0..count).step_by(w) {
        let end = (block + w).min(count);
        // bwd[k] goes where window k's value goes, which the forward pass
        // then reads and overwrites (no array besides `out`, and the
        // lines it writes are those it has just read).
        let mut acc = T::splat(id);
        for k in (end..(block + w).min(valid)).rev() {
            acc = op(acc, ld::<T>(x, from + k - xb));
        }
        for k in (block..end).rev() {
            acc = op(acc, ld::<T>(x, from + k - xb));
            acc.write_lanes(&mut out[at(lo + k)..]);
        }
        // The block's first window continues the running value; the next
        // restarts it (its j = k + w − 1 starts a block).
        let j = block + w - 1;
        if j < valid {
            fwd = op(fwd, ld::<T>(x, from + j - xb));
        }
        op(fwd, ld::<T>(out, lo + block - ob)).write_lanes(&mut out[at(lo + block)..]);
        fwd = T::splat(id);
        // k < `real` reads a value (j < valid).
        let real = (valid + 1).saturating_sub(w).clamp(block + 1, end);
        for k in block + 1..real {
            fwd = op(fwd, ld::<T>(x, from + k + w - 1 - xb));
            op(fwd, ld::<T>(out, lo + k - ob)).write_lanes(&mut out[at(lo + k)..]);
        }
        for k in real..end {
            op(fwd, ld::<T>(out, lo + k - ob)).write_lanes(&mut out[at(lo + k)..]);
        }
    }
}

/// The value of `e` at grid index `i` of `signals` (`signals[s][i]`).
fn naive_expr(e: &Expr, signals: &[Vec<f64>], i: usize) -> f64 {
    match e {
        Expr::Num(x) => *x,
        Expr::Sig(s) => signals[s.index()][i],
        Expr::Abs(a) => naive_expr(a, signals, i).abs(),
        Expr::Neg(a) => -naive_expr(a, signals, i),
        Expr::Add(a, b) => naive_expr(a, signals, i) + naive_expr(b, signals, i),
        Expr::Sub(a, b) => naive_expr(a, signals, i) - naive_expr(b, signals, i),
        Expr::Mul(a, b) => naive_expr(a, signals, i) * naive_expr(b, signals, i),
        Expr::Div(a, b) => naive_expr(a, signals, i) / naive_expr(b, signals, i),
    }
}

/// `ρ(φ, i)` straight from REQUIREMENTS.md's definitions, on full signal
/// traces `signals[s][0 … N]` (indexed by [`Signal::index`]) of step `h`;
/// quadratic in the windows, for the tests.
pub fn naive(f: &Formula, signals: &[Vec<f64>], h: f64, i: usize) -> f64 {
    let n = signals.iter().map(Vec::len).max().unwrap_or(1) - 1;
    let window = |w: &Option<Interval>| -> (usize, usize) {
        let (lo, hi) = Win::of(*w).indices(h);
        (i.saturating_add(lo), i.saturating_add(hi).min(n))
    };
    match f {
        Formula::Atom(l, cmp, r) => {
            let (l, r) = (naive_expr(l, signals, i), naive_expr(r, signals, i));
            match cmp {
                Cmp::Lt | Cmp::Le => r - l,
                Cmp::Gt | Cmp::Ge => l - r,
            }
        }
        Formula::Not(a) => -naive(a, signals, h, i),
        Formula::And(a, b) => naive(a, signals, h, i).min(naive(b, signals, h, i)),
        Formula::Or(a, b) => naive(a, signals, h, i).max(naive(b, signals, h, i)),
        Formula::Implies(a, b) => (-naive(a, signals, h, i)).max(naive(b, signals, h, i)),
        Formula::Always(w, a) => {
            let (lo, hi) = window(w);
            (lo..=hi).map(|j| naive(a, signals, h, j)).fold(f64::INFINITY, f64::min)
        }
        Formula::Eventually(w, a) => {
            let (lo, hi) = window(w);
            (lo..=hi).map(|j| naive(a, signals, h, j)).fold(f64::NEG_INFINITY, f64::max)
        }
        Formula::Rose(a) => {
            let prev = if i == 0 { f64::NEG_INFINITY } else { naive(a, signals, h, i - 1) };
            naive(a, signals, h, i).min(-prev)
        }
    }
}

/// The traces of a run whose force is `f` (N) at step `h` (s) against a
/// desired 40 N: `t`, `f`, `F_d` and `e` set, every other signal 0.
#[cfg(test)]
pub(super) fn force_signals(f: &[f64], h: f64) -> Vec<Vec<f64>> {
    let n = f.len();
    let mut signals = vec![vec![0.0; n]; N_SIGNALS];
    signals[Signal::T.index()] = (0..n).map(|i| i as f64 * h).collect();
    signals[Signal::F.index()] = f.to_vec();
    signals[Signal::Fd.index()] = vec![40.0; n];
    signals[Signal::E.index()] = f.iter().map(|x| x - 40.0).collect();
    signals
}

/// The atom values of `program` on full signal traces (`signals[s][i]`), as
/// the kernel computes them: for [`Program::evaluate`] on a recorded trace.
pub fn atoms_of(program: &Program, signals: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n = signals.iter().map(Vec::len).max().unwrap_or(0);
    let mut stack = vec![0.0; program.stack_depth().max(1)];
    program
        .atoms()
        .iter()
        .map(|ops| {
            (0..n)
                .map(|i| {
                    let sig: [f64; N_SIGNALS] = std::array::from_fn(|s| signals[s].get(i).copied().unwrap_or(0.0));
                    atom_value(ops, &sig, &mut stack)
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::requirement::parse;

    #[test]
    fn sliding_windows_are_the_plain_min_and_max() {
        let x: Vec<f64> = (0..37).map(|i| ((i * 7919) % 23) as f64 - 11.0).collect();
        let n = x.len() - 1;
        for lo in [0, 1, 3, 36, 37, 50] {
            for hi in [0, 1, 2, 5, 11, 36, 40, usize::MAX] {
                for is_min in [true, false] {
                    let got = sliding(&x, lo, hi, is_min);
                    for (i, g) in got.iter().enumerate() {
                        let (a, b) = (i.saturating_add(lo), i.saturating_add(hi).min(n));
                        let want = if a > b {
                            if is_min { f64::INFINITY } else { f64::NEG_INFINITY }
                        } else if is_min {
                            x[a..=b].iter().copied().fold(f64::INFINITY, f64::min)
                        } else {
                            x[a..=b].iter().copied().fold(f64::NEG_INFINITY, f64::max)
                        };
                        assert_eq!(*g, want, "lo {lo} hi {hi} i {i} min {is_min}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_range_of_windows_is_the_same_as_the_whole() {
        let x: Vec<f64> = (0..300).map(|i| ((i * 104729) % 97) as f64).collect();
        for (a, b) in [(0, 0), (0, 5), (3, 40), (10, 299), (0, usize::MAX), (250, 400), (299, 299)] {
            for is_min in [true, false] {
                let whole = sliding(&x, a, b, is_min);
                for (lo, hi) in [(0, 0), (0, 299), (17, 18), (100, 260), (290, 299), (5, 5)] {
                    let mut out = vec![f64::NAN; x.len()];
                    if is_min {
                        sliding_into::<f64, true>((&x, 0), x.len() - 1, a, b, (lo, hi), (&mut out, 0));
                    } else {
                        sliding_into::<f64, false>((&x, 0), x.len() - 1, a, b, (lo, hi), (&mut out, 0));
                    }
                    assert_eq!(&out[lo..=hi], &whole[lo..=hi], "a {a} b {b} range {lo}..={hi} min {is_min}");
                }
            }
        }
    }

    #[test]
    fn lanes_evaluate_each_lane_as_it_alone_would() {
        // Four runs interleaved: every operator, windows long and short,
        // NaN and ties in the data; each lane's robustness and deciding
        // time are its own run's, bit for bit.
        use crate::model::real::F64x4;
        let (h, n) = (0.01, 400);
        let texts = [
            "always[0.5, 2] abs(f - 3) < 1 and eventually[0, 0.3] e > -0.5",
            "always (rose(f > 1) -> eventually[0, 0.3] always[0, 1] abs(e) <= 0.5)",
            "not (f <= 2 or always[1, 1.5] u1 >= -1)",
            "eventually[3.5, 10] f > 4",
            "f <= 80",
        ];
        let formulas: Vec<Formula> = texts.iter().map(|t| parse::parse(t).unwrap()).collect();
        let p = Program::compile(&formulas);
        #[allow(clippy::needless_range_loop)] // one grid index into several signals
        let run = |lane: usize| -> Vec<Vec<f64>> {
            let mut sig = vec![vec![0.0; n + 1]; N_SIGNALS];
            for i in 0..=n {
                let t = i as f64 * h;
                let f = if lane == 3 && i == 200 { f64::NAN } else { 3.0 + ((lane + 1) as f64 * t).sin() * 1.5 };
                sig[Signal::F.index()][i] = if lane == 2 { f.round() } else { f };
                sig[Signal::E.index()][i] = f - 3.0;
                sig[Signal::U1.index()][i] = (t * 0.7 + lane as f64).cos();
            }
            atoms_of(&p, &sig)
        };
        let runs: Vec<Vec<Vec<f64>>> = (0..8).map(run).collect();
        let interleave = |width: usize| -> Vec<Vec<f64>> {
            (0..p.atoms().len())
                .map(|k| (0..=n).flat_map(|i| runs[..width].iter().map(move |r| r[k][i])).collect())
                .collect()
        };
        let (four, eight) = (interleave(4), interleave(8));
        // One scratch for both widths, the wider first: what a thread's pool
        // holds after a sixteen-lane batch.
        let mut scratch = Scratch::default();
        let refs: Vec<&[f64]> = eight.iter().map(Vec::as_slice).collect();
        let mut wide = p.evaluate_lanes::<crate::model::real::F64x8>(&refs, h, &mut scratch);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            #[target_feature(enable = "avx512f")]
            unsafe fn on_avx512(p: &Program, refs: &[&[f64]], h: f64, scratch: &mut Scratch) -> Vec<Vec<Robustness>> {
                p.evaluate_lanes::<crate::model::x86::Avx512x8>(refs, h, scratch)
            }
            // SAFETY: the CPU has AVX-512F.
            let zmm = unsafe { on_avx512(&p, &refs, h, &mut scratch) };
            assert_eq!(zmm, wide, "avx512 lanes");
            wide = zmm;
        }
        let refs: Vec<&[f64]> = four.iter().map(Vec::as_slice).collect();
        let narrow = p.evaluate_lanes::<F64x4>(&refs, h, &mut scratch);
        for (l, r) in runs.iter().enumerate() {
            let alone = p.evaluate(r, h);
            let results = if l < 4 { vec![&narrow[l], &wide[l]] } else { vec![&wide[l]] };
            for got in results {
                for (got, want) in got.iter().zip(&alone) {
                    assert_eq!(got.rho.to_bits(), want.rho.to_bits(), "lane {l}: {got:?} vs {want:?}");
                    assert_eq!(got.at, want.at, "lane {l}");
                }
            }
        }
    }

    #[test]
    fn indices_take_near_integers_as_integers() {
        assert_eq!(ceil_index(8.0 / 0.0005), 16000);
        assert_eq!(floor_index(0.3 / 0.001), 300);
        assert_eq!(ceil_index(2.5), 3);
        assert_eq!(floor_index(2.5), 2);
        assert_eq!(ceil_index(3.0 + 2e-9), 4);
    }

    #[test]
    fn the_program_is_the_definition_and_says_where_it_was_decided() {
        let h = 0.1;
        let n = 40;
        let f: Vec<f64> = (0..=n).map(|i| if i < 5 { 0.0 } else { 40.0 + (i as f64 * 0.7).sin() }).collect();
        let signals = force_signals(&f, h);
        let texts = [
            "always[1.5, 10] abs(f - F_d) < 0.5",
            "always (rose(f > 1) -> eventually[0, 0.3] always[0, 1] abs(e) <= 0.5)",
            "eventually[0, 2] f > 1",
            "always f <= 80",
            "not not always[1, 3] e > -2",
            "f > 1 or eventually[3.95, 4] f > 40.5",
            "always[9, 9.99] f > 0",
        ];
        let formulas: Vec<Formula> = texts.iter().map(|t| parse(t).unwrap()).collect();
        let p = Program::compile(&formulas);
        let r = p.evaluate(&atoms_of(&p, &signals), h);
        for (k, f) in formulas.iter().enumerate() {
            assert_eq!(r[k].rho.to_bits(), (naive(f, &signals, h, 0) + 0.0).to_bits(), "{}", texts[k]);
        }
        // The peak sample decides `always f <= 80`.
        let peak = (0..=n).max_by(|a, b| f[*a].total_cmp(&f[*b]).then(b.cmp(a))).unwrap();
        assert_eq!(r[3].at, peak as f64 * h);
        assert_eq!(r[3].rho, 80.0 - f[peak]);
        // The earliest largest force within [0, 2] s decides the eventually.
        let best = (0..=20).fold(0, |b, i| if f[i] > f[b] { i } else { b });
        assert_eq!(r[2].at, best as f64 * h);
        // The same value in both readings of a double negation.
        assert_eq!(r[4].rho, p.evaluate(&atoms_of(&p, &signals), h)[4].rho);
        assert_eq!(r[6].rho, f64::INFINITY, "an empty window");
    }
}
