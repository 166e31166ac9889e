//! What the controller does not know (MODEL.md): defaults change no bit,
//! MODEL.md's known answers, model equal to plant reproduces the previous
//! behaviour, the SIMD lanes equal the scalar path under every kind of
//! mismatch, and bad values are refused before anything runs.

use forcesweep::control::Gains;
use forcesweep::metrics::{Metric, Metrics};
use forcesweep::model::Scenario;
use forcesweep::sim::{
    Reference, RunInput, RunOutcome, SimdPath, simulate, simulate_batch, simulate_batch_on, simulate_scenario,
};
use forcesweep::study::sampling::{NOISE_STREAM, stream};
use forcesweep::study::{NoProgress, Plan, Study, run_one, run_range};

use crate::common::{rng, root, run_in, study_file, text};

/// Metrics of a few rows of `runs.parquet` for `studies/seed.toml` and
/// `studies/ci.toml` as the tool wrote them before the controller had a
/// model of its own (printed by `rerun` at full precision, so each literal
/// is the exact f64), re-pinned when the elementary functions (`exp`, `sin`,
/// ...) moved from glibc to the libm crate (`src/model/libm.rs`): values
/// then moved in the eleventh significant digit or later. NaN stands for a
/// null metric.
const SEED_PINS: [(u64, [f64; 14]); 3] = [
    (
        0,
        [
            0.5714419634897063,
            0.5730000000000001,
            0.019122344626900323,
            42.31740894609657,
            5.793522365241426,
            0.14176633571684671,
            0.05544083912826497,
            0.06066202725510703,
            0.1331144448762842,
            0.032379377996904386,
            0.263463852311574,
            0.03238238944100999,
            0.0,
            0.0,
        ],
    ),
    (
        57,
        [
            0.5714419634897063,
            0.5730000000000001,
            0.019120755612469287,
            42.290315945957325,
            5.725789864893311,
            0.14232758113227462,
            0.052146679524944096,
            0.07152967238861133,
            0.1989363734631553,
            0.032366215518904076,
            0.263362121657007,
            0.0323692256544786,
            0.0,
            0.0,
        ],
    ),
    (
        199,
        [
            0.5714419634897063,
            0.5730000000000001,
            0.019102262836368178,
            42.330917252473924,
            5.82729313118481,
            0.15576111947125115,
            0.05397498930020679,
            0.12939860492315064,
            0.34267797631675023,
            0.032386148984705335,
            0.2635287977780232,
            0.032391166335923115,
            0.0,
            0.0,
        ],
    ),
];
const CI_PINS: [(u64, [f64; 14]); 3] = [
    (
        0,
        [
            0.5714419634897063,
            0.5750000000000001,
            0.031312612009842256,
            40.14851513719864,
            0.3712878429966082,
            0.1461066905068611,
            0.017641440202683302,
            0.07393661195757023,
            0.19106861409513698,
            0.06421030551072633,
            0.7068310493130725,
            0.0640112809178398,
            0.0,
            0.0,
        ],
    ),
    (
        13,
        [
            0.5714419634897063,
            0.5740000000000001,
            0.020358542350302322,
            40.47492018751773,
            1.18730046879433,
            0.06256638072361842,
            0.012870706697959424,
            0.036321346332368804,
            0.08598877140438077,
            0.04704777445722776,
            0.3771280451693171,
            0.046904468806960455,
            0.0,
            0.0,
        ],
    ),
    (
        31,
        [
            0.5714419634897063,
            0.577,
            0.07597607657248018,
            40.185957655487165,
            0.46489413871791285,
            0.3464809230486253,
            -0.03644962398822842,
            0.08698288827142252,
            0.1799699833578785,
            0.12594395731513408,
            1.500324182161783,
            0.1246760437335771,
            f64::NAN,
            0.0,
        ],
    ),
];

fn assert_pinned(m: &Metrics, pin: &[f64; 14], what: &str) {
    for (&name, want) in Metric::ALL.iter().zip(pin) {
        let got = m.get(name);
        if want.is_nan() {
            assert_eq!(got, None, "{what}: {name}");
        } else {
            assert_eq!(got.map(f64::to_bits), Some(want.to_bits()), "{what}: {name} = {got:?}, pinned {want}");
        }
    }
}

