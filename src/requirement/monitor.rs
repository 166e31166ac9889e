//! The operators of a [`Program`] evaluated as the atom values arrive, a
//! few grid points at a time, in SIMD lanes, with memory bounded by the
//! windows rather than by the run's length.
//!
//! Every node is computed only at the indices its parents read
//! ([`Program::need`]). A node needed at `i = 0` only whose operator is
//! `always` / `eventually` (the outermost temporal operators) is a
//! **fold**: a running `min` / `max` over its window, with the earliest
//! sample that attains it, as the operand's values come; it keeps no array.
//! Every other node keeps its values over a sliding span of indices: the
//! pointwise operators as soon as their operands have them, a windowed
//! operator by van Herk / Gil-Werman once its operand is known
//! `⌊b/h⌋` samples ahead, in chunks of at least twice the window, so each
//! value costs a few comparisons whatever the window's length. A value is
//! dropped once no parent will read it again.
//!
//! Every `min` / `max` of a window ignores NaN (as `f64::min` does) and is
//! otherwise exact, so the result does not depend on how the points were
//! chunked: a window's extremum is one of its values, whichever order they
//! were compared in (a zero's sign aside, which the robustness `+ 0.0`
//! removes). The batch kernel and a one-lane evaluation of a recorded trace
//! therefore give the same bits.
//!
//! Memory per node: `(span kept) × lanes × 8` bytes, the span being about
//! `3 ⌊b/h⌋ + 1024` grid points for the operand of a bounded window, a
//! thousand or so for everything else, and the whole run only under a
//! window without an end (`always φ` below the outermost operator).

use super::eval::{Node, Program, Robustness, ld, mn, mx, sliding_into};
use crate::model::real::Real;

/// Points a windowed operator waits for before computing a chunk, at least.
const MIN_CHUNK: usize = 1024;

/// Dead points a buffer accumulates before it is compacted, at least.
const MIN_DEAD: usize = 1024;

/// How a node is computed.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Role {
    /// No parent reads it.
    Skip,
    /// An outermost `always` / `eventually`: one running value.
    Fold,
    /// Values over a span of indices.
    Values,
}

/// A node's or an atom's values at indices `base …`, lane-interleaved.
#[derive(Debug, Default)]
struct Buf {
    base: usize,
    data: Vec<f64>,
}

/// Working memory of a [`Monitor`], kept between evaluations (a thread's
/// batches reuse it: fresh pages cost more than the evaluation).
#[derive(Debug, Default)]
pub struct Scratch {
    pool: Vec<Vec<f64>>,
    blocks: [Vec<f64>; 3],
}

/// The online evaluation of a [`Program`] for `lanes` runs (see the module
/// doc): atoms in with [`Monitor::push`], robustness out with
/// [`Monitor::finish`].
#[derive(Debug)]
pub struct Monitor<'p> {
    program: &'p Program,
    lanes: usize,
    h: f64,
    /// The last grid index, `N`.
    last: usize,
    need: Vec<(usize, usize)>,
    role: Vec<Role>,
    /// Per node, the next index to compute (a fold: the next operand index
    /// to fold in).
    next: Vec<usize>,
    /// Per entity (the nodes, then the atoms), its values.
    bufs: Vec<Buf>,
    /// Per entity, its value at index 0 once known (what decides reads).
    at0: Vec<Vec<f64>>,
    /// Per fold node, the grid index of its running value (`−1`: none yet).
    index: Vec<Vec<f64>>,
    /// Per entity, the nodes that read it.
    readers: Vec<Vec<usize>>,
    /// Atom points pushed so far.
    recorded: usize,
    blocks: [Vec<f64>; 3],
}

impl<'p> Monitor<'p> {
    /// A monitor of `program` for runs of `points` grid points (`N + 1`) of
    /// step `h` (s) on `lanes` lanes, its arrays taken from `scratch`.
    pub fn new(program: &'p Program, points: usize, h: f64, lanes: usize, scratch: &mut Scratch) -> Self {
        let last = points.max(1) - 1;
        let nodes = program.nodes();
        let need = program.need(h, last);
        let entities = nodes.len() + program.atoms().len();
        let mut take = || {
            let mut v = scratch.pool.pop().unwrap_or_default();
            v.clear();
            v
        };
        let mut bufs: Vec<Buf> = (0..entities).map(|_| Buf { base: 0, data: take() }).collect();
        let at0 = (0..entities).map(|_| vec![f64::NAN; lanes]).collect();
        let mut readers = vec![Vec::new(); entities];
        let mut role = vec![Role::Skip; nodes.len()];
        let mut next = vec![0; nodes.len()];
        let mut index = vec![Vec::new(); nodes.len()];
        let entity = |c: usize| match nodes[c] {
            Node::Atom(j) => nodes.len() + j,
            _ => c,
        };
        for (k, node) in nodes.iter().enumerate() {
            let (lo, hi) = need[k];
            if lo > hi || matches!(node, Node::Atom(_)) {
                continue;
            }
            for c in node.operands() {
                readers[entity(c)].push(k);
            }
            match node {
                Node::Always(w, _) | Node::Eventually(w, _) if (lo, hi) == (0, 0) => {
                    role[k] = Role::Fold;
                    next[k] = w.indices(h).0;
                    let id = if matches!(node, Node::Always(..)) { f64::INFINITY } else { f64::NEG_INFINITY };
                    // The running value lives where the node's value at 0 goes.
                    let mut v = take();
                    v.resize(lanes, id);
                    index[k] = vec![-1.0; lanes];
                    bufs[k].data = v;
                }
                _ => {
                    role[k] = Role::Values;
                    next[k] = lo;
                    bufs[k].base = lo;
                }
            }
        }
        let blocks = std::mem::take(&mut scratch.blocks);
        Monitor { program, lanes, h, last, need, role, next, bufs, at0, index, readers, recorded: 0, blocks }
    }

