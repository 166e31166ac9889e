//! The `hybrid` design: the seed's law (MODEL.md, "Controller"). A
//! feedback-linearizing joint PD tracks the reference, and once the latch
//! has engaged a force PID acts through `Ĵᵀ`:
//!
//! ```text
//! ∫e_f += e_f T_c,   e_f = F_d + f̄_x
//! F_u,x = −f̄_x + K_fp e_f + K_fi ∫e_f − K_fd v_x,   F_u,y = −f̄_y
//! U = U_pos + Ĵᵀ (F_u,x, F_u,y, 0)
//! ```

use super::Gains;
use crate::model::real::{Real, lanes};

/// The force loop's gains and integral, per lane.
#[derive(Clone, Copy, Debug)]
pub struct Hybrid<T> {
    /// `K_fp`.
    pub fkp: T,
    /// `K_fi` (1/s).
    pub fki: T,
    /// `K_fd` (N·s/m).
    pub fkd: T,
    /// `∫e_f dt` (N·s), zero until engaged.
    pub integral: T,
}

impl<T: Real> Hybrid<T> {
    /// The force loops of `runs` (all `hybrid`), one per lane.
    #[inline(always)]
    pub fn new(runs: &[&Gains]) -> Self {
        let g = |k: &str| lanes::<T>(runs.iter().map(|g| g.get(k).expect("a hybrid gain set")));
        Hybrid { fkp: g("force_kp"), fki: g("force_ki"), fkd: g("force_kd"), integral: T::splat(0.0) }
    }

    /// The task-space force command `(F_u,x, F_u,y)` of this sample, zero
    /// where `on` is not set; the integral is updated first, in the engaged
    /// lanes only.
    #[inline(always)]
    pub fn command(&mut self, on: T::Mask, e_f: T, fbar: [T; 2], vx: T, period: T) -> (T, T) {
        self.integral = T::select(on, self.integral + e_f * period, self.integral);
        let fux = -fbar[0] + self.fkp * e_f + self.fki * self.integral - self.fkd * vx;
        let zero = T::splat(0.0);
        (T::select(on, fux, zero), T::select(on, -fbar[1], zero))
    }
}
