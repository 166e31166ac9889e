//! Runs per second at the default scenario (10 s, T_c = 1 ms, substeps = 2,
//! stiffness noise on): one scalar run, a batch of sixteen runs on each SIMD
//! path the CPU has (`batch(avx512|avx2|portable)`: one sixteen-lane kernel
//! call on AVX-512, four four-lane ones otherwise; runs/s on one core),
//! and a study on 1 and 2 threads on the path chosen at start-up; and one
//! scalar run and one batch per path with every kind of controller
//! uncertainty on (`*_mismatch`: the controller computes its own model terms,
//! delays, filters and limits).
//!
//! `design(...)`: a batch of sixteen runs per controller design on the
//! fastest path (the design's own gains of studies/designs.toml; `*-seek`
//! with a link 2 mm short, so the reference creeps to the wall and every
//! sample after 1 s needs the inverse kinematics of a moved reference).
//!
//! `batch_requirements(path)`: the `batch` benchmark with REQUIREMENTS.md's
//! three example requirements evaluated in the lanes, against `batch`.
//!
//! `own_law(path)`: the `batch` benchmark under `examples/own_law.rs`'s
//! deadband law (a law of your own through `ControlLaw`), against `batch`.
//!
//! `cargo bench --bench throughput`

use divan::counter::ItemsCount;
use divan::{Bencher, black_box};
use forcesweep::control::Gains;
use forcesweep::model::Scenario;
use forcesweep::requirement::RequirementSet;
use forcesweep::sim::{BATCH, Reference, SimdPath, simulate};
use forcesweep::study::sampling::{NOISE_STREAM, stream};
use forcesweep::study::{NoProgress, Plan, Study, run_range};

mod common;
#[allow(dead_code)]
#[path = "../examples/own_law.rs"]
mod example;

use common::{design_gains, example_requirements, noisy};

fn main() {
    example::register();
    divan::main();
}

/// Latency of one run on the scalar path.
#[divan::bench(sample_count = 20)]
fn single_run_scalar(b: Bencher) {
    let s = noisy();
    let g = Gains::default();
    let r = Reference::new(&s).unwrap();
    b.counter(ItemsCount::new(1usize)).bench(|| simulate(black_box(&s), &g, &r, stream(1, NOISE_STREAM), None));
}

/// The default scenario with an unknown payload, a link 3 mm long, a
/// delayed, filtered, biased sensor and torque limits.
fn mismatched() -> Scenario {
    Scenario {
        m3: 1.5,
        a3: 1.003,
        sensor_delay: 2,
        force_filter_time_constant: 0.005,
        force_bias: 0.1,
        torque_limit: [60.0, 80.0, 20.0],
        ..noisy()
    }
}

/// Latency of one run with controller uncertainty on, scalar path.
#[divan::bench(sample_count = 20)]
fn single_run_scalar_mismatch(b: Bencher) {
    let s = mismatched();
    let g = Gains::default();
    let r = Reference::new(&s).unwrap();
    b.counter(ItemsCount::new(1usize)).bench(|| simulate(black_box(&s), &g, &r, stream(1, NOISE_STREAM), None));
}

/// The SIMD paths this CPU has (the others are not benchmarked).
fn paths() -> Vec<&'static str> {
    SimdPath::ALL.into_iter().filter(|p| p.available()).map(SimdPath::name).collect()
}

/// [`BATCH`] runs on `path`'s lanes: the four wall stiffnesses of the former
/// four-lane benchmark, four times.
fn bench_batch(b: Bencher, path: &str, scenario: fn() -> Scenario) {
    let path = SimdPath::parse(path).expect("a path name");
    bench_lanes(b, path, scenario(), &Gains::default());
}

/// [`BATCH`] runs of `base` on four wall stiffnesses, four times, with
/// gains `g`, in one call on `path`'s lanes.
fn bench_lanes(b: Bencher, path: SimdPath, base: Scenario, g: &Gains) {
    let batch = common::Batch::new(base, g.clone(), RequirementSet::default());
    b.counter(ItemsCount::new(BATCH)).bench(|| batch.run(path));
}

/// [`BATCH`] runs on SIMD lanes with the three example requirements, per
/// path (compare with `batch`).
#[divan::bench(args = paths(), sample_count = 20)]
fn batch_requirements(b: Bencher, path: &str) {
    let path = SimdPath::parse(path).expect("a path name");
    let batch = common::Batch::new(noisy(), Gains::default(), example_requirements());
    b.counter(ItemsCount::new(BATCH)).bench(|| batch.run(path));
}

/// [`BATCH`] mismatched runs on SIMD lanes, per path.
#[divan::bench(args = paths(), sample_count = 20)]
fn batch_mismatch(b: Bencher, path: &str) {
    bench_batch(b, path, mismatched);
}

/// [`batch`] under the deadband law of `examples/own_law.rs`.
#[divan::bench(args = paths(), sample_count = 20)]
fn own_law(b: Bencher, path: &str) {
    let path = SimdPath::parse(path).expect("a path name");
    let g = Gains { name: "deadband".into(), own_law: Some("deadband".into()), ..Gains::default() };
    bench_lanes(b, path, noisy(), &g);
}

/// [`BATCH`] runs in lock-step on SIMD lanes, per path.
#[divan::bench(args = paths(), sample_count = 20)]
fn batch(b: Bencher, path: &str) {
    bench_batch(b, path, noisy);
}

/// [`BATCH`] runs of one design on the fastest SIMD path.
#[divan::bench(args = ["hybrid", "admittance", "impedance", "hybrid-seek", "admittance-seek", "impedance-seek"], sample_count = 20)]
fn design(b: Bencher, name: &str) {
    let a3 = if name.ends_with("-seek") { 0.998 } else { 1.0 };
    bench_lanes(b, SimdPath::detect(), Scenario { a3, ..noisy() }, &design_gains(name));
}

const STUDY: &str = r#"
[study]
name = "bench"
seed = 1
runs = 64
[vary.wall_stiffness]
uniform = [6000.0, 60000.0]
[vary.stiffness_noise_std]
uniform = [0.0, 1000.0]
"#;

/// A 64-run study (reference shared, SIMD batches on the path chosen at
/// start-up, rayon) on 1 and 2 threads.
#[divan::bench(args = [1, 2], sample_count = 10)]
fn study_throughput(b: Bencher, threads: usize) {
    let study = Study::parse(STUDY, "bench.toml").unwrap();
    let plan = Plan::new(&study);
    b.counter(ItemsCount::new(study.total_runs() as usize))
        .bench(|| run_range(&study, &plan, 0..study.total_runs(), threads, &NoProgress).unwrap());
}