#[test]
fn default_studies_give_the_pinned_rows_bit_for_bit() {
    for (file, pins) in [("seed.toml", &SEED_PINS), ("ci.toml", &CI_PINS)] {
        let study = Study::load(&root().join("studies").join(file)).unwrap();
        let plan = Plan::new(&study);
        // The SIMD batches of the study runner and the scalar path of rerun.
        let rows = run_range(&study, &plan, 0..study.total_runs(), 2, &NoProgress).unwrap();
        for (run, pin) in pins {
            assert_pinned(&rows[*run as usize].outcome.metrics, pin, &format!("{file} run {run} (batch)"));
            assert_pinned(&run_one(&study, &plan, *run, None).outcome.metrics, pin, &format!("{file} run {run}"));
        }
    }
}

fn seed_scenario() -> Scenario {
    Scenario::default()
}

fn run(s: &Scenario) -> RunOutcome {
    s.validate().unwrap();
    simulate_scenario(s, &Gains::default(), rng(1), None)
}

fn metric(o: &RunOutcome, name: &str) -> f64 {
    o.metrics.get(Metric::from_name(name).expect("a metric")).unwrap_or_else(|| panic!("{name} is null"))
}

#[test]
fn a_force_bias_moves_the_steady_state_error_by_the_bias() {
    // MODEL.md: the integral drives the biased reading to F_d, so the true
    // force settles b_f high; at the seed scenario 0.055 N becomes ~0.355 N.
    let base = metric(&run(&seed_scenario()), "ss_error_mean");
    assert!((base - 0.055).abs() < 0.005, "{base}");
    for b in [0.3, -0.2, 0.1] {
        let biased = metric(&run(&Scenario { force_bias: b, ..seed_scenario() }), "ss_error_mean");
        assert!((biased - base - b).abs() < 0.01 * (1.0 + b.abs()), "bias {b}: {base} -> {biased}");
    }
    let b = metric(&run(&Scenario { force_bias: 0.3, ..seed_scenario() }), "ss_error_mean");
    assert!((b - 0.355).abs() < 0.005, "{b}");
}

#[test]
fn an_unknown_payload_and_a_long_link_raise_the_peak() {
    // MODEL.md: m3 = 1.5 kg with model_m3 = 1 kg peaks at about 44.0 N; a link
    // 1 cm longer than modelled enters the wall early, about 107 N.
    let payload = metric(&run(&Scenario { m3: 1.5, ..seed_scenario() }), "peak_force");
    assert!((payload - 44.0).abs() < 0.1, "{payload}");
    let long = metric(&run(&Scenario { a3: 1.01, ..seed_scenario() }), "peak_force");
    assert!((long - 107.0).abs() < 1.5, "{long}");
}

#[test]
fn torque_limits_above_the_need_change_no_bit_and_tight_ones_saturate() {
    // MODEL.md: the unlimited law needs up to about 38 N·m, 42 N, 10.4 N·m.
    let free = run(&seed_scenario());
    let loose = run(&Scenario { torque_limit: [39.0, 43.0, 10.5], ..seed_scenario() });
    assert_eq!(free, loose);
    let huge = run(&Scenario { torque_limit: [1e6; 3], ..seed_scenario() });
    assert_eq!(free, huge);
    // Joint 1 saturates during the sweep: ss_error_max_abs near 3 N.
    let tight = run(&Scenario { torque_limit: [35.0, 45.0, 12.0], ..seed_scenario() });
    let e = metric(&tight, "ss_error_max_abs");
    assert!((e - 3.0).abs() < 0.3, "{e}");
    // Just below the need something changes.
    assert_ne!(free, run(&Scenario { torque_limit: [37.0, 43.0, 10.5], ..seed_scenario() }));
}

