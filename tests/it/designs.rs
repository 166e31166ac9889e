//! Controller designs and the guarded approach: MODEL.md's known answers,
//! the bits they must not change, lanes against the scalar path with mixed
//! designs, the refusals, and every gain field through study file, flag and
//! reproduce line.

use clap::Parser;
use forcesweep::cli::{Cli, Command};
use forcesweep::control::{Design, GAIN_FIELDS, Gains};
use forcesweep::metrics::Metric;
use forcesweep::model::Scenario;
use forcesweep::search::simulate_args;
use forcesweep::sim::{Reference, RunInput, SimdPath, TraceRow, simulate, simulate_batch_on, simulate_scenario};
use forcesweep::study::sampling::{NOISE_STREAM, stream};
use forcesweep::study::{NoProgress, Plan, Study, run_one, run_range};
use proptest::prelude::*;

use crate::common::{StudyText, UNIT_KP_GAINS, run_in, study_file, text};

fn metric(s: &Scenario, g: &Gains, name: &str) -> f64 {
    let o = simulate_scenario(s, g, stream(1, NOISE_STREAM), None);
    assert!(!o.diverged(), "{name}: diverged");
    o.metrics.get(Metric::from_name(name).expect("a metric")).unwrap_or(f64::NAN)
}

fn seed_wall() -> Scenario {
    Scenario::default()
}

fn soft_wall() -> Scenario {
    Scenario { wall_stiffness: 6000.0, ..Scenario::default() }
}

fn admittance() -> Gains {
    Gains::of(Design::Admittance, "a").with("admittance_mass", 20.0).with("admittance_damping", 3000.0)
}

fn impedance() -> Gains {
    Gains::of(Design::Impedance, "i")
        .with("impedance_mass", 2.0)
        .with("impedance_stiffness", 200.0)
        .with("impedance_damping", 40.0)
}

fn unit_kp() -> Gains {
    Gains::hybrid("unit-kp", [50.0, 1.0, 1.0, 5.0, 200.0])
}

#[test]
fn model_md_known_answers_of_the_designs() {
    // admittance M_a = 20, B_a = 3000: ss_error_max_abs ≈ 0.26 N at the seed
    // wall, ≈ 0.20 N at k = 6000 N/m.
    let a = metric(&seed_wall(), &admittance(), "ss_error_max_abs");
    assert!((a - 0.26).abs() < 0.01, "admittance at the seed wall: {a}");
    let a = metric(&soft_wall(), &admittance(), "ss_error_max_abs");
    assert!((a - 0.20).abs() < 0.01, "admittance at 6000 N/m: {a}");
    // impedance M_i = 2, K_i = 200, B_i = 40: ss_error_mean ≈ −1.12 N at
    // k = 6000 N/m and a peak of about 72.7 N at the seed wall.
    let m = metric(&soft_wall(), &impedance(), "ss_error_mean");
    assert!((m + 1.12).abs() < 0.01, "impedance ss_error_mean at 6000 N/m: {m}");
    let p = metric(&seed_wall(), &impedance(), "peak_force");
    assert!((p - 72.7).abs() < 0.1, "impedance peak at the seed wall: {p}");
    // The equilibrium f_n = F_d + K_i (x_r − x), by hand: −1.16 N at 6000 N/m
    // with x_r = x_w + δ_ref (the y sweep moves it a little).
    let (fd, k, kmodel, ki) = (40.0, 6000.0, 60000.0, 200.0);
    let f = (fd + ki * fd / kmodel) / (1.0 + ki / k);
    assert!((m - (f - fd)).abs() < 0.06, "{m} against the static equilibrium {}", f - fd);
}

