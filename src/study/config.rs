//! The study file, validated into a [`Study`] before any simulation
//! starts. [`Study::parse`] reads the file into raw tables (`raw`), then
//! validates it step by step, each step in its own module: the `[study]`
//! header (`header`), the fixed `[scenario]` (`scenario`), the
//! distributions of `[vary]` ([`dist`](super::dist)), what the varied
//! ranges reach (`reach`), the `[[gains]]` sets (`gains`), `[tolerance]`
//! ([`tolerance`](super::tolerance)), `[sensitivity]` and `[search]`
//! ([`settings`](super::settings)) and `[tune]` ([`tune`](super::tune)).
//! Every refusal names the file, the dotted key and the reason. The study's
//! identity (its resolved form and hashes) is in `identity`.

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use super::dist::{Dist, MAX_NORMAL_STD_RATIO, NORMAL_REACH};
pub use super::raw::suggest;
use super::raw::{Ctx, RawStudy};
pub use super::settings::{MAX_BOOTSTRAP, MAX_NOISE_SEEDS, MAX_SEARCH_BUDGET, SearchSettings, SensitivitySettings};
pub use super::tolerance::Tolerance;
use super::{gains, header, reach, scenario, settings, tolerance, tune};
use crate::control::Gains;
use crate::model::{PARAMS, Scenario};
use crate::sim::reference::REFERENCE_PARAMS;

/// A study file that cannot be used, with the key at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {key}: {reason}")]
pub struct StudyError {
    /// The study file.
    pub file: String,
    /// Dotted key path (e.g. `vary.wall_stiffness.uniform`).
    pub key: String,
    /// What is wrong.
    pub reason: String,
}

/// How sample points are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sampler {
    /// Independent draws per point.
    Random,
    /// Latin hypercube: each varied parameter stratified over the points.
    Lhs,
    /// Full factorial of every `values` list.
    Grid,
    /// Owen-scrambled Sobol' quasi-random points (at most 2^16).
    Sobol,
    /// Saltelli's design for Sobol' indices: `runs = N` base points (a power
    /// of two), each giving the rows A, B and one AB_i per factor (the
    /// varied parameters and the sensor noise), `N (d + 2)` points in all.
    Saltelli,
}

/// A validated study.
#[derive(Clone, Debug, PartialEq)]
pub struct Study {
    /// Output folder name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// Study seed.
    pub seed: u64,
    /// Number of sample points (each run once per gain set).
    pub points: u64,
    /// Sampler.
    pub sampler: Sampler,
    /// The scenario every point starts from.
    pub scenario: Scenario,
    /// Varied parameters, in [`PARAMS`] order.
    pub vary: Vec<(String, Dist)>,
    /// Gain sets.
    pub gains: Vec<Gains>,
    /// Pass criteria.
    pub tolerance: Tolerance,
    /// Parameters the summary is also grouped by.
    pub group_by: Vec<String>,
    /// Bins for continuous `group_by` parameters.
    pub group_bins: u32,
    /// Settings of the sensitivity analysis (`[sensitivity]`).
    pub sensitivity: SensitivitySettings,
    /// Settings of the worst-case search (`[search]`).
    pub search: SearchSettings,
    /// Settings of `forcesweep estimate` (`[estimate]`).
    pub estimate: super::settings::EstimateSettings,
    /// Settings of `forcesweep tune` (`[tune]`), if the study has them.
    pub tune: Option<super::tune::TuneSettings>,
    /// Path the study was read from (not part of its identity).
    pub source: String,
}

/// Most base points of a saltelli study, and points of a sobol study (the
/// length of `sobol_burley`'s sequence).
pub const MAX_SOBOL_POINTS: u64 = 1 << 16;
/// Fewest base points of a saltelli study: below this the variance ratios
/// and their bootstrap say nothing (one base point gave indices of 4133 %).
pub const MIN_SALTELLI_BASE: u64 = 16;

pub use crate::model::short;

/// The least search or tuning budget per searched dimension.
pub const MIN_BUDGET_PER_DIM: u64 = 10;

/// Most Sobol' dimensions (`sobol_burley`'s).
pub const MAX_SOBOL_DIMS: usize = 256;

/// Scenario parameters that are always written as columns (the ones a
/// report plots against).
pub const ALWAYS_COLUMNS: [&str; 5] =
    ["wall_stiffness", "stiffness_noise_std", "force_noise_std", "desired_force", "control_period"];

/// Most bins of a continuous `group_by` parameter.
pub const MAX_GROUP_BINS: i64 = 64;
/// Longest study or gain-set name (they become file and folder names).
pub const MAX_NAME_LEN: usize = 64;

/// The file-name form of a gain-set name in report figures: letters, digits,
/// `-` and `_` kept, anything else `_`. Two gain sets of a study never share
/// one (validation refuses it).
pub fn file_stem(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}

