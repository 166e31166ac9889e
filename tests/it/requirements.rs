//! Requirements over time (REQUIREMENTS.md section 1): the robustness the
//! kernel computes in its lanes against a scalar evaluator written straight
//! from the definitions, on random and simulated signals; the consistency
//! with the metrics; the study file's refusals; the tables.

use forcesweep::control::Gains;
use forcesweep::model::Scenario;
use forcesweep::requirement::eval::{atoms_of, naive};
use forcesweep::requirement::{Program, Requirement, RequirementSet, Signal, parse};
use forcesweep::sim::{Reference, RunInput, SimdPath, simulate_batch_on_with, simulate_signals, simulate_with};
use forcesweep::study::sampling::{NOISE_STREAM, stream};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{SEED_GAINS, StudyText, UNIT_KP_GAINS, assert_refused, run_in, study_file, text};

fn set(formulas: &[&str]) -> RequirementSet {
    RequirementSet::new(
        formulas.iter().enumerate().map(|(i, f)| Requirement::new(&format!("r{i}"), f, None).unwrap()).collect(),
    )
}

fn seed_gains() -> Gains {
    let mut g = Gains::default();
    for (k, v) in [("force_kp", 0.5), ("force_ki", 0.5), ("force_kd", 50.0)] {
        assert!(g.set(k, v));
    }
    g
}

/// A random formula of the grammar, as text: at most `temporal` nested
/// temporal operators, windows within `[0, span]` s.
fn formula(rng: &mut ChaCha8Rng, depth: u32, temporal: u32, span: f64) -> String {
    let signals = ["t", "f", "e", "F_d", "pen", "v", "fhat", "engaged", "q1_err", "q3_err", "d2_err", "u1", "u2", "u3"];
    let num = |rng: &mut ChaCha8Rng| -> String {
        let v: f64 = rng.random_range(-50.0..50.0);
        format!("{:.3}", v.abs())
    };
    let expr = |rng: &mut ChaCha8Rng| -> String {
        let s = signals[rng.random_range(0..signals.len())];
        match rng.random_range(0..6) {
            0 => format!("abs({s} - {})", num(rng)),
            1 => format!("-{s} * 2"),
            2 => format!("({s} + {}) / 4", num(rng)),
            3 => num(rng),
            _ => s.to_string(),
        }
    };
    let atom = |rng: &mut ChaCha8Rng| -> String {
        let op = ["<", "<=", ">", ">="][rng.random_range(0..4)];
        format!("{} {op} {}", expr(rng), expr(rng))
    };
    if depth == 0 {
        return atom(rng);
    }
    let window = |rng: &mut ChaCha8Rng| -> String {
        if rng.random_bool(0.2) {
            return String::new();
        }
        let a: f64 = rng.random_range(0.0..span);
        let b: f64 = a + rng.random_range(0.0..span);
        format!("[{a:.4}, {b:.4}]")
    };
    let sub = |rng: &mut ChaCha8Rng, t: u32| formula(rng, depth - 1, t, span);
    match rng.random_range(0..9) {
        0 => format!("not {}", sub(rng, temporal)),
        1 => format!("({} and {})", sub(rng, temporal), sub(rng, temporal)),
        2 => format!("({} or {})", sub(rng, temporal), sub(rng, temporal)),
        3 => format!("({} -> {})", sub(rng, temporal), sub(rng, temporal)),
        4 => format!("rose({})", sub(rng, temporal)),
        5 | 6 if temporal > 0 => format!("always{} {}", window(rng), sub(rng, temporal - 1)),
        7 | 8 if temporal > 0 => format!("eventually{} {}", window(rng), sub(rng, temporal - 1)),
        _ => atom(rng),
    }
}

/// The kernel's way (atoms as stack code, van Herk windows) and the
/// definitions agree bit for bit on random signals, with ties, infinities
/// of empty windows and every operator.
#[test]
fn the_evaluator_is_the_definition_on_random_signals() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for case in 0..300 {
        let n = rng.random_range(1..80);
        let h = [0.01, 0.005, 0.02][case % 3];
        // Few distinct values, so ties are common.
        let signals: Vec<Vec<f64>> = (0..Signal::ALL.len())
            .map(|_| (0..=n).map(|_| f64::from(rng.random_range(-4i32..5)) * 0.5).collect())
            .collect();
        let text = formula(&mut rng, 4, 2, 0.3);
        let f = parse(&text).unwrap_or_else(|e| panic!("{text}: {e}"));
        let p = Program::compile([&f]);
        let got = p.evaluate(&atoms_of(&p, &signals), h)[0].rho;
        let want = naive(&f, &signals, h, 0) + 0.0;
        assert_eq!(got.to_bits(), want.to_bits(), "{text}: {got} vs {want}");
        // A double negation changes no bit.
        let g = parse(&format!("not not ({text})")).unwrap();
        let q = Program::compile([&g]);
        assert_eq!(q.evaluate(&atoms_of(&q, &signals), h)[0].rho.to_bits(), got.to_bits(), "{text}");
    }
}

