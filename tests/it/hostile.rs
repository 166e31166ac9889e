//! Hostile input: every bad study file and flag is refused before any work
//! (exit 2, one line naming the file or flag, the key and the reason), with
//! no panic, no hang and no silent overflow.

use std::io::Read as _;
use std::process::Stdio;

use forcesweep::study::Study;
use proptest::prelude::*;

use crate::common::{StudyText, bin, run_in, small_study, study_file, text};

/// Each case: the study text, the key the message must name, and a part of
/// the reason.
fn bad_studies() -> Vec<(String, &'static str, &'static str)> {
    let good = small_study("hostile", 4, "random");
    let long_name = "n".repeat(250);
    let long_gain = "g".repeat(300);
    vec![
        (good.replace("runs = 4", "runs = 4\ngroup_bins = 4294967296"), "study.group_bins", "more than 64"),
        (good.replace("runs = 4", "runs = 4\ngroup_bins = 2000"), "study.group_bins", "more than 64"),
        (
            good.replace("runs = 4", "runs = 4\ngroup_by = [\"wall_stiffness\", \"wall_stiffness\"]"),
            "study.group_by[1]",
            "named twice",
        ),
        (
            good.replace("runs = 4", "runs = 4\ngroup_by = [\"joint_damping\"]")
                .replace("[vary.wall_stiffness]", "[vary.joint_damping]\nuniform = [0.0, 1.0]\n[vary.wall_stiffness]"),
            "study.group_by[0]",
            "one column per joint",
        ),
        (good.replace("name = \"hostile\"", &format!("name = \"{long_name}\"")), "study.name", "at most 64"),
        (good.replacen("name = \"seed\"", &format!("name = \"{long_gain}\""), 1), "gains[0].name", "at most 64"),
        (good.replacen("name = \"seed\"", "name = \"a/b\"", 1), "gains[0].name", "letters, digits"),
        (good.replacen("name = \"seed\"", "name = \"a\\u0007b\"", 1), "gains[0].name", "letters, digits"),
        (
            good.replacen("name = \"seed\"", "name = \"a.b\"", 1).replacen("name = \"unit-kp\"", "name = \"a_b\"", 1),
            "gains[1].name",
            "same report files",
        ),
        (good.replace("duration = 2.0", "duration = 400000.0"), "scenario.duration", "integrator steps"),
        (
            good.replace("duration = 2.0\n", "").replace("ss_window = 0.5\n", "")
                + "[vary.duration]\nuniform = [2.5, 4.0]\n[vary.ss_window]\nuniform = [0.5, 3.0]\n",
            "vary.ss_window",
            "whole box",
        ),
        (
            good.replace("duration = 2.0\n", "") + "[vary.duration]\nuniform = [0.4, 3.0]\n",
            "vary.duration",
            "ss_window",
        ),
        (
            good.replace("duration = 2.0\n", "")
                + "[vary.duration]\nuniform = [0.6, 3.0]\n[vary.joint_error_skip]\nuniform = [0.0, 1.0]\n",
            "vary.",
            "joint_error_skip",
        ),
        (good + "[vary.y_amplitude]\nuniform = [0.1, 6.0]\n", "vary.y_amplitude", "workspace"),
        (
            small_study("hostile", 4, "random").replace("engage_samples = 2", "engage_samples = 4294967297"),
            "scenario.engage_samples",
            "32-bit",
        ),
        (
            small_study("hostile", 4, "random")
                .replace("ss_error_max_abs = 0.5", "ss_error_max_abs = 0.5\nmin_pass_rate = 1.0"),
            "tolerance.min_pass_rate",
            "can never be passed",
        ),
    ]
}

#[test]
fn bad_study_files_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    crate::common::assert_refused(
        dir.path(),
        bad_studies(),
        &[&["run", "bad.toml", "--out", "out"], &["check", "bad.toml", "--out", "out"]],
    );
}

