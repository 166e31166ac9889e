//! The operators of a [`Program`] evaluated as the atom values arrive, a
//! few grid points at a time, in SIMD lanes, with memory bounded by the
//! windows rather than by the run's length.
//!
//! Every node is computed only at the indices its parents read
//! (`Program::need`). A node needed at `i = 0` only whose operator is
//! `always` / `eventually` (the outermost temporal operators) is a
//! **fold**: a running `min` / `max` over its window, with the earliest
//! sample that attains it, as the operand's values come (a block of 32 is
//! compared against the running value first, and the earliest-sample rule
//! runs only where a lane is beaten); it keeps no array.
//! Every other node keeps its values over a sliding span of indices: the
//! pointwise operators as soon as their operands have them; a window of
//! `w` samples needed at `w` indices or more (a **slide**) by van Herk /
//! Gil-Werman as its operand's values arrive, in one array of `w` points
//! ([`Slide`]); any other window (wider than the indices it is needed at,
//! or without an end) by van Herk once its operand is known `⌊b/h⌋`
//! samples ahead, in chunks of at least twice the window. Each value costs
//! a few comparisons whatever the window's length. A value is dropped once
//! no parent will read it again (its span is compacted every fourth tile).
//!
//! Every `min` / `max` of a window ignores NaN (as `f64::min` does) and is
//! otherwise exact, so the result does not depend on how the points were
//! chunked: a window's extremum is one of its values, whichever order they
//! were compared in (a zero's sign aside, which the robustness `+ 0.0`
//! removes). The batch kernel and a one-lane evaluation of a recorded trace
//! therefore give the same bits.
//!
//! Memory per node: `(span kept) × lanes × 8` bytes, the span being up to
//! three times the indices its readers still need plus a few tiles: a few
//! hundred grid points for most nodes, as many as a reader lags behind
//! (the operand of `->` whose other operand is a nested window waits for
//! it; a pointwise node read only by pointwise nodes is a ring, which
//! holds its readers' lag and a few tiles and is never copied), `w` more
//! for a slide, `3 ⌊b/h⌋ + 1024` for the operand of another bounded
//! window, and the whole run only under a window without an end (`always
//! φ` below the outermost operator): for REQUIREMENTS.md's three examples,
//! 0.96 MB for sixteen lanes until the last tile and 1.8 MB after it
//! (which completes every window at once), whatever the run's length.

use super::eval::{Node, Program, Robustness, ld, mn, mx, op, sliding_into};
use crate::model::real::Real;

/// Points a windowed operator waits for before computing a chunk, at least.
const MIN_CHUNK: usize = 1024;

/// Samples a fold compares at once against its running value.
const FOLD_BLOCK: usize = 32;

/// Dead points a buffer accumulates before it is compacted, at least.
const MIN_DEAD: usize = 128;

/// Compaction is considered at every this many calls of `advance`.
const COMPACT_EVERY: usize = 4;

/// A ring's storage grows in steps of this many points.
const MIN_RING: usize = 1024;

/// How a node is computed.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Role {
    /// No parent reads it.
    Skip,
    /// An outermost `always` / `eventually`: one running value.
    Fold,
    /// Values over a span of indices.
    Values,
    /// A bounded window over at most as many samples as it is needed at:
    /// values over a span, computed as its operand's arrive ([`Slide`]).
    Slide,
}

/// A window of `w` samples computed as its operand's values arrive, by van
/// Herk / Gil-Werman in one array of `w` points: the operand sequence
/// `y[k] = x[lo + ⌈a/h⌉ + k]` (the identity past what the windows reach)
/// is cut into blocks of `w`; when a block is complete its suffix extrema
/// replace its values, and window `k` of the next block's arrivals is the
/// previous block's suffix from `k` with the running extremum of the
/// arrivals (each arrival overwrites the suffix value read just before it).
/// Each value is taken from its operand once, in the tile it arrives in, so
/// the operand keeps a tile, not a chunk of twice the window.
#[derive(Debug)]
struct Slide {
    /// Samples in a window, `⌊b/h⌋ − ⌈a/h⌉ + 1`.
    w: usize,
    /// The operand index of `y[0]`.
    start: usize,
    /// Values of `y` that are the operand's (the rest is the identity).
    valid: usize,
    /// Values of `y` every window needs: windows needed plus `w − 1`.
    total: usize,
    /// Values of `y` taken so far.
    taken: usize,
    /// The running extremum of the current block's arrivals, per lane.
    fwd: Vec<f64>,
    /// The current block's values up to its arrivals, the previous block's
    /// suffix extrema beyond them (`w × lanes`).
    block: Vec<f64>,
}

