//! The requirements inside the batch kernel: at every grid point the
//! signals the atoms read are kept, and every [`TILE`] points each distinct
//! atom's value is computed on the tile in the lanes (the same operations on
//! every lane and path, in the order a one-point evaluation takes them, no
//! fused multiply-add; an instruction dispatched once per tile, not per
//! point) into its whole-run buffer; when the batch ends the operators are evaluated on all lanes at once, in
//! the lanes ([`Program::evaluate_lanes`]: a running `min` of sixteen runs
//! is one chain of vector operations, not sixteen chains of scalar ones),
//! so a lane's robustness is the bits a one-lane run gives.
//!
//! Memory: `(atoms + operators + 1) × (N + 1) × lanes × 8` bytes per batch
//! at most (the atoms as recorded, one array per operator node below a
//! requirement's outermost one, which needs one value, and one working
//! array of the sliding windows), `N` the grid points of a run: for the
//! three example requirements of REQUIREMENTS.md (three distinct atoms, four
//! inner operators) at the default 10 s and `h = 0.5 ms`, 20 MB for sixteen
//! lanes; for a 60 s run, 123 MB; the tile adds `(signals read + stack
//! depth) × TILE × lanes × 8` bytes (24 kB). The buffers are kept for the
//! next batch on the same thread (fresh pages for every batch cost more
//! than the evaluation), so the memory is one batch's per thread: it grows
//! with a run's length, never with the number of runs.

use std::cell::RefCell;

use super::eval::{Program, Robustness, Scratch, atom_tile};
use super::{N_SIGNALS, Signal};
use crate::model::real::Real;

thread_local! {
    /// Buffers of finished batches, reused by the next batch on the same
    /// thread: a batch's atom values are megabytes, and fresh pages for
    /// each batch cost more than evaluating the requirements.
    static POOL: RefCell<(Vec<Vec<f64>>, Option<Scratch>)> = const { RefCell::new((Vec::new(), None)) };
}

/// Grid points whose signals are kept before the atoms are computed on them
/// all at once: small enough for the first-level cache (the tile of three
/// signals and a stack of three on sixteen lanes are 24 kB), large enough
/// that an atom's instructions are dispatched once per 32 points.
const TILE: usize = 32;

/// The atom values of a batch's lanes, recorded grid point by grid point:
/// the signals the atoms read are kept for a tile of [`TILE`] points, then
/// each atom is computed on the whole tile ([`atom_tile`]) into its
/// whole-run buffer.
pub struct Recorder<'p, T: Real> {
    program: &'p Program,
    points: usize,
    /// Per atom, the lanes' values at each grid point in turn.
    bufs: Vec<Vec<f64>>,
    /// Grid points written to `bufs` so far.
    next: usize,
    /// The signals the atoms read (their indices), in `tile` order.
    read: Vec<usize>,
    /// Each signal's place in `read` (unread signals: 0, never looked up).
    slot: [usize; N_SIGNALS],
    /// The read signals at the tile's points: signal `read[j]` at point `k`
    /// of the tile, lane `l`, at `j * TILE * LANES + k * LANES + l`.
    tile: Vec<f64>,
    /// Points in the tile.
    in_tile: usize,
    /// The atoms' stack, `depth × TILE × LANES` values.
    stack: Vec<f64>,
    scratch: Scratch,
    _lanes: std::marker::PhantomData<T>,
}

impl<T: Real> Drop for Recorder<'_, T> {
    fn drop(&mut self) {
        let bufs = std::mem::take(&mut self.bufs);
        let scratch = std::mem::take(&mut self.scratch);
        POOL.with(|p| {
            let mut p = p.borrow_mut();
            p.0.extend(bufs);
            p.1 = Some(scratch);
        });
    }
}

impl<'p, T: Real> Recorder<'p, T> {
    /// A recorder of `program` for runs of `points` grid points (`N + 1`);
    /// `None` when there is nothing to record.
    pub fn new(program: &'p Program, points: usize) -> Option<Self> {
        if program.is_empty() {
            return None;
        }
        let (mut bufs, scratch) = POOL.with(|p| {
            let mut p = p.borrow_mut();
            (std::mem::take(&mut p.0), p.1.take().unwrap_or_default())
        });
        // Whole-run buffers, written grid point by grid point (a buffer of
        // the last batch keeps its length and is overwritten: no zeroing).
        let mut take = || {
            let mut b = bufs.pop().unwrap_or_default();
            if b.len() != points * T::LANES {
                b.clear();
                b.resize(points * T::LANES, 0.0);
            }
            b
        };
        let atoms = program.atoms().len();
        let mine: Vec<Vec<f64>> = (0..atoms).map(|_| take()).collect();
        let read: Vec<usize> = Signal::ALL.iter().filter(|&&s| program.needs(s)).map(|s| s.index()).collect();
        let mut slot = [0usize; N_SIGNALS];
        for (j, &i) in read.iter().enumerate() {
            slot[i] = j;
        }
        let width = TILE * T::LANES;
        Some(Recorder {
            program,
            points,
            bufs: mine,
            next: 0,
            tile: vec![0.0; read.len().max(1) * width],
            read,
            slot,
            in_tile: 0,
            stack: vec![0.0; program.stack_depth().max(1) * width],
            scratch,
            _lanes: std::marker::PhantomData,
        })
    }

    /// Whether some atom reads `s` (the kernel computes only those).
    #[inline(always)]
    pub fn needs(&self, s: Signal) -> bool {
        self.program.needs(s)
    }

    /// Records the next grid point: `sig[s]` is signal `s` in every lane;
    /// only the signals the atoms read are kept.
    #[inline(always)]
    pub fn record(&mut self, sig: &[T; N_SIGNALS]) {
        let (at, width) = (self.in_tile * T::LANES, TILE * T::LANES);
        for (j, &i) in self.read.iter().enumerate() {
            sig[i].write_lanes(&mut self.tile[j * width + at..]);
        }
        self.in_tile += 1;
        if self.in_tile == TILE {
            self.flush();
        }
    }

    /// Computes every atom on the tile's points into its buffer.
    #[inline(always)]
    fn flush(&mut self) {
        let (m, width, at) = (self.in_tile, TILE * T::LANES, self.next * T::LANES);
        for (ops, buf) in self.program.atoms().iter().zip(&mut self.bufs) {
            atom_tile::<T>(ops, &self.tile, &self.slot, width, m, &mut self.stack, &mut buf[at..]);
        }
        self.next += m;
        self.in_tile = 0;
    }

    /// Each lane's robustness of every requirement (`[lane][requirement]`),
    /// once every grid point is recorded, on a grid of step `h` (s): every
    /// lane at once, those that diverged too (whose results nobody reads).
    #[inline(always)]
    pub fn finish(&mut self, h: f64) -> Vec<Vec<Robustness>> {
        self.flush();
        debug_assert_eq!(self.next, self.points, "every grid point recorded");
        let refs: Vec<&[f64]> = self.bufs.iter().map(Vec::as_slice).collect();
        self.program.evaluate_lanes::<T>(&refs, h, &mut self.scratch)
    }
}