/// Short runs of the seed and a few uncertain scenarios.
fn scenarios() -> Vec<Scenario> {
    let mut out = Vec::new();
    for (i, k) in [6000.0, 20000.0, 45000.0, 60000.0].into_iter().enumerate() {
        let mut s = Scenario { duration: 0.9, wall_stiffness: k, ..Scenario::default() };
        s.force_noise_std = 0.1 * i as f64;
        s.stiffness_noise_std = 300.0 * i as f64;
        s.a3 = 1.0 + 0.0005 * i as f64;
        s.sensor_delay = i as u32;
        s.force_bias = 0.05 * i as f64;
        out.push(s);
    }
    out
}

/// On simulated signals, the robustness recorded in the kernel's lanes is
/// the scalar definition on the run's own grid signals, for random
/// formulas; and every SIMD path gives the scalar bits.
#[test]
fn the_kernel_gives_the_definition_on_simulated_signals_on_every_path() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let scen = scenarios();
    let gains = seed_gains();
    let texts: Vec<String> = (0..24).map(|_| formula(&mut rng, 3, 2, 0.25)).collect();
    let mut all: Vec<&str> = texts.iter().map(String::as_str).collect();
    all.extend(["always[0.6, 0.9] abs(f - F_d) < 0.5", "eventually[0, 0.7] f > 1", "always v < 100 and u2 > -500"]);
    let reqs = set(&all);
    for (i, s) in scen.iter().enumerate() {
        let reference = Reference::new(s).unwrap();
        let (out, signals) = simulate_signals(s, &gains, &reference, stream(i as u64, NOISE_STREAM));
        assert!(!out.diverged());
        assert_eq!(signals[0].len(), s.samples() * s.substeps as usize + 1, "one value per grid point");
        let scalar = simulate_with(s, &gains, &reference, stream(i as u64, NOISE_STREAM), None, &reqs);
        assert_eq!(scalar.metrics, out.metrics, "recording the signals changes no metric");
        for (k, r) in reqs.list().iter().enumerate() {
            let want = naive(&r.formula, &signals, s.step(), 0) + 0.0;
            assert_eq!(scalar.requirements[k].to_bits(), want.to_bits(), "{}: {}", r.text, scalar.requirements[k]);
        }
    }
    // Sixteen runs (four scenarios × four seeds) on every path.
    let s0 = &scen[0];
    let reference = Reference::new(s0).unwrap();
    let alike: Vec<Scenario> =
        (0..16).map(|j| Scenario { wall_stiffness: 6000.0 + 3000.0 * j as f64, ..s0.clone() }).collect();
    let want: Vec<_> = alike
        .iter()
        .enumerate()
        .map(|(j, s)| simulate_with(s, &gains, &reference, stream(100 + j as u64, NOISE_STREAM), None, &reqs))
        .collect();
    for path in SimdPath::ALL.into_iter().filter(|p| p.available()) {
        for n in [16, 11, 5, 3] {
            let inputs: Vec<RunInput> = alike[..n]
                .iter()
                .enumerate()
                .map(|(j, s)| RunInput { scenario: s, gains: &gains, rng: stream(100 + j as u64, NOISE_STREAM) })
                .collect();
            let got = simulate_batch_on_with(path, &inputs, &reference, &reqs);
            for (j, o) in got.iter().enumerate() {
                assert_eq!(o, &want[j], "{path}, {n} runs, lane {j}");
            }
        }
    }
}

/// REQUIREMENTS.md's consistency: with `ss_window = 2`, `duration = 10`,
/// `always[8, 10] abs(e) <= 0.5` is `0.5 − ss_error_max_abs` and `always f
/// <= 80` is `80 − peak_force`, exactly.
#[test]
fn requirements_agree_with_the_metrics_exactly() {
    let reqs = set(&["always[8, 10] abs(e) <= 0.5", "always f <= 80", "not not always f <= 80"]);
    let g = seed_gains();
    for (i, k) in [6000.0, 30000.0, 60000.0].into_iter().enumerate() {
        let s = Scenario { wall_stiffness: k, force_noise_std: 0.2 * i as f64, ..Scenario::default() };
        assert_eq!((s.duration, s.ss_window), (10.0, 2.0));
        let reference = Reference::new(&s).unwrap();
        let o = simulate_with(&s, &g, &reference, stream(i as u64, NOISE_STREAM), None, &reqs);
        let m = &o.metrics;
        assert_eq!(o.requirements[0].to_bits(), (0.5 - m.ss_error_max_abs.unwrap()).to_bits(), "k = {k}");
        assert_eq!(o.requirements[1].to_bits(), (80.0 - m.peak_force.unwrap()).to_bits(), "k = {k}");
        assert_eq!(o.requirements[2].to_bits(), o.requirements[1].to_bits());
    }
}

