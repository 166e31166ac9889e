//! Scenario parameters: every number of MODEL.md a study can set or vary,
//! with its unit and default.

use serde::{Deserialize, Serialize};

/// What kind of value a parameter holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamKind {
    /// A real number.
    Real,
    /// A whole number >= 0 (counts; the scenario's own check sets any
    /// larger lower bound, e.g. `substeps >= 1`).
    Count,
    /// Three reals, one per joint (table columns `<name>_1..3`); varying
    /// it sets all three to one value.
    PerJoint,
}

/// Name, unit and meaning of one scenario parameter.
#[derive(Clone, Copy, Debug)]
pub struct ParamSpec {
    /// Key in the study file and column name in the tables.
    pub name: &'static str,
    /// Unit.
    pub unit: &'static str,
    /// Kind of value.
    pub kind: ParamKind,
    /// One-line meaning.
    pub doc: &'static str,
}

macro_rules! scenario {
    ($( $field:ident : $ty:ty = $default:expr, $kind:ident, $unit:literal, $doc:literal; )*) => {
        /// One run's scenario: plant, wall, sensor, reference, timing and metric
        /// settings. Defaults are MODEL.md's single-run defaults.
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct Scenario {
            $( #[doc = concat!($doc, " (", $unit, ")")] pub $field: $ty, )*
        }

        impl Default for Scenario {
            fn default() -> Self {
                Scenario { $( $field: $default, )* }
            }
        }

        /// Every scenario parameter, in table-column order.
        pub const PARAMS: &[ParamSpec] = &[
            $( ParamSpec { name: stringify!($field), unit: $unit, kind: ParamKind::$kind, doc: $doc }, )*
        ];

        impl Scenario {
            /// The value of parameter `name` (for per-joint parameters, joint 1's).
            pub fn get(&self, name: &str) -> Option<f64> {
                match name {
                    $( stringify!($field) => Some(scenario!(@get self.$field, $kind)), )*
                    _ => None,
                }
            }

            /// Sets parameter `name` to `value` (counts are rounded; per-joint
            /// parameters take the value on all three joints). Returns false for
            /// an unknown name.
            pub fn set(&mut self, name: &str, value: f64) -> bool {
                match name {
                    $( stringify!($field) => { scenario!(@set self.$field, $kind, value); true } )*
                    _ => false,
                }
            }

            /// The three values of per-joint parameter `name` (None for an
            /// unknown name or a parameter that is not per joint).
            pub fn joints(&self, name: &str) -> Option<[f64; 3]> {
                match name {
                    $( stringify!($field) => scenario!(@joints self.$field, $kind), )*
                    _ => None,
                }
            }

            /// Sets the three values of per-joint parameter `name`; false for an
            /// unknown name or a parameter that is not per joint.
            pub fn set_joints(&mut self, name: &str, values: [f64; 3]) -> bool {
                match name {
                    $( stringify!($field) => scenario!(@set_joints self.$field, $kind, values), )*
                    _ => false,
                }
            }
        }
    };
    (@joints $e:expr, PerJoint) => { Some($e) };
    (@joints $e:expr, $other:ident) => { None };
    (@set_joints $e:expr, PerJoint, $v:expr) => {{ $e = $v; true }};
    (@set_joints $e:expr, $other:ident, $v:expr) => {{ let _ = $v; false }};
    (@get $e:expr, Real) => { $e };
    (@get $e:expr, Count) => { $e as f64 };
    (@get $e:expr, PerJoint) => { $e[0] };
    (@set $e:expr, Real, $v:expr) => { $e = $v };
    (@set $e:expr, Count, $v:expr) => { $e = $v.round() as u32 };
    (@set $e:expr, PerJoint, $v:expr) => { $e = [$v; 3] };
}

scenario! {
    duration: f64 = 10.0, Real, "s", "Simulated time";
    control_period: f64 = 0.001, Real, "s", "Controller period T_c (zero-order hold)";
    substeps: u32 = 2, Count, "1", "RK4 steps per control period";
    gravity: f64 = 9.81, Real, "m/s²", "Gravitational acceleration along −y";
    a3: f64 = 1.0, Real, "m", "Link length from elbow to end effector";
    m2: f64 = 1.0, Real, "kg", "Point mass at the elbow";
    m3: f64 = 1.0, Real, "kg", "Point mass at the end effector";
    joint_damping: [f64; 3] = [0.1, 0.1, 0.1], PerJoint, "N·m·s/rad, N·s/m, N·m·s/rad", "Viscous joint damping b1, b2, b3";
    model_a3: f64 = 1.0, Real, "m", "Controller's model of a3 (reference IK, Jacobian, D̂ Ĉ Ĝ); a3 is the true plant";
    model_m2: f64 = 1.0, Real, "kg", "Controller's model of m2 (D̂ Ĉ Ĝ); m2 is the true plant";
    model_m3: f64 = 1.0, Real, "kg", "Controller's model of m3 (D̂ Ĉ Ĝ); m3 is the true plant (payload)";
    torque_limit: [f64; 3] = [f64::INFINITY; 3], PerJoint, "N·m, N, N·m", "Actuator limits, U_i clamped to ±U_i,max after the full law; each > 0";
    wall_position: f64 = 0.6005, Real, "m", "Wall plane x_w";
    wall_stiffness: f64 = 56_769.789_4, Real, "N/m", "True wall stiffness k";
    wall_friction: f64 = 1.0, Real, "N·s/m", "Wall drag c along y";
    stiffness_noise_std: f64 = 0.0, Real, "N/m", "Sensor stiffness noise σ_k per sample";
    force_noise_std: f64 = 0.0, Real, "N", "Additive sensor force noise σ_f per sample";
    force_bias: f64 = 0.0, Real, "N", "Sensor bias b_f added to f̂_x in and out of contact";
    sensor_delay: u32 = 0, Count, "samples", "Whole control samples n_d between a reading and the controller";
    force_filter_time_constant: f64 = 0.0, Real, "s", "First-order low-pass τ_f on the delayed reading (0: none)";
    desired_force: f64 = 40.0, Real, "N", "Desired normal force F_d";
    model_stiffness: f64 = 60_000.0, Real, "N/m", "Stiffness the reference assumes (δ_ref = F_d / k_model)";
    contact_threshold: f64 = 0.5, Real, "N", "|f̂_x| above which a sample counts toward engagement";
    engage_samples: u32 = 1, Count, "1", "Consecutive samples above threshold that latch the force loop";
    x_start: f64 = 0.4005, Real, "m", "Reference x at t = 0";
    approach_distance: f64 = 0.2, Real, "m", "Approach length L (reference ends at x_start + L + δ_ref)";
    approach_rate: f64 = 10.0, Real, "1/s", "Exponential approach rate λ";
    y_center: f64 = 0.6, Real, "m", "Centre y0 of the sinusoidal sweep";
    y_amplitude: f64 = 0.4, Real, "m", "Amplitude A of the sweep";
    y_frequency: f64 = 1.0, Real, "rad/s", "Angular frequency ω of the sweep";
    settle_band_pct: f64 = 2.0, Real, "%", "Settling band around F_d";
    ss_window: f64 = 2.0, Real, "s", "Final window of the steady-state error";
    joint_error_skip: f64 = 0.5, Real, "s", "Initial time excluded from the joint-error maxima";
}

/// The unit of parameter `name` (`""` for a name that is not one).
pub fn param_unit(name: &str) -> &'static str {
    PARAMS.iter().find(|p| p.name == name).map_or("", |p| p.unit)
}