    /// Gives the monitor's arrays back to `scratch`.
    pub fn recycle(self, scratch: &mut Scratch) {
        scratch.pool.extend(self.bufs.into_iter().map(|b| b.data));
        scratch.blocks = self.blocks;
    }

    /// The entity (a node, or an atom after the nodes) whose values node `c`
    /// has.
    fn entity(&self, c: usize) -> usize {
        match self.program.nodes()[c] {
            Node::Atom(j) => self.program.nodes().len() + j,
            _ => c,
        }
    }

    /// The last index of node `c` known so far (`None`: none yet;
    /// `usize::MAX`: all its parents will read).
    fn known(&self, c: usize) -> Option<usize> {
        match self.program.nodes()[c] {
            Node::Atom(_) => {
                if self.recorded > self.last {
                    Some(usize::MAX)
                } else {
                    self.recorded.checked_sub(1)
                }
            }
            _ => match self.role[c] {
                Role::Skip => Some(usize::MAX),
                Role::Fold => self.fold_done(c).then_some(usize::MAX),
                Role::Values => {
                    if self.next[c] > self.need[c].1 {
                        Some(usize::MAX)
                    } else {
                        self.next[c].checked_sub(1).filter(|&i| i >= self.need[c].0)
                    }
                }
            },
        }
    }

    /// Whether fold node `k` has taken in its whole window.
    fn fold_done(&self, k: usize) -> bool {
        let (a, b) = self.window(k);
        a > b || self.next[k] > b
    }

    /// The operand indices of temporal node `k` at `i = 0`: `⌈a/h⌉ …
    /// min(⌊b/h⌋, N)` (empty when `a > b`).
    fn window(&self, k: usize) -> (usize, usize) {
        let (a, b) = self.program.nodes()[k].window().expect("a temporal node").indices(self.h);
        (a, b.min(self.last))
    }

    /// The atoms' values at the next `m` grid points: `atoms[j]` holds atom
    /// `j` at `m × lanes` values, point-major, lane-interleaved. Every
    /// operator that can is brought up to date.
    #[inline(always)]
    pub fn push<T: Real>(&mut self, atoms: &[&[f64]], m: usize) {
        let n = self.program.nodes().len();
        let len = m * self.lanes;
        for (j, a) in atoms.iter().enumerate() {
            if self.recorded == 0 {
                self.at0[n + j].copy_from_slice(&a[..self.lanes]);
            }
            self.bufs[n + j].data.extend_from_slice(&a[..len]);
        }
        self.recorded += m;
        self.advance::<T>();
    }

    /// The space atom `j`'s next `m` points go to (`m × lanes` values,
    /// whatever they held): for a caller that computes them in place,
    /// then calls [`Monitor::pushed`].
    pub fn space(&mut self, j: usize, m: usize) -> &mut [f64] {
        let b = &mut self.bufs[self.program.nodes().len() + j].data;
        let start = b.len();
        b.resize(start + m * self.lanes, 0.0);
        &mut b[start..]
    }

    /// Every atom's next `m` points are in their [`Monitor::space`]: the
    /// operators are brought up to date.
    #[inline(always)]
    pub fn pushed<T: Real>(&mut self, m: usize) {
        if self.recorded == 0 {
            let n = self.program.nodes().len();
            for j in 0..self.program.atoms().len() {
                let b = &self.bufs[n + j];
                self.at0[n + j].copy_from_slice(&b.data[..self.lanes]);
            }
        }
        self.recorded += m;
        self.advance::<T>();
    }

