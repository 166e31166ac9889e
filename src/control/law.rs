//! The control law as a trait: the part of the controller a design decides.
//!
//! Every design shares the controller's shell (MODEL.md, "Controller"): the
//! sensor's delay line and low-pass filter, the engagement latch, the
//! guarded approach, the torque clamp and the controller's own model of the
//! arm. What differs is the law between the filtered reading and the torque:
//! [`ControlLaw`] is that law, lane-generic, so one implementation runs on
//! the scalar path and on every SIMD path and computes the same bits on each.
//!
//! The three designs implement it through [`BuiltIn`]; a law of your own
//! implements it too, is registered under a name with
//! [`crate::sim::register_law`], and is picked by a gain set's `law` key
//! (`examples/own_law.rs`).

use super::admittance::Admittance;
use super::hybrid::Hybrid;
use super::impedance::{Impedance, TaskLanes};
use super::{Design, Gains, LaneRef, ModelTerms, PositionGains, position_torque};
use crate::model::dynamics::dot;
use crate::model::kinematics::Pose;
use crate::model::real::{Real, array};
use crate::model::{Scenario, Vec3};

/// What the controller knows of the force at one sample, per lane.
#[derive(Clone, Copy, Debug)]
pub struct Reading<T: Real> {
    /// The lanes whose force loop has latched (once latched, a lane stays).
    pub engaged: T::Mask,
    /// The filtered reading `f̄ = (f̄_x, f̄_y)` (N), the sensor's sign: the
    /// arm pushing on the wall reads `f̄_x < 0`.
    pub force: [T; 2],
    /// The force error `e_f = F_d + f̄_x` (N).
    pub force_error: T,
    /// The desired force `F_d` (N).
    pub desired_force: T,
    /// The control period `T_c` (s).
    pub period: T,
}

/// Everything a law may use at one sample, per lane.
#[derive(Clone, Copy, Debug)]
pub struct LawInput<'a, T: Real> {
    /// The force reading.
    pub reading: &'a Reading<T>,
    /// The measured joints' pose (trigonometry done once).
    pub pose: &'a Pose<T>,
    /// Joint positions `q`.
    pub q: &'a Vec3<T>,
    /// Joint rates `q̇`.
    pub qd: &'a Vec3<T>,
    /// The controller's model terms `D̂`, `Ĉ`, `Ĝ` at the state.
    pub terms: &'a ModelTerms<T>,
    /// The controller's model's Jacobian x row `Ĵ_x`.
    pub jx: &'a Vec3<T>,
    /// The controller's model's Jacobian y row `Ĵ_y`.
    pub jy: &'a Vec3<T>,
    /// The controller's model of `a3` (m).
    pub model_a3: T,
    /// The position loop's gains.
    pub position: &'a PositionGains<T>,
    /// The commanded joint reference: the table's, moved where a seeking
    /// approach or the law's [`ControlLaw::displace`] moved it (the table's
    /// unmoved when [`ControlLaw::joint_reference`] says the law does not
    /// read it).
    pub joint: &'a LaneRef<T>,
    /// The commanded task reference `(p_r, v_r, a_r)`, moved as `joint` is.
    pub task: &'a TaskLanes<T>,
}

impl<T: Real> LawInput<'_, T> {
    /// The position loop on the commanded joint reference:
    /// `D̂ (q̈_ref + K_d (q̇_ref − q̇) + K_p (q_ref − q)) + Ĉ + Ĝ`.
    #[inline(always)]
    pub fn position_torque(&self) -> Vec3<T> {
        position_torque(self.terms, self.q, self.qd, self.joint, self.position)
    }

    /// `Ĵᵀ (f_x, f_y, 0)`: a task-space force as joint torques.
    #[inline(always)]
    pub fn task_force(&self, fx: T, fy: T) -> Vec3<T> {
        array(|i| self.jx[i] * fx + self.jy[i] * fy)
    }

    /// The end effector's x velocity by the controller's model, `Ĵ_x q̇` (m/s).
    #[inline(always)]
    pub fn velocity_x(&self) -> T {
        dot(self.jx, self.qd)
    }
}

