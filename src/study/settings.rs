//! The `[sensitivity]`, `[search]` and `[estimate]` tables: settings of the
//! Sobol' analysis, of `forcesweep search` and of `forcesweep estimate`.

use serde::Serialize;
use toml::Value;

use super::config::{Sampler, StudyError};
use super::raw::{Ctx, RawEstimate, RawSearch, RawSensitivity, did_you_mean};
use super::tolerance::Tolerance;
use crate::metrics::METRIC_NAMES;

/// The `[sensitivity]` table: which outputs get Sobol' indices, and their
/// bootstrap.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SensitivitySettings {
    /// Metric names, or `pass` (as a 0/1 output). Default: the metrics under
    /// `[tolerance]`, then `pass`.
    pub metrics: Vec<String>,
    /// Bootstrap resamples of the intervals (default 500).
    pub bootstrap: u64,
    /// Confidence level of the intervals (default 0.95).
    pub confidence: f64,
}

impl SensitivitySettings {
    /// The defaults for a study with `tolerance`.
    pub fn default_for(tolerance: &Tolerance) -> Self {
        SensitivitySettings {
            metrics: tolerance.bounds.keys().map(|m| m.name().to_string()).chain(["pass".to_string()]).collect(),
            bootstrap: 500,
            confidence: 0.95,
        }
    }
}

/// The `[search]` table: how `forcesweep search` judges and budgets its
/// candidates.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct SearchSettings {
    /// Noise streams every candidate is simulated on; the worst counts
    /// (default 4).
    pub noise_seeds: u64,
    /// Evaluations per method and gain set (default 400; `--budget`
    /// overrides it).
    pub budget: u64,
}

impl Default for SearchSettings {
    fn default() -> Self {
        SearchSettings { noise_seeds: 4, budget: 400 }
    }
}

/// Most noise streams per search candidate.
pub const MAX_NOISE_SEEDS: u64 = 64;
/// Most bootstrap resamples of the sensitivity intervals (each holds the
/// study's base points; 10⁵ is far past where the interval stops moving).
pub const MAX_BOOTSTRAP: u64 = 100_000;
/// Most evaluations of a search per method and gain set (each is
/// `noise_seeds` runs; 10⁶ is days of computing).
pub const MAX_SEARCH_BUDGET: u64 = 1_000_000;

/// Reads `[sensitivity]` (only a saltelli study has one): metrics that
/// exist, at least one resample, a confidence level in (0, 1).
pub(super) fn parse_sensitivity(
    cx: &Ctx,
    v: Option<Value>,
    tolerance: &Tolerance,
    sampler: Sampler,
) -> Result<SensitivitySettings, StudyError> {
    let mut out = SensitivitySettings::default_for(tolerance);
    let Some(v) = v else { return Ok(out) };
    cx.table("sensitivity", &v)?;
    if sampler != Sampler::Saltelli {
        return cx.err(
            "sensitivity",
            "Sobol' indices need sampler = \"saltelli\"; remove [sensitivity] or change the sampler",
        );
    }
    let raw: RawSensitivity = cx.read("sensitivity", v, RawSensitivity::KEYS, "key")?;
    // The keys in the file's (alphabetical) order, so that of two faults the
    // first key's is named.
    if let Some(val) = &raw.bootstrap {
        out.bootstrap = cx.integer("sensitivity.bootstrap", val, 1)? as u64;
        if out.bootstrap > MAX_BOOTSTRAP {
            return cx
                .err("sensitivity.bootstrap", format!("{} resamples is more than {MAX_BOOTSTRAP}", out.bootstrap));
        }
    }
    if let Some(val) = &raw.confidence {
        let c = cx.number("sensitivity.confidence", val)?;
        if !(c > 0.0 && c < 1.0) {
            return cx.err("sensitivity.confidence", "must be strictly between 0 and 1");
        }
        out.confidence = c;
    }
    if let Some(val) = &raw.metrics {
        let path = "sensitivity.metrics";
        let arr = val
            .as_array()
            .map_or_else(|| cx.err(path, format!("expected an array of metric names, found {}", val.type_str())), Ok)?;
        if arr.is_empty() {
            return cx.err(path, "needs at least one metric");
        }
        let mut names = Vec::new();
        for (i, m) in arr.iter().enumerate() {
            let key = format!("{path}[{i}]");
            let m = cx.string(&key, m)?;
            if m != "pass" && !METRIC_NAMES.contains(&m) {
                let hint = did_you_mean(m, METRIC_NAMES.iter().copied().chain(["pass"]));
                return cx.err(key, format!("`{m}` is not a metric (nor `pass`){hint}"));
            }
            names.push(m.to_string());
        }
        out.metrics = names;
    }
    Ok(out)
}