/// The table column that holds parameter `name`'s value: the name itself,
/// or for a per-joint parameter (varied as one value on all three joints)
/// its first joint's column, `<name>_1`.
pub fn value_column(name: &str) -> String {
    match PARAMS.iter().find(|p| p.name == name) {
        Some(p) if p.kind == ParamKind::PerJoint => format!("{name}_1"),
        _ => name.to_string(),
    }
}

/// A scenario that is not physically meaningful.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct ScenarioError {
    /// The offending parameter.
    pub key: &'static str,
    /// Why it is rejected.
    pub reason: String,
}

/// Largest number of integrator steps a run may take. The reference
/// trajectory is kept for every step (about 150 bytes a step), so this keeps
/// a typo such as `duration = 400000` or `control_period = 1e-9` from asking
/// for gigabytes or running for days: 2e7 steps is 10,000 s at the default
/// timing.
pub const MAX_STEPS: f64 = 2e7;

/// Longest sensor delay a scenario may ask for, `sensor_delay · control_period`
/// (s). Longer than the approach itself, a delay leaves no loop to study.
pub const MAX_SENSOR_DELAY: f64 = 1.0;

impl Scenario {
    /// Number of control periods, `round(duration / control_period)`.
    pub fn samples(&self) -> usize {
        (self.duration / self.control_period).round() as usize
    }