#[test]
fn bad_flags_are_refused_clearly() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &small_study("flags", 2, "random"));
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["run", "s.toml", "--threads", "20000", "--out", "o"], "--threads 20000"),
        (vec!["simulate", "--duration", "1e9"], "--duration"),
        (vec!["simulate", "--force-ki", "-1"], "--force-ki: must be >= 0"),
        (vec!["run", "s.toml", "--shard", "4/4", "--out", "o"], "not below the count"),
    ];
    for (args, want) in cases {
        let o = run_in(dir.path(), &args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        assert!(text(&o).contains(want), "{args:?}: `{want}` in {}", text(&o));
        assert!(!dir.path().join("o").exists());
    }
    // Spaces around the parts of a shard spec are accepted the same way.
    for spec in ["1/ 2", " 1/2", "1 /2 "] {
        let o = run_in(dir.path(), &["run", "s.toml", "--shard", spec, "--out", "sh", "--quiet", "--force"]);
        assert!(o.status.success(), "{spec:?}: {}", text(&o));
    }
    // A negative gain is a value, refused by the gain's own rule.
    let o = run_in(dir.path(), &["simulate", "--force-kp", "-0.5", "--duration", "3"]);
    assert!(text(&o).contains("--force-kp") && !text(&o).contains("unexpected argument"), "{}", text(&o));
}

