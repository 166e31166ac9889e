//! The requirements inside the batch kernel: at every grid point the
//! signals the atoms read are kept, and every `TILE` points each distinct
//! atom's value is computed on the tile in the lanes (the same operations on
//! every lane and path, in the order a one-point evaluation takes them, no
//! fused multiply-add; an instruction dispatched once per tile, not per
//! point) and handed to a [`Monitor`], which brings every operator up to
//! date in the lanes (a running `min` of sixteen runs is one chain of
//! vector operations, not sixteen chains of scalar ones), so a lane's
//! robustness is the bits a one-lane evaluation of its trace gives.
//!
//! Memory: the monitor's spans (a few thousand grid points per node, more
//! for a long window, the whole run only under a window without an end
//! below the outermost operator; see [`super::monitor`]) and the tile,
//! `(signals read + stack depth) × TILE × lanes × 8` bytes (48 kB for the
//! three example requirements of REQUIREMENTS.md on sixteen lanes, of which
//! a tile's passes touch the signals and one stack slot, 32 kB). With the
//! spans, 1.8 MB for sixteen lanes (0.96 MB until the last tile), the same
//! for a 10 s and a 60 s run (a test of [`super::monitor`] pins it). The
//! arrays are kept for the next batch on the same thread, so the memory is
//! one batch's per thread.

use std::cell::RefCell;

use super::eval::{Loc, Program, Robustness, atom_tile};
use super::monitor::{Monitor, Scratch};
use super::{N_SIGNALS, Signal};
use crate::model::real::{Real, Work};

thread_local! {
    /// The arrays of finished batches, reused by the next batch on the same
    /// thread: fresh pages for each batch cost more than evaluating the
    /// requirements.
    static POOL: RefCell<Option<Scratch>> = const { RefCell::new(None) };
}

/// Grid points whose signals are kept before the atoms are computed on them
/// all at once: small enough for the first-level cache (three signals and
/// the stack slot a pass writes are 32 kB on sixteen lanes), large enough
/// that an atom's instructions are dispatched, and every node's
/// bookkeeping done, once per 64 points (at 32, the bookkeeping was one
/// instruction in a hundred of a batch's with the three examples).
pub(super) const TILE: usize = 64;

/// The requirements of a batch's lanes, recorded grid point by grid point:
/// the signals the atoms read are kept for a tile of `TILE` points, then
/// each atom is computed on the whole tile ([`atom_tile`]) and the tile goes
/// to the [`Monitor`].
pub struct Recorder<'p, T: Real> {
    program: &'p Program,
    monitor: Option<Monitor<'p>>,
    /// The signals the atoms read (their indices), in `tile` order.
    read: Vec<usize>,
    /// Each signal's place in `read` (unread signals: 0, never looked up).
    slot: [usize; N_SIGNALS],
    /// `read` as bits (see [`Recorder::reads`]).
    bits: u32,
    /// The read signals at the tile's points: signal `read[j]` at point `k`
    /// of the tile, lane `l`, at `j * TILE * LANES + k * LANES + l`.
    tile: Vec<f64>,
    /// Points in the tile.
    in_tile: usize,
    /// The atoms' stack, `depth × TILE × LANES` values.
    stack: Vec<f64>,
    /// Where each value of an atom's stack code is ([`atom_tile`]).
    locs: Vec<Loc>,
    _lanes: std::marker::PhantomData<T>,
}

impl<T: Real> Drop for Recorder<'_, T> {
    fn drop(&mut self) {
        if let Some(m) = self.monitor.take() {
            POOL.with(|p| {
                let mut p = p.borrow_mut();
                let mut scratch = p.take().unwrap_or_default();
                m.recycle(&mut scratch);
                *p = Some(scratch);
            });
        }
    }
}

impl<'p, T: Real> Recorder<'p, T> {
    /// A recorder of `program` for runs of `points` grid points (`N + 1`)
    /// of step `h` (s); `None` when there is nothing to record.
    pub fn new(program: &'p Program, points: usize, h: f64) -> Option<Self> {
        if program.is_empty() {
            return None;
        }
        let mut scratch = POOL.with(|p| p.borrow_mut().take()).unwrap_or_default();
        let monitor = Monitor::new(program, points, h, T::LANES, &mut scratch);
        POOL.with(|p| *p.borrow_mut() = Some(scratch));
        let read: Vec<usize> = Signal::ALL.iter().filter(|&&s| program.needs(s)).map(|s| s.index()).collect();
        let mut slot = [0usize; N_SIGNALS];
        for (j, &i) in read.iter().enumerate() {
            slot[i] = j;
        }
        let width = TILE * T::LANES;
        Some(Recorder {
            program,
            monitor: Some(monitor),
            tile: vec![0.0; read.len().max(1) * width],
            bits: read.iter().fold(0, |b, &i| b | 1 << i),
            read,
            slot,
            in_tile: 0,
            stack: vec![0.0; program.stack_depth().max(1) * width],
            locs: Vec::with_capacity(program.stack_depth().max(1)),
            _lanes: std::marker::PhantomData,
        })
    }