/// A force-control law over `T::LANES` runs at once.
///
/// The controller calls, at every control sample and in this order,
/// [`displace`](ControlLaw::displace) (after the latch is updated), then
/// [`torque`](ControlLaw::torque); the torque is clamped to the limits
/// afterwards. Lanes never interact: lane `l` of every value is run `l`'s,
/// and computing each lane as the scalar path would (the [`Real`]
/// operations, no `mul_add`) keeps every path's tables identical.
///
/// Mark the methods `#[inline(always)]`: the kernel is compiled once per
/// instruction set, and a law left out of line runs without the kernel's
/// vector instructions.
pub trait ControlLaw: Send + Sync + 'static {
    /// The law's state over `T::LANES` runs (integrators, filters).
    type State<T: Real>;

    /// The state of each run `(scenario, gains)`, one per lane, at rest.
    fn start<T: Real>(&self, runs: &[(&Scenario, &Gains)]) -> Self::State<T>;

    /// The law's own displacement `(Δx, Δv, Δa)` of the commanded task
    /// reference along x in the engaged lanes (an admittance's compliant
    /// motion), or `None`. The joint-error metrics never see it: they
    /// measure against the task reference's joints.
    #[inline(always)]
    fn displace<T: Real>(&self, _state: &mut Self::State<T>, _reading: &Reading<T>) -> Option<[T; 3]> {
        None
    }

    /// Whether [`torque`](ControlLaw::torque) reads the joint reference
    /// (`LawInput::joint`); a task-space law says no and saves the inverse
    /// kinematics of a moved reference.
    #[inline(always)]
    fn joint_reference<T: Real>(&self, _state: &Self::State<T>) -> bool {
        true
    }

    /// The joint torque `U` of this sample, before the clamp.
    fn torque<T: Real>(&self, state: &mut Self::State<T>, input: &LawInput<'_, T>) -> Vec3<T>;
}

/// The three designs of MODEL.md, chosen per batch by the gain sets' design.
#[derive(Clone, Copy, Debug, Default)]
pub struct BuiltIn;

/// The state of a batch of one built-in design.
#[derive(Clone, Debug)]
pub enum BuiltInState<T> {
    /// `hybrid`: the force integrator.
    Hybrid(Hybrid<T>),
    /// `admittance`: the virtual mass–damper.
    Admittance(Admittance<T>),
    /// `impedance`: the target impedance.
    Impedance(Impedance<T>),
}

impl ControlLaw for BuiltIn {
    type State<T: Real> = BuiltInState<T>;

    #[inline(always)]
    fn start<T: Real>(&self, runs: &[(&Scenario, &Gains)]) -> BuiltInState<T> {
        let design = runs[0].1.design();
        assert!(runs.iter().all(|(_, g)| g.design() == design), "the lanes of a batch share one design");
        let gains: Vec<&Gains> = runs.iter().map(|(_, g)| *g).collect();
        match design {
            Design::Hybrid => BuiltInState::Hybrid(Hybrid::new(&gains)),
            Design::Admittance => BuiltInState::Admittance(Admittance::new(&gains)),
            Design::Impedance => BuiltInState::Impedance(Impedance::new(&gains)),
        }
    }

    #[inline(always)]
    fn displace<T: Real>(&self, state: &mut BuiltInState<T>, r: &Reading<T>) -> Option<[T; 3]> {
        match state {
            BuiltInState::Admittance(a) => {
                a.step(r.engaged, r.force_error, r.period);
                (T::mask_bits(r.engaged) != 0).then_some([a.dx, a.dv, a.da])
            }
            _ => None,
        }
    }

    #[inline(always)]
    fn joint_reference<T: Real>(&self, state: &BuiltInState<T>) -> bool {
        !matches!(state, BuiltInState::Impedance(_))
    }

    #[inline(always)]
    fn torque<T: Real>(&self, state: &mut BuiltInState<T>, x: &LawInput<'_, T>) -> Vec3<T> {
        let r = x.reading;
        match state {
            BuiltInState::Hybrid(h) => {
                let (fux, fuy) = h.command(r.engaged, r.force_error, r.force, x.velocity_x(), r.period);
                let u_pos = x.position_torque();
                array(|i| u_pos[i] + x.jx[i] * fux + x.jy[i] * fuy)
            }
            BuiltInState::Admittance(_) => x.position_torque(),
            BuiltInState::Impedance(imp) => {
                let push = T::select(r.engaged, r.desired_force, T::splat(0.0));
                imp.torque(x.terms, x.pose, x.model_a3, (x.jx, x.jy), x.q, x.qd, x.task, r.force, push, x.position)
            }
        }
    }
}
