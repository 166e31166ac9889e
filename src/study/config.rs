//! The study file: TOML read into raw tables (`raw`), then validated into
//! a [`Study`]. Every error names the file, the key and the reason, and is
//! raised before any simulation starts.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use toml::Table;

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

/// Most sample points of a study (at about 1000 runs/s per core, a billion
/// points is months of computing).
pub const MAX_POINTS: u64 = 1_000_000_000;
/// Most sample points of a Latin-hypercube study.
pub const MAX_LHS_POINTS: u64 = 100_000_000;

impl Study {
    /// Reads and validates a study file.
    pub fn load(path: &Path) -> Result<Study, StudyError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| StudyError {
            file: file.clone(),
            key: "<file>".into(),
            reason: format!("cannot read: {e}"),
        })?;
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
        let tolerance = tolerance::parse_tolerance(&cx, raw.tolerance.as_ref())?;
        let group_by = header::parse_group_by(&cx, head.group_by.as_ref(), &vary)?;
        let sensitivity = settings::parse_sensitivity(&cx, raw.sensitivity, &tolerance, head.sampler)?;
        let search = settings::parse_search(&cx, raw.search)?;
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

    /// The study as resolved (every default filled in), as TOML; loading
    /// this text gives the same study.
    pub fn resolved_toml(&self) -> String {
        #[derive(Serialize)]
        struct Head<'a> {
            name: &'a str,
            description: &'a str,
            seed: u64,
            runs: u64,
            sampler: Sampler,
            #[serde(skip_serializing_if = "<[String]>::is_empty")]
            group_by: &'a [String],
            group_bins: u32,
        }
        #[derive(Serialize)]
        struct Out<'a> {
            study: Head<'a>,
            scenario: Table,
            #[serde(skip_serializing_if = "BTreeMap::is_empty")]
            vary: BTreeMap<&'a str, &'a Dist>,
            gains: &'a [Gains],
            tolerance: BTreeMap<String, f64>,
            #[serde(skip_serializing_if = "Option::is_none")]
            sensitivity: Option<&'a SensitivitySettings>,
            #[serde(skip_serializing_if = "Option::is_none")]
            search: Option<&'a SearchSettings>,
            #[serde(skip_serializing_if = "Option::is_none")]
            tune: Option<Table>,
        }
        let mut tol = self.tolerance.bounds.clone();
        if let Some(r) = self.tolerance.min_pass_rate {
            tol.insert("min_pass_rate".into(), r);
        }
        tol.insert("confidence".into(), self.tolerance.confidence);
        let out = Out {
            study: Head {
                name: &self.name,
                description: &self.description,
                seed: self.seed,
                runs: self.base_points().unwrap_or(self.points),
                sampler: self.sampler,
                group_by: &self.group_by,
                group_bins: self.group_bins,
            },
            scenario: {
                // Varied parameters are listed under [vary] only.
                let mut t = Table::try_from(&self.scenario).expect("a scenario serializes");
                for (name, _) in &self.vary {
                    t.remove(name);
                }
                // "No torque limit" is +inf, which a study file cannot state.
                if !self.scenario.torque_limited() {
                    t.remove("torque_limit");
                }
                t
            },
            vary: self.vary.iter().map(|(n, d)| (n.as_str(), d)).collect(),
            gains: &self.gains,
            tolerance: tol,
            sensitivity: (self.sensitivity != SensitivitySettings::default_for(&self.tolerance))
                .then_some(&self.sensitivity),
            search: (self.search != SearchSettings::default()).then_some(&self.search),
            tune: self.tune.as_ref().map(|t| t.to_table(&self.gains)),
        };
        toml::to_string(&out).expect("a study always serializes")
    }

    /// The study's identity: BLAKE3 of its resolved TOML, hex.
    pub fn hash(&self) -> String {
        blake3::hash(self.resolved_toml().as_bytes()).to_hex().to_string()
    }

    /// The identity of the study's sample plan: BLAKE3 (hex) of its sampler,
    /// seed, point count, varied parameters and base scenario, and nothing
    /// else (not its name, gains or tolerance). Two studies with the same plan
    /// hash meet the same walls and noise sequences at every point, so their
    /// runs can be paired point by point.
    pub fn plan_hash(&self) -> String {
        #[derive(Serialize)]
        struct PlanKey<'a> {
            sampler: Sampler,
            seed: u64,
            runs: u64,
            scenario: Table,
            vary: BTreeMap<&'a str, &'a Dist>,
        }
        let mut scenario = Table::try_from(&self.scenario).expect("a scenario serializes");
        for (name, _) in &self.vary {
            scenario.remove(name);
        }
        let key = PlanKey {
            sampler: self.sampler,
            seed: self.seed,
            runs: self.points,
            scenario,
            vary: self.vary.iter().map(|(n, d)| (n.as_str(), d)).collect(),
        };
        blake3::hash(toml::to_string(&key).expect("a plan serializes").as_bytes()).to_hex().to_string()
    }
}