#[test]
fn model_md_known_answer_of_the_seeking_approach() {
    // Link 2 mm short, k = 60000, unit-kp, v_s = 5 mm/s: contact at about
    // 1.27 s and ss_error_max_abs ≈ 0.014 N; without seeking it never touches.
    let s = Scenario { a3: 0.998, model_a3: 1.0, wall_stiffness: 60000.0, ..Scenario::default() };
    let seek = unit_kp().with("seek_speed", 0.005);
    let o = simulate_scenario(&s, &seek, stream(1, NOISE_STREAM), None);
    let tc = o.metrics.contact_time.unwrap();
    assert!((tc - 1.27).abs() < 0.01, "contact at {tc}");
    let e = o.metrics.ss_error_max_abs.unwrap();
    assert!((e - 0.014).abs() < 0.002, "ss_error_max_abs {e}");
    let plain = simulate_scenario(&s, &unit_kp(), stream(1, NOISE_STREAM), None);
    assert_eq!(plain.metrics.contact_time, None);
}

/// Every bit of an outcome and a trace.
fn bits(o: &forcesweep::sim::RunOutcome) -> Vec<Option<u64>> {
    let mut v: Vec<Option<u64>> = Metric::ALL.iter().map(|&m| o.metrics.get(m).map(f64::to_bits)).collect();
    v.push(Some(u64::from(o.diverged())));
    v
}