/// A node's or an atom's values at indices `base … base + held − 1`,
/// lane-interleaved, at the front of `data` (storage that grows and is
/// reused, never shrunk nor filled again: what lies past `held` is stale),
/// or, in a **ring**, index `i` at point `i mod cap` of `data` (`cap`
/// points): a span its reader lags far behind is not copied to the front,
/// and its new values go to the lines its reader has just read.
#[derive(Debug, Default)]
struct Buf {
    base: usize,
    held: usize,
    data: Vec<f64>,
    ring: bool,
}

impl Buf {
    /// Holds `points` points from `base`, growing the storage if need be;
    /// the new points' values are whatever the storage had.
    fn hold(&mut self, points: usize, lanes: usize) {
        if self.ring {
            let cap = self.data.len() / lanes;
            if points > cap {
                // A quarter more, in steps of MIN_RING points (a few copies
                // while a reader's lag grows, none once the storage is the
                // next batch's).
                let grown = (points + points / 4).next_multiple_of(MIN_RING);
                let mut data = vec![0.0; grown * lanes];
                for i in self.base..self.base + self.held {
                    let (from, to) = ((i % cap) * lanes, (i % grown) * lanes);
                    data[to..to + lanes].copy_from_slice(&self.data[from..from + lanes]);
                }
                self.data = data;
            }
        } else if self.data.len() < points * lanes {
            self.data.resize(points * lanes, 0.0);
        }
        self.held = points;
    }

    /// Where index `i` is in `data`, in points.
    #[inline(always)]
    fn slot(&self, i: usize, lanes: usize) -> usize {
        if self.ring { i % (self.data.len() / lanes) } else { i - self.base }
    }

    /// Index `i` and the points after it stored contiguously, at most `n`:
    /// `(slot, points)`.
    #[inline(always)]
    fn run(&self, i: usize, n: usize, lanes: usize) -> (usize, usize) {
        let at = self.slot(i, lanes);
        if self.ring { (at, n.min(self.data.len() / lanes - at)) } else { (at, n) }
    }
}

/// Working memory of a [`Monitor`], kept between evaluations (a thread's
/// batches reuse it: fresh pages cost more than the evaluation).
#[derive(Debug, Default)]
pub struct Scratch {
    pool: Vec<Vec<f64>>,
    blocks: Vec<Vec<f64>>,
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
    /// Per temporal node, its window's `(⌈a/h⌉, ⌊b/h⌋)` (computed once:
    /// the bookkeeping asks for it at every tile).
    win: Vec<(usize, usize)>,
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
    /// Per node, its streaming window (a [`Role::Slide`]).
    slides: Vec<Option<Slide>>,
    /// Atom points pushed so far.
    recorded: usize,
    /// Calls of `advance` so far.
    advances: usize,
}

