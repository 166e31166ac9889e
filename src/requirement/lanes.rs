//! The requirements inside the batch kernel: at every grid point each
//! distinct atom's value is computed in the lanes (the same operations on
//! every lane and path, no fused multiply-add) and stored, one vector store;
//! when the batch ends the operators are evaluated on all lanes at once, in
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
//! lanes; for a 60 s run, 123 MB. The buffers are kept for the next batch on
//! the same thread (fresh pages for every batch cost more than the
//! evaluation), so the memory is one batch's per thread: it grows with a
//! run's length, never with the number of runs.

use std::cell::RefCell;

use super::eval::{Program, Robustness, Scratch, atom_value};
use super::{N_SIGNALS, Signal};
use crate::model::real::Real;

thread_local! {
    /// Buffers of finished batches, reused by the next batch on the same
    /// thread: a batch's atom values are megabytes, and fresh pages for
    /// each batch cost more than evaluating the requirements.
    static POOL: RefCell<(Vec<Vec<f64>>, Option<Scratch>)> = const { RefCell::new((Vec::new(), None)) };
}

/// The atom values of a batch's lanes, recorded grid point by grid point.
pub struct Recorder<'p, T: Real> {
    program: &'p Program,
    points: usize,
    /// Per atom, the lanes' values at each grid point in turn (one vector
    /// store per atom and grid point).
    bufs: Vec<Vec<f64>>,
    /// Grid points recorded so far.
    next: usize,
    stack: Vec<T>,
    scratch: Scratch,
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
        Some(Recorder {
            program,
            points,
            bufs: mine,
            next: 0,
            stack: vec![T::splat(0.0); program.stack_depth().max(1)],
            scratch,
        })
    }

    /// Whether some atom reads `s` (the kernel computes only those).
    #[inline(always)]
    pub fn needs(&self, s: Signal) -> bool {
        self.program.needs(s)
    }

    /// Records the next grid point: `sig[s]` is signal `s` in every lane.
    #[inline(always)]
    pub fn record(&mut self, sig: &[T; N_SIGNALS]) {
        let at = self.next * T::LANES;
        for (ops, buf) in self.program.atoms().iter().zip(&mut self.bufs) {
            atom_value(ops, sig, &mut self.stack).write_lanes(&mut buf[at..]);
        }
        self.next += 1;
    }

    /// Each lane's robustness of every requirement (`[lane][requirement]`),
    /// once every grid point is recorded, on a grid of step `h` (s): every
    /// lane at once, those that diverged too (whose results nobody reads).
    #[inline(always)]
    pub fn finish(&mut self, h: f64) -> Vec<Vec<Robustness>> {
        debug_assert_eq!(self.next, self.points, "every grid point recorded");
        let refs: Vec<&[f64]> = self.bufs.iter().map(Vec::as_slice).collect();
        self.program.evaluate_lanes::<T>(&refs, h, &mut self.scratch)
    }
}
