//! The `[tune]` table of a study file: which gain set to start from, which
//! of its fields to tune over which ranges, the budget, the fixed training
//! sample, the fresh validation sample and the objective (see
//! `forcesweep tune` and `search::tune`).

use serde::Serialize;
use toml::{Table, Value};

use super::config::MIN_BUDGET_PER_DIM;
use super::config::{MAX_SEARCH_BUDGET, Study, short};
use crate::control::{GainRule, Gains, gain_field};

/// The range a tuned gain field is searched over.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GainRange {
    /// `[a, b]`, searched linearly.
    Linear([f64; 2]),
    /// `{ log_uniform = [a, b] }`, `0 < a < b`, searched logarithmically.
    LogUniform([f64; 2]),
}

/// What a candidate gain set's training runs are scored by (lower is better).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TuneObjective {
    /// The mean of the worst `cvar_level` fraction of the training points'
    /// violation margins (conditional value at risk).
    Cvar,
    /// The largest margin (pass on every training point).
    Worst,
}

/// The validated `[tune]` table.
#[derive(Clone, Debug, PartialEq)]
pub struct TuneSettings {
    /// Index of the gain set tuning starts from.
    pub start: usize,
    /// The fields to tune and their ranges, in the start's field order.
    pub gains: Vec<(String, GainRange)>,
    /// Candidate gain sets (default 400).
    pub budget: u64,
    /// Training points per candidate: the study's first `train` points (default 256).
    pub train: u64,
    /// Fresh validation points (default 4096).
    pub validate: u64,
    /// The objective (default `cvar`).
    pub objective: TuneObjective,
    /// The CVaR fraction (default 0.1).
    pub cvar_level: f64,
}

/// Most validation points (each is one run per gain set of the study).
pub const MAX_VALIDATE: u64 = 10_000_000;

impl TuneSettings {
    /// The table as a study file writes it (for the resolved study).
    pub fn to_table(&self, gains: &[Gains]) -> Table {
        let mut t = Table::new();
        t.insert("start".into(), Value::String(gains[self.start].name.clone()));
        let mut g = Table::new();
        for (name, r) in &self.gains {
            let v = match r {
                GainRange::Linear([a, b]) => Value::Array(vec![Value::Float(*a), Value::Float(*b)]),
                GainRange::LogUniform([a, b]) => {
                    let mut lt = Table::new();
                    lt.insert("log_uniform".into(), Value::Array(vec![Value::Float(*a), Value::Float(*b)]));
                    Value::Table(lt)
                }
            };
            g.insert(name.clone(), v);
        }
        t.insert("gains".into(), Value::Table(g));
        t.insert("budget".into(), Value::Integer(self.budget as i64));
        t.insert("train".into(), Value::Integer(self.train as i64));
        t.insert("validate".into(), Value::Integer(self.validate as i64));
        let obj = match self.objective {
            TuneObjective::Cvar => "cvar",
            TuneObjective::Worst => "worst",
        };
        t.insert("objective".into(), Value::String(obj.into()));
        t.insert("cvar_level".into(), Value::Float(self.cvar_level));
        t
    }
}

/// Why a `[tune]` table is refused: the key and the reason.
pub type TuneError = (String, String);

fn number(key: &str, v: &Value) -> Result<f64, TuneError> {
    let x = match v {
        Value::Float(f) => *f,
        Value::Integer(i) => *i as f64,
        other => return Err((key.into(), format!("expected a number, found {}", other.type_str()))),
    };
    if !x.is_finite() {
        return Err((key.into(), "must be a finite number".into()));
    }
    Ok(x)
}

fn count(key: &str, v: &Value) -> Result<u64, TuneError> {
    match v {
        Value::Integer(i) if *i >= 1 => Ok(*i as u64),
        Value::Integer(i) => Err((key.into(), format!("{i} is not a count: must be >= 1"))),
        other => Err((key.into(), format!("expected a whole number, found {}", other.type_str()))),
    }
}

fn pair(key: &str, v: &Value) -> Result<[f64; 2], TuneError> {
    let Some(arr) = v.as_array() else {
        return Err((key.into(), format!("expected [low, high], found {}", v.type_str())));
    };
    let vals: Vec<f64> =
        arr.iter().enumerate().map(|(i, x)| number(&format!("{key}[{i}]"), x)).collect::<Result<_, _>>()?;
    let Ok([a, b]) = <[f64; 2]>::try_from(vals) else {
        return Err((key.into(), "expected [low, high]".into()));
    };
    if a >= b {
        return Err((key.into(), format!("empty or inverted range [{}, {}]: low must be < high", short(a), short(b))));
    }
    if !(b - a).is_finite() {
        return Err((key.into(), format!("the range [{}, {}] is wider than a number can hold", short(a), short(b))));
    }
    Ok([a, b])
}

