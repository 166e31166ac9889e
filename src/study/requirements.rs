//! The `[[requirement]]` tables (REQUIREMENTS.md section 1): each a unique
//! name, a formula of the requirement language and an optional scale, every
//! refusal naming the requirement and the reason before any run.

use toml::Value;

use super::config::{Dist, StudyError};
use super::raw::{Ctx, RawRequirement, join};
use crate::model::{Scenario, short};
use crate::requirement::{Requirement, RequirementSet};

/// Longest requirement name (it names a table column).
pub const MAX_REQUIREMENT_NAME: usize = 64;

/// Whether `name` is a valid requirement name: `[A-Za-z0-9_.-]{1,64}`.
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= MAX_REQUIREMENT_NAME
        && name.chars().all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c))
}

/// Reads the `[[requirement]]` array. A window of an outermost temporal
/// operator must start before the shortest duration a run of the study can
/// have (else its robustness could only be `±∞`).
pub(super) fn parse_requirements(
    cx: &Ctx,
    v: Option<Value>,
    scenario: &Scenario,
    vary: &[(String, Dist)],
) -> Result<RequirementSet, StudyError> {
    let tables = match v {
        None => return Ok(RequirementSet::default()),
        Some(Value::Array(t)) => t,
        Some(other) => {
            return cx.err("requirement", format!("expected [[requirement]] tables, found {}", other.type_str()));
        }
    };
    let shortest = vary.iter().find(|(n, _)| n == "duration").map_or(scenario.duration, |(_, d)| d.support().0);
    let mut list: Vec<Requirement> = Vec::new();
    for (i, t) in tables.into_iter().enumerate() {
        let path = format!("requirement[{i}]");
        let raw: RawRequirement = cx.read(&path, t, RawRequirement::KEYS, "key")?;
        let name = match &raw.name {
            None => return cx.err(join(&path, "name"), "missing: every requirement needs a name"),
            Some(v) => cx.string(&join(&path, "name"), v)?.to_string(),
        };
        if !valid_name(&name) {
            return cx.err(
                join(&path, "name"),
                format!(
                    "`{name}` must be 1 to {MAX_REQUIREMENT_NAME} letters, digits, '_', '.' or '-' (it names a column)"
                ),
            );
        }
        let at = format!("requirement.{name}");
        if list.iter().any(|r| r.name == name) {
            return cx.err(at, format!("`{name}` names two requirements"));
        }
        let text = match &raw.formula {
            None => return cx.err(at, "formula: missing"),
            Some(v) => cx.string(&format!("{at}.formula"), v)?.to_string(),
        };
        let scale = match &raw.scale {
            None => None,
            Some(v) => {
                let s = cx.number(&format!("{at}.scale"), v)?;
                if s <= 0.0 {
                    return cx.err(format!("{at}.scale"), "must be > 0 (the robustness is divided by it)");
                }
                Some(s)
            }
        };
        let req = match Requirement::new(&name, &text, scale) {
            Ok(r) => r,
            Err(e) => return cx.err(at, format!("formula: {e}")),
        };
        for w in req.formula.outermost_windows().into_iter().flatten() {
            if w.a >= shortest {
                return cx.err(
                    at,
                    format!(
                        "formula: the window [{}, {}] starts at or after the run's duration ({} s): its robustness \
                         could only be ±∞",
                        short(w.a),
                        short(w.b),
                        short(shortest)
                    ),
                );
            }
        }
        list.push(req);
    }
    Ok(RequirementSet::new(list))
}
