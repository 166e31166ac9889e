//! The `[[gains]]` tables: each a named gain set of one design, with every
//! gain of that design (the gain fields are declared in `control::gains`).

use toml::Value;

use super::config::{MAX_NAME_LEN, StudyError, file_stem};
use super::dist::Dist;
use super::raw::{Ctx, RawGainSet, did_you_mean, join};
use crate::control::{Design, GAIN_FIELDS, Gains, gain_field};
use crate::model::Scenario;

/// Reads `[[gains]]` (the seed report's gains when there is none). Each
/// `seek_start` must be below the shortest duration the study runs, and no
/// two sets may share a name or the file names of their report figures.
pub(super) fn parse_gains(
    cx: &Ctx,
    v: Option<Value>,
    scenario: &Scenario,
    vary: &[(String, Dist)],
) -> Result<Vec<Gains>, StudyError> {
    let sets = match v {
        None => return Ok(vec![Gains::default()]),
        Some(Value::Array(sets)) => sets,
        Some(other) => return cx.err("gains", format!("expected [[gains]] tables, found {}", other.type_str())),
    };
    if sets.is_empty() {
        return cx.err("gains", "needs at least one [[gains]] set");
    }
    let shortest = vary.iter().find(|(n, _)| n == "duration").map_or(scenario.duration, |(_, d)| d.support().0);
    let mut gains: Vec<Gains> = Vec::new();
    for (i, g) in sets.into_iter().enumerate() {
        let path = format!("gains[{i}]");
        let set = parse_gain_set(cx, &path, g, shortest)?;
        if gains.iter().any(|g| g.name == set.name) {
            return cx.err(join(&path, "name"), format!("`{}` names two gain sets", set.name));
        }
        if set.name.len() > MAX_NAME_LEN || !set.name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.+ ".contains(c))
        {
            return cx.err(
                join(&path, "name"),
                format!(
                    "must be at most {MAX_NAME_LEN} characters of letters, digits, ' ', '-', '_', '.', '+' \
                     (it names report files)"
                ),
            );
        }
        if let Some(g) = gains.iter().find(|g| file_stem(&g.name) == file_stem(&set.name)) {
            return cx.err(
                join(&path, "name"),
                format!("`{}` and `{}` would name the same report files; rename one", g.name, set.name),
            );
        }
        gains.push(set);
    }
    Ok(gains)
}

/// Reads the gain set `v` at `path`: a name, a design (default `hybrid`),
/// a registered law of the program's own if it names one (`law`), every
/// gain of the design and no gain of another, each within its rule,
/// `seek_start` below `shortest` (the shortest duration).
fn parse_gain_set(cx: &Ctx, path: &str, v: Value, shortest: f64) -> Result<Gains, StudyError> {
    let known: Vec<&str> = GAIN_FIELDS.iter().map(|f| f.name).chain(["name", "design", "law"]).collect();
    let t: RawGainSet = cx.read(path, v, &known, "gain")?;
    let name = match &t.name {
        Some(v) => cx.string(&join(path, "name"), v)?.to_string(),
        None => {
            return cx.err(join(path, "name"), "missing: every gain set needs a name");
        }
    };
    let design = match &t.design {
        None => Design::Hybrid,
        Some(v) => {
            let d = cx.string(&join(path, "design"), v)?;
            let all: Vec<&str> = Design::ALL.iter().map(|d| d.name()).collect();
            match Design::parse(d) {
                Some(d) => d,
                None => {
                    return cx.err(
                        join(path, "design"),
                        format!(
                            "`{d}` is not a design (gain set `{name}`); one of {}{}",
                            all.join(", "),
                            did_you_mean(d, all.iter().copied())
                        ),
                    );
                }
            }
        }
    };
    let mut set = Gains::of(design, &name);
    if let Some(v) = &t.law {
        let law = cx.string(&join(path, "law"), v)?;
        if let Err(e) = crate::sim::known_law(law) {
            return cx.err(
                join(path, "law"),
                format!(
                    "`{law}` is not a control law this program knows (gain set `{name}`; {}{}). A law of your \
                     own runs in a program that registers it with forcesweep::sim::register_law: see \
                     examples/own_law.rs",
                    e.have(),
                    did_you_mean(law, e.known.iter().map(String::as_str))
                ),
            );
        }
        set.own_law = Some(law.to_string());
    }
    for (key, v) in &t.fields {
        let f = gain_field(key).expect("the keys were checked against GAIN_FIELDS");
        if !f.optional && !design.fields().contains(&f.name) {
            let owner: Vec<&str> =
                Design::ALL.iter().filter(|d| d.fields().contains(&f.name)).map(|d| d.name()).collect();
            return cx.err(
                join(path, key),
                format!(
                    "is a gain of the {} design, not of `{}` (gain set `{name}`, whose gains are {})",
                    owner.join("/"),
                    design.name(),
                    design.fields().join(", ")
                ),
            );
        }
        set.set(key, cx.number(&join(path, key), v)?);
    }
    for key in design.fields() {
        if !t.fields.contains_key(*key) {
            return cx.err(
                join(path, key),
                format!(
                    "missing in gain set `{name}` (the {} design needs {})",
                    design.name(),
                    design.fields().join(", ")
                ),
            );
        }
    }
    if let Err(e) = set.validate(Some(shortest)) {
        return cx.err(join(path, &e.key), format!("{} (gain set `{name}`)", e.reason));
    }
    Ok(set)
}