    /// Computes what the values known so far allow, then drops what no
    /// node will read again.
    #[inline(always)]
    fn advance<T: Real>(&mut self) {
        let nodes = self.program.nodes();
        let all_in = self.recorded > self.last;
        for k in 0..nodes.len() {
            match self.role[k] {
                Role::Skip => {}
                Role::Fold => self.fold::<T>(k),
                Role::Values => self.values::<T>(k, all_in),
            }
        }
        for e in 0..self.bufs.len() {
            self.compact(e);
        }
    }

    /// Fold node `k`: takes in its operand's new values.
    #[inline(always)]
    fn fold<T: Real>(&mut self, k: usize) {
        let node = self.program.nodes()[k];
        let c = node.operands().next().expect("an operand");
        let (_, b) = self.window(k);
        let Some(known) = self.known(c) else { return };
        let from = self.next[k];
        let to = known.min(b);
        if self.fold_done(k) || from > to {
            return;
        }
        let lanes = self.lanes;
        let ce = self.entity(c);
        let (acc_buf, x_buf) = pair(&mut self.bufs, k, ce);
        let (x, base) = (&x_buf.data, x_buf.base);
        let mut acc = ld::<T>(&acc_buf.data, 0);
        let mut at = ld::<T>(&self.index[k], 0);
        let none = T::splat(0.0);
        if matches!(node, Node::Always(..)) {
            for i in from..=to {
                let v = ld::<T>(x, i - base);
                // The earliest sample attaining the min: a smaller value,
                // or the first that equals the identity `+∞`.
                let better = v.lt(acc);
                let first = better | (at.lt(none) & v.ge(acc));
                acc = T::select(better, v, acc);
                at = T::select(first, T::splat(i as f64), at);
            }
        } else {
            for i in from..=to {
                let v = ld::<T>(x, i - base);
                let better = v.gt(acc);
                let first = better | (at.lt(none) & v.le(acc));
                acc = mx(acc, v);
                at = T::select(first, T::splat(i as f64), at);
            }
        }
        acc.write_lanes(&mut acc_buf.data[..lanes]);
        at.write_lanes(&mut self.index[k][..lanes]);
        self.next[k] = to + 1;
        if self.fold_done(k) {
            self.at0[k].copy_from_slice(&self.bufs[k].data[..lanes]);
        }
    }

    /// Value node `k`: computes the indices its operands now allow (a
    /// windowed one in chunks of at least [`MIN_CHUNK`] and twice its
    /// window, or the rest once every atom is in).
    #[inline(always)]
    fn values<T: Real>(&mut self, k: usize, all_in: bool) {
        let node = self.program.nodes()[k];
        let (lo, hi) = self.need[k];
        let p = self.next[k];
        if p > hi {
            return;
        }
        let lanes = self.lanes;
        let mut q = hi;
        let mut chunk = 1;
        for c in node.operands() {
            let Some(known) = self.known(c) else { return };
            let upto = match node.window() {
                Some(w) if known != usize::MAX => {
                    // Index i needs the operand up to min(i + ⌊b/h⌋, N).
                    let (_, wb) = w.indices(self.h);
                    if wb == usize::MAX {
                        return;
                    }
                    chunk = MIN_CHUNK.max(2 * wb);
                    match known.checked_sub(wb) {
                        Some(i) => i,
                        None => return,
                    }
                }
                _ => known,
            };
            q = q.min(upto);
        }
        if q < p || (q < hi && q - p + 1 < chunk && !all_in) {
            return;
        }
        let last = self.last;
        let mut out = std::mem::take(&mut self.bufs[k]);
        if out.data.is_empty() {
            out.base = p;
        }
        out.data.resize((q + 1 - out.base) * lanes, 0.0);
        let ob = out.base;
        let (bufs, blocks) = (&self.bufs, &mut self.blocks);
        let entity = |c: usize| match self.program.nodes()[c] {
            Node::Atom(j) => self.program.nodes().len() + j,
            _ => c,
        };
        let src = |c: usize| -> (&[f64], usize) {
            let b = &bufs[entity(c)];
            (&b.data, b.base)
        };
        match node {
            Node::Atom(_) => unreachable!("atoms are pushed"),
            Node::Not(a) => {
                let (x, xb) = src(a);
                for i in p..=q {
                    (-ld::<T>(x, i - xb)).write_lanes(&mut out.data[(i - ob) * lanes..]);
                }
            }
            Node::And(a, b) | Node::Or(a, b) | Node::Implies(a, b) => {
                let ((x, xb), (y, yb)) = (src(a), src(b));
                for i in p..=q {
                    let (u, v) = (ld::<T>(x, i - xb), ld::<T>(y, i - yb));
                    let r = match node {
                        Node::And(..) => mn(u, v),
                        Node::Or(..) => mx(u, v),
                        _ => mx(-u, v),
                    };
                    r.write_lanes(&mut out.data[(i - ob) * lanes..]);
                }
            }
            Node::Rose(a) => {
                let (x, xb) = src(a);
                for i in p..=q {
                    let before = if i == 0 { T::splat(f64::INFINITY) } else { -ld::<T>(x, i - 1 - xb) };
                    mn(ld::<T>(x, i - xb), before).write_lanes(&mut out.data[(i - ob) * lanes..]);
                }
            }
            Node::Always(w, a) | Node::Eventually(w, a) => {
                let (wa, wb) = w.indices(self.h);
                let (x, xb) = src(a);
                let always = matches!(node, Node::Always(..));
                if always {
                    sliding_into::<T, true>((x, xb), last, wa, wb, (p, q), (&mut out.data, ob), blocks);
                } else {
                    sliding_into::<T, false>((x, xb), last, wa, wb, (p, q), (&mut out.data, ob), blocks);
                }
            }
        }
        if p == 0 && lo == 0 {
            self.at0[k].copy_from_slice(&out.data[..lanes]);
        }
        self.bufs[k] = out;
        self.next[k] = q + 1;
    }