/// `simulate --requirement` prints `req_<i> ρ t` after the metrics.
#[test]
fn simulate_prints_each_requirement_with_the_time_that_decides_it() {
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(
        dir.path(),
        &["simulate", "--requirement", "always f <= 80", "--requirement", "always[8, 10] abs(e) <= 0.5"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let value = |key: &str| -> String {
        out.lines().find_map(|l| l.strip_prefix(key)).map(|v| v.trim().to_string()).unwrap_or_default()
    };
    let peak: f64 = value("peak_force").parse().unwrap();
    let ss: f64 = value("ss_error_max_abs").parse().unwrap();
    let r1: Vec<&str> = out.lines().find(|l| l.starts_with("req_1 ")).unwrap().split(' ').collect();
    assert_eq!(r1.len(), 3, "{out}");
    assert_eq!(r1[1].parse::<f64>().unwrap(), 80.0 - peak);
    let t: f64 = r1[2].parse().unwrap();
    assert!(t > 0.5 && t < 1.0, "the peak follows first contact: {t}");
    let r2: Vec<&str> = out.lines().find(|l| l.starts_with("req_2 ")).unwrap().split(' ').collect();
    assert_eq!(r2[1].parse::<f64>().unwrap(), 0.5 - ss);
    let bad = run_in(dir.path(), &["simulate", "--requirement", "always[1.5, 10] f <"]);
    assert_eq!(bad.status.code(), Some(2), "{}", text(&bad));
    assert!(text(&bad).contains("column 20: expected a number or a signal after '<'"), "{}", text(&bad));
}

fn study_with(reqs: &str) -> String {
    StudyText::new("req")
        .seed(5)
        .runs(12)
        .scenario("duration", 2.0)
        .scenario("ss_window", 0.5)
        .scenario("force_noise_std", 0.05)
        .vary_uniform("wall_stiffness", 6000.0, 60000.0)
        .vary_uniform("a3", 0.998, 1.002)
        .gains(SEED_GAINS)
        .gains(UNIT_KP_GAINS)
        .tolerance("ss_error_max_abs", 2.0)
        .table(reqs)
        .build()
}

/// Every refusal of REQUIREMENTS.md: one line naming the file, the
/// requirement and the reason, before any run, for every command that reads
/// a study.
#[test]
fn bad_requirements_are_refused_before_any_run() {
    let dir = tempfile::tempdir().unwrap();
    let req = |name: &str, f: &str| format!("[[requirement]]\nname = \"{name}\"\nformula = \"{f}\"\n");
    let cases = vec![
        (
            study_with(&req("hold", "always[1.5, 10] f <")),
            "requirement.hold",
            "formula: column 20: expected a number or a signal after '<'",
        ),
        (
            study_with(&req("hold", "always force < 1")),
            "requirement.hold",
            "unknown signal 'force'; the known signals are t, f, e, F_d",
        ),
        (study_with(&req("hold", "always[2, 1] f < 1")), "requirement.hold", "a > b"),
        (study_with(&req("hold", "always[-1, 1] f < 1")), "requirement.hold", "negative bound"),
        (study_with(&req("late", "always[2, 3] f < 100")), "requirement.late", "starts at or after the run's duration"),
        (study_with(&req("late", "f > 1 and eventually[2.5, 3] f < 100")), "requirement.late", "starts at or after"),
        (study_with(&(req("a", "f < 100") + &req("a", "f < 90"))), "requirement.a", "names two requirements"),
        (study_with(&req("bad name", "f < 100")), "requirement[0].name", "letters, digits"),
        (
            study_with("[[requirement]]\nname = \"x\"\nformula = \"f < 1\"\nscale = 0\n"),
            "requirement.x.scale",
            "must be > 0",
        ),
        (
            study_with("[[requirement]]\nname = \"x\"\nformla = \"f < 1\"\n"),
            "requirement[0].formla",
            "did you mean `formula`",
        ),
        (study_with("[[requirement]]\nname = \"x\"\n"), "requirement.x", "formula: missing"),
    ];
    assert_refused(dir.path(), cases, &[&["run", "bad.toml", "--out", "out"], &["check", "bad.toml", "--out", "out"]]);
}

/// A study with requirements: `req_<name>` columns (null where a run did not
/// complete), `pass` the tolerance and every requirement, the summary's
/// failure and robustness columns, the resolved study reloading to the same
/// hash, and `rerun` reproducing a row's robustness.
#[test]
fn a_study_with_requirements_writes_them_in_every_table() {
    let dir = tempfile::tempdir().unwrap();
    let reqs = "[[requirement]]\nname = \"touch\"\nformula = \"eventually[0, 1.2] f > 1\"\n\n\
                [[requirement]]\nname = \"hold\"\nformula = \"always[1.5, 2] abs(e) <= 0.3\"\nscale = 0.3\n";
    let path = study_file(dir.path(), "req.toml", &study_with(reqs));
    let o = run_in(dir.path(), &["run", path.to_str().unwrap(), "--out", "out", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let runs = forcesweep::output::read_parquet(&dir.path().join("out/runs.parquet")).unwrap();
    let names: Vec<String> = runs.get_column_names().iter().map(|n| n.to_string()).collect();
    let at = |n: &str| names.iter().position(|c| c == n).unwrap_or_else(|| panic!("{n} in {names:?}"));
    assert!(
        at("contact_losses") < at("req_touch") && at("req_touch") < at("req_hold") && at("req_hold") < at("diverged")
    );
    let col = |n: &str| runs.column(n).unwrap().f64().unwrap().clone();
    let (touch, hold, ss) = (col("req_touch"), col("req_hold"), col("ss_error_max_abs"));
    let pass = runs.column("pass").unwrap().bool().unwrap().clone();
    let diverged = runs.column("diverged").unwrap().bool().unwrap().clone();
    let contact = col("contact_time");
    // Each failing run counted once: diverged, never touched, the bound,
    // then the first requirement it breaks (file order), per gain set.
    let mut broke = [[0u64; 2]; 2];
    for i in 0..runs.height() {
        if diverged.get(i) == Some(true) {
            assert!(touch.get(i).is_none() && hold.get(i).is_none());
            assert_eq!(pass.get(i), Some(false));
            continue;
        }
        let (t, h) = (touch.get(i).unwrap(), hold.get(i).unwrap());
        let tol_ok = ss.get(i).is_some_and(|v| v.abs() <= 2.0);
        assert_eq!(pass.get(i), Some(tol_ok && t >= 0.0 && h >= 0.0), "row {i}");
        if contact.get(i).is_none() || !tol_ok {
            continue;
        }
        if t < 0.0 {
            broke[i % 2][0] += 1;
        } else if h < 0.0 {
            broke[i % 2][1] += 1;
        }
    }
    assert!(pass.iter().any(|p| p == Some(true)), "some runs pass");
    assert!(broke.iter().flatten().sum::<u64>() > 0, "some runs break a requirement: {broke:?}");
    let summary = forcesweep::output::read_parquet(&dir.path().join("out/summary.parquet")).unwrap();
    for c in ["broke_req_touch", "broke_req_hold", "req_touch_min", "req_touch_p5", "req_touch_p50", "req_hold_p50"] {
        assert!(summary.column(c).is_ok(), "{c}");
    }
    for (k, c) in ["broke_req_touch", "broke_req_hold"].into_iter().enumerate() {
        let got: Vec<u64> = summary.column(c).unwrap().u64().unwrap().iter().take(2).map(|v| v.unwrap()).collect();
        assert_eq!(got, vec![broke[0][k], broke[1][k]], "{c}");
    }
    let min = summary.column("req_hold_min").unwrap().f64().unwrap().get(0).unwrap();
    let want = (0..runs.height()).step_by(2).filter_map(|i| hold.get(i)).fold(f64::INFINITY, f64::min);
    assert_eq!(min, want, "the seed gains' least robustness");
    // The folder's resolved study reads back to the same study (its hash
    // checks out), and a re-simulated row reproduces its robustness.
    // `rerun` prints each ρ as the table holds it, with its deciding sample
    // and the window it came from.
    for run in [0usize, 3, 7] {
        let rerun = run_in(dir.path(), &["rerun", "out", "--run", &run.to_string()]);
        assert!(rerun.status.success(), "{}", text(&rerun));
        let out = text(&rerun);
        for (name, col, window) in [("req_touch", &touch, "[0, 1.2]"), ("req_hold", &hold, "[1.5, 2]")] {
            let line = out.lines().find(|l| l.starts_with(name)).unwrap_or_else(|| panic!("{name} in\n{out}"));
            let rho: f64 = line[name.len()..].split_whitespace().next().unwrap().parse().unwrap();
            match col.get(run) {
                Some(want) => assert_eq!(rho.to_bits(), want.to_bits(), "{line}"),
                None => continue,
            }
            assert!(line.contains(&format!("of the window {window} s)")), "{line}");
        }
    }
}