#[test]
fn a_model_equal_to_the_plant_reproduces_the_previous_behaviour() {
    // Before the controller had its own model, varying m2, m3, a3 changed the
    // controller's model too. `simulate --m3 1.5 --m2 0.8 --a3 1.02
    // --stiffness-noise-std 400 --seed 9 --duration 3 --ss-window 1` printed
    // (re-pinned with the libm crate's elementary functions, as above):
    let before = [
        0.5713519322401682,
        0.5730000000000001,
        0.02087092637003163,
        41.683073861803315,
        4.207684654508288,
        0.1646430310489091,
        0.08374316335868344,
        0.10213487514795785,
        0.24644999747540908,
        0.030511264329725098,
        0.26681369293890533,
        0.030898013992518875,
        0.0,
        0.0,
    ];
    let s = Scenario {
        m3: 1.5,
        m2: 0.8,
        a3: 1.02,
        model_m3: 1.5,
        model_m2: 0.8,
        model_a3: 1.02,
        stiffness_noise_std: 400.0,
        duration: 3.0,
        ss_window: 1.0,
        ..Scenario::default()
    };
    assert!(s.model_is_plant());
    let out = simulate_scenario(&s, &Gains::default(), stream(9, NOISE_STREAM), None);
    assert_pinned(&out.metrics, &before, "model = plant");
    // The same plant with the nominal model is a different run.
    let unknown = Scenario { model_m3: 1.0, model_m2: 1.0, model_a3: 1.0, ..s };
    let other = simulate_scenario(&unknown, &Gains::default(), stream(9, NOISE_STREAM), None);
    assert_ne!(other.metrics, out.metrics);
}

#[test]
fn mismatch_on_the_simd_lanes_equals_the_scalar_path_lane_by_lane() {
    let gains = [Gains::default(), Gains::hybrid("u", [50.0, 1.0, 1.0, 5.0, 200.0])];
    // One batch shares one reference, so one model_a3; everything else differs per lane.
    let base = Scenario { duration: 2.0, ss_window: 0.5, model_a3: 1.002, ..Scenario::default() };
    let scen = [
        Scenario { m3: 1.7, a3: 0.9995, stiffness_noise_std: 500.0, sensor_delay: 3, ..base.clone() },
        Scenario { m2: 0.7, model_m3: 1.2, force_filter_time_constant: 0.015, force_bias: -0.25, ..base.clone() },
        Scenario {
            a3: 1.004,
            torque_limit: [30.0, 40.0, 9.0],
            force_noise_std: 0.05,
            wall_stiffness: 9000.0,
            ..base.clone()
        },
        Scenario { a3: 1.002, sensor_delay: 5, force_bias: 0.3, force_filter_time_constant: 0.004, ..base.clone() },
    ];
    let reference = Reference::new(&scen[0]).unwrap();
    let inputs: Vec<RunInput> = scen
        .iter()
        .enumerate()
        .map(|(i, s)| RunInput { scenario: s, gains: &gains[i % 2], rng: rng(40 + i as u64) })
        .collect();
    let batch = simulate_batch(&inputs, &reference);
    for (i, inp) in inputs.iter().enumerate() {
        let single = simulate(inp.scenario, inp.gains, &reference, rng(40 + i as u64), None);
        assert_eq!(batch[i], single, "lane {i}");
        assert!(!single.diverged(), "lane {i} diverged");
    }
    // Lanes alone (a partial batch, other neighbours) give the same bits.
    assert_eq!(simulate_batch(&inputs[2..], &reference), batch[2..].to_vec());
    // Sixteen lanes (the AVX-512 batch) on every path the CPU has: the same
    // bits in every lane, whatever its neighbours and the batch's length.
    let sixteen: Vec<RunInput> = (0..16)
        .map(|i| RunInput { scenario: &scen[i % 4], gains: &gains[(i / 4) % 2], rng: rng(60 + i as u64) })
        .collect();
    let singles: Vec<RunOutcome> =
        (0..16).map(|i| simulate(&scen[i % 4], &gains[(i / 4) % 2], &reference, rng(60 + i as u64), None)).collect();
    for path in SimdPath::ALL.into_iter().filter(|p| p.available()) {
        for r in [0..16, 2..13, 0..8, 3..8, 6..8, 14..16] {
            assert_eq!(
                simulate_batch_on(path, &sixteen[r.clone()], &reference),
                singles[r.clone()],
                "{path}, runs {r:?}"
            );
        }
    }
    // The mismatch is real: lane 3 (model = plant but a delayed, biased,
    // filtered sensor) differs from the ideal sensor.
    let ideal = Scenario { sensor_delay: 0, force_bias: 0.0, force_filter_time_constant: 0.0, ..scen[3].clone() };
    assert_ne!(simulate(&ideal, &gains[1], &reference, rng(43), None), batch[3]);
}