    /// Records the next grid point: `sig[s]` is signal `s` in every lane;
    /// only the signals the atoms read are kept.
    #[inline(always)]
    pub fn record(&mut self, sig: &[T; N_SIGNALS]) {
        let (at, width) = (self.in_tile * T::LANES, TILE * T::LANES);
        for (j, &i) in self.read.iter().enumerate() {
            sig[i].write_lanes(&mut self.tile[j * width + at..]);
        }
        self.next_point();
    }

    /// The signals it keeps as bits: bit `i` for [`Signal::ALL`]`[i]`.
    #[inline(always)]
    pub fn reads(&self) -> u32 {
        self.bits
    }

    /// Puts signal `i` (its index in [`Signal::ALL`], one it keeps) of the
    /// next grid point, every lane; [`Recorder::next_point`] when all are
    /// in.
    #[inline(always)]
    pub fn put_signal(&mut self, i: usize, v: T) {
        self.put(self.slot[i], v);
    }

    /// Puts kept signal `j` (the `j`-th it keeps) of the next grid point, every
    /// lane; [`Recorder::next_point`] when all are in. What
    /// [`Recorder::record`] does without an array of every signal.
    #[inline(always)]
    pub fn put(&mut self, j: usize, v: T) {
        let (at, width) = (self.in_tile * T::LANES, TILE * T::LANES);
        v.write_lanes(&mut self.tile[j * width + at..]);
    }

    /// Every kept signal of the grid point is in ([`Recorder::put`]).
    #[inline(always)]
    pub fn next_point(&mut self) {
        self.in_tile += 1;
        if self.in_tile == TILE {
            self.flush();
        }
    }

    /// Computes every atom on the tile's points and hands them to the
    /// monitor.
    #[inline(always)]
    fn flush(&mut self) {
        let (m, width) = (self.in_tile, TILE * T::LANES);
        if m == 0 {
            return;
        }
        let monitor = self.monitor.as_mut().expect("a monitor until dropped");
        // Out of the kernel's function, in one of its own for the lanes'
        // instruction set: the loops over the tile get the registers.
        T::apart(Flush {
            program: self.program,
            tile: &self.tile,
            slot: &self.slot,
            width,
            m,
            stack: &mut self.stack,
            locs: &mut self.locs,
            monitor,
            _lanes: std::marker::PhantomData::<T>,
        });
        self.in_tile = 0;
    }

    /// Each lane's robustness of every requirement (`[lane][requirement]`),
    /// once every grid point is recorded: every lane at once, those that
    /// diverged too (whose results nobody reads).
    #[inline(always)]
    pub fn finish(&mut self) -> Vec<Vec<Robustness>> {
        self.flush();
        let monitor = self.monitor.as_mut().expect("a monitor until dropped");
        T::apart(Finish { monitor, _lanes: std::marker::PhantomData::<T> })
    }
}

/// A tile's atoms computed and handed to the monitor ([`Real::apart`]).
struct Flush<'a, 'p, T> {
    program: &'p Program,
    tile: &'a [f64],
    slot: &'a [usize; N_SIGNALS],
    width: usize,
    m: usize,
    stack: &'a mut [f64],
    locs: &'a mut Vec<Loc>,
    monitor: &'a mut Monitor<'p>,
    _lanes: std::marker::PhantomData<T>,
}

impl<T: Real> Work for Flush<'_, '_, T> {
    type Out = ();
    #[inline(always)]
    fn run(self) {
        for (j, ops) in self.program.atoms().iter().enumerate() {
            let out = self.monitor.space(j, self.m);
            atom_tile::<T>(ops, self.tile, self.slot, self.width, self.m, self.stack, self.locs, out);
        }
        self.monitor.pushed::<T>(self.m);
    }
}

/// The monitor's results ([`Real::apart`]).
struct Finish<'a, 'p, T> {
    monitor: &'a mut Monitor<'p>,
    _lanes: std::marker::PhantomData<T>,
}

impl<T: Real> Work for Finish<'_, '_, T> {
    type Out = Vec<Vec<Robustness>>;
    #[inline(always)]
    fn run(self) -> Self::Out {
        self.monitor.finish::<T>()
    }
}
