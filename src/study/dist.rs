//! The `[vary.<param>]` tables: the distribution of each varied parameter
//! (its quantile function is in `sampling`).

use serde::{Deserialize, Serialize};
use toml::{Table, Value};

use super::config::StudyError;
use super::raw::{Ctx, RawNormal, join};
use crate::model::{PARAMS, ParamKind, short};

/// The distribution of one varied parameter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Dist {
    /// Uniform on `[a, b]`.
    Uniform([f64; 2]),
    /// Log-uniform on `[a, b]`, `0 < a < b`.
    LogUniform([f64; 2]),
    /// Normal, optionally truncated to `[min, max]`.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation.
        std: f64,
        /// Lower truncation.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        min: Option<f64>,
        /// Upper truncation.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        max: Option<f64>,
    },
    /// One of these values, equally likely (grid: each in turn).
    Values(Vec<f64>),
}

impl Dist {
    /// Smallest and largest value the distribution can produce (an
    /// unbounded normal: [`NORMAL_REACH`] std either side of its mean).
    pub fn support(&self) -> (f64, f64) {
        match self {
            Dist::Uniform([a, b]) | Dist::LogUniform([a, b]) => (*a, *b),
            // The sampler reaches at most ±NORMAL_REACH std past the mean.
            Dist::Normal { mean, std, min, max } => {
                (min.unwrap_or(mean - NORMAL_REACH * std), max.unwrap_or(mean + NORMAL_REACH * std))
            }
            Dist::Values(v) => {
                v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(*x), hi.max(*x)))
            }
        }
    }
}

/// How far an unbounded normal reaches, in standard deviations: the sampler
/// draws from quantiles in `[2.2e-308, 1 − 1e-16]`, within ±38.5 std.
pub const NORMAL_REACH: f64 = 38.5;
/// Largest truncated normal `std` relative to its `[min, max]` width: wider
/// than this the distribution is uniform on `[min, max]` to 1e-12, so the
/// study says so with `uniform`.
pub const MAX_NORMAL_STD_RATIO: f64 = 1e6;

/// Distribution keys of `[vary.<param>]`.
const DIST_KEYS: [&str; 4] = ["uniform", "log_uniform", "normal", "values"];

/// Reads `[vary]`: each key a scenario parameter that `[scenario]` does not
/// fix, each with one distribution. In [`PARAMS`] order.
pub(super) fn parse_vary(cx: &Ctx, v: Option<&Value>, fixed: &[String]) -> Result<Vec<(String, Dist)>, StudyError> {
    let mut vary = Vec::new();
    let Some(v) = v else { return Ok(vary) };
    let vt = cx.table("vary", v)?;
    for key in vt.keys() {
        if !PARAMS.iter().any(|p| p.name == key) {
            return cx.unknown("vary", key, PARAMS.iter().map(|p| p.name), "scenario parameter");
        }
        if fixed.contains(key) {
            return cx.err(join("vary", key), "is also set in [scenario]; a parameter is either fixed or varied");
        }
    }
    for spec in PARAMS {
        let Some(dv) = vt.get(spec.name) else {
            continue;
        };
        let path = join("vary", spec.name);
        let dist = parse_dist(cx, &path, cx.table(&path, dv)?, spec.kind)?;
        vary.push((spec.name.to_string(), dist));
    }
    Ok(vary)
}