    /// Integrator step `h = T_c / substeps` (s).
    pub fn step(&self) -> f64 {
        self.control_period / self.substeps as f64
    }

    /// Whether the controller's arm model is the true plant (bit for bit), so
    /// the control law may share the plant's `D`, `C`, `G` and Jacobian.
    pub fn model_is_plant(&self) -> bool {
        self.model_a3.to_bits() == self.a3.to_bits()
            && self.model_m2.to_bits() == self.m2.to_bits()
            && self.model_m3.to_bits() == self.m3.to_bits()
    }

    /// Whether any joint's torque is limited.
    pub fn torque_limited(&self) -> bool {
        self.torque_limit.iter().any(|u| u.is_finite())
    }

    /// Checks every parameter's range; the first violation is returned.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let err = |key: &'static str, reason: &str| Err(ScenarioError { key, reason: reason.to_string() });
        for p in PARAMS {
            let v = self.get(p.name).expect("every listed parameter has a value");
            // A torque limit of +inf is "no limit" (the default).
            if p.name != "torque_limit" && !v.is_finite() {
                return err(p.name, "must be a finite number");
            }
        }
        if self.joint_damping.iter().any(|b| !b.is_finite() || *b < 0.0) {
            return err("joint_damping", "every value must be finite and >= 0");
        }
        if self.torque_limit.iter().any(|u| u.is_nan() || *u <= 0.0) {
            return err("torque_limit", "every value must be > 0 (N·m, N, N·m; inf for no limit)");
        }
        let positive = [
            ("duration", self.duration),
            ("control_period", self.control_period),
            ("a3", self.a3),
            ("m2", self.m2),
            ("m3", self.m3),
            ("model_a3", self.model_a3),
            ("model_m2", self.model_m2),
            ("model_m3", self.model_m3),
            ("wall_stiffness", self.wall_stiffness),
            ("desired_force", self.desired_force),
            ("model_stiffness", self.model_stiffness),
            ("approach_rate", self.approach_rate),
            ("ss_window", self.ss_window),
            ("settle_band_pct", self.settle_band_pct),
        ];
        for (key, v) in positive {
            if v <= 0.0 {
                return err(key, "must be > 0");
            }
        }
        let non_negative = [
            ("gravity", self.gravity),
            ("wall_friction", self.wall_friction),
            ("stiffness_noise_std", self.stiffness_noise_std),
            ("force_noise_std", self.force_noise_std),
            ("force_filter_time_constant", self.force_filter_time_constant),
            ("contact_threshold", self.contact_threshold),
            ("y_amplitude", self.y_amplitude),
            ("y_frequency", self.y_frequency),
            ("joint_error_skip", self.joint_error_skip),
        ];
        for (key, v) in non_negative {
            if v < 0.0 {
                return err(key, "must be >= 0");
            }
        }
        if self.substeps == 0 {
            return err("substeps", "must be a whole number >= 1");
        }
        if self.engage_samples == 0 {
            return err("engage_samples", "must be a whole number >= 1");
        }
        if self.sensor_delay as f64 * self.control_period > MAX_SENSOR_DELAY {
            return Err(ScenarioError {
                key: "sensor_delay",
                reason: format!(
                    "{} samples of {} s are {} s, more than {MAX_SENSOR_DELAY} s: the controller would act on \
                     readings too old for a force loop to mean anything",
                    self.sensor_delay,
                    self.control_period,
                    self.sensor_delay as f64 * self.control_period
                ),
            });
        }
        if self.control_period > self.duration {
            return err("control_period", "must not exceed duration");
        }
        let steps = self.duration / self.step();
        if steps > MAX_STEPS {
            let reason = format!(
                "{} s at control_period {} s and {} substeps is {steps:.3e} integrator steps, more than {MAX_STEPS:.0e} \
                 (about 150 bytes of reference trajectory each)",
                self.duration, self.control_period, self.substeps
            );
            return Err(ScenarioError { key: "duration", reason });
        }
        if self.settle_band_pct >= 100.0 {
            return err("settle_band_pct", "must be < 100");
        }
        if self.ss_window > self.duration {
            return err("ss_window", "must not exceed duration");
        }
        if self.joint_error_skip >= self.duration {
            return err("joint_error_skip", "must be < duration");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_listed() {
        let s = Scenario::default();
        s.validate().unwrap();
        assert_eq!(PARAMS.len(), 33);
        assert!(s.model_is_plant() && !s.torque_limited());
        assert_eq!(s.samples(), 10_000);
        assert_eq!(s.get("wall_stiffness"), Some(56_769.789_4));
    }

    #[test]
    fn set_and_get_round_trip_by_name() {
        let mut s = Scenario::default();
        for p in PARAMS {
            assert!(s.set(p.name, 3.0));
            assert_eq!(s.get(p.name), Some(3.0), "{}", p.name);
        }
        assert!(!s.set("wal_stiffness", 1.0));
        assert_eq!(s.joint_damping, [3.0; 3]);
        assert_eq!(s.torque_limit, [3.0; 3]);
        for p in PARAMS {
            let per_joint = p.kind == ParamKind::PerJoint;
            assert_eq!(s.joints(p.name).is_some(), per_joint, "{}", p.name);
            assert_eq!(s.set_joints(p.name, [1.0, 2.0, 4.0]), per_joint, "{}", p.name);
        }
        assert_eq!((s.joint_damping, s.torque_limit), ([1.0, 2.0, 4.0], [1.0, 2.0, 4.0]));
    }

    #[test]
    fn bad_values_are_named() {
        let s = Scenario { m2: -1.0, ..Scenario::default() };
        assert_eq!(s.validate().unwrap_err().key, "m2");
        let s = Scenario { substeps: 0, ..Scenario::default() };
        assert_eq!(s.validate().unwrap_err().key, "substeps");
        let s = Scenario { wall_stiffness: f64::NAN, ..Scenario::default() };
        assert_eq!(s.validate().unwrap_err().key, "wall_stiffness");
        for (s, key) in [
            (Scenario { model_m3: 0.0, ..Scenario::default() }, "model_m3"),
            (Scenario { model_a3: -1.0, ..Scenario::default() }, "model_a3"),
            (Scenario { force_filter_time_constant: -0.01, ..Scenario::default() }, "force_filter_time_constant"),
            (Scenario { torque_limit: [35.0, 0.0, 12.0], ..Scenario::default() }, "torque_limit"),
            (Scenario { torque_limit: [35.0, f64::NAN, 12.0], ..Scenario::default() }, "torque_limit"),
            (Scenario { force_bias: f64::INFINITY, ..Scenario::default() }, "force_bias"),
            (Scenario { sensor_delay: 1001, ..Scenario::default() }, "sensor_delay"),
        ] {
            assert_eq!(s.validate().unwrap_err().key, key);
        }
        // One second of delay is the most a scenario may have.
        Scenario { sensor_delay: 1000, ..Scenario::default() }.validate().unwrap();
        Scenario { torque_limit: [35.0, 45.0, f64::INFINITY], ..Scenario::default() }.validate().unwrap();
        let s = Scenario { sensor_delay: 11, control_period: 0.1, ..Scenario::default() };
        assert!(s.validate().unwrap_err().reason.contains("more than 1 s"));
    }
}
