//! The `[tune]` table of a study file: which gain set to start from, which
//! of its fields to tune over which ranges, the budget, the fixed training
//! sample, the fresh validation sample and the objective (see
//! `forcesweep tune` and `search::tune`).

use serde::Serialize;
use toml::{Table, Value};

use super::config::{MIN_BUDGET_PER_DIM, Study, StudyError};
use super::dist::range;
use super::raw::{Ctx, RawTune, did_you_mean};
use super::settings::MAX_SEARCH_BUDGET;
use crate::control::{GainRule, Gains, gain_field};
use crate::model::short;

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

/// `v` at `key` as a count (at least 1).
fn count(cx: &Ctx, key: &str, v: &Value) -> Result<u64, StudyError> {
    match v {
        Value::Integer(i) if *i >= 1 => Ok(*i as u64),
        Value::Integer(i) => cx.err(key, format!("{i} is not a count: must be >= 1")),
        other => cx.err(key, format!("expected a whole number, found {}", other.type_str())),
    }
}

/// Validates the `[tune]` table `v` of `study` (already validated without
/// it). Every refusal names the key (`tune.…`) and the reason.
pub(super) fn parse_tune(cx: &Ctx, v: Value, study: &Study) -> Result<TuneSettings, StudyError> {
    let known = RawTune::KEYS;
    if let Some(key) = cx.table("tune", &v)?.keys().find(|k| !known.contains(&k.as_str())) {
        return cx.err(
            format!("tune.{key}"),
            format!("unknown key{}; the keys are {}", did_you_mean(key, known.iter().copied()), known.join(", ")),
        );
    }
    let t: RawTune = cx.decode("tune", v)?;
    if !study.tolerance.has_criteria() {
        return cx.err(
            "tune",
            "tuning needs [tolerance] bounds or [[requirement]]s to pass: the study has none (nothing to tune for)",
        );
    }
    let start_name = match &t.start {
        Some(Value::String(s)) => s.clone(),
        Some(other) => {
            return cx.err("tune.start", format!("expected a gain-set name, found {}", other.type_str()));
        }
        None => return cx.err("tune.start", "missing: the gain set to start from"),
    };
    let names: Vec<&str> = study.gains.iter().map(|g| g.name.as_str()).collect();
    let Some(start) = study.gains.iter().position(|g| g.name == start_name) else {
        return cx.err(
            "tune.start",
            format!("`{start_name}` is not a gain set of the study (they are {})", names.join(", ")),
        );
    };
    let g = &study.gains[start];
    let Some(Value::Table(gt)) = &t.gains else {
        return cx.err("tune.gains", "missing: a table of the fields to tune, each with its range");
    };
    if gt.is_empty() {
        return cx.err("tune.gains", "names no field to tune");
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
            return cx.err(key, reason);
        }
        let range = match rv {
            Value::Array(_) => GainRange::Linear(range(cx, &key, rv)?),
            Value::Table(lt) => {
                if lt.len() != 1 || !lt.contains_key("log_uniform") {
                    return cx.err(key, "expected [low, high] or { log_uniform = [low, high] }");
                }
                let [a, b] = range(cx, &format!("{key}.log_uniform"), &lt["log_uniform"])?;
                if a <= 0.0 {
                    return cx.err(format!("{key}.log_uniform"), "log_uniform needs 0 < low");
                }
                GainRange::LogUniform([a, b])
            }
            other => {
                return cx.err(
                    key,
                    format!("expected [low, high] or {{ log_uniform = [low, high] }}, found {}", other.type_str()),
                );
            }
        };
        let [a, b] = match range {
            GainRange::Linear(r) | GainRange::LogUniform(r) => r,
        };
        let spec = gain_field(field).expect("own fields are declared");
        match spec.rule {
            GainRule::Positive if a <= 0.0 => {
                return cx.err(key, format!("{field} must be > 0, so the range must start above 0"));
            }
            GainRule::NonNegative if a < 0.0 => {
                return cx.err(key, format!("{field} must be >= 0, so the range must start at 0 or above"));
            }
            _ => {}
        }
        // Below the shortest duration the study runs (a varied duration's low end).
        let shortest =
            study.vary.iter().find(|(n, _)| n == "duration").map_or(study.scenario.duration, |(_, d)| d.support().0);
        if field == "seek_start" && b >= shortest {
            return cx.err(key, format!("seek_start must be below the shortest duration ({} s)", short(shortest)));
        }
        gains.push((field.clone(), range));
    }
    // In the start's field order, so the search space does not depend on how the file lists them.
    gains.sort_by_key(|(f, _)| own.iter().position(|o| o == f));
    let get_count = |k: &str, v: &Option<Value>, default: u64| {
        v.as_ref().map_or(Ok(default), |v| count(cx, &format!("tune.{k}"), v))
    };
    let budget = get_count("budget", &t.budget, 400)?;
    let train = get_count("train", &t.train, 256)?;
    let validate = get_count("validate", &t.validate, 4096)?;
    let least = MIN_BUDGET_PER_DIM * gains.len() as u64;
    if budget < least {
        return cx.err(
            "tune.budget",
            format!(
                "{budget} candidates is under {MIN_BUDGET_PER_DIM} × the {} tuned fields; give at least {least}",
                gains.len()
            ),
        );
    }
    if budget > MAX_SEARCH_BUDGET {
        return cx.err("tune.budget", format!("{budget} candidates is more than {MAX_SEARCH_BUDGET}"));
    }
    if train > study.points {
        return cx.err(
            "tune.train",
            format!("{train} training points, but the study has {} (they are its first `train` points)", study.points),
        );
    }
    if validate > MAX_VALIDATE {
        return cx.err("tune.validate", format!("{validate} points is more than {MAX_VALIDATE}"));
    }
    let objective = match &t.objective {
        None => TuneObjective::Cvar,
        Some(Value::String(s)) if s == "cvar" => TuneObjective::Cvar,
        Some(Value::String(s)) if s == "worst" => TuneObjective::Worst,
        Some(other) => return cx.err("tune.objective", format!("{other} is not one of cvar, worst")),
    };
    let cvar_level = match &t.cvar_level {
        None => 0.1,
        Some(v) => {
            let c = cx.number("tune.cvar_level", v)?;
            if !(c > 0.0 && c <= 1.0) {
                return cx.err("tune.cvar_level", "must be within (0, 1]");
            }
            c
        }
    };
    Ok(TuneSettings { start, gains, budget, train, validate, objective, cvar_level })
}