fn trace_bits(rows: &[TraceRow]) -> Vec<u64> {
    rows.iter()
        .flat_map(|r| {
            [r.t, r.f_n, r.fhat_x]
                .into_iter()
                .chain(r.q)
                .chain(r.qd)
                .chain(r.q_ref)
                .map(f64::to_bits)
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn a_seeking_run_that_engages_before_seek_start_is_the_run_without_seeking() {
    // The seed scenario touches at 0.57 s, before t_s = 1 s: not one bit moves,
    // for every design, with noise, bias, delay and a filter on.
    let s = Scenario {
        stiffness_noise_std: 700.0,
        force_bias: 0.1,
        sensor_delay: 2,
        force_filter_time_constant: 0.005,
        ..Scenario::default()
    };
    for g in [Gains::default(), admittance(), impedance()] {
        let seek = g.clone().with("seek_speed", 0.01).with("seek_start", 1.0);
        let (mut ta, mut tb) = (Vec::new(), Vec::new());
        let a = simulate_scenario(&s, &g, stream(3, NOISE_STREAM), Some(&mut ta));
        let b = simulate_scenario(&s, &seek, stream(3, NOISE_STREAM), Some(&mut tb));
        assert!(a.metrics.engage_time.unwrap() < 1.0);
        assert_eq!(bits(&a), bits(&b), "{}", g.design().name());
        assert_eq!(trace_bits(&ta), trace_bits(&tb), "{}", g.design().name());
    }
}

/// An admittance gain set that seeks the wall from 0.8 s.
const ADM_SEEK_GAINS: &str = r#"[[gains]]
name = "adm"
design = "admittance"
position_omega_n = 50.0
position_zeta = 1.0
admittance_mass = 20.0
admittance_damping = 1000.0
seek_speed = 0.01
seek_start = 0.8
"#;

/// An impedance gain set that seeks the wall from 0.8 s.
const IMP_SEEK_GAINS: &str = r#"[[gains]]
name = "imp"
design = "impedance"
position_omega_n = 40.0
position_zeta = 0.9
impedance_mass = 2.0
impedance_stiffness = 20.0
impedance_damping = 700.0
seek_speed = 0.01
seek_start = 0.8
"#;

/// The unit-kp gains seeking the wall from 0.8 s.
const UNIT_KP_SEEK_GAINS: &str = r#"[[gains]]
name = "unit-kp-seek"
position_omega_n = 50.0
position_zeta = 1.0
force_kp = 1.0
force_ki = 5.0
force_kd = 200.0
seek_speed = 0.01
seek_start = 0.8
"#;

/// A study whose runs alternate designs, with and without seeking, a link
/// short enough that seeking matters, and every kind of uncertainty.
fn mixed_study(points: u32) -> String {
    StudyText::new("mixed")
        .seed(5)
        .runs(points)
        .scenario("duration", 3.0)
        .scenario("ss_window", 0.5)
        .scenario("force_noise_std", 0.05)
        .scenario("contact_threshold", 1.0)
        .scenario("engage_samples", 2)
        .vary_uniform("wall_stiffness", 6000.0, 60000.0)
        .vary_uniform("stiffness_noise_std", 0.0, 1000.0)
        .vary_uniform("a3", 0.997, 1.002)
        .vary("sensor_delay", "values = [0, 2]")
        .vary_uniform("force_filter_time_constant", 0.0, 0.01)
        .vary_uniform("m3", 0.8, 1.5)
        .gains(UNIT_KP_GAINS)
        .gains(ADM_SEEK_GAINS)
        .gains(IMP_SEEK_GAINS)
        .gains(UNIT_KP_SEEK_GAINS)
        .tolerance("ss_error_max_abs", 0.5)
        .build()
}

#[test]
fn lanes_equal_the_scalar_path_for_every_design_in_a_mixed_study() {
    let study = Study::parse(&mixed_study(19), "mixed.toml").unwrap();
    let plan = Plan::new(&study);
    let rows = run_range(&study, &plan, 0..study.total_runs(), 2, &NoProgress).unwrap();
    assert_eq!(rows.len(), 76);
    let mut touched = [0usize; 4];
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.run, i as u64, "rows in run order");
        let one = run_one(&study, &plan, r.run, None);
        assert_eq!(bits(&r.outcome), bits(&one.outcome), "run {} ({})", r.run, study.gains[r.gain].name);
        if r.outcome.metrics.contact_time.is_some() {
            touched[r.gain] += 1;
        }
    }
    // Seeking finds the wall where the short link alone does not.
    assert!(touched[3] > touched[0], "{touched:?}");
    // Each path, each design, sixteen and fewer lanes, against the scalar run.
    for path in SimdPath::ALL.into_iter().filter(|p| p.available()) {
        for g in 0..4 {
            let mine: Vec<u64> = (0..study.points).collect();
            for take in [16usize, 9, 5, 3] {
                let scen: Vec<Scenario> = mine.iter().take(take).map(|&p| plan.scenario(p)).collect();
                let reference = Reference::new(&scen[0]).unwrap();
                let inputs: Vec<RunInput> = scen
                    .iter()
                    .zip(&mine)
                    .map(|(s, &p)| RunInput {
                        scenario: s,
                        gains: &study.gains[g],
                        rng: stream(plan.seed(p), NOISE_STREAM),
                    })
                    .collect();
                let lanes = simulate_batch_on(path, &inputs, &reference);
                for (l, (s, &p)) in scen.iter().zip(&mine).enumerate() {
                    let one = simulate(s, &study.gains[g], &reference, stream(plan.seed(p), NOISE_STREAM), None);
                    assert_eq!(bits(&lanes[l]), bits(&one), "{path}, gain set {g}, {take} lanes, lane {l}");
                }
            }
        }
    }
}

#[test]
fn tables_do_not_depend_on_threads_for_mixed_designs() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "m.toml", &mixed_study(40));
    for (out, threads) in [("one", "1"), ("two", "2")] {
        let o = run_in(dir.path(), &["run", "m.toml", "--out", out, "--threads", threads, "--no-report", "--quiet"]);
        assert!(o.status.success(), "{}", text(&o));
    }
    crate::common::same_tables(&dir.path().join("one"), &dir.path().join("two"));
    // rerun reproduces a row of every design bit for bit.
    for run in [0, 1, 2, 3, 157] {
        let o = run_in(dir.path(), &["rerun", "one", "--run", &run.to_string()]);
        assert!(o.status.success() && text(&o).contains("identical, bit for bit"), "run {run}: {}", text(&o));
    }
}