#[test]
fn a_reader_that_goes_away_ends_the_output_quietly() {
    let dir = tempfile::tempdir().unwrap();
    // Every run fails a strict bound: far more output than a pipe buffers.
    let body = small_study("pipe", 400, "random").replace("ss_error_max_abs = 0.5", "ss_error_max_abs = 0.0001");
    study_file(dir.path(), "s.toml", &body);
    assert!(run_in(dir.path(), &["run", "s.toml", "--out", "r", "--no-report", "--quiet"]).status.success());
    let mut child = bin()
        .current_dir(dir.path())
        .args(["check", "--results", "r", "--max-lines", "100000"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read 50 bytes, then close the pipe, as `| head -c 50` does.
    let mut out = child.stdout.take().unwrap();
    let mut first = [0u8; 50];
    out.read_exact(&mut first).unwrap();
    drop(out);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{err}");
    assert!(matches!(o.status.code(), Some(0 | 1)), "{:?} {err}", o.status);
}

#[test]
fn zero_bounds_read_plainly_in_failures() {
    let dir = tempfile::tempdir().unwrap();
    // Past its stability limit (T_c = 11.5 ms on the stiffest wall) the seed
    // gains chatter against the wall: contact is lost many times.
    let body = StudyText::new("zero")
        .runs(2)
        .scenario("duration", 3.0)
        .scenario("ss_window", 1.0)
        .scenario("control_period", 0.0115)
        .scenario("wall_stiffness", 60000.0)
        .tolerance("contact_losses", 0)
        .build();
    study_file(dir.path(), "z.toml", &body);
    let o = run_in(dir.path(), &["check", "z.toml", "--out", "r", "--quiet"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("contact_losses = ") && t.contains("exceeds 0"), "{t}");
    assert!(!t.contains("inf"), "{t}");
}

/// The keys of a study file, with a sample of what each may hold.
const KEYS: &[&str] = &[
    "study.name",
    "study.seed",
    "study.runs",
    "study.sampler",
    "study.group_by",
    "study.group_bins",
    "scenario.duration",
    "scenario.control_period",
    "scenario.substeps",
    "scenario.engage_samples",
    "scenario.joint_damping",
    "scenario.ss_window",
    "scenario.y_amplitude",
    "vary.wall_stiffness.uniform",
    "vary.stiffness_noise_std.normal",
    "vary.substeps.values",
    "tolerance.ss_error_max_abs",
    "tolerance.min_pass_rate",
    "tolerance.confidence",
    "gains",
];

fn toml_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<i64>().prop_map(|i| i.to_string()),
        any::<f64>().prop_map(|f| if f.is_finite() { format!("{f:?}") } else { "nan".to_string() }),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("4294967297".to_string()),
        "[a-z/ _.\\-]{0,12}".prop_map(|s| format!("{s:?}")),
        Just("true".to_string()),
        Just("[]".to_string()),
        Just("[1.0, 2.0]".to_string()),
        Just("[2.0, 1.0, 0.5]".to_string()),
        Just("{ mean = 1.0, std = 0.0 }".to_string()),
        Just("{ mean = 0.0, std = 1.0, min = 9.0 }".to_string()),
        Just("[\"wall_stiffness\"]".to_string()),
        Just("{}".to_string()),
    ]
}

/// Sets dotted `key` of the TOML document `base` to the literal `value`.
fn with_key(base: &str, key: &str, value: &str) -> String {
    let mut doc: toml::Table = base.parse().unwrap();
    let parsed: toml::Value = match format!("v = {value}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap(),
        Err(_) => toml::Value::String(value.to_string()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    let mut t = &mut doc;
    for p in &parts[..parts.len() - 1] {
        t = t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new())).as_table_mut().unwrap();
    }
    let last = parts[parts.len() - 1];
    if key.starts_with("vary.") {
        t.clear();
    }
    t.insert(last.to_string(), parsed);
    toml::to_string(&doc).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// Arbitrary values for every key never panic, and every refusal names
    /// a key of the file.
    #[test]
    fn any_value_for_any_key_is_validated_or_refused_by_name(
        k in 0..KEYS.len(),
        k2 in 0..KEYS.len(),
        v in toml_value(),
        v2 in toml_value(),
    ) {
        let base = small_study("fuzz", 4, "random");
        let text_ = with_key(&with_key(&base, KEYS[k], &v), KEYS[k2], &v2);
        match std::panic::catch_unwind(|| Study::parse(&text_, "fuzz.toml")) {
            Err(_) => prop_assert!(false, "panicked on:\n{}", text_),
            Ok(Ok(_)) => {}
            Ok(Err(e)) => {
                prop_assert_eq!(&e.file, "fuzz.toml");
                prop_assert!(!e.key.is_empty() && !e.reason.is_empty(), "{:?}", e);
                let top = e.key.split(['.', '[']).next().unwrap_or("");
                prop_assert!(
                    ["study", "scenario", "vary", "gains", "tolerance", "sensitivity"].contains(&top) || e.key.starts_with("line "),
                    "the refusal names a key: {:?}\n{}", e, text_
                );
            }
        }
    }
}

/// A small study varying `param` over `dist` (TOML), with a tolerance.
fn varying(param: &str, dist: &str) -> String {
    let mut s = StudyText::new("v").seed(3).runs(4);
    if param != "duration" {
        s = s.scenario("duration", 2.0);
    }
    if param != "ss_window" {
        s = s.scenario("ss_window", 0.5);
    }
    s.vary(param, dist).tolerance("ss_error_max_abs", 0.5).tolerance("contact_losses", 0).build()
}

#[test]
fn every_parameter_can_be_varied_under_a_tolerance_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    for p in forcesweep::model::PARAMS {
        let d = forcesweep::model::Scenario::default();
        let dist = match p.kind {
            forcesweep::model::ParamKind::Count => {
                let v = d.get(p.name).unwrap();
                format!("values = [{v}, {}]", v + 1.0)
            }
            _ => match (p.name, d.get(p.name).unwrap()) {
                ("torque_limit", _) => "uniform = [30.0, 60.0]".to_string(),
                ("duration", _) => "uniform = [1.9, 2.1]".to_string(),
                ("ss_window", _) => "uniform = [0.4, 0.6]".to_string(),
                ("stiffness_noise_std", _) => "uniform = [0.0, 100.0]".to_string(),
                ("force_noise_std", _) => "uniform = [0.0, 0.01]".to_string(),
                ("force_bias", _) => "uniform = [-0.1, 0.1]".to_string(),
                ("force_filter_time_constant", _) => "uniform = [0.0, 0.005]".to_string(),
                (_, v) => format!("uniform = [{}, {}]", 0.95 * v, 1.05 * v),
            },
        };
        study_file(dir.path(), "s.toml", &varying(p.name, &dist));
        let o = run_in(dir.path(), &["run", "s.toml", "--out", "o", "--report-dir", "rep", "--force", "--quiet"]);
        assert!(o.status.success(), "{} ({dist}): {}", p.name, text(&o));
        let o = run_in(dir.path(), &["analyze", "o", "--report-dir", "rep"]);
        assert!(o.status.success(), "analyze with {} varied: {}", p.name, text(&o));
    }
}