impl<'p> Monitor<'p> {
    /// A monitor of `program` for runs of `points` grid points (`N + 1`) of
    /// step `h` (s) on `lanes` lanes, its arrays taken from `scratch`.
    pub fn new(program: &'p Program, points: usize, h: f64, lanes: usize, scratch: &mut Scratch) -> Self {
        let last = points.max(1) - 1;
        let nodes = program.nodes();
        let need = program.need(h, last);
        let entities = nodes.len() + program.atoms().len();
        let win: Vec<(usize, usize)> = nodes.iter().map(|n| n.window().map_or((0, 0), |w| w.indices(h))).collect();
        // A span's storage keeps its length (its stale values are never
        // read): clearing it would have the next `hold` fill it again, every
        // batch (megabytes of `memset` per batch for long windows).
        let mut take = || scratch.pool.pop().unwrap_or_default();
        let mut bufs: Vec<Buf> = (0..entities).map(|_| Buf { base: 0, held: 0, data: take(), ring: false }).collect();
        let at0 = (0..entities).map(|_| vec![f64::NAN; lanes]).collect();
        let mut readers = vec![Vec::new(); entities];
        let mut role = vec![Role::Skip; nodes.len()];
        let mut next = vec![0; nodes.len()];
        let mut index = vec![Vec::new(); nodes.len()];
        let mut slides: Vec<Option<Slide>> = (0..nodes.len()).map(|_| None).collect();
        let entity = |c: usize| entity_of(nodes, c);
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
                    next[k] = win[k].0;
                    let id = if matches!(node, Node::Always(..)) { f64::INFINITY } else { f64::NEG_INFINITY };
                    // The running value lives where the node's value at 0 goes.
                    let v = &mut bufs[k].data;
                    v.clear();
                    v.resize(lanes, id);
                    index[k] = vec![-1.0; lanes];
                    bufs[k].held = 1;
                }
                Node::Always(..) | Node::Eventually(..)
                    if win[k].0 <= win[k].1 && win[k].1 <= last && win[k].1 - win[k].0 < hi - lo + 1 =>
                {
                    let (wa, wb) = win[k];
                    let w = wb - wa + 1;
                    let start = lo + wa;
                    let valid = ((hi + wb).min(last) + 1).saturating_sub(start);
                    let mut block = scratch.blocks.pop().unwrap_or_default();
                    if block.len() < w * lanes {
                        block.resize(w * lanes, 0.0);
                    }
                    let id = if matches!(node, Node::Always(..)) { f64::INFINITY } else { f64::NEG_INFINITY };
                    let total = hi - lo + w;
                    slides[k] = Some(Slide { w, start, valid, total, taken: 0, fwd: vec![id; lanes], block });
                    role[k] = Role::Slide;
                    next[k] = lo;
                    bufs[k].base = lo;
                }
                _ => {
                    role[k] = Role::Values;
                    next[k] = lo;
                    bufs[k].base = lo;
                }
            }
        }
        // A pointwise node read only by pointwise nodes is a ring: its
        // readers may lag far behind it (the operand of `->` whose other
        // operand is a nested window waits for that window), and a ring's
        // points are read and written where they are.
        let pointwise = |k: usize| {
            role[k] == Role::Values
                && matches!(nodes[k], Node::Not(_) | Node::And(..) | Node::Or(..) | Node::Implies(..) | Node::Rose(_))
        };
        for k in 0..nodes.len() {
            bufs[k].ring = pointwise(k) && !readers[k].is_empty() && readers[k].iter().all(|&r| pointwise(r));
        }
        Monitor {
            program,
            lanes,
            h,
            last,
            need,
            win,
            role,
            next,
            bufs,
            at0,
            index,
            readers,
            slides,
            recorded: 0,
            advances: 0,
        }
    }

    /// Bytes of storage the monitor's spans hold now
    /// (each span's storage is its largest extent so far).
    pub fn storage(&self) -> usize {
        let spans: usize = self.bufs.iter().map(|b| b.data.len()).sum();
        let blocks: usize = self.slides.iter().flatten().map(|s| s.block.len()).sum();
        (spans + blocks) * std::mem::size_of::<f64>()
    }

    /// Gives the monitor's arrays back to `scratch`.
    pub fn recycle(self, scratch: &mut Scratch) {
        // In reverse, so that the next monitor's entity `e` pops this
        // one's storage `e` (each keeps the extent it needed).
        scratch.pool.extend(self.bufs.into_iter().rev().map(|b| b.data));
        scratch.blocks.extend(self.slides.into_iter().rev().flatten().map(|s| s.block));
    }

    /// The entity (a node, or an atom after the nodes) whose values node `c`
    /// has.
    fn entity(&self, c: usize) -> usize {
        entity_of(self.program.nodes(), c)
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
                Role::Values | Role::Slide => {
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
        debug_assert!(self.program.nodes()[k].window().is_some(), "a temporal node");
        let (a, b) = self.win[k];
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
            let b = &mut self.bufs[n + j];
            let start = b.held * self.lanes;
            b.hold(b.held + m, self.lanes);
            b.data[start..start + len].copy_from_slice(&a[..len]);
        }
        self.recorded += m;
        self.advance::<T>();
    }

    /// The space atom `j`'s next `m` points go to (`m × lanes` values,
    /// whatever they held): for a caller that computes them in place,
    /// then calls [`Monitor::pushed`].
    pub fn space(&mut self, j: usize, m: usize) -> &mut [f64] {
        let b = &mut self.bufs[self.program.nodes().len() + j];
        let start = b.held * self.lanes;
        b.hold(b.held + m, self.lanes);
        &mut b.data[start..start + m * self.lanes]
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
        for (k, node) in nodes.iter().enumerate() {
            match self.role[k] {
                Role::Skip => {}
                Role::Fold => self.fold::<T>(k),
                Role::Values => self.values::<T>(k, all_in),
                Role::Slide => {
                    if matches!(node, Node::Always(..)) {
                        self.slide::<T, true>(k);
                    } else {
                        self.slide::<T, false>(k);
                    }
                }
            }
        }
        // Compaction every fourth tile: what it drops is at least MIN_DEAD
        // points, so looking at every tile only cost the look.
        self.advances += 1;
        if self.advances.is_multiple_of(COMPACT_EVERY) {
            for e in 0..self.bufs.len() {
                self.compact(e);
            }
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
        if matches!(node, Node::Always(..)) {
            fold_into::<T, true>((x, base), (from, to), &mut acc, &mut at);
        } else {
            fold_into::<T, false>((x, base), (from, to), &mut acc, &mut at);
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
                Some(_) if known != usize::MAX => {
                    // Index i needs the operand up to min(i + ⌊b/h⌋, N).
                    let (_, wb) = self.win[k];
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
        if out.held == 0 {
            out.base = p;
        }
        out.hold(q + 1 - out.base, lanes);
        let ob = out.base;
        let bufs = &self.bufs;
        let nodes = self.program.nodes();
        let src = |c: usize| -> &Buf { &bufs[entity_of(nodes, c)] };
        // The pointwise operators over exact slices, one operation per loop
        // (no bounds check nor operator dispatch per point), in runs of
        // points stored contiguously in the output and every operand (one
        // run, unless a ring goes around its end within the points).
        macro_rules! runs {
            // `$body` computes a run of at most `$n` points from `$i` and
            // gives its length.
            ($from:expr, |$i:ident, $n:ident| $body:block) => {{
                let mut $i = $from;
                while $i <= q {
                    let $n = q + 1 - $i;
                    $i += $body;
                }
            }};
        }
        match node {
            Node::Atom(_) => unreachable!("atoms are pushed"),
            Node::Not(a) => {
                let x = src(a);
                runs!(p, |i, n| {
                    let (os, n) = out.run(i, n, lanes);
                    let (xs, n) = x.run(i, n, lanes);
                    let o = &mut out.data[os * lanes..(os + n) * lanes];
                    for (o, u) in o.chunks_exact_mut(lanes).zip(x.data[xs * lanes..].chunks_exact(lanes)) {
                        (-ld::<T>(u, 0)).write_lanes(o);
                    }
                    n
                });
            }
            Node::And(a, b) | Node::Or(a, b) | Node::Implies(a, b) => {
                let (x, y) = (src(a), src(b));
                macro_rules! each {
                    (|$u:ident, $v:ident| $e:expr) => {
                        runs!(p, |i, n| {
                            let (os, n) = out.run(i, n, lanes);
                            let (xs, n) = x.run(i, n, lanes);
                            let (ys, n) = y.run(i, n, lanes);
                            let o = &mut out.data[os * lanes..(os + n) * lanes];
                            let (u, v) = (&x.data[xs * lanes..], &y.data[ys * lanes..]);
                            for ((o, u), v) in
                                o.chunks_exact_mut(lanes).zip(u.chunks_exact(lanes)).zip(v.chunks_exact(lanes))
                            {
                                let ($u, $v): (T, T) = (ld(u, 0), ld(v, 0));
                                $e.write_lanes(o);
                            }
                            n
                        })
                    };
                }
                match node {
                    Node::And(..) => each!(|u, v| mn(u, v)),
                    Node::Or(..) => each!(|u, v| mx(u, v)),
                    _ => each!(|u, v| mx(-u, v)),
                }
            }
            Node::Rose(a) => {
                let x = src(a);
                let mut from = p;
                if p == 0 {
                    let (os, xs) = (out.slot(0, lanes), x.slot(0, lanes));
                    mn(ld::<T>(&x.data, xs), T::splat(f64::INFINITY)).write_lanes(&mut out.data[os * lanes..]);
                    from = 1;
                }
                runs!(from, |i, n| {
                    let (os, n) = out.run(i, n, lanes);
                    let (xs, n) = x.run(i, n, lanes);
                    let (bs, n) = x.run(i - 1, n, lanes);
                    let o = &mut out.data[os * lanes..(os + n) * lanes];
                    let (now, before) = (&x.data[xs * lanes..], &x.data[bs * lanes..]);
                    for ((o, u), v) in
                        o.chunks_exact_mut(lanes).zip(now.chunks_exact(lanes)).zip(before.chunks_exact(lanes))
                    {
                        mn(ld::<T>(u, 0), -ld::<T>(v, 0)).write_lanes(o);
                    }
                    n
                });
            }
            Node::Always(_, a) | Node::Eventually(_, a) => {
                let (wa, wb) = self.win[k];
                let x = src(a);
                debug_assert!(!x.ring && !out.ring, "a window reads and writes a span from its front");
                let x = (&x.data[..], x.base);
                let always = matches!(node, Node::Always(..));
                if always {
                    sliding_into::<T, true>(x, last, wa, wb, (p, q), (&mut out.data, ob));
                } else {
                    sliding_into::<T, false>(x, last, wa, wb, (p, q), (&mut out.data, ob));
                }
            }
        }
        if p == 0 && lo == 0 {
            self.at0[k].copy_from_slice(&out.data[..lanes]);
        }
        self.bufs[k] = out;
        self.next[k] = q + 1;
    }

    /// Slide node `k` (`MIN`: an `always`): takes in the operand's new
    /// values (and the identity past them once they are all in), writing
    /// each window as soon as its last sample is in.
    #[inline(always)]
    fn slide<T: Real, const MIN: bool>(&mut self, k: usize) {
        let c = self.program.nodes()[k].operands().next().expect("an operand");
        let mut s = self.slides[k].take().expect("a slide's state");
        let avail = match self.known(c) {
            Some(usize::MAX) => s.valid,
            Some(known) => (known + 1).saturating_sub(s.start).min(s.valid),
            None => 0,
        };
        // The identity follows the operand's last value.
        let upto = if avail >= s.valid { s.total } else { avail };
        if upto > s.taken {
            let (lo, lanes, w) = (self.need[k].0, self.lanes, s.w);
            let id = T::splat(if MIN { f64::INFINITY } else { f64::NEG_INFINITY });
            let done = s.taken.saturating_sub(w - 1);
            let (out, x) = pair(&mut self.bufs, k, entity_of(self.program.nodes(), c));
            // Windows 0 … upto − w are written by the end.
            out.hold((lo + upto + 1).saturating_sub(w + out.base), lanes);
            let mut fwd = ld::<T>(&s.fwd, 0);
            let mut j = s.taken;
            while j < upto {
                let r = j % w;
                let n = (w - r).min(upto - j);
                let real = n.min(s.valid.saturating_sub(j));
                let y: &[f64] = if real > 0 { &x.data[(s.start + j - x.base) * lanes..] } else { &[] };
                // Arrival r + t writes window j + t − w + 1 (from the
                // second block on, but for a block's last arrival).
                let emit = if j >= w { n.min(w - 1 - r) } else { 0 };
                let o = &mut out.data[(lo + j + 1).saturating_sub(w + out.base) * lanes..];
                // The operand's values, then the identity past them.
                let e = emit.min(real);
                arrive::<T, MIN, false>(y, &mut s.block, r, (real, e), &mut fwd, id, o);
                arrive::<T, MIN, true>(
                    &[],
                    &mut s.block,
                    r + real,
                    (n - real, emit - e),
                    &mut fwd,
                    id,
                    &mut o[e * lanes..],
                );
                j += n;
                if r + n == w {
                    // The block is complete: its suffix extrema, and its
                    // first window, which is all of it.
                    let mut acc = id;
                    for v in s.block[..w * lanes].chunks_exact_mut(lanes).rev() {
                        acc = op::<T, MIN>(acc, ld::<T>(v, 0));
                        acc.write_lanes(v);
                    }
                    acc.write_lanes(&mut out.data[(lo + j - w - out.base) * lanes..]);
                    fwd = id;
                }
            }
            fwd.write_lanes(&mut s.fwd);
            s.taken = upto;
            let now = upto.saturating_sub(w - 1);
            if lo == 0 && done == 0 && now > 0 {
                self.at0[k].copy_from_slice(&self.bufs[k].data[..lanes]);
            }
            self.next[k] = lo + now;
        }
        self.slides[k] = Some(s);
    }

    /// Drops the values of entity `e` below the first index a reader will
    /// still read, once they are many and at least twice as many as those
    /// kept.
    fn compact(&mut self, e: usize) {
        // Too few points held to drop MIN_DEAD of them: not worth a look
        // at the readers.
        if self.bufs[e].held < MIN_DEAD {
            return;
        }
        let nodes = self.program.nodes();
        let Some(keep) = self.readers[e]
            .iter()
            .map(|&r| {
                let p = self.next[r];
                match (self.role[r], nodes[r]) {
                    (Role::Values | Role::Slide, _) if p > self.need[r].1 => usize::MAX,
                    (Role::Slide, _) => {
                        let s = self.slides[r].as_ref().expect("a slide's state");
                        if s.taken >= s.valid { usize::MAX } else { s.start + s.taken }
                    }
                    (Role::Fold, _) if self.fold_done(r) => usize::MAX,
                    (Role::Values, Node::Rose(_)) => p.saturating_sub(1),
                    (Role::Values, Node::Always(..) | Node::Eventually(..)) => p.saturating_add(self.win[r].0),
                    _ => p,
                }
            })
            .min()
        else {
            // An atom nothing reads (its windows lie past the run): keep
            // nothing. (A root has no reader and keeps its value.)
            if e >= nodes.len() {
                self.bufs[e].held = 0;
            }
            return;
        };
        let lanes = self.lanes;
        let b = &mut self.bufs[e];
        let held = b.held;
        let dead = keep.saturating_sub(b.base).min(held);
        if b.ring {
            // Nothing to copy: the dead points' slots take the next values.
            b.base += dead;
            b.held -= dead;
            return;
        }
        // At most half a copy per point kept, and at most three times the
        // points still read (plus MIN_DEAD) held.
        if dead >= MIN_DEAD && dead >= 2 * (held - dead) {
            b.data.copy_within(dead * lanes..held * lanes, 0);
            b.base += dead;
            b.held -= dead;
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

/// Folds `x.0[(j − x.1) · LANES ..]`, `j = from … to`, into the running
/// `min` (`MIN`, else `max`) `acc` and the index `at` of the earliest
/// sample attaining it (`−1`: none yet): `at` moves to a sample that beats
/// `acc`, or to the first that equals the identity `±∞` while there is none
/// (a NaN never beats, as `f64::min` ignores it).
#[inline(always)]
fn fold_into<T: Real, const MIN: bool>(
    (x, base): (&[f64], usize),
    (from, to): (usize, usize),
    acc: &mut T,
    at: &mut T,
) {
    let none = T::splat(0.0);
    let id = T::splat(if MIN { f64::INFINITY } else { f64::NEG_INFINITY });
    let (mut a, mut t) = (*acc, *at);
    let mut i = from;
    while i <= to {
        let end = (i + FOLD_BLOCK - 1).min(to);
        // A block that beats no lane's running value, once every lane has
        // an index, changes nothing: one comparison per sample tells, and
        // the exact rule runs only where a lane is beaten (the running
        // value improves rarely once the run settles).
        // Four running values, not one: one is a chain of dependent
        // comparisons, a few cycles each. (Which of two equal values a
        // lane keeps may differ; only whether one beats `a` is used.)
        let op = op::<T, MIN>;
        let lanes = T::LANES;
        // Over exact chunks: no bounds check per sample.
        let xs = &x[(i - base) * lanes..(end + 1 - base) * lanes];
        let mut part = [id; 4];
        let mut quads = xs.chunks_exact(4 * lanes);
        for q in &mut quads {
            for (u, p) in part.iter_mut().enumerate() {
                *p = op(*p, ld::<T>(q, u));
            }
        }
        for v in quads.remainder().chunks_exact(lanes) {
            part[0] = op(part[0], ld::<T>(v, 0));
        }
        let best = op(op(part[0], part[1]), op(part[2], part[3]));
        let beats = if MIN { best.lt(a) } else { best.gt(a) };
        if T::mask_bits(beats | t.lt(none)) != 0 {
            for (j, v) in (i..=end).zip(xs.chunks_exact(lanes)) {
                let v = ld::<T>(v, 0);
                let (better, first) = if MIN {
                    let better = v.lt(a);
                    (better, better | (t.lt(none) & v.ge(a)))
                } else {
                    let better = v.gt(a);
                    (better, better | (t.lt(none) & v.le(a)))
                };
                a = if MIN { T::select(better, v, a) } else { mx(a, v) };
                t = T::select(first, T::splat(j as f64), t);
            }
        }
        i = end + 1;
    }
    (*acc, *at) = (a, t);
}

/// `n` arrivals at positions `r …` of a [`Slide`]'s block: `y`'s values
/// (`PAD`: the identity `id`); each goes into `block` and the running
/// `fwd`, and the first `emit` also write their window to `out` (the
/// previous block's suffix extremum one position on, with `fwd`), in turn.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn arrive<T: Real, const MIN: bool, const PAD: bool>(
    y: &[f64],
    block: &mut [f64],
    r: usize,
    (n, emit): (usize, usize),
    fwd: &mut T,
    id: T,
    out: &mut [f64],
) {
    if n == 0 {
        return;
    }
    let lanes = T::LANES;
    let mut f = *fwd;
    let b = &mut block[r * lanes..(r + n) * lanes + if emit == n { lanes } else { 0 }];
    // Arrival t's window reads the suffix value of position r + t + 1
    // before position r + t + 1 takes its arrival: so every window is
    // written first, from the suffix values as they are, then the block
    // takes the arrivals. (Over exact chunks: no bounds check per point.)
    let out = out[..emit * lanes].chunks_exact_mut(lanes);
    let suffix = b[lanes..(emit + 1) * lanes].chunks_exact(lanes);
    if PAD {
        // The identity never beats `f` (nor does it a NaN): `f` stays.
        for (o, s) in out.zip(suffix) {
            op::<T, MIN>(ld::<T>(s, 0), f).write_lanes(o);
        }
        for v in b[..n * lanes].chunks_exact_mut(lanes) {
            id.write_lanes(v);
        }
    } else {
        let y = &y[..n * lanes];
        for ((o, s), v) in out.zip(suffix).zip(y.chunks_exact(lanes)) {
            f = op::<T, MIN>(f, ld::<T>(v, 0));
            op::<T, MIN>(ld::<T>(s, 0), f).write_lanes(o);
        }
        for v in y[emit * lanes..].chunks_exact(lanes) {
            f = op::<T, MIN>(f, ld::<T>(v, 0));
        }
        b[..n * lanes].copy_from_slice(y);
    }
    *fwd = f;
}

/// The entity (a node, or an atom after the nodes) whose values node `c`
/// of `nodes` has.
fn entity_of(nodes: &[Node], c: usize) -> usize {
    match nodes[c] {
        Node::Atom(j) => nodes.len() + j,
        _ => c,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::requirement::eval::{atoms_of, force_signals, naive};
    use crate::requirement::lanes::TILE;
    use crate::requirement::parse::parse;

    /// Pushes one lane's atoms `tile` points at a time.
    fn monitored(p: &Program, atoms: &[Vec<f64>], h: f64, tile: usize, scratch: &mut Scratch) -> Vec<Robustness> {
        let n = atoms[0].len();
        let mut m = Monitor::new(p, n, h, 1, scratch);
        let mut i = 0;
        while i < n {
            let k = tile.min(n - i);
            let part: Vec<&[f64]> = atoms.iter().map(|a| &a[i..i + k]).collect();
            m.push::<f64>(&part, k);
            i += k;
        }
        let out = m.finish::<f64>().remove(0);
        m.recycle(scratch);
        out
    }

    /// The largest storage of a monitor of the three examples of
    /// REQUIREMENTS.md over a run of `n + 1` points at `h = 0.5 ms`, fed a
    /// tile at a time as the kernel does: before the last tile, and after.
    fn peak_storage(n: usize, lanes_bytes: usize) -> (usize, usize) {
        let texts = [
            "always[1.5, 10] abs(f - F_d) < 0.5",
            "always (rose(f > 1) -> eventually[0, 0.3] always[0, 1] abs(e) <= 0.5)",
            "always f <= 80",
        ];
        let formulas: Vec<_> = texts.iter().map(|t| parse(t).unwrap()).collect();
        let p = Program::compile(&formulas);
        let mut scratch = Scratch::default();
        let mut m = Monitor::new(&p, n + 1, 0.0005, 1, &mut scratch);
        let tile: Vec<f64> = (0..TILE).map(|i| (i as f64 * 0.37).sin()).collect();
        let (mut i, mut before, mut peak) = (0, 0, 0);
        while i <= n {
            let k = TILE.min(n + 1 - i);
            let part: Vec<&[f64]> = p.atoms().iter().map(|_| &tile[..k]).collect();
            before = peak;
            m.push::<f64>(&part, k);
            peak = peak.max(m.storage());
            i += k;
        }
        m.finish::<f64>();
        (before * lanes_bytes, peak * lanes_bytes)
    }

    #[test]
    fn memory_is_bounded_by_the_windows_not_by_the_run() {
        // One lane; sixteen hold sixteen times as much.
        let (until, ten) = peak_storage(20_000, 16);
        let (sixty_until, sixty) = peak_storage(120_000, 16);
        // Until the last tile, the same to within where the compactions
        // fall: 1 %.
        assert!(
            sixty_until.abs_diff(until) * 100 <= until,
            "a 60 s run holds what a 10 s run holds: {sixty_until} vs {until} bytes until the last tile"
        );
        // With the last tile, which completes every window at once, to
        // within where the compactions (every four tiles) fall against the
        // run's end: 5 %.
        assert!(sixty.abs_diff(ten) * 20 <= ten, "a 60 s run holds what a 10 s run holds: {sixty} vs {ten} bytes");
        // A whole-run array of one operand for sixteen lanes is 2.6 MB;
        // the examples hold less than two of them, whatever the length.
        assert!(ten < 2 * 20_001 * 16 * 8, "{ten} bytes");
        eprintln!("three examples, sixteen lanes: {until} bytes until the last tile, {ten} after it");
    }

    #[test]
    fn a_window_taken_as_its_operand_arrives_is_the_definition() {
        // Windows needed at more indices than they are long (slides), one
        // reaching past the run's end, one starting after `i`, a NaN now
        // and then: against the definition, in tiles that cut the blocks
        // anywhere.
        let (h, n) = (0.001, 3000);
        let f: Vec<f64> = (0..=n)
            .map(|i| match i % 211 {
                5 => f64::NAN,
                _ => 40.0 + 30.0 * (i as f64 * 0.013).sin() * (i as f64 * 0.0021).cos(),
            })
            .collect();
        let signals = force_signals(&f, h);
        let texts = [
            "always (eventually[0.01, 0.05] f > 55 -> always[0, 0.2] f < 60)",
            "eventually always[0.3, 0.9] f > 12",
            "always[0, 2.9] eventually[0, 0.25] f > 65",
        ];
        let formulas: Vec<_> = texts.iter().map(|t| parse(t).unwrap()).collect();
        let p = Program::compile(&formulas);
        let atoms = atoms_of(&p, &signals);
        let mut scratch = Scratch::default();
        let m = Monitor::new(&p, n + 1, h, 1, &mut scratch);
        assert_eq!(m.role.iter().filter(|&&r| r == Role::Slide).count(), 4, "{:?}", m.role);
        m.recycle(&mut scratch);
        let want: Vec<f64> = formulas.iter().map(|f| naive(f, &signals, h, 0) + 0.0).collect();
        definition_in_tiles(&p, &atoms, h, &[1, 13, 32, 600, n + 1], &want, &texts, &mut scratch);
    }

    /// The monitor of `p` on `atoms` gives each formula's robustness
    /// `want[k]` (its definition's), bit for bit, in tiles of each of
    /// `tiles` points.
    fn definition_in_tiles(
        p: &Program,
        atoms: &[Vec<f64>],
        h: f64,
        tiles: &[usize],
        want: &[f64],
        texts: &[impl AsRef<str>],
        scratch: &mut Scratch,
    ) {
        for &tile in tiles {
            let got = monitored(p, atoms, h, tile, scratch);
            for (k, want) in want.iter().enumerate() {
                assert_eq!(got[k].rho.to_bits(), want.to_bits(), "{} in tiles of {tile}", texts[k].as_ref());
            }
        }
    }

    #[test]
    fn a_span_read_far_behind_goes_round_a_ring_and_is_the_definition() {
        // The operand of `->` waits for the nested windows of the other
        // (hundreds of points behind), an `or` for a `rose`: rings, gone
        // round a few times over the run, in tiles that end anywhere across
        // a ring's end. Each requirement reads a twentieth of a second of
        // the run, so that every value of the rings counts. (No NaN: a
        // pointwise operator whose first operand is NaN gives NaN, where
        // `f64::min` gives the other.)
        let (h, n) = (0.001, 3000);
        let mut x = 0.3_f64;
        let f: Vec<f64> = (0..=n)
            .map(|i| {
                x = (x * 3.95 * (1.0 - x)).clamp(1e-9, 1.0 - 1e-9);
                20.0 + 40.0 * x + 10.0 * (i as f64 * 0.004).sin()
            })
            .collect();
        let signals = force_signals(&f, h);
        let mut texts = Vec::new();
        for j in 0..60 {
            let (a, b) = (j as f64 * 0.05, j as f64 * 0.05 + 0.049);
            texts.push(format!("always[{a}, {b}] (rose(f > 45) -> eventually[0, 0.1] always[0, 0.25] f < 62)"));
            texts.push(format!("always[{a}, {b}] (not (f > 50 or e < -10) -> always[0, 0.4] f > 21)"));
            texts.push(format!("always[{a}, {b}] eventually[0, 0.002] rose(f > 40 or f < 30)"));
        }
        let formulas: Vec<_> = texts.iter().map(|t| parse(t).unwrap()).collect();
        let want: Vec<f64> = formulas.iter().map(|f| naive(f, &signals, h, 0) + 0.0).collect();
        let p = Program::compile(&formulas);
        let atoms = atoms_of(&p, &signals);
        let mut scratch = Scratch::default();
        let m = Monitor::new(&p, n + 1, h, 1, &mut scratch);
        assert!(m.bufs.iter().filter(|b| b.ring).count() >= 4, "rings: {:?}", m.bufs.iter().map(|b| b.ring));
        m.recycle(&mut scratch);
        definition_in_tiles(&p, &atoms, h, &[1, 7, 64, 257, 1000, n + 1], &want, &texts, &mut scratch);
    }

    #[test]
    fn the_result_does_not_depend_on_how_the_points_arrive() {
        // Long enough that spans are compacted and windows computed in
        // several chunks; a few NaN, plateaus and zeros of both signs.
        let (h, n) = (0.001, 9000);
        let mut x = 0.5_f64;
        let f: Vec<f64> = (0..=n)
            .map(|i| {
                x = (x * 3.9 * (1.0 - x)).clamp(1e-9, 1.0 - 1e-9);
                match i % 997 {
                    13 => f64::NAN,
                    14 => -0.0,
                    _ if (4000..4300).contains(&i) => 41.0,
                    _ => 40.0 * x.sqrt() + (i as f64 * 1e-3).sin(),
                }
            })
            .collect();
        let signals = force_signals(&f, h);
        let texts = [
            "always[1.5, 10] abs(f - F_d) < 30",
            "always (rose(f > 20) -> eventually[0, 0.3] always[0, 1] abs(e) <= 30)",
            "always f <= 80",
            "eventually[0.5, 2.5] always[0, 2.2] f > 3",
            "always[0, 8] (eventually[0, 0.004] e > 0 or not always[0.1, 0.2] f < 30)",
            "always always f >= 0",
            "always[20, 30] f > 0",
        ];
        let formulas: Vec<_> = texts.iter().map(|t| parse(t).unwrap()).collect();
        let p = Program::compile(&formulas);
        let atoms = atoms_of(&p, &signals);
        let mut scratch = Scratch::default();
        let whole = monitored(&p, &atoms, h, n + 1, &mut scratch);
        // The definition (but for the nested windows, slow to evaluate from
        // it: the property tests of tests/it/requirements.rs cover them).
        for (k, f) in formulas.iter().enumerate().filter(|(k, _)| ![1, 4].contains(k)) {
            assert_eq!(whole[k].rho.to_bits(), (naive(f, &signals, h, 0) + 0.0).to_bits(), "{}", texts[k]);
        }
        for tile in [1, 7, 32, 1000, 4097] {
            let got = monitored(&p, &atoms, h, tile, &mut scratch);
            for k in 0..texts.len() {
                assert_eq!(got[k].rho.to_bits(), whole[k].rho.to_bits(), "{} in tiles of {tile}", texts[k]);
                assert_eq!(got[k].at, whole[k].at, "{} in tiles of {tile}", texts[k]);
            }
        }
    }
}
