//! Gain sets: a name, a controller design with its own gains, and the
//! optional guarded approach (MODEL.md, "Controller designs" and "A
//! reference that looks for the wall").
//!
//! Every gain field is declared once, in [`GAIN_FIELDS`] (name, unit,
//! meaning, default, rule) and in the `designs!` table below (which design
//! has which field). The study keys, the `simulate` flags, the reproduce
//! lines, the resolved study file and the README check are all generated
//! from these two places.

use serde::ser::{Serialize, SerializeMap, Serializer};

/// What values a gain field may take.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GainRule {
    /// Finite and `> 0`.
    Positive,
    /// Finite and `>= 0`.
    NonNegative,
}

/// Name, unit, meaning, default and rule of one gain field.
#[derive(Clone, Copy, Debug)]
pub struct GainField {
    /// Key in the study file (`[[gains]]`), flag of `simulate` (`_` → `-`).
    pub name: &'static str,
    /// Unit.
    pub unit: &'static str,
    /// One-line meaning.
    pub doc: &'static str,
    /// The value of a design's field when a flag or study does not give it
    /// (`simulate` starts from these; a study file must give every field).
    pub default: f64,
    /// What values it may take.
    pub rule: GainRule,
    /// Whether every design may give it, and a study file may leave it out
    /// (the seeking approach).
    pub optional: bool,
}

/// Every gain field, in the order flags and reproduce lines list them.
pub const GAIN_FIELDS: &[GainField] = &[
    GainField {
        name: "position_omega_n",
        unit: "rad/s",
        doc: "Position-loop natural frequency ω_n (K_p = ω_n²)",
        default: 50.0,
        rule: GainRule::Positive,
        optional: false,
    },
    GainField {
        name: "position_zeta",
        unit: "1",
        doc: "Position-loop damping ratio ζ (K_d = 2 ζ ω_n)",
        default: 1.0,
        rule: GainRule::NonNegative,
        optional: false,
    },
    GainField {
        name: "force_kp",
        unit: "1",
        doc: "hybrid: force proportional gain K_fp",
        default: 0.5,
        rule: GainRule::NonNegative,
        optional: false,
    },
    GainField {
        name: "force_ki",
        unit: "1/s",
        doc: "hybrid: force integral gain K_fi",
        default: 0.5,
        rule: GainRule::NonNegative,
        optional: false,
    },
    GainField {
        name: "force_kd",
        unit: "N·s/m",
        doc: "hybrid: force damping gain K_fd on the end-effector x velocity",
        default: 50.0,
        rule: GainRule::NonNegative,
        optional: false,
    },
    GainField {
        name: "admittance_mass",
        unit: "kg",
        doc: "admittance: virtual mass M_a moved by the force error",
        default: 20.0,
        rule: GainRule::Positive,
        optional: false,
    },
    GainField {
        name: "admittance_damping",
        unit: "N·s/m",
        doc: "admittance: virtual damping B_a",
        default: 3000.0,
        rule: GainRule::NonNegative,
        optional: false,
    },
    GainField {
        name: "impedance_mass",
        unit: "kg",
        doc: "impedance: target mass M_i along x",
        default: 2.0,
        rule: GainRule::Positive,
        optional: false,
    },
    GainField {
        name: "impedance_stiffness",
        unit: "N/m",
        doc: "impedance: target stiffness K_i along x",
        default: 200.0,
        rule: GainRule::Positive,
        optional: false,
    },
    GainField {
        name: "impedance_damping",
        unit: "N·s/m",
        doc: "impedance: target damping B_i along x",
        default: 40.0,
        rule: GainRule::NonNegative,
        optional: false,
    },
    GainField {
        name: "seek_speed",
        unit: "m/s",
        doc: "Guarded approach: speed v_s at which the x reference creeps toward the wall after seek_start until the force loop engages (0: off)",
        default: 0.0,
        rule: GainRule::NonNegative,
        optional: true,
    },
    GainField {
        name: "seek_start",
        unit: "s",
        doc: "Guarded approach: time t_s from which the reference creeps (within [0, duration))",
        default: 1.0,
        rule: GainRule::NonNegative,
        optional: true,
    },
];