#[test]
fn the_second_hostile_tests_bad_numbers_are_refused_with_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let salt = |runs: u32| {
        StudyText::new("s")
            .runs(runs)
            .sampler("saltelli")
            .scenario("duration", 2.0)
            .scenario("ss_window", 0.5)
            .vary_uniform("wall_stiffness", 6000.0, 60000.0)
            .vary_uniform("stiffness_noise_std", 0.0, 1000.0)
            .tolerance("ss_error_max_abs", 0.5)
            .build()
    };
    let cases: Vec<(String, &str, &str)> = vec![
        (salt(1), "study.runs", "at least 16"),
        (salt(2), "study.runs", "at least 16"),
        (salt(16) + "[sensitivity]\nbootstrap = 1000000000\n", "sensitivity.bootstrap", "more than 100000"),
        (varying("wall_stiffness", "uniform = [-1e308, 1e308]"), "vary.wall_stiffness.uniform", "wider than a number"),
        (varying("force_bias", "uniform = [-1e308, 1e308]"), "vary.force_bias.uniform", "wider than a number"),
        (
            varying("wall_stiffness", "normal = { mean = 30000.0, std = 1e15, min = 6000.0, max = 60000.0 }"),
            "vary.wall_stiffness.normal.std",
            "uniform = [6000, 60000]",
        ),
        (varying("force_bias", "normal = { mean = 0.0, std = 1e307 }"), "vary.force_bias.normal.std", "overflows"),
        (
            varying("wall_stiffness", "uniform = [6000.0, 60000.0]") + "[search]\nbudget = 9223372036854775807\n",
            "search.budget",
            "more than 1000000",
        ),
        (varying("model_stiffness", "values = [1e-300, 60000.0]"), "vary.model_stiffness", "not finite"),
    ];
    crate::common::assert_refused(dir.path(), cases, &[&["run", "bad.toml", "--out", "out"]]);
    study_file(dir.path(), "w.toml", &varying("wall_stiffness", "uniform = [6000.0, 60000.0]"));
    let o = run_in(dir.path(), &["search", "w.toml", "--budget", "1000000000000", "--out", "out"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--budget") && text(&o).contains("more than 1000000"), "{}", text(&o));
    let o = run_in(dir.path(), &["simulate", "--model-stiffness", "1e-300"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("not finite") && !text(&o).contains("d2 = 0.72"), "{}", text(&o));
}

#[test]
fn valid_studies_the_first_tool_refused_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let ok = [
        // An unbounded normal on a parameter that takes any finite value.
        varying("force_bias", "normal = { mean = 0.0, std = 0.1 }"),
        // Varied below their defaults, under a duration shorter than the defaults.
        varying("ss_window", "uniform = [0.2, 0.6]").replace("duration = 2.0", "duration = 1.5"),
        varying("joint_error_skip", "uniform = [0.1, 0.3]")
            .replace("duration = 2.0", "duration = 1.5")
            .replace("ss_window = 0.5", "ss_window = 0.5\n"),
    ];
    for (i, body) in ok.iter().enumerate() {
        study_file(dir.path(), "ok.toml", body);
        let o = run_in(dir.path(), &["run", "ok.toml", "--out", "o", "--no-report", "--force", "--quiet"]);
        assert!(o.status.success(), "case {i}: {}", text(&o));
    }
    // A truncated normal with a huge but accepted std samples its range evenly.
    study_file(
        dir.path(),
        "n.toml",
        &varying("wall_stiffness", "normal = { mean = 30000.0, std = 1e9, min = 6000.0, max = 60000.0 }")
            .replace("runs = 4", "runs = 400"),
    );
    let study = Study::load(&dir.path().join("n.toml")).unwrap();
    let plan = forcesweep::study::Plan::new(&study);
    let ks: Vec<f64> = (0..400).map(|p| plan.scenario(p).wall_stiffness).collect();
    let upper = ks.iter().filter(|k| **k > 59_000.0).count();
    assert!(upper < 20, "{upper} of 400 on the upper bound");
    let mean = ks.iter().sum::<f64>() / 400.0;
    assert!((mean - 33000.0).abs() < 2500.0, "mean {mean}");
}