#[test]
fn bad_design_input_is_refused_naming_file_gain_set_key_and_reason() {
    let dir = tempfile::tempdir().unwrap();
    let good = mixed_study(4);
    let cases: Vec<(String, &str, &str)> = vec![
        (
            good.replacen("admittance_mass = 20.0", "admittance_mass = 20.0\nforce_ki = 1.0", 1),
            "gains[1].force_ki",
            "hybrid design",
        ),
        (
            good.replacen("admittance_damping = 1000.0\n", "", 1),
            "gains[1].admittance_damping",
            "missing in gain set `adm`",
        ),
        (
            good.replacen("admittance_mass = 20.0", "admittance_mass = 0.0", 1),
            "gains[1].admittance_mass",
            "must be > 0",
        ),
        (
            good.replacen("impedance_stiffness = 20.0", "impedance_stiffness = -5.0", 1),
            "gains[2].impedance_stiffness",
            "must be > 0",
        ),
        (
            good.replacen("impedance_damping = 700.0", "impedance_damping = -1.0", 1),
            "gains[2].impedance_damping",
            "must be >= 0",
        ),
        (good.replacen("seek_speed = 0.01", "seek_speed = -0.01", 1), "gains[1].seek_speed", "must be >= 0"),
        (good.replacen("seek_start = 0.8", "seek_start = 3.0", 1), "gains[1].seek_start", "within [0, duration)"),
        (good.replacen("seek_start = 0.8", "seek_start = -0.1", 1), "gains[1].seek_start", "must be >= 0"),
        (
            good.replacen("design = \"admittance\"", "design = \"admitance\"", 1),
            "gains[1].design",
            "did you mean `admittance`",
        ),
        (
            good.replacen("admittance_mass = 20.0", "admittance_mas = 20.0", 1),
            "gains[1].admittance_mas",
            "did you mean `admittance_mass`",
        ),
    ];
    crate::common::assert_refused(dir.path(), cases, &[&["run", "bad.toml", "--out", "out"]]);
    // Flags of another design are refused with the reason.
    for (args, want) in [
        (vec!["simulate", "--design", "admittance", "--force-ki", "2"], "--force-ki"),
        (vec!["simulate", "--impedance-mass", "2"], "not a gain of the hybrid design"),
        (vec!["simulate", "--design", "pid"], "not a design"),
        (vec!["simulate", "--design", "impedance", "--impedance-stiffness", "0"], "--impedance-stiffness: must be > 0"),
        (vec!["simulate", "--seek-speed", "0.01", "--seek-start", "12"], "--seek-start"),
    ] {
        let o = run_in(dir.path(), &args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        assert!(text(&o).contains(want), "{args:?}: `{want}` in {}", text(&o));
        // One line, as every bad input is: no top-level usage after it.
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: --"), "{args:?}: {err}");
    }
}

/// A gain set of design `d` from unit values, one per field.
fn gains_from(d: Design, u: &[f64], seek: Option<(f64, f64)>) -> Gains {
    let mut g = Gains::of(d, "g");
    for (f, x) in d.fields().iter().zip(u) {
        // Positive values over six decades, not round numbers.
        g.set(f, 10f64.powf(-2.0 + 6.0 * x));
    }
    if let Some((v, t)) = seek {
        g.seek_speed = v;
        g.seek_start = t;
    }
    g
}

fn study_with(g: &Gains) -> String {
    StudyText::new("p")
        .runs(1)
        .scenario("duration", 2.0)
        .scenario("ss_window", 0.5)
        .gains(&toml::to_string(&std::collections::BTreeMap::from([("gains", vec![g])])).unwrap())
        .build()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn every_gain_field_round_trips_through_study_file_flag_and_reproduce_line(
        d in 0usize..3,
        u in proptest::collection::vec(0.0f64..1.0, 5),
        seek in proptest::option::of((0.0001f64..0.05, 0.0f64..1.9)),
    ) {
        let design = Design::ALL[d];
        let g = gains_from(design, &u, seek);
        // Study file, and the resolved study a results folder keeps.
        let study = Study::parse(&study_with(&g), "p.toml").unwrap();
        prop_assert_eq!(&study.gains[0], &g);
        let again = Study::parse(&study.resolved_toml(), "study.toml").unwrap();
        prop_assert_eq!(&again.gains[0], &g);
        // The reproduce line, parsed as the command line.
        let s = Scenario { duration: 2.0, ss_window: 0.5, ..Scenario::default() };
        let args = simulate_args(&s, &g, 7);
        let cli = Cli::try_parse_from(&args).unwrap();
        let Command::Simulate(a) = cli.command else { panic!("not simulate") };
        prop_assert_eq!(a.gains.design(), design);
        for f in GAIN_FIELDS.iter().map(|f| f.name) {
            prop_assert_eq!(a.gains.get(f).map(f64::to_bits), g.get(f).map(f64::to_bits), "{}", f);
        }
        prop_assert_eq!(a.scenario, s);
        prop_assert_eq!(a.seed, 7);
    }
}

#[test]
fn every_gain_field_is_documented_in_the_readme_and_the_help() {
    // The gain table lives on docs/designs.md, linked from the README.
    let readme = std::fs::read_to_string(crate::common::root().join("docs/designs.md")).unwrap();
    assert!(std::fs::read_to_string(crate::common::root().join("README.md")).unwrap().contains("docs/designs.md"));
    let help = text(&run_in(&crate::common::root(), &["simulate", "--help"]));
    for f in GAIN_FIELDS {
        let row = format!("| `{}` | {} |", f.name, f.unit);
        assert!(readme.contains(&row), "docs/designs.md's gain table lacks `{row}`");
        let flag = format!("--{}", f.name.replace('_', "-"));
        assert!(help.contains(&flag), "simulate --help lacks {flag}");
    }
    assert!(help.contains("--design"));
}

#[test]
fn the_help_names_every_design_not_only_the_hybrid_law() {
    for args in [&["--help"][..], &["-h"][..]] {
        let help = text(&run_in(&crate::common::root(), args));
        assert!(!help.contains("hybrid force control"), "{args:?}: {help}");
        for design in ["hybrid", "admittance", "impedance"] {
            assert!(help.contains(design), "{args:?} does not name {design}: {help}");
        }
    }
}

#[test]
fn the_readme_command_table_names_every_flag_of_run() {
    let readme = std::fs::read_to_string(crate::common::root().join("README.md")).unwrap();
    let row = readme.lines().find(|l| l.starts_with("| `forcesweep run STUDY.toml")).expect("the run row");
    let help = text(&run_in(&crate::common::root(), &["run", "--help"]));
    let flags: Vec<&str> = help
        .split_whitespace()
        .filter(|w| w.starts_with("--") && w.len() > 2 && *w != "--help")
        .map(|w| w.trim_end_matches(','))
        .collect();
    assert!(flags.contains(&"--report-dir"), "{help}");
    for flag in flags {
        assert!(row.contains(&format!("[{flag}")), "README's run row lacks {flag}: {row}");
    }
}

#[test]
fn the_gain_table_calls_its_defaults_simulates_since_a_study_must_give_every_field() {
    let doc = std::fs::read_to_string(crate::common::root().join("docs/designs.md")).unwrap();
    assert!(doc.contains("| key | unit | `simulate` default | designs | meaning |"), "the gain table's header");
    let dir = tempfile::tempdir().unwrap();
    let study = "[study]\nname = \"g\"\nseed = 1\nruns = 2\n[[gains]]\nname = \"g\"\nforce_kp = 1.0\n";
    crate::common::study_file(dir.path(), "g.toml", study);
    let o = run_in(dir.path(), &["run", "g.toml", "--out", "out"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("gains[0].position_omega_n: missing in gain set `g`"), "{}", text(&o));
}