/// The field called `name`.
pub fn gain_field(name: &str) -> Option<&'static GainField> {
    GAIN_FIELDS.iter().find(|f| f.name == name)
}

fn default_of(name: &str) -> f64 {
    gain_field(name).map_or(0.0, |f| f.default)
}

macro_rules! designs {
    ($( $variant:ident $key:literal $strukt:ident $doc:literal { $($field:ident),* } )*) => {
        /// A controller design (the `design` key of a gain set).
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Design {
            $( #[doc = $doc] $variant, )*
        }

        impl Design {
            /// Every design, in the order they are listed.
            pub const ALL: &'static [Design] = &[$(Design::$variant,)*];

            /// The name in study files, tables and flags.
            pub fn name(self) -> &'static str {
                match self { $(Design::$variant => $key,)* }
            }

            /// The design called `name`.
            pub fn parse(name: &str) -> Option<Design> {
                Design::ALL.iter().copied().find(|d| d.name() == name)
            }

            /// The gain fields this design requires, in order.
            pub fn fields(self) -> &'static [&'static str] {
                match self { $(Design::$variant => &[$(stringify!($field)),*],)* }
            }
        }

        $(
            #[doc = concat!("The gains of the `", $key, "` design.")]
            #[derive(Clone, Copy, Debug, PartialEq)]
            pub struct $strukt {
                $( #[doc = concat!("`", stringify!($field), "` (see [`GAIN_FIELDS`]).")] pub $field: f64, )*
            }
        )*

        /// A design with its own gains.
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub enum Law {
            $( #[doc = $doc] $variant($strukt), )*
        }

        impl Law {
            /// Which design this is.
            pub fn design(&self) -> Design {
                match self { $(Law::$variant(_) => Design::$variant,)* }
            }

            /// The design `d` with every gain at its default.
            pub fn defaults(d: Design) -> Law {
                match d { $(Design::$variant => Law::$variant($strukt { $($field: default_of(stringify!($field)),)* }),)* }
            }

            /// The gain `name` of this design (`None` for a field it does not have).
            pub fn get(&self, name: &str) -> Option<f64> {
                match self {
                    $(Law::$variant(g) => match name { $(stringify!($field) => Some(g.$field),)* _ => None },)*
                }
            }

            /// Sets gain `name`; false when this design has no such field.
            pub fn set(&mut self, name: &str, value: f64) -> bool {
                match self {
                    $(Law::$variant(g) => match name {
                        $(stringify!($field) => { g.$field = value; true })*
                        _ => { let _ = value; false }
                    },)*
                }
            }
        }
    };
}

designs! {
    Hybrid "hybrid" HybridGains "The seed's law: joint PD position loop plus a latched force PID through Jᵀ." {
        position_omega_n, position_zeta, force_kp, force_ki, force_kd
    }
    Admittance "admittance" AdmittanceGains "A virtual mass–damper driven by the force error moves the x reference; the joint position loop tracks it." {
        position_omega_n, position_zeta, admittance_mass, admittance_damping
    }
    Impedance "impedance" ImpedanceGains "Task-space inverse dynamics giving the end effector a target mass–spring–damper along x." {
        position_omega_n, position_zeta, impedance_mass, impedance_stiffness, impedance_damping
    }
}

/// A named gain set: its design and gains, and the guarded approach.
#[derive(Clone, Debug, PartialEq)]
pub struct Gains {
    /// Name, used as the `gain_set` column.
    pub name: String,
    /// The design and its gains.
    pub law: Law,
    /// Seeking speed `v_s` (m/s, 0: off).
    pub seek_speed: f64,
    /// Seeking start `t_s` (s).
    pub seek_start: f64,
    /// The name of a control law of the program's own
    /// ([`crate::sim::register_law`]) that runs this gain set in place of
    /// its design's (the `law` key; the design still names its gains).
    pub own_law: Option<String>,
}

impl Default for Gains {
    /// The seed report's gains: `hybrid`, ω_n = 50 rad/s, ζ = 1,
    /// K_fp = K_fi = 0.5, K_fd = 50, no seeking.
    fn default() -> Self {
        Gains::of(Design::Hybrid, "seed")
    }
}

/// A gain field that is not valid, with the reason.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct GainError {
    /// The field.
    pub key: String,
    /// Why.
    pub reason: String,
}