/// Largest study file read (bytes): a study is a few kilobytes; 64 MiB
/// leaves room for generated ones.
pub const MAX_STUDY_BYTES: u64 = 64 << 20;

/// Most sample points of a study (at about 1000 runs/s per core, a billion
/// points is months of computing).
pub const MAX_POINTS: u64 = 1_000_000_000;
/// Most sample points of a Latin-hypercube study.
pub const MAX_LHS_POINTS: u64 = 100_000_000;

impl Study {
    /// Reads and validates a study file.
    pub fn load(path: &Path) -> Result<Study, StudyError> {
        let file = path.display().to_string();
        let refuse = |reason: String| StudyError { file: file.clone(), key: "<file>".into(), reason };
        // Read at most one byte past the cap, so `/dev/zero` or a runaway
        // file is refused instead of read without bound.
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| std::io::Read::read_to_end(&mut std::io::Read::take(f, MAX_STUDY_BYTES + 1), &mut bytes))
            .map_err(|e| refuse(format!("cannot read: {e}")))?;
        if bytes.len() as u64 > MAX_STUDY_BYTES {
            return Err(refuse(format!("larger than {} MiB: not a study file", MAX_STUDY_BYTES >> 20)));
        }
        let text =
            String::from_utf8(bytes).map_err(|_| refuse("cannot read: stream did not contain valid UTF-8".into()))?;
        Study::parse(&text, &file)
    }

    /// Validates study text; `file` names it in errors. The steps run in
    /// this order, and the first refusal is the one reported.
    pub fn parse(text: &str, file: &str) -> Result<Study, StudyError> {
        let cx = Ctx { file };
        let raw = RawStudy::parse(&cx, text)?;
        let head = header::parse_header(&cx, raw.study)?;
        let (scenario, fixed) = scenario::parse_scenario(&cx, raw.scenario.as_ref())?;
        let vary = super::dist::parse_vary(&cx, raw.vary.as_ref(), &fixed)?;
        reach::check_reach(&cx, &scenario, &vary)?;
        let points = header::points(&cx, &head, &vary)?;
        let gains = gains::parse_gains(&cx, raw.gains, &scenario, &vary)?;
        let mut tolerance = tolerance::parse_tolerance(&cx, raw.tolerance.as_ref())?;
        tolerance.requirements = super::requirements::parse_requirements(&cx, raw.requirement, &scenario, &vary)?;
        let group_by = header::parse_group_by(&cx, head.group_by.as_ref(), &vary)?;
        let sensitivity = settings::parse_sensitivity(&cx, raw.sensitivity, &tolerance, head.sampler)?;
        let search = settings::parse_search(&cx, raw.search)?;
        let estimate = settings::parse_estimate(&cx, raw.estimate)?;
        let mut study = Study {
            name: head.name,
            description: head.description,
            seed: head.seed,
            points,
            sampler: head.sampler,
            scenario,
            vary,
            gains,
            tolerance,
            group_by,
            group_bins: head.group_bins,
            sensitivity,
            search,
            estimate,
            tune: None,
            source: file.to_string(),
        };
        // [tune] names gain sets and the point count of the study without it.
        if let Some(v) = raw.tune {
            study.tune = Some(tune::parse_tune(&cx, v, &study)?);
        }
        reach::check_reference(&cx, &study)?;
        Ok(study)
    }

    /// For a saltelli study, the number of base points `N` (its `runs`).
    pub fn base_points(&self) -> Option<u64> {
        (self.sampler == Sampler::Saltelli).then(|| self.points / self.saltelli_stride())
    }

    /// Points per base point of a saltelli study: A, B, one AB_i per varied
    /// parameter and AB_noise.
    pub fn saltelli_stride(&self) -> u64 {
        self.vary.len() as u64 + 3
    }

    /// Total number of runs: points × gain sets.
    pub fn total_runs(&self) -> u64 {
        self.points * self.gains.len() as u64
    }

    /// Whether any varied parameter changes the reference trajectory.
    pub fn trajectory_varies(&self) -> bool {
        self.vary.iter().any(|(name, _)| REFERENCE_PARAMS.contains(&name.as_str()))
    }

    /// Scenario parameters written as table columns: the always-shown ones,
    /// the varied ones and the ones that differ from MODEL.md's defaults, in
    /// [`PARAMS`] order. A per-joint parameter (`joint_damping`,
    /// `torque_limit`) becomes three columns.
    pub fn columns(&self) -> Vec<&'static str> {
        let default = Scenario::default();
        PARAMS
            .iter()
            .filter(|p| {
                ALWAYS_COLUMNS.contains(&p.name)
                    || self.vary.iter().any(|(n, _)| n == p.name)
                    || self.scenario.joints(p.name) != default.joints(p.name)
                    || self.scenario.get(p.name) != default.get(p.name)
            })
            .map(|p| p.name)
            .collect()
    }
}
