//! Control laws of a program's own: the registry (`register_law`), the
//! one check of a law's name (`known_law`), and the kernel compiled for each
//! registered law behind a pointer.

use super::*;

/// The kernel compiled for a law of the program's own, behind a pointer so
/// that a registry can hold laws of different types.
pub(super) trait Kernel: Send + Sync {
    /// One batch on `path`, as [`simulate_batch_on_with`].
    fn batch(&self, path: SimdPath, inputs: &[RunInput], reference: &Reference, p: &Program) -> Vec<RunOutcome>;
    /// One run on the scalar path, optionally with its trace and signals.
    fn scalar(
        &self,
        inputs: &mut [RunInput],
        reference: &Reference,
        trace: Option<&mut Vec<TraceRow>>,
        p: &Program,
        grid: Option<&mut Vec<[f64; N_SIGNALS]>>,
    ) -> Vec<(RunOutcome, Vec<Robustness>)>;
    /// One run on [`Counted`] lanes, as [`count_operations`].
    fn counted(&self, inputs: &mut [RunInput], reference: &Reference, p: &Program) -> (RunOutcome, Counts);
}

impl<L: ControlLaw> Kernel for L {
    fn batch(&self, path: SimdPath, inputs: &[RunInput], reference: &Reference, p: &Program) -> Vec<RunOutcome> {
        batch_of(self, path, inputs, reference, p)
    }

    fn scalar(
        &self,
        inputs: &mut [RunInput],
        reference: &Reference,
        trace: Option<&mut Vec<TraceRow>>,
        p: &Program,
        grid: Option<&mut Vec<[f64; N_SIGNALS]>>,
    ) -> Vec<(RunOutcome, Vec<Robustness>)> {
        run_lanes::<f64, L>(self, inputs, reference, trace, p, grid)
    }

    fn counted(&self, inputs: &mut [RunInput], reference: &Reference, p: &Program) -> (RunOutcome, Counts) {
        let (mut out, counts) =
            crate::model::counted::count(|| run_lanes::<Counted, L>(self, inputs, reference, None, p, None));
        (out.pop().expect("one lane").0, counts)
    }
}

/// The laws registered by [`register_law`], by name.
static LAWS: RwLock<Vec<(String, Arc<dyn Kernel>)>> = RwLock::new(Vec::new());

/// A control law could not be registered.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LawError {
    /// The name is empty, too long, or has a character a study file's
    /// `law` key cannot carry.
    #[error("`{0}` cannot name a law: use 1 to 64 letters, digits, '-', '_' or '.'")]
    Name(String),
    /// The name is a built-in design's.
    #[error("`{0}` is a built-in design; give your law a name of its own")]
    BuiltIn(String),
    /// Another law has the name.
    #[error("a law named `{0}` is already registered")]
    Taken(String),
}

/// Registers `law` under `name`: every gain set whose `law` key is `name`
/// then runs under it, on every path, in every command of this process
/// (`forcesweep::cli::main_with` after registering gives a `forcesweep` with
/// the law built in; see `examples/own_law.rs`). Name a law anew when what
/// it computes changes: the name, not the code, is part of the study's
/// identity.
pub fn register_law<L: ControlLaw>(name: &str, law: L) -> Result<(), LawError> {
    let valid =
        !name.is_empty() && name.len() <= 64 && name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
    if !valid {
        return Err(LawError::Name(name.to_string()));
    }
    if crate::control::Design::parse(name).is_some() {
        return Err(LawError::BuiltIn(name.to_string()));
    }
    let mut laws = LAWS.write().unwrap_or_else(|p| p.into_inner());
    if laws.iter().any(|(n, _)| n == name) {
        return Err(LawError::Taken(name.to_string()));
    }
    laws.push((name.to_string(), Arc::new(law)));
    Ok(())
}

/// The names of the registered laws, in the order they were registered.
pub fn registered_laws() -> Vec<String> {
    LAWS.read().unwrap_or_else(|p| p.into_inner()).iter().map(|(n, _)| n.clone()).collect()
}

/// A control law name no registered law has (see [`known_law`]).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("`{name}` is not a control law this program knows ({})", self.have())]
pub struct UnknownLaw {
    /// The name asked for.
    pub name: String,
    /// The registered laws' names.
    pub known: Vec<String>,
}

impl UnknownLaw {
    /// `this program has none of its own`, or `this program's are a, b`.
    pub fn have(&self) -> String {
        if self.known.is_empty() {
            "this program has none of its own".to_string()
        } else {
            format!("this program's are {}", self.known.join(", "))
        }
    }
}

/// Checks that `name` is a registered law: the one check a study's
/// `law = "name"` and `simulate --law` make.
pub fn known_law(name: &str) -> Result<(), UnknownLaw> {
    let known = registered_laws();
    if known.iter().any(|k| k == name) { Ok(()) } else { Err(UnknownLaw { name: name.to_string(), known }) }
}

/// The kernel of `gains`' own law, or `None` for its built-in design.
///
/// # Panics
/// When the law is not registered (a study naming one is refused when it
/// is loaded).
pub(super) fn own_kernel(gains: &Gains) -> Option<Arc<dyn Kernel>> {
    let name = gains.own_law.as_deref()?;
    let laws = LAWS.read().unwrap_or_else(|p| p.into_inner());
    let k = laws.iter().find(|(n, _)| n == name).map(|(_, k)| k.clone());
    Some(k.unwrap_or_else(|| panic!("gain set `{}` names law `{name}`, which is not registered", gains.name)))
}