impl Gains {
    /// Design `d` with its default gains, named `name`, no seeking.
    pub fn of(d: Design, name: &str) -> Gains {
        Gains {
            name: name.to_string(),
            law: Law::defaults(d),
            seek_speed: default_of("seek_speed"),
            seek_start: default_of("seek_start"),
            own_law: None,
        }
    }

    /// A `hybrid` gain set from its five gains
    /// `[position_omega_n, position_zeta, force_kp, force_ki, force_kd]`.
    pub fn hybrid(name: &str, g: [f64; 5]) -> Gains {
        let mut out = Gains::of(Design::Hybrid, name);
        for (f, v) in Design::Hybrid.fields().iter().zip(g) {
            out.set(f, v);
        }
        out
    }

    /// This gain set with `name` set to `value` (panics on a field its
    /// design does not have: for building gain sets in code).
    pub fn with(mut self, name: &str, value: f64) -> Gains {
        assert!(self.set(name, value), "the {} design has no gain `{name}`", self.design().name());
        self
    }

    /// The design.
    pub fn design(&self) -> Design {
        self.law.design()
    }

    /// Every field this gain set has: its design's, then the approach's.
    pub fn fields(&self) -> impl Iterator<Item = &'static str> {
        self.design().fields().iter().copied().chain(["seek_speed", "seek_start"])
    }

    /// The field called `name` (`None` for one its design does not have).
    pub fn get(&self, name: &str) -> Option<f64> {
        match name {
            "seek_speed" => Some(self.seek_speed),
            "seek_start" => Some(self.seek_start),
            _ => self.law.get(name),
        }
    }

    /// Sets field `name`; false for one its design does not have.
    pub fn set(&mut self, name: &str, value: f64) -> bool {
        match name {
            "seek_speed" => self.seek_speed = value,
            "seek_start" => self.seek_start = value,
            _ => return self.law.set(name, value),
        }
        true
    }

    /// Whether the guarded approach is on (`seek_speed > 0`).
    pub fn seeks(&self) -> bool {
        self.seek_speed > 0.0
    }

    /// Checks the name and every field against its rule; `duration` (s),
    /// when given, bounds `seek_start` to `[0, duration)`.
    pub fn validate(&self, duration: Option<f64>) -> Result<(), GainError> {
        let err = |key: &str, reason: String| Err(GainError { key: key.to_string(), reason });
        if self.name.trim().is_empty() {
            return err("name", "must not be empty".into());
        }
        for name in self.fields() {
            let f = gain_field(name).expect("every design field is declared in GAIN_FIELDS");
            let v = self.get(name).expect("a field of its own design");
            if !v.is_finite() {
                return err(name, "must be a finite number".into());
            }
            match f.rule {
                GainRule::Positive if v <= 0.0 => return err(name, format!("must be > 0 ({}), found {v}", f.unit)),
                GainRule::NonNegative if v < 0.0 => {
                    return err(name, format!("must be >= 0 ({}), found {v}", f.unit));
                }
                _ => {}
            }
        }
        if let Some(t) = duration
            && self.seeks()
            && self.seek_start >= t
        {
            return err(
                "seek_start",
                format!(
                    "{} s is not within [0, duration) = [0, {t}) s: the approach would never start",
                    self.seek_start
                ),
            );
        }
        Ok(())
    }
}

impl Gains {
    /// One line naming the design and every gain with its unit, and the
    /// approach when it seeks: `hybrid: position_omega_n = 50 rad/s, …`.
    pub fn describe(&self) -> String {
        let fields: Vec<String> = self
            .design()
            .fields()
            .iter()
            .map(|f| {
                let unit = gain_field(f).map_or("", |g| g.unit);
                let v = self.get(f).expect("own field");
                if unit == "1" { format!("{f} = {v}") } else { format!("{f} = {v} {unit}") }
            })
            .collect();
        let seek = if self.seeks() {
            format!("; seeks the wall at {} m/s from t = {} s", self.seek_speed, self.seek_start)
        } else {
            String::new()
        };
        format!("{}: {}{seek}", self.design().name(), fields.join(", "))
    }
}