/// Reads the distribution table `t` at `path` of a parameter of `kind`:
/// exactly one of [`DIST_KEYS`], with a range that is not empty, inverted
/// or wider than a number can hold, and (for a count) whole values.
fn parse_dist(cx: &Ctx, path: &str, t: &Table, kind: ParamKind) -> Result<Dist, StudyError> {
    let mut found = None;
    for (key, v) in t {
        if !DIST_KEYS.contains(&key.as_str()) {
            return cx.unknown(path, key, DIST_KEYS, "distribution");
        }
        if found.is_some() {
            return cx.err(path, "give exactly one of uniform, log_uniform, normal, values");
        }
        found = Some((key.as_str(), v));
    }
    let Some((key, v)) = found else {
        return cx
            .err(path, "give one of uniform = [a, b], log_uniform = [a, b], normal = { mean, std }, values = [..]");
    };
    let kpath = join(path, key);
    if kind == ParamKind::Count && key != "values" {
        return cx.err(&kpath, "a whole-number parameter can only be varied over `values`");
    }
    Ok(match key {
        "uniform" => Dist::Uniform(range(cx, &kpath, v)?),
        "log_uniform" => {
            let [a, b] = range(cx, &kpath, v)?;
            if a <= 0.0 {
                return cx.err(&kpath, "log_uniform needs 0 < low");
            }
            Dist::LogUniform([a, b])
        }
        "values" => {
            let vals = cx.numbers(&kpath, v)?;
            if vals.is_empty() {
                return cx.err(&kpath, "needs at least one value");
            }
            if kind == ParamKind::Count && vals.iter().any(|x| x.fract() != 0.0 || *x < 0.0) {
                return cx.err(&kpath, "a whole-number parameter takes whole values >= 0");
            }
            if kind == ParamKind::Count && vals.iter().any(|x| *x > f64::from(u32::MAX)) {
                return cx.err(&kpath, format!("a count must be at most {} (32 bits)", u32::MAX));
            }
            Dist::Values(vals)
        }
        _ => normal(cx, &kpath, v.clone())?,
    })
}

/// `[low, high]` at `key`: two numbers, low below high, their difference finite.
pub(super) fn range(cx: &Ctx, key: &str, v: &Value) -> Result<[f64; 2], StudyError> {
    let v = cx.numbers(key, v)?;
    let Ok([a, b]) = <[f64; 2]>::try_from(v) else {
        return cx.err(key, "expected [low, high]");
    };
    if a >= b {
        return cx.err(key, format!("empty or inverted range [{}, {}]: low must be < high", short(a), short(b)));
    }
    if !(b - a).is_finite() {
        return cx.err(key, format!("the range [{}, {}] is wider than a number can hold", short(a), short(b)));
    }
    Ok([a, b])
}

/// `normal = { mean, std, min, max }` at `key`: a positive std whose reach
/// stays finite, a truncation that is not empty and not so narrow against
/// the std that the distribution is uniform there.
fn normal(cx: &Ctx, key: &str, v: Value) -> Result<Dist, StudyError> {
    let raw: RawNormal = cx.read(key, v, RawNormal::KEYS, "key")?;
    let get = |k: &str, x: &Option<Value>| x.as_ref().map(|x| cx.number(&join(key, k), x)).transpose();
    let (Some(mean), Some(std)) = (get("mean", &raw.mean)?, get("std", &raw.std)?) else {
        return cx.err(key, "needs both `mean` and `std`");
    };
    if std <= 0.0 {
        return cx.err(join(key, "std"), "must be > 0");
    }
    let (min, max) = (get("min", &raw.min)?, get("max", &raw.max)?);
    if let (Some(a), Some(b)) = (min, max) {
        if a >= b {
            return cx.err(key, format!("empty or inverted truncation [{}, {}]", short(a), short(b)));
        }
        if !(b - a).is_finite() {
            return cx.err(key, format!("the truncation [{}, {}] is wider than a number can hold", short(a), short(b)));
        }
        if std > MAX_NORMAL_STD_RATIO * (b - a) {
            return cx.err(
                join(key, "std"),
                format!(
                    "{} is more than {} × the width of [min, max]: the distribution is uniform there; \
                     write uniform = [{}, {}]",
                    short(std),
                    short(MAX_NORMAL_STD_RATIO),
                    short(a),
                    short(b)
                ),
            );
        }
    }
    let reach = NORMAL_REACH * std;
    if !(mean - reach).is_finite() || !(mean + reach).is_finite() {
        return cx.err(
            join(key, "std"),
            format!("mean ± {NORMAL_REACH} std overflows (std = {}); give a smaller std", short(std)),
        );
    }
    Ok(Dist::Normal { mean, std, min, max })
}
