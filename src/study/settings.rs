//! The `[sensitivity]` and `[search]` tables: settings of the Sobol'
//! analysis and of `forcesweep search`.

use serde::Serialize;
use toml::Value;

use super::config::{Sampler, StudyError};
use super::raw::{Ctx, RawSearch, RawSensitivity, did_you_mean};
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