#[test]
fn the_joint_reference_is_the_controllers() {
    // The reference depends on model_a3 and not on the true a3.
    let a = Reference::new(&Scenario { a3: 0.97, ..Scenario::default() }).unwrap();
    let b = Reference::new(&Scenario::default()).unwrap();
    assert_eq!(a.grid, b.grid);
    let c = Reference::new(&Scenario { model_a3: 0.97, ..Scenario::default() }).unwrap();
    assert_ne!(c.grid, b.grid);
    assert_eq!(Reference::key(&Scenario { a3: 0.97, ..Scenario::default() }), Reference::key(&Scenario::default()));
}

const GOOD: &str = r#"
[study]
name = "unc"
seed = 3
runs = 4
[scenario]
duration = 2.0
ss_window = 0.5
[vary.wall_stiffness]
uniform = [6000.0, 60000.0]
"#;

#[test]
fn bad_uncertainty_values_exit_2_naming_file_key_and_reason() {
    let dir = tempfile::tempdir().unwrap();
    let with = |extra: &str| GOOD.replace("ss_window = 0.5", &format!("ss_window = 0.5\n{extra}"));
    let cases: Vec<(String, &str, &str)> = vec![
        (with("model_m3 = 0.0"), "scenario.model_m3", "must be > 0"),
        (with("model_m2 = -1.0"), "scenario.model_m2", "must be > 0"),
        (with("model_a3 = 0.0"), "scenario.model_a3", "must be > 0"),
        (with("sensor_delay = -1"), "scenario.sensor_delay", ">= 0"),
        (with("sensor_delay = 1.5"), "scenario.sensor_delay", "whole number"),
        (with("sensor_delay = 1001"), "scenario.sensor_delay", "more than 1 s"),
        (with("force_filter_time_constant = -0.01"), "scenario.force_filter_time_constant", "must be >= 0"),
        (with("torque_limit = [35.0, 0.0, 12.0]"), "scenario.torque_limit", "must be > 0"),
        (with("torque_limit = -5.0"), "scenario.torque_limit", "must be > 0"),
        (with("torque_limit = [35.0, 45.0]"), "scenario.torque_limit", "three values"),
        (GOOD.to_string() + "[vary.sensor_delay]\nvalues = [0, 2.5]\n", "vary.sensor_delay.values", "whole values"),
        (GOOD.to_string() + "[vary.sensor_delay]\nvalues = [0, -1]\n", "vary.sensor_delay.values", "whole values"),
        (GOOD.to_string() + "[vary.sensor_delay]\nuniform = [0, 5]\n", "vary.sensor_delay.uniform", "values"),
        (GOOD.to_string() + "[vary.sensor_delay]\nvalues = [0, 5000]\n", "vary.sensor_delay", "more than 1 s"),
        (GOOD.to_string() + "[vary.model_m3]\nuniform = [-0.5, 1.0]\n", "vary.model_m3", "must be > 0"),
        (GOOD.to_string() + "[vary.torque_limit]\nuniform = [0.0, 10.0]\n", "vary.torque_limit", "must be > 0"),
        (
            GOOD.to_string() + "[vary.force_filter_time_constant]\nuniform = [-0.01, 0.02]\n",
            "vary.force_filter_time_constant",
            "must be >= 0",
        ),
    ];
    for (body, key, reason) in cases {
        study_file(dir.path(), "bad.toml", &body);
        let out = run_in(dir.path(), &["run", "bad.toml", "--out", "out"]);
        let msg = text(&out);
        assert_eq!(out.status.code(), Some(2), "{key}: {msg}");
        assert!(
            msg.contains("bad.toml") && msg.contains(key) && msg.contains(reason),
            "expected `{key}` / `{reason}` in: {msg}"
        );
        assert!(!dir.path().join("out").exists(), "{key}: something was written");
    }
    for (flag, value, reason) in [
        ("--sensor-delay", "-1", "not a whole number"),
        ("--sensor-delay", "2000", "more than 1 s"),
        ("--model-m2", "0", "must be > 0"),
        ("--torque-limit", "35,-1,12", "must be > 0"),
        ("--force-filter-time-constant", "-1", "must be >= 0"),
    ] {
        let out = run_in(dir.path(), &["simulate", flag, value]);
        let msg = text(&out);
        assert_eq!(out.status.code(), Some(2), "{flag} {value}: {msg}");
        assert!(msg.contains(flag) && msg.contains(reason), "{flag} {value}: {msg}");
    }
}

