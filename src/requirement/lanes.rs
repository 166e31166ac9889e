//! The requirements inside the batch kernel: at every grid point each
//! distinct atom's value is computed in the lanes (the same operations on
//! every lane and path, no fused multiply-add) and stored, one vector store;
//! when the batch ends each completed lane's atom values are gathered and the
//! operators evaluated ([`Program::evaluate`]), so a lane's robustness is the
//! bits a one-lane run gives.
//!
//! Memory: `atoms × (N + 1) × lanes × 8` bytes per batch, `N` the grid
//! points of a run (for the three example requirements, two distinct atoms
//! of the default 10 s at `h = 0.5 ms`: 5.1 MB for sixteen lanes; a 60 s run
//! at `h = 0.5 ms`: 31 MB), released when the batch ends, so it grows with a
//! run's length but never with the number of runs.

use super::eval::{Program, Robustness, atom_value};
use super::{N_SIGNALS, Signal};
use crate::model::real::{MAX_LANES, Real};

/// The atom values of a batch's lanes, recorded grid point by grid point.
pub struct Recorder<'p, T: Real> {
    program: &'p Program,
    points: usize,
    bufs: Vec<Vec<f64>>,
    stack: Vec<T>,
}

impl<'p, T: Real> Recorder<'p, T> {
    /// A recorder of `program` for runs of `points` grid points (`N + 1`);
    /// `None` when there is nothing to record.
    pub fn new(program: &'p Program, points: usize) -> Option<Self> {
        if program.is_empty() {
            return None;
        }
        Some(Recorder {
            program,
            points,
            bufs: program.atoms().iter().map(|_| Vec::with_capacity(points * T::LANES)).collect(),
            stack: vec![T::splat(0.0); program.stack_depth().max(1)],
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
    pub fn finish(&self, lane: usize, h: f64) -> Vec<Robustness> {
        let lanes = T::LANES;
        let atoms: Vec<Vec<f64>> = self
            .bufs
            .iter()
            .map(|b| {
                debug_assert_eq!(b.len(), self.points * lanes, "every grid point recorded");
                b.iter().skip(lane).step_by(lanes).copied().collect()
            })
            .collect();
        self.program.evaluate(&atoms, h)
    }
}
