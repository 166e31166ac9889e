//! The `admittance` design (MODEL.md, "Controller designs"): a virtual
//! mass–damper driven by the force error moves the x reference, and the
//! joint position loop tracks the moved reference; no force is added through
//! `Ĵᵀ`. At each engaged sample, first
//!
//! ```text
//! e_f = F_d + f̄_x,   Δa = (e_f − B_a Δv) / M_a,   Δv ← Δv + T_c Δa,   Δx ← Δx + T_c Δv
//! ```
//!
//! then the commanded reference is `p_r + (Δx, 0, 0)` with rate `v_r + Δv`
//! and acceleration `a_r + Δa`, turned into joints as the reference is.
//! At steady state `Δv = 0` forces `e_f = 0`: integral force control through
//! a position-controlled arm.

use super::Gains;
use crate::model::real::{Real, lanes};

/// The virtual mass–damper of each lane.
#[derive(Clone, Copy, Debug)]
pub struct Admittance<T> {
    /// `M_a` (kg).
    pub mass: T,
    /// `B_a` (N·s/m).
    pub damping: T,
    /// `Δx` (m).
    pub dx: T,
    /// `Δv` (m/s).
    pub dv: T,
    /// `Δa` of the last sample (m/s², zero before engagement).
    pub da: T,
}

impl<T: Real> Admittance<T> {
    /// The mass–dampers of `runs` (all `admittance`), at rest.
    #[inline(always)]
    pub fn new(runs: &[&Gains]) -> Self {
        let g = |k: &str| lanes::<T>(runs.iter().map(|g| g.get(k).expect("an admittance gain set")));
        let z = T::splat(0.0);
        Admittance { mass: g("admittance_mass"), damping: g("admittance_damping"), dx: z, dv: z, da: z }
    }

    /// Advances the engaged lanes by one sample of the force error `e_f`.
    #[inline(always)]
    pub fn step(&mut self, on: T::Mask, e_f: T, period: T) {
        let da = (e_f - self.damping * self.dv) / self.mass;
        let dv = self.dv + period * da;
        let dx = self.dx + period * dv;
        let zero = T::splat(0.0);
        self.da = T::select(on, da, zero);
        self.dv = T::select(on, dv, self.dv);
        self.dx = T::select(on, dx, self.dx);
    }
}