#[test]
fn uncertainty_parameters_are_columns_only_when_used() {
    let plain = Study::parse(GOOD, "g.toml").unwrap();
    let cols = forcesweep::output::param_columns(&plain);
    assert!(!cols.iter().any(|c| c.starts_with("torque_limit") || c.starts_with("model_") || c == "sensor_delay"));
    let used = Study::parse(
        &(GOOD.replace("ss_window = 0.5", "ss_window = 0.5\ntorque_limit = [35.0, 45.0, 12.0]\nmodel_m3 = 1.2")
            + "[vary.sensor_delay]\nvalues = [0, 2]\n"),
        "u.toml",
    )
    .unwrap();
    let cols = forcesweep::output::param_columns(&used);
    for c in ["model_m3", "torque_limit_1", "torque_limit_2", "torque_limit_3", "sensor_delay"] {
        assert!(cols.iter().any(|x| x == c), "{c} in {cols:?}");
    }
    // The resolved study reloads to the same study (no limit is not written out).
    let again = Study::parse(&used.resolved_toml(), "r.toml").unwrap();
    assert_eq!(used.hash(), again.hash());
    let plain_again = Study::parse(&plain.resolved_toml(), "r.toml").unwrap();
    assert_eq!(plain_again.scenario.torque_limit, [f64::INFINITY; 3]);
    // And the tables carry the values.
    let plan = Plan::new(&used);
    let rows = run_range(&used, &plan, 0..used.total_runs(), 1, &NoProgress).unwrap();
    let df = forcesweep::output::runs_frame(&used, &plan, &rows).unwrap();
    let tl = df.column("torque_limit_2").unwrap().f64().unwrap().get(0);
    assert_eq!(tl, Some(45.0));
    let col = df.column("sensor_delay").unwrap().u32().unwrap().clone();
    let delays: Vec<Option<u32>> = (0..col.len()).map(|i| col.get(i)).collect();
    assert!(delays.iter().all(|d| matches!(d, Some(0) | Some(2))), "{delays:?}");
}

#[test]
fn the_uncertainty_study_is_valid_and_large_enough() {
    let study = Study::load(&root().join("studies/uncertainty.toml")).unwrap();
    assert!(study.total_runs() >= 20_000);
    assert!(!study.trajectory_varies(), "the nominal model keeps one shared reference");
    let again = Study::parse(&study.resolved_toml(), "resolved.toml").unwrap();
    assert_eq!(study.hash(), again.hash());
}

#[test]
fn every_metric_is_documented_with_its_unit_in_column_order() {
    let doc = std::fs::read_to_string(root().join("docs/outputs.md")).unwrap();
    assert!(std::fs::read_to_string(root().join("README.md")).unwrap().contains("docs/outputs.md"));
    let mut at = 0;
    for m in forcesweep::metrics::Metric::ALL {
        let row = format!("| `{}` | {} |", m.name(), m.unit());
        let found =
            doc[at..].find(&row).unwrap_or_else(|| panic!("docs/outputs.md lacks `{row}` (after the previous metric)"));
        at += found + row.len();
    }
}

#[test]
fn every_scenario_parameter_is_documented_in_the_readme_and_the_help() {
    // The parameter table lives on docs/parameters.md, linked from the README.
    let readme = std::fs::read_to_string(root().join("docs/parameters.md")).unwrap();
    assert!(std::fs::read_to_string(root().join("README.md")).unwrap().contains("docs/parameters.md"));
    let help = text(&run_in(&root(), &["simulate", "--help"]));
    for p in forcesweep::model::PARAMS {
        let row = format!("| `{}` | {} |", p.name, p.unit);
        assert!(readme.contains(&row), "docs/parameters.md's table lacks `{row}`");
        let flag = format!("--{}", p.name.replace('_', "-"));
        assert!(help.contains(&flag), "simulate --help lacks {flag}");
    }
}