impl Serialize for Gains {
    /// `name`, `design` (left out for `hybrid`, the default), `law` (only
    /// for a law of the program's own), the design's
    /// gains in order, then `seek_speed` and `seek_start` only when they
    /// differ from their defaults: a study of `hybrid` gain sets without
    /// seeking resolves to the same text, and so the same hash, as before
    /// designs existed.
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("name", &self.name)?;
        if self.design() != Design::Hybrid {
            m.serialize_entry("design", self.design().name())?;
        }
        if let Some(law) = &self.own_law {
            m.serialize_entry("law", law)?;
        }
        for f in self.design().fields() {
            m.serialize_entry(f, &self.law.get(f).expect("own field"))?;
        }
        for f in ["seek_speed", "seek_start"] {
            let v = self.get(f).expect("every gain set has it");
            if v.to_bits() != default_of(f).to_bits() {
                m.serialize_entry(f, &v)?;
            }
        }
        m.end()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_design_field_is_declared_once_with_its_metadata() {
        let mut seen = std::collections::HashSet::new();
        for f in GAIN_FIELDS {
            assert!(seen.insert(f.name), "{} declared twice", f.name);
        }
        for d in Design::ALL {
            for f in d.fields() {
                let spec = gain_field(f).unwrap_or_else(|| panic!("{f} of {} has no GAIN_FIELDS entry", d.name()));
                assert!(!spec.optional, "{f}");
            }
            let g = Gains::of(*d, "x");
            g.validate(Some(10.0)).unwrap();
            assert_eq!(Design::parse(d.name()), Some(*d));
        }
        // Every non-optional field belongs to some design.
        for f in GAIN_FIELDS.iter().filter(|f| !f.optional) {
            assert!(Design::ALL.iter().any(|d| d.fields().contains(&f.name)), "{}", f.name);
        }
    }

    #[test]
    fn seed_gains_and_set_by_name() {
        let g = Gains::default();
        assert_eq!(g.design(), Design::Hybrid);
        assert_eq!(g.fields().map(|f| g.get(f).unwrap()).collect::<Vec<_>>(), [50.0, 1.0, 0.5, 0.5, 50.0, 0.0, 1.0]);
        let mut a = Gains::of(Design::Admittance, "a");
        assert!(!a.set("force_ki", 1.0), "not an admittance field");
        assert!(a.set("admittance_mass", 7.0) && a.get("admittance_mass") == Some(7.0));
        assert_eq!(a.get("force_ki"), None);
    }

    #[test]
    fn refusals_name_the_field() {
        let bad = Gains::default().with("force_ki", f64::INFINITY);
        assert_eq!(bad.validate(None).unwrap_err().key, "force_ki");
        let bad = Gains::of(Design::Impedance, "i").with("impedance_stiffness", 0.0);
        assert_eq!(bad.validate(None).unwrap_err().key, "impedance_stiffness");
        let bad = Gains::of(Design::Admittance, "a").with("admittance_damping", -1.0);
        assert_eq!(bad.validate(None).unwrap_err().key, "admittance_damping");
        let bad = Gains::default().with("seek_speed", -0.001);
        assert_eq!(bad.validate(None).unwrap_err().key, "seek_speed");
        let late = Gains::default().with("seek_start", 10.0);
        assert!(late.validate(Some(10.0)).is_ok(), "not seeking: seek_start says nothing");
        let late = late.with("seek_speed", 0.01);
        assert!(late.validate(None).is_ok());
        assert_eq!(late.validate(Some(10.0)).unwrap_err().key, "seek_start");
    }

    #[test]
    fn hybrid_without_seeking_serializes_as_before_designs() {
        let t = toml::to_string(&Gains::default()).unwrap();
        assert_eq!(
            t,
            "name = \"seed\"\nposition_omega_n = 50.0\nposition_zeta = 1.0\nforce_kp = 0.5\nforce_ki = 0.5\nforce_kd = 50.0\n"
        );
        let t = toml::to_string(&Gains::of(Design::Impedance, "i").with("seek_speed", 0.005)).unwrap();
        assert!(t.contains("design = \"impedance\"") && t.contains("seek_speed = 0.005") && !t.contains("seek_start"));
    }
}