/// Reads `[search]`: at least one noise stream, at most
/// [`MAX_NOISE_SEEDS`]; a budget of at least one evaluation.
pub(super) fn parse_search(cx: &Ctx, v: Option<Value>) -> Result<SearchSettings, StudyError> {
    let mut out = SearchSettings::default();
    let Some(v) = v else { return Ok(out) };
    let raw: RawSearch = cx.read("search", v, RawSearch::KEYS, "key")?;
    // In the file's (alphabetical) key order, as [sensitivity].
    if let Some(val) = &raw.budget {
        out.budget = cx.integer("search.budget", val, 1)? as u64;
        if out.budget > MAX_SEARCH_BUDGET {
            return cx.err(
                "search.budget",
                format!("{} evaluations is more than {MAX_SEARCH_BUDGET} per method and gain set", out.budget),
            );
        }
    }
    if let Some(val) = &raw.noise_seeds {
        out.noise_seeds = cx.integer("search.noise_seeds", val, 1)? as u64;
        if out.noise_seeds > MAX_NOISE_SEEDS {
            return cx.err("search.noise_seeds", format!("at most {MAX_NOISE_SEEDS} noise streams per candidate"));
        }
    }
    Ok(out)
}

/// The `[estimate]` table: how `forcesweep estimate` estimates a failure
/// probability by subset simulation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EstimateSettings {
    /// The method (`subset`, the only one).
    pub method: String,
    /// The conditional probability of each intermediate level, in (0, 0.5]
    /// (default 0.1).
    pub level_probability: f64,
    /// Samples per level, at least [`MIN_PER_LEVEL`] (default 2000).
    pub per_level: u64,
    /// Most levels, level 0 included (default 10).
    pub max_levels: u64,
    /// The coefficient of variation to stop at (default 0.3).
    pub target_cov: f64,
    /// Most runs per gain set, over all strata (default 50,000).
    pub budget: u64,
}

impl Default for EstimateSettings {
    fn default() -> Self {
        EstimateSettings {
            method: "subset".into(),
            level_probability: 0.1,
            per_level: 2000,
            max_levels: 10,
            target_cov: 0.3,
            budget: 50_000,
        }
    }
}

/// Fewest samples per level of an estimate.
pub const MIN_PER_LEVEL: u64 = 100;
/// Most samples per level of an estimate.
pub const MAX_PER_LEVEL: u64 = 1_000_000;
/// Most levels of an estimate (0.1^50 is far below any probability a
/// simulation means).
pub const MAX_LEVELS: u64 = 50;
/// Most runs of an estimate per gain set.
pub const MAX_ESTIMATE_BUDGET: u64 = 100_000_000;

/// Reads `[estimate]`: `method = "subset"`, a level probability in (0, 0.5],
/// at least [`MIN_PER_LEVEL`] samples per level, 2 to [`MAX_LEVELS`]
/// levels, a positive target CoV and a budget of at least one run (whether
/// it holds two levels is checked with the study's strata, by the command).
pub(super) fn parse_estimate(cx: &Ctx, v: Option<Value>) -> Result<EstimateSettings, StudyError> {
    let mut out = EstimateSettings::default();
    let Some(v) = v else { return Ok(out) };
    let raw: RawEstimate = cx.read("estimate", v, RawEstimate::KEYS, "key")?;
    if let Some(val) = &raw.budget {
        out.budget = cx.integer("estimate.budget", val, 1)? as u64;
        if out.budget > MAX_ESTIMATE_BUDGET {
            return cx.err("estimate.budget", format!("{} runs is more than {MAX_ESTIMATE_BUDGET}", out.budget));
        }
    }
    if let Some(val) = &raw.level_probability {
        let p = cx.number("estimate.level_probability", val)?;
        if !(p > 0.0 && p <= 0.5) {
            return cx.err("estimate.level_probability", "must be in (0, 0.5] (0.1 is the usual choice)");
        }
        out.level_probability = p;
    }
    if let Some(val) = &raw.max_levels {
        out.max_levels = cx.integer("estimate.max_levels", val, 2)? as u64;
        if out.max_levels > MAX_LEVELS {
            return cx.err("estimate.max_levels", format!("at most {MAX_LEVELS} levels"));
        }
    }
    if let Some(val) = &raw.method {
        let m = cx.string("estimate.method", val)?;
        if m != "subset" {
            return cx.err("estimate.method", format!("`{m}` is not a method; the one method is \"subset\""));
        }
    }
    if let Some(val) = &raw.per_level {
        out.per_level = cx.integer("estimate.per_level", val, MIN_PER_LEVEL as i64)? as u64;
        if out.per_level > MAX_PER_LEVEL {
            return cx.err("estimate.per_level", format!("at most {MAX_PER_LEVEL} samples per level"));
        }
    }
    if let Some(val) = &raw.target_cov {
        let c = cx.number("estimate.target_cov", val)?;
        if !(c > 0.0 && c.is_finite()) {
            return cx.err("estimate.target_cov", "must be a positive number (0.3 is the usual choice)");
        }
        out.target_cov = c;
    }
    Ok(out)
}
