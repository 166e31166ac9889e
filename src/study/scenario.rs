//! The `[scenario]` table: the fixed values every sample point starts from.

use toml::Value;

use super::config::StudyError;
use super::raw::{Ctx, join};
use crate::model::{PARAMS, ParamKind, Scenario};

/// Reads `[scenario]` (each key a parameter, in the form its kind takes)
/// over MODEL.md's defaults: the scenario, and the parameters it sets. The
/// scenario's own limits are checked later, with the varied ranges.
pub(super) fn parse_scenario(cx: &Ctx, v: Option<&Value>) -> Result<(Scenario, Vec<String>), StudyError> {
    let mut scenario = Scenario::default();
    let mut fixed = Vec::new();
    let Some(v) = v else { return Ok((scenario, fixed)) };
    for (key, val) in cx.table("scenario", v)? {
        let path = join("scenario", key);
        let Some(spec) = PARAMS.iter().find(|p| p.name == key) else {
            return cx.unknown("scenario", key, PARAMS.iter().map(|p| p.name), "scenario parameter");
        };
        match spec.kind {
            ParamKind::Real => {
                scenario.set(key, cx.number(&path, val)?);
            }
            ParamKind::Count => {
                let n = cx.integer(&path, val, 0)?;
                if n > i64::from(u32::MAX) {
                    return cx.err(path, format!("{n} is more than {} (a 32-bit count)", u32::MAX));
                }
                scenario.set(key, n as f64);
            }
            ParamKind::PerJoint => match val {
                Value::Array(_) => {
                    let v = cx.numbers(&path, val)?;
                    let Ok(b) = <[f64; 3]>::try_from(v) else {
                        return cx.err(path, "expected three values, one per joint");
                    };
                    scenario.set_joints(key, b);
                }
                other => {
                    scenario.set(key, cx.number(&path, other)?);
                }
            },
        }
        fixed.push(key.clone());
    }
    Ok((scenario, fixed))
}
