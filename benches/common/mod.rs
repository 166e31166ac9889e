//! What the benchmarks share: the default scenario with stiffness noise, the
//! design benchmarks' gains, REQUIREMENTS.md's example requirements and a
//! batch of [`BATCH`] runs.

#![allow(dead_code)] // each benchmark uses its own part

use forcesweep::control::{Design, Gains};
use forcesweep::model::Scenario;
use forcesweep::requirement::{Requirement, RequirementSet};
use forcesweep::sim::{BATCH, Reference, RunInput, RunOutcome, SimdPath, simulate_batch_on_with};
use forcesweep::study::sampling::{NOISE_STREAM, stream};
use std::hint::black_box;

/// The default scenario (10 s, `T_c = 1 ms`, `substeps = 2`) with stiffness
/// noise on.
pub fn noisy() -> Scenario {
    Scenario { stiffness_noise_std: 500.0, ..Scenario::default() }
}

/// REQUIREMENTS.md's three example requirements.
pub fn example_requirements() -> RequirementSet {
    let list = [
        ("holds_force", "always[1.5, 10] abs(f - F_d) < 0.5"),
        ("settles_after_touch", "always (rose(f > 1) -> eventually[0, 0.3] always[0, 1] abs(e) <= 0.5)"),
        ("no_spike", "always f <= 80"),
    ];
    RequirementSet::new(list.iter().map(|(n, f)| Requirement::new(n, f, None).expect("a valid formula")).collect())
}

/// The gain set of a design benchmark (`hybrid`, `admittance`,
/// `impedance`, each optionally `-seek`).
pub fn design_gains(name: &str) -> Gains {
    let seek = name.ends_with("-seek");
    let g = match name.trim_end_matches("-seek") {
        "hybrid" => Gains::hybrid("unit-kp", [50.0, 1.0, 1.0, 5.0, 200.0]),
        "admittance" => {
            Gains::of(Design::Admittance, "a").with("admittance_mass", 20.0).with("admittance_damping", 1000.0)
        }
        _ => Gains::of(Design::Impedance, "i")
            .with("impedance_mass", 2.0)
            .with("impedance_stiffness", 20.0)
            .with("impedance_damping", 700.0),
    };
    if seek { g.with("seek_speed", 0.005) } else { g }
}

/// [`BATCH`] runs of one scenario on four wall stiffnesses, four times, with
/// one gain set and requirement set.
pub struct Batch {
    scenarios: Vec<Scenario>,
    gains: Gains,
    requirements: RequirementSet,
    reference: Reference,
}

impl Batch {
    /// The batch of `base` under `gains`.
    pub fn new(base: Scenario, gains: Gains, requirements: RequirementSet) -> Batch {
        let scenarios: Vec<Scenario> = (0..BATCH)
            .map(|i| Scenario { wall_stiffness: 6000.0 + 15000.0 * (i % 4) as f64, ..base.clone() })
            .collect();
        let reference = Reference::new(&scenarios[0]).expect("the default reference");
        Batch { scenarios, gains, requirements, reference }
    }

    /// Runs the batch on `path` (one kernel call of sixteen lanes on
    /// `avx512`, two of eight on `avx2`, four of four on `portable`).
    pub fn run(&self, path: SimdPath) -> Vec<RunOutcome> {
        let lanes: Vec<RunInput> = self
            .scenarios
            .iter()
            .enumerate()
            .map(|(i, s)| RunInput { scenario: s, gains: &self.gains, rng: stream(i as u64, NOISE_STREAM) })
            .collect();
        simulate_batch_on_with(path, black_box(&lanes), &self.reference, &self.requirements)
    }
}
