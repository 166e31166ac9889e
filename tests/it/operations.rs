//! The work one run is: the lane operations of one default run, counted on
//! `model::counted::Counted` lanes by part of the kernel, pinned so that a
//! change that adds work to the kernel shows up here (update the figures and
//! docs/performance.md's table with `cargo bench --bench peak`).

use forcesweep::control::Gains;
use forcesweep::model::Scenario;
use forcesweep::model::counted::{Counts, Part};
use forcesweep::requirement::RequirementSet;
use forcesweep::sim::{Reference, count_operations, simulate_with};
use forcesweep::study::sampling::{NOISE_STREAM, stream};

/// The benchmarks' scenario, gains and requirements: the runs counted here
/// are the runs `cargo bench --bench peak` times.
#[path = "../../benches/common/mod.rs"]
mod bench;

use bench::{design_gains, example_requirements, noisy};

fn counted(s: &Scenario, g: &Gains, reqs: &RequirementSet) -> Counts {
    let r = Reference::new(s).unwrap();
    let (out, c) = count_operations(s, g, &r, stream(3, NOISE_STREAM), reqs);
    // Counting changes nothing: the run is the scalar path's, bit for bit.
    assert_eq!(out, simulate_with(s, g, &r, stream(3, NOISE_STREAM), None, reqs));
    assert!(!out.diverged());
    c
}

fn by_part(c: &Counts) -> Vec<(&'static str, u64)> {
    Part::ALL.iter().map(|&p| (p.name(), c.part(p).total())).collect()
}

#[test]
fn one_default_hybrid_run_does_the_work_it_did() {
    let c = counted(&noisy(), &Gains::default(), &RequirementSet::default());
    assert_eq!(by_part(&c), PINNED_HYBRID);
    // Stage shapes: every RK4 stage evaluates the same model, every
    // sample the same sensor.
    let s = noisy();
    let (samples, steps) = (s.samples() as u64, (s.samples() * s.substeps as usize) as u64);
    assert_eq!(c.part(Part::Sensor).total() % samples, 0);
    assert_eq!(c.part(Part::Integrator).total() % steps, 0);
    assert_eq!(c.part(Part::Requirements).total(), 0, "no requirement, no work");
}

#[test]
fn each_design_and_the_requirements_do_the_work_they_did() {
    let seek = |g: Gains| g.with("seek_speed", 0.005);
    let short = Scenario { a3: 0.998, ..noisy() };
    let none = RequirementSet::default();
    let list = [
        ("admittance", counted(&noisy(), &design_gains("admittance"), &none)),
        ("impedance", counted(&noisy(), &design_gains("impedance"), &none)),
        ("hybrid-seek", counted(&short, &seek(Gains::default()), &none)),
        ("admittance-seek", counted(&short, &design_gains("admittance-seek"), &none)),
        ("three requirements", counted(&noisy(), &Gains::default(), &example_requirements())),
    ];
    let got: Vec<(&str, u64)> = list.iter().map(|(n, c)| (*n, c.total().total())).collect();
    assert_eq!(got, PINNED_OTHERS);
}

/// One default hybrid run: 254 operations per RK4 stage (80 000 stages, and
/// the pose of the last state), 74 per RK4 step's combinations, 9 per
/// sample for the sensor and 80 for the controller, 51 per grid point for
/// the metrics and the divergence test.
const PINNED_HYBRID: [(&str, u64); 8] = [
    ("setup", 7),
    ("dynamics", 20_320_108),
    ("integrator", 1_480_000),
    ("sensor", 90_000),
    ("controller", 800_000),
    ("reference", 0),
    ("metrics", 1_020_091),
    ("requirements", 0),
];

/// The other designs, the seeking reference of a link 2 mm short, and the
/// three example requirements of REQUIREMENTS.md (their signals and atoms at
/// every grid point, and their operators evaluated in the lanes as the values
/// arrive; a window of `w` samples three operations per sample, taken in
/// blocks of `w` as they arrive; the controller's signals only when a
/// requirement reads them).
const PINNED_OTHERS: [(&str, u64); 5] = [
    ("admittance", 25_093_922),
    ("impedance", 24_280_196),
    ("hybrid-seek", 27_014_150),
    ("admittance-seek", 27_800_723),
    ("three requirements", 24_218_153),
];
