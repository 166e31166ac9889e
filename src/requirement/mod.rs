//! Requirements over time: the signal temporal logic of REQUIREMENTS.md.
//!
//! A requirement is a formula over the run's signals ([`Signal`]) on the
//! integrator grid, with quantitative (robustness) semantics: `ρ ≥ 0` holds,
//! and `ρ` says by how much, in the units of its atoms.
//!
//! - [`parse`]: formula text → a typed tree, signal names checked, refusals
//!   with the column of the first bad token;
//! - [`eval`]: the operators over a run's atom values (a branch-free sliding
//!   window min/max, van Herk / Gil-Werman), the robustness at `i = 0` and
//!   the sample that decides it;
//! - [`monitor`]: the operators evaluated as the atoms' values arrive, in
//!   SIMD lanes, with memory bounded by the windows;
//! - [`lanes`]: the atoms computed per SIMD lane inside the batch kernel and
//!   fed to a monitor every few grid points.
//!
//! No I/O; this module sits beside `metrics`, below `sim`.

pub mod eval;
pub mod lanes;
pub mod monitor;
pub mod parse;

pub use eval::{Program, Robustness};
pub use lanes::Recorder;
pub use parse::{Cmp, Expr, Formula, Interval, ParseError, parse};

/// The prefix of a requirement's robustness column in the tables (`req_<name>`).
pub const COLUMN_PREFIX: &str = "req_";

/// Declares the signals once: variant, name in formulas, unit, meaning.
macro_rules! signals {
    ($( $variant:ident $name:literal $unit:literal $doc:literal; )+) => {
        /// A signal a requirement may read, sampled on the integrator grid.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Signal {
            $( #[doc = $doc] $variant, )+
        }

        impl Signal {
            /// Every signal, in the order of REQUIREMENTS.md's table.
            pub const ALL: &'static [Signal] = &[$(Signal::$variant),+];

            /// Its name in a formula.
            pub const fn name(self) -> &'static str {
                match self { $(Signal::$variant => $name),+ }
            }

            /// Its unit.
            pub const fn unit(self) -> &'static str {
                match self { $(Signal::$variant => $unit),+ }
            }

            /// What it is.
            pub const fn doc(self) -> &'static str {
                match self { $(Signal::$variant => $doc),+ }
            }
        }
    };
}

signals! {
    T "t" "s" "time t_i = i h";
    F "f" "N" "true normal contact force max(0, k δ)";
    E "e" "N" "force error f − F_d";
    Fd "F_d" "N" "the desired force (a constant of the run)";
    Pen "pen" "mm" "penetration δ (negative: distance to the wall)";
    V "v" "mm/s" "end-effector velocity along the wall normal, (J(q; a3) q̇)_x";
    Fhat "fhat" "N" "the controller's reading of the normal force, −f̄_x (biased, delayed, filtered, noisy)";
    Engaged "engaged" "1" "1 from the sample the force loop latched, else 0";
    Q1Err "q1_err" "°" "θ1 − θ1_ref (the metrics' reference)";
    Q3Err "q3_err" "°" "θ3 − θ3_ref (the metrics' reference)";
    D2Err "d2_err" "mm" "d2 − d2_ref (the metrics' reference)";
    U1 "u1" "N·m" "commanded torque of joint 1 after the limits";
    U2 "u2" "N" "commanded force of the prismatic joint after the limit";
    U3 "u3" "N·m" "commanded torque of joint 3 after the limits";
}

/// Number of signals.
pub const N_SIGNALS: usize = Signal::ALL.len();

impl Signal {
    /// The signal called `name` in a formula.
    pub fn from_name(name: &str) -> Option<Signal> {
        Signal::ALL.iter().copied().find(|s| s.name() == name)
    }

    /// Its index in [`Signal::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// `t, f, e, …`: the known names, for messages.
    pub fn known() -> String {
        Signal::ALL.iter().map(|s| s.name()).collect::<Vec<_>>().join(", ")
    }
}

impl std::fmt::Display for Signal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One `[[requirement]]` of a study: its name, the formula as written, the
/// parsed formula and the scale its robustness is normalised by.
#[derive(Clone, Debug)]
pub struct Requirement {
    /// Unique name (`[A-Za-z0-9_.-]{1,64}`); its column is `req_<name>`.
    pub name: String,
    /// The formula as written.
    pub text: String,
    /// The parsed formula.
    pub formula: Formula,
    /// The scale of the normalised robustness `ρ / scale` (> 0).
    pub scale: f64,
}

impl PartialEq for Requirement {
    fn eq(&self, o: &Self) -> bool {
        self.name == o.name && self.text == o.text && self.scale.to_bits() == o.scale.to_bits()
    }
}

impl Requirement {
    /// A requirement from its name, formula text and optional scale (the
    /// default: the largest absolute numeric constant among the atoms, 1 if
    /// none or if that is 0).
    pub fn new(name: &str, text: &str, scale: Option<f64>) -> Result<Requirement, ParseError> {
        let formula = parse(text)?;
        let scale = scale.unwrap_or_else(|| formula.default_scale());
        Ok(Requirement { name: name.to_string(), text: text.to_string(), formula, scale })
    }

    /// Its column in `runs.parquet`.
    pub fn column(&self) -> String {
        format!("{COLUMN_PREFIX}{}", self.name)
    }

    /// The unit its robustness is in: that of its atoms' first signal
    /// (`1` for an atom of numbers only).
    pub fn unit(&self) -> &'static str {
        self.formula.first_signal().map_or("1", Signal::unit)
    }

    /// Where `r` (this requirement's robustness in a run of `t_end` s) was
    /// decided, for a person: `at t = 1.873 s of the window [1.5, 2] s`, or
    /// `at t = 0 s` when an atom at time 0 decides.
    pub fn decided(&self, r: &Robustness, t_end: f64) -> String {
        let s = |x: f64| {
            let t = format!("{x:.4}");
            t.trim_end_matches('0').trim_end_matches('.').to_string()
        };
        match self.formula.deciding_window(r.at, t_end) {
            Some((a, b)) => format!("at t = {} s of the window [{}, {}] s", s(r.at), s(a), s(b)),
            None => format!("at t = {} s", s(r.at)),
        }
    }
}

/// A study's requirements, compiled once into one [`Program`] that the batch
/// kernel records and evaluates.
#[derive(Clone, Debug, Default)]
pub struct RequirementSet {
    list: Vec<Requirement>,
    program: Program,
}

impl PartialEq for RequirementSet {
    fn eq(&self, o: &Self) -> bool {
        self.list == o.list
    }
}

impl RequirementSet {
    /// The set of `list` (in file order).
    pub fn new(list: Vec<Requirement>) -> RequirementSet {
        let program = Program::compile(list.iter().map(|r| &r.formula));
        RequirementSet { list, program }
    }

    /// The requirements, in file order.
    pub fn list(&self) -> &[Requirement] {
        &self.list
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// How many there are.
    pub fn len(&self) -> usize {
        self.list.len()
    }

    /// The compiled program of all of them.
    pub fn program(&self) -> &Program {
        &self.program
    }
}

/// `ρ` for output: full precision, `inf` / `-inf`, and `0` for `−0`.
pub fn format_rho(rho: f64) -> String {
    if rho == f64::INFINITY {
        "inf".into()
    } else if rho == f64::NEG_INFINITY {
        "-inf".into()
    } else {
        format!("{}", rho + 0.0)
    }
}
