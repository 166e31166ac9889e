//! The kernel against the machine's limit: for each SIMD path the CPU has,
//! the peak double-precision operations per second of one core
//! (`sim::peak`: independent multiply and add chains, no FMA), the kernel's
//! runs per second on a batch of sixteen default runs (the `batch`
//! benchmark's batch), the lane operations one run does (`sim::count_operations`)
//! and so the operations per second the kernel achieves and its fraction of
//! the peak. Then the operations of one default run by part of the kernel
//! and by design.
//!
//! The paths are measured alternately, `ROUNDS` rounds, and each figure is
//! the median of its rounds (the machines this runs on drift).
//!
//! `cargo bench --bench peak`

mod common;

use std::time::Instant;

use common::{Batch, design_gains, example_requirements, noisy};
use forcesweep::control::Gains;
use forcesweep::model::Scenario;
use forcesweep::model::counted::{Counts, Ops, Part};
use forcesweep::requirement::RequirementSet;
use forcesweep::sim::peak::arithmetic_chains;
use forcesweep::sim::{BATCH, Reference, SimdPath, count_operations};
use forcesweep::study::sampling::{NOISE_STREAM, stream};
use forcesweep::study::{NoProgress, Plan, Study, run_range};

const ROUNDS: usize = 9;

fn main() {
    // `cargo test` runs benchmarks once in test mode: only check they run.
    let quick = std::env::args().any(|a| a == "--test");
    let paths: Vec<SimdPath> = SimdPath::ALL.into_iter().filter(|p| p.available()).collect();
    let default = counts(&noisy(), &Gains::default(), &RequirementSet::default());
    let rounds = if quick { 1 } else { ROUNDS };

    let batch = Batch::new(noisy(), Gains::default(), RequirementSet::default());
    let with_reqs = Batch::new(noisy(), Gains::default(), example_requirements());
    let mut peak: Vec<Vec<f64>> = vec![Vec::new(); paths.len()];
    let mut runs: Vec<Vec<f64>> = vec![Vec::new(); paths.len()];
    let mut reqs: Vec<Vec<f64>> = vec![Vec::new(); paths.len()];
    let reps = if quick { 1 } else { 8 };
    let rate = |b: &Batch, p: SimdPath| {
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(b.run(p));
        }
        (reps * BATCH) as f64 / t.elapsed().as_secs_f64()
    };
    for _ in 0..rounds {
        for (i, &p) in paths.iter().enumerate() {
            peak[i].push(peak_rate(p, if quick { 1_000 } else { 20_000_000 }));
            runs[i].push(rate(&batch, p));
            reqs[i].push(rate(&with_reqs, p));
        }
    }

    let per_run = default.total();
    println!(
        "One core, default scenario (10 s, T_c = 1 ms, substeps = 2, stiffness noise on), hybrid, median of {rounds} rounds:\n"
    );
    println!(
        "| path | peak (Gop/s) | runs/s | lane operations per run | arithmetic per run | achieved arithmetic (Gop/s) | of peak |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (i, p) in paths.iter().enumerate() {
        let (pk, rs) = (median(&mut peak[i]), median(&mut runs[i]));
        let achieved = per_run.arithmetic() as f64 * rs;
        println!(
            "| `{p}` | {:.1} | {rs:.0} | {:.2} M | {:.2} M | {:.2} | {:.0} % |",
            pk / 1e9,
            per_run.total() as f64 / 1e6,
            per_run.arithmetic() as f64 / 1e6,
            achieved / 1e9,
            100.0 * achieved / pk,
        );
    }

    println!("\nThe same batches with REQUIREMENTS.md's three example requirements:\n");
    println!("| path | runs/s without | runs/s with | with / without |");
    println!("|---|---|---|---|");
    for (i, p) in paths.iter().enumerate() {
        let (a, b) = (median(&mut runs[i]), median(&mut reqs[i]));
        println!("| `{p}` | {a:.0} | {b:.0} | {:.2} |", b / a);
    }

    println!(
        "\nOperations of one default hybrid run by part (thousands; per unit: the part's total over its count):\n"
    );
    println!("| part | + − | × | ÷ | √ | compare | other | total | per unit |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let s = noisy();
    let (samples, grid) = (s.samples() as f64, (s.samples() * s.substeps as usize + 1) as f64);
    let stages = (s.samples() * s.substeps as usize * 4) as f64;
    for part in Part::ALL {
        let o = default.part(part);
        let unit = match part {
            Part::Dynamics => format!("{:.0} per RK4 stage", o.total() as f64 / stages),
            Part::Integrator => format!("{:.0} per step", o.total() as f64 / (grid - 1.0)),
            Part::Sensor | Part::Controller => format!("{:.0} per sample", o.total() as f64 / samples),
            Part::Reference | Part::Metrics | Part::Requirements => {
                format!("{:.1} per grid point", o.total() as f64 / grid)
            }
            Part::Setup => format!("{} per run", o.total()),
        };
        row(part.name(), &o, &unit);
    }
    row("**all**", &per_run, "");

    println!("\nOne default run per design, and with REQUIREMENTS.md's three example requirements (thousands):\n");
    println!("| run | + − | × | ÷ | √ | compare | other | total | against hybrid |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let base = per_run.total() as f64;
    for name in ["hybrid", "admittance", "impedance", "hybrid-seek", "admittance-seek", "impedance-seek"] {
        let a3 = if name.ends_with("-seek") { 0.998 } else { 1.0 };
        let c = counts(&Scenario { a3, ..noisy() }, &design_gains(name), &RequirementSet::default()).total();
        row(name, &c, &format!("{:.2}×", c.total() as f64 / base));
    }
    let c = counts(&noisy(), &Gains::default(), &example_requirements()).total();
    row("hybrid, three requirements", &c, &format!("{:.2}×", c.total() as f64 / base));

    study_against_kernel(if quick { 1 } else { ROUNDS });
}

/// `benches/speed.toml` (2000 default runs), one thread, three ways,
/// alternated: its runs as bare kernel batches, `run_range` in memory
/// (sampling, batching and rows too), and `forcesweep run` end to end
/// (start-up, chunks, runs.parquet, summary.parquet, manifest).
fn study_against_kernel(rounds: usize) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/speed.toml");
    let text = std::fs::read_to_string(path).expect("benches/speed.toml");
    let study = Study::parse(&text, path).expect("a valid study");
    let plan = Plan::new(&study);
    let n = study.total_runs();
    let batch = Batch::new(noisy(), Gains::default(), RequirementSet::default());
    let active = SimdPath::active();
    let out = std::env::temp_dir().join(format!("forcesweep-speed-{}", std::process::id()));
    let (mut kernel, mut memory, mut run) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds {
        let t = Instant::now();
        for _ in 0..n.div_ceil(BATCH as u64) {
            std::hint::black_box(batch.run(active));
        }
        kernel.push(n as f64 / t.elapsed().as_secs_f64());
        let t = Instant::now();
        std::hint::black_box(run_range(&study, &plan, 0..n, 1, &NoProgress).expect("the runs"));
        memory.push(n as f64 / t.elapsed().as_secs_f64());
        let t = Instant::now();
        let status = std::process::Command::new(env!("CARGO_BIN_EXE_forcesweep"))
            .args(["run", path, "--threads", "1", "--no-report", "--quiet", "--force", "--out"])
            .arg(&out)
            .status()
            .expect("forcesweep runs");
        assert!(status.success(), "forcesweep run {path}: {status}");
        run.push(n as f64 / t.elapsed().as_secs_f64());
    }
    let _ = std::fs::remove_dir_all(&out);
    let k = median(&mut kernel);
    println!(
        "\nA study against its kernel: benches/speed.toml ({n} runs), one thread, `{active}` path, median of {rounds} rounds:\n"
    );
    println!("| what | runs/s | of the kernel |");
    println!("|---|---|---|");
    println!("| the runs as kernel batches | {k:.0} | 1 |");
    let m = median(&mut memory);
    println!("| `run_range` in memory (sampling, batching, rows) | {m:.0} | {:.2} |", m / k);
    let r = median(&mut run);
    println!("| `forcesweep run` end to end | {r:.0} | {:.2} |", r / k);
}

/// The operations of one run of `s` under `g` (noise stream of run 0).
fn counts(s: &Scenario, g: &Gains, reqs: &RequirementSet) -> Counts {
    let r = Reference::new(s).expect("the default reference");
    let (out, c) = count_operations(s, g, &r, stream(0, NOISE_STREAM), reqs);
    assert!(!out.diverged(), "the counted run completes");
    c
}

/// Lane operations per second of `rounds` rounds of the chains on `path`.
fn peak_rate(path: SimdPath, rounds: u64) -> f64 {
    let t = Instant::now();
    let (ops, sum) = arithmetic_chains(path, rounds);
    let secs = t.elapsed().as_secs_f64();
    std::hint::black_box(sum);
    ops as f64 / secs
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn row(name: &str, o: &Ops, last: &str) {
    let k = |x: u64| format!("{:.1}", x as f64 / 1e3);
    println!(
        "| {name} | {} | {} | {} | {} | {} | {} | {} | {last} |",
        k(o.add),
        k(o.mul),
        k(o.div),
        k(o.sqrt),
        k(o.cmp),
        k(o.other),
        k(o.total())
    );
}