/// Validates the `[tune]` table `v` of `study` (already validated without
/// it). Every refusal names the key (`tune.…`) and the reason.
pub fn parse_tune(v: &Value, study: &Study) -> Result<TuneSettings, TuneError> {
    let Some(t) = v.as_table() else {
        return Err(("tune".into(), format!("expected a table, found {}", v.type_str())));
    };
    let known = ["start", "gains", "budget", "train", "validate", "objective", "cvar_level"];
    for key in t.keys() {
        if !known.contains(&key.as_str()) {
            let hint =
                super::config::suggest(key, known).map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default();
            return Err((format!("tune.{key}"), format!("unknown key{hint}; the keys are {}", known.join(", "))));
        }
    }
    if study.tolerance.bounds.is_empty() {
        return Err((
            "tune".into(),
            "tuning needs [tolerance] bounds to pass: the study has none (nothing to tune for)".into(),
        ));
    }
    let start_name = match t.get("start") {
        Some(Value::String(s)) => s.clone(),
        Some(other) => {
            return Err(("tune.start".into(), format!("expected a gain-set name, found {}", other.type_str())));
        }
        None => return Err(("tune.start".into(), "missing: the gain set to start from".into())),
    };
    let names: Vec<&str> = study.gains.iter().map(|g| g.name.as_str()).collect();
    let Some(start) = study.gains.iter().position(|g| g.name == start_name) else {
        return Err((
            "tune.start".into(),
            format!("`{start_name}` is not a gain set of the study (they are {})", names.join(", ")),
        ));
    };
    let g = &study.gains[start];
    let Some(Value::Table(gt)) = t.get("gains") else {
        return Err(("tune.gains".into(), "missing: a table of the fields to tune, each with its range".into()));
    };
    if gt.is_empty() {
        return Err(("tune.gains".into(), "names no field to tune".into()));
    }
    let own: Vec<&str> = g.fields().collect();
    let mut gains = Vec::new();
    for (field, rv) in gt {
        let key = format!("tune.gains.{field}");
        if !own.contains(&field.as_str()) {
            let reason = match gain_field(field) {
                Some(_) => format!(
                    "is not a gain of the {} design of `{start_name}` (its gains: {})",
                    g.design().name(),
                    own.join(", ")
                ),
                None => format!("is not a tunable gain (the {} design's are {})", g.design().name(), own.join(", ")),
            };
            return Err((key, reason));
        }
        let range = match rv {
            Value::Array(_) => GainRange::Linear(pair(&key, rv)?),
            Value::Table(lt) => {
                if lt.len() != 1 || !lt.contains_key("log_uniform") {
                    return Err((key, "expected [low, high] or { log_uniform = [low, high] }".into()));
                }
                let [a, b] = pair(&format!("{key}.log_uniform"), &lt["log_uniform"])?;
                if a <= 0.0 {
                    return Err((format!("{key}.log_uniform"), "log_uniform needs 0 < low".into()));
                }
                GainRange::LogUniform([a, b])
            }
            other => {
                return Err((
                    key,
                    format!("expected [low, high] or {{ log_uniform = [low, high] }}, found {}", other.type_str()),
                ));
            }
        };
        let [a, b] = match range {
            GainRange::Linear(r) | GainRange::LogUniform(r) => r,
        };
        let spec = gain_field(field).expect("own fields are declared");
        match spec.rule {
            GainRule::Positive if a <= 0.0 => {
                return Err((key, format!("{field} must be > 0, so the range must start above 0")));
            }
            GainRule::NonNegative if a < 0.0 => {
                return Err((key, format!("{field} must be >= 0, so the range must start at 0 or above")));
            }
            _ => {}
        }
        if field == "seek_start" && b >= study.scenario.duration {
            return Err((key, format!("seek_start must be below the duration ({} s)", study.scenario.duration)));
        }
        gains.push((field.clone(), range));
    }
    // In the start's field order, so the search space does not depend on how the file lists them.
    gains.sort_by_key(|(f, _)| own.iter().position(|o| o == f));
    let get_count = |k: &str, default: u64| t.get(k).map_or(Ok(default), |v| count(&format!("tune.{k}"), v));
    let budget = get_count("budget", 400)?;
    let train = get_count("train", 256)?;
    let validate = get_count("validate", 4096)?;
    let least = MIN_BUDGET_PER_DIM * gains.len() as u64;
    if budget < least {
        return Err((
            "tune.budget".into(),
            format!(
                "{budget} candidates is under {MIN_BUDGET_PER_DIM} × the {} tuned fields; give at least {least}",
                gains.len()
            ),
        ));
    }
    if budget > MAX_SEARCH_BUDGET {
        return Err(("tune.budget".into(), format!("{budget} candidates is more than {MAX_SEARCH_BUDGET}")));
    }
    if train > study.points {
        return Err((
            "tune.train".into(),
            format!("{train} training points, but the study has {} (they are its first `train` points)", study.points),
        ));
    }
    if validate > MAX_VALIDATE {
        return Err(("tune.validate".into(), format!("{validate} points is more than {MAX_VALIDATE}")));
    }
    let objective = match t.get("objective") {
        None => TuneObjective::Cvar,
        Some(Value::String(s)) if s == "cvar" => TuneObjective::Cvar,
        Some(Value::String(s)) if s == "worst" => TuneObjective::Worst,
        Some(other) => return Err(("tune.objective".into(), format!("{other} is not one of cvar, worst"))),
    };
    let cvar_level = match t.get("cvar_level") {
        None => 0.1,
        Some(v) => {
            let c = number("tune.cvar_level", v)?;
            if !(c > 0.0 && c <= 1.0) {
                return Err(("tune.cvar_level".into(), "must be within (0, 1]".into()));
            }
            c
        }
    };
    Ok(TuneSettings { start, gains, budget, train, validate, objective, cvar_level })
}