    /// Drops the values of entity `e` below the first index a reader will
    /// still read, once they are many and at least as many as those kept.
    fn compact(&mut self, e: usize) {
        let nodes = self.program.nodes();
        let Some(keep) = self.readers[e]
            .iter()
            .map(|&r| {
                let p = self.next[r];
                match (self.role[r], nodes[r]) {
                    (Role::Values, _) if p > self.need[r].1 => usize::MAX,
                    (Role::Values, Node::Rose(_)) => p.saturating_sub(1),
                    (Role::Values, Node::Always(w, _) | Node::Eventually(w, _)) => {
                        p.saturating_add(w.indices(self.h).0)
                    }
                    _ => p,
                }
            })
            .min()
        else {
            // An atom nothing reads (its windows lie past the run): keep
            // nothing. (A root has no reader and keeps its value.)
            if e >= nodes.len() {
                self.bufs[e].data.clear();
            }
            return;
        };
        let lanes = self.lanes;
        let b = &mut self.bufs[e];
        let held = b.data.len() / lanes;
        let dead = keep.saturating_sub(b.base).min(held);
        if dead >= MIN_DEAD && 2 * dead >= held {
            b.data.drain(..dead * lanes);
            b.base += dead;
        }
    }

    /// Each lane's robustness of every requirement (`[lane][requirement]`),
    /// once every grid point is pushed.
    #[inline(always)]
    pub fn finish<T: Real>(&mut self) -> Vec<Vec<Robustness>> {
        debug_assert!(self.recorded > self.last, "every grid point pushed");
        let nodes = self.program.nodes();
        // Folds over empty windows never ran: their value is the identity.
        for k in 0..nodes.len() {
            if self.role[k] == Role::Fold && self.at0[k][0].is_nan() {
                let lanes = self.lanes;
                self.at0[k].copy_from_slice(&self.bufs[k].data[..lanes]);
            }
        }
        (0..self.lanes)
            .map(|l| {
                self.program
                    .roots()
                    .iter()
                    .map(|&r| {
                        let rho = self.value(r, l) + 0.0;
                        Robustness { rho, at: self.decide(r, l) as f64 * self.h }
                    })
                    .collect()
            })
            .collect()
    }

    /// Node `k` at `i = 0`, lane `l`.
    fn value(&self, k: usize, l: usize) -> f64 {
        self.at0[self.entity(k)][l]
    }

    /// The sample deciding node `k` at `i = 0` in lane `l`.
    fn decide(&self, k: usize, l: usize) -> usize {
        let v = |a: usize| self.value(a, l);
        match self.program.nodes()[k] {
            Node::Atom(_) | Node::Rose(_) => 0,
            Node::Not(a) => self.decide(a, l),
            Node::And(a, b) => self.decide(if v(a) <= v(b) { a } else { b }, l),
            Node::Or(a, b) => self.decide(if v(a) >= v(b) { a } else { b }, l),
            Node::Implies(a, b) => self.decide(if -v(a) >= v(b) { a } else { b }, l),
            Node::Always(..) | Node::Eventually(..) => {
                let (a, b) = self.window(k);
                let at = self.index[k].get(l).copied().unwrap_or(-1.0);
                if a > b || at < 0.0 { a.min(self.last) } else { at as usize }
            }
        }
    }
}

/// `bufs[i]` and `bufs[j]` at once (`i ≠ j`).
fn pair(bufs: &mut [Buf], i: usize, j: usize) -> (&mut Buf, &Buf) {
    debug_assert_ne!(i, j);
    if i < j {
        let (a, b) = bufs.split_at_mut(j);
        (&mut a[i], &b[0])
    } else {
        let (a, b) = bufs.split_at_mut(i);
        (&mut b[0], &a[j])
    }
}
