//! The requirements inside the batch kernel: at every grid point each
//! distinct atom's value is computed in the lanes (the same operations on
//! every lane and path, no fused multiply-add) and stored, one vector store;
//! when the batch ends each completed lane's atom values are gathered and the
//! operators evaluated ([`Program::evaluate`]), so a lane's robustness is the
//! bits a one-lane run gives.
//!
//! Memory: `2 × atoms × (N + 1) × lanes × 8` bytes per batch (the values as
//! recorded, and lane by lane), `N` the grid points of a run: for the three
//! example requirements of REQUIREMENTS.md (three distinct atoms) at the
//! default 10 s and `h = 0.5 ms`, 15 MB for sixteen lanes; for a 60 s run, 92
//! MB. The buffers are kept for the next batch on the same thread (fresh
//! pages for every batch cost more than the evaluation), so the memory is
//! one batch's per thread: it grows with a run's length, never with the
//! number of runs.

use std::cell::RefCell;

use super::eval::{Program, Robustness, Scratch, atom_value};
use super::{N_SIGNALS, Signal};
use crate::model::real::{MAX_LANES, Real};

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
    /// Per atom, the same values lane-major (lane `l`'s run at `l × points`),
    /// transposed once when the batch ends.
    lane_major: Vec<Vec<f64>>,
    transposed: bool,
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
            p.0.extend(std::mem::take(&mut self.lane_major));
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
        let mut take = || {
            let mut b = bufs.pop().unwrap_or_default();
            b.clear();
            b.reserve(points * T::LANES);
            b
        };
        let atoms = program.atoms().len();
        let mine: Vec<Vec<f64>> = (0..atoms).map(|_| take()).collect();
        let lane_major: Vec<Vec<f64>> = (0..atoms).map(|_| take()).collect();
        Some(Recorder {
            program,
            points,
            bufs: mine,
            lane_major,
            transposed: false,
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
        let mut tmp = [0.0; MAX_LANES];
        for (ops, buf) in self.program.atoms().iter().zip(&mut self.bufs) {
            atom_value(ops, sig, &mut self.stack).write_lanes(&mut tmp);
            buf.extend_from_slice(&tmp[..T::LANES]);
        }
    }

    /// Each requirement's robustness for `lane`, once every grid point is
    /// recorded, on a grid of step `h` (s).
    pub fn finish(&mut self, lane: usize, h: f64) -> Vec<Robustness> {
        let (p, lanes) = (self.points, T::LANES);
        if !self.transposed {
            for (b, out) in self.bufs.iter().zip(&mut self.lane_major) {
                debug_assert_eq!(b.len(), p * lanes, "every grid point recorded");
                out.clear();
                out.resize(p * lanes, 0.0);
                for (n, row) in b.chunks_exact(lanes).enumerate() {
                    for (l, v) in row.iter().enumerate() {
                        out[l * p + n] = *v;
                    }
                }
            }
            self.transposed = true;
        }
        let refs: Vec<&[f64]> = self.lane_major.iter().map(|b| &b[lane * p..(lane + 1) * p]).collect();
        self.program.evaluate_in(&refs, h, &mut self.scratch)
    }
}
