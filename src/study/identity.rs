//! A study's identity: its resolved form (every default filled in), whose
//! BLAKE3 hash names its results, and the hash of its sample plan alone,
//! which says whether two studies' runs can be paired point by point.

use std::collections::BTreeMap;

use serde::Serialize;
use toml::Table;

use super::config::{Dist, Sampler, SearchSettings, SensitivitySettings, Study};
use super::settings::EstimateSettings;
use crate::control::Gains;

impl Study {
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
            tolerance: BTreeMap<&'a str, f64>,
            #[serde(skip_serializing_if = "Vec::is_empty")]
            requirement: Vec<Req<'a>>,
            #[serde(skip_serializing_if = "Option::is_none")]
            sensitivity: Option<&'a SensitivitySettings>,
            #[serde(skip_serializing_if = "Option::is_none")]
            search: Option<&'a SearchSettings>,
            #[serde(skip_serializing_if = "Option::is_none")]
            tune: Option<Table>,
            #[serde(skip_serializing_if = "Option::is_none")]
            estimate: Option<&'a EstimateSettings>,
        }
        #[derive(Serialize)]
        struct Req<'a> {
            name: &'a str,
            formula: &'a str,
            scale: f64,
        }
        let mut tol: BTreeMap<&str, f64> = self.tolerance.bounds.iter().map(|(m, b)| (m.name(), *b)).collect();
        if let Some(r) = self.tolerance.min_pass_rate {
            tol.insert("min_pass_rate", r);
        }
        tol.insert("confidence", self.tolerance.confidence);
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
            requirement: self
                .tolerance
                .requirements
                .list()
                .iter()
                .map(|r| Req { name: &r.name, formula: &r.text, scale: r.scale })
                .collect(),
            sensitivity: (self.sensitivity != SensitivitySettings::default_for(&self.tolerance))
                .then_some(&self.sensitivity),
            search: (self.search != SearchSettings::default()).then_some(&self.search),
            tune: self.tune.as_ref().map(|t| t.to_table(&self.gains)),
            estimate: (self.estimate != EstimateSettings::default()).then_some(&self.estimate),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kind of key a study file has: each distribution, a per-joint
    /// value, two designs with the guarded approach, the gate, `[search]`
    /// and `[tune]`.
    const PINNED: &str = r#"[study]
name = "pinned"
description = "identity pin"
seed = 42
runs = 20
sampler = "lhs"
group_by = ["wall_stiffness"]
group_bins = 3

[scenario]
duration = 2.0
ss_window = 0.5
joint_damping = [0.1, 0.2, 0.3]
substeps = 3
force_noise_std = 0.05

[vary.wall_stiffness]
log_uniform = [6000.0, 60000.0]
[vary.stiffness_noise_std]
uniform = [0.0, 1000.0]
[vary.m3]
normal = { mean = 1.0, std = 0.1, min = 0.8, max = 1.2 }
[vary.sensor_delay]
values = [0, 1, 2]

[[gains]]
name = "seed"
position_omega_n = 50.0
position_zeta = 1.0
force_kp = 0.5
force_ki = 0.5
force_kd = 50.0

[[gains]]
name = "adm"
design = "admittance"
position_omega_n = 50.0
position_zeta = 1.0
admittance_mass = 20.0
admittance_damping = 1000.0
seek_speed = 0.01
seek_start = 0.8

[tolerance]
ss_error_max_abs = 0.5
contact_losses = 0
min_pass_rate = 0.9
confidence = 0.9

[search]
noise_seeds = 2
budget = 50

[tune]
start = "seed"
budget = 30
train = 16
validate = 48
[tune.gains]
force_kp = [0.0, 3.0]
force_ki = { log_uniform = [0.1, 20.0] }
"#;

    /// A saltelli study with `[sensitivity]`.
    const PINNED_SALTELLI: &str = r#"[study]
name = "pinned-salt"
seed = 3
runs = 16
sampler = "saltelli"
[vary.wall_stiffness]
uniform = [6000.0, 60000.0]
[vary.force_noise_std]
uniform = [0.0, 0.1]
[tolerance]
ss_error_max_abs = 0.5
[sensitivity]
metrics = ["ss_error_max_abs"]
bootstrap = 100
"#;

    #[test]
    fn the_identity_of_a_study_is_pinned() {
        // Results folders are named by these hashes: a change to the resolved
        // form or to the plan key orphans every folder already written.
        let s = Study::parse(PINNED, "pinned.toml").unwrap();
        assert_eq!(s.hash(), "7f2ac88439bbe96ec0b0a835e123b32adfc567b372d0b7794c3d35ea1efde546");
        assert_eq!(s.plan_hash(), "d7e1b621b7b55f8d09f5c912529da59786ab2b612649afe3109544fafc6fe4b6");
        let s = Study::parse(PINNED_SALTELLI, "pinned.toml").unwrap();
        assert_eq!(s.hash(), "7571b86bf1e38a0419acf22ca6b403b47fb78093789beeb3d114fe514c7c9ae3");
        assert_eq!(s.plan_hash(), "fa55e9c970a68a1744cab34babd1c984b211151157138abced0f8ac4d2c00448");
    }

    #[test]
    fn the_resolved_study_reloads_to_itself() {
        for text in [PINNED, PINNED_SALTELLI] {
            let s = Study::parse(text, "pinned.toml").unwrap();
            let again = Study::parse(&s.resolved_toml(), "study.toml").unwrap();
            assert_eq!(again.resolved_toml(), s.resolved_toml());
            assert_eq!(Study { source: String::new(), ..again }, Study { source: String::new(), ..s });
        }
    }
}
