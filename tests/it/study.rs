//! Studies: validation, sampling, determinism, atomic output, table schema.

use std::path::Path;

use forcesweep::commands::{FolderOptions, RunOptions, run};
use forcesweep::metrics::Metric;
use forcesweep::output::read_parquet;
use forcesweep::study::{Plan, Study};
use polars::prelude::{CompatLevel, DataType, SchemaExt};

use crate::common::{SEED_GAINS, StudyText, UNIT_KP_GAINS, root, run_in, small_study, study_file, text};

fn opts(out: &Path, threads: usize) -> RunOptions {
    RunOptions {
        folder: FolderOptions {
            out: Some(out.to_path_buf()),
            threads,
            no_report: true,
            quiet: true,
            ..FolderOptions::default()
        },
        ..RunOptions::default()
    }
}

#[test]
fn tables_are_identical_for_one_and_two_threads_and_repeated_runs() {
    let dir = tempfile::tempdir().unwrap();
    let study = study_file(dir.path(), "s.toml", &small_study("det", 23, "random"));
    let bytes = |sub: &str, threads: usize| {
        let out = dir.path().join(sub);
        run(&study, &opts(&out, threads)).unwrap();
        (std::fs::read(out.join("runs.parquet")).unwrap(), std::fs::read(out.join("summary.parquet")).unwrap())
    };
    let one = bytes("t1", 1);
    let two = bytes("t2", 2);
    let again = bytes("t2b", 2);
    assert_eq!(one.0, two.0, "runs.parquet differs between 1 and 2 threads");
    assert_eq!(one.1, two.1, "summary.parquet differs between 1 and 2 threads");
    assert_eq!(two, again);
    let df = read_parquet(&dir.path().join("t1/runs.parquet")).unwrap();
    assert_eq!(df.height(), 46);
    let runs: Vec<u64> = df.column("run").unwrap().u64().unwrap().iter().map(|x| x.unwrap()).collect();
    assert_eq!(runs, (0..46).collect::<Vec<_>>());
}

#[test]
fn gain_sets_of_a_point_share_its_wall_and_noise() {
    let study = Study::parse(&small_study("crn", 5, "random"), "s.toml").unwrap();
    let plan = Plan::new(&study);
    let a = forcesweep::study::run_one(&study, &plan, 4, None);
    let b = forcesweep::study::run_one(&study, &plan, 5, None);
    // Runs 4 and 5 are point 2 under gain sets 0 and 1: one seed, two controllers.
    assert_eq!(a.seed, b.seed);
    assert_eq!((a.gain, b.gain), (0, 1));
    assert_ne!(a.outcome, b.outcome);
    let c = forcesweep::study::run_one(&study, &plan, 6, None);
    assert_ne!(c.seed, a.seed);
}

#[test]
fn lhs_puts_one_point_in_every_stratum() {
    let n = 50;
    let study = Study::parse(&small_study("lhs", n, "lhs"), "s.toml").unwrap();
    let plan = Plan::new(&study);
    for (j, (name, _)) in study.vary.iter().enumerate() {
        let (lo, hi) = if name == "wall_stiffness" { (6000.0, 60000.0) } else { (0.0, 1000.0) };
        let mut seen = vec![false; n as usize];
        for p in 0..n as u64 {
            let v = plan.values(p)[j];
            let s = (((v - lo) / (hi - lo)) * n as f64) as usize;
            assert!(!seen[s], "{name}: stratum {s} drawn twice");
            seen[s] = true;
        }
    }
    // Seeded: the same plan twice.
    let again = Plan::new(&study);
    assert_eq!(plan.values(17), again.values(17));
}

#[test]
fn grid_is_the_full_factorial() {
    let text = StudyText::new("g")
        .sampler("grid")
        .vary("wall_stiffness", "values = [6000.0, 30000.0, 60000.0]")
        .vary("control_period", "values = [0.001, 0.002]")
        .build();
    let study = Study::parse(&text, "g.toml").unwrap();
    assert_eq!(study.points, 6);
    let plan = Plan::new(&study);
    let mut cells: Vec<(u64, u64)> = (0..6)
        .map(|p| {
            let v = plan.values(p);
            ((v[0] * 1e6) as u64, v[1] as u64)
        })
        .collect();
    cells.sort();
    cells.dedup();
    assert_eq!(cells.len(), 6);
    let bad = text.replace("sampler = \"grid\"", "sampler = \"grid\"\nruns = 5");
    let e = Study::parse(&bad, "g.toml").unwrap_err();
    assert_eq!(e.key, "study.runs");
}

/// Each bad study gives one line naming the file, the key and the reason.
#[test]
fn bad_studies_name_the_file_key_and_reason() {
    let good = small_study("bad", 4, "random");
    let cases: Vec<(String, &str, &str)> = vec![
        (
            good.replace("[vary.wall_stiffness]", "[vary.wal_stiffness]"),
            "vary.wal_stiffness",
            "did you mean `wall_stiffness`",
        ),
        (good.replace("duration = 2.0", "duraton = 2.0"), "scenario.duraton", "did you mean `duration`"),
        (good.replace("duration = 2.0", "duration = \"long\""), "scenario.duration", "expected a number"),
        (
            good.replace("uniform = [6000.0, 60000.0]", "uniform = [60000.0, 6000.0]"),
            "vary.wall_stiffness.uniform",
            "inverted",
        ),
        (
            good.replace("uniform = [6000.0, 60000.0]", "uniform = [6000.0, 6000.0]"),
            "vary.wall_stiffness.uniform",
            "empty",
        ),
        (
            good.replace("uniform = [6000.0, 60000.0]", "uniform = [-100.0, 6000.0]"),
            "vary.wall_stiffness",
            "must be > 0",
        ),
        (good.replace("duration = 2.0", "duration = 2.0\nm2 = -1.0"), "scenario.m2", "must be > 0"),
        (good.replace("runs = 4", "runs = 0"), "study.runs", ">= 1"),
        (
            good.replace("runs = 4", "runs = 200000000").replace("\"random\"", "\"lhs\""),
            "study.runs",
            "split the study",
        ),
        (good.replacen("name = \"seed\"\n", "", 1), "gains[0].name", "needs a name"),
        (good.replace("force_kd = 200.0", ""), "gains[1].force_kd", "missing"),
        (good.replace("sampler = \"random\"", "sampler = \"lhc\""), "study.sampler", "did you mean `lhs`"),
        (
            good.replace("ss_error_max_abs = 0.5", "ss_eror_max_abs = 0.5"),
            "tolerance.ss_eror_max_abs",
            "did you mean `ss_error_max_abs`",
        ),
        (
            good.replace(
                "[vary.stiffness_noise_std]",
                "[vary.stiffness_noise_std]\nnormal = { mean = 1.0, std = 1.0 }",
            ),
            "vary.stiffness_noise_std",
            "exactly one",
        ),
        (
            good.replace("uniform = [0.0, 1000.0]", "normal = { mean = 100.0, std = 50.0 }"),
            "vary.stiffness_noise_std",
            "std), which would make stiffness_noise_std invalid",
        ),
        (good.replace("runs = 4", "runs = 4\nrnus = 3"), "study.rnus", "did you mean `runs`"),
        (good.replace("[study]", "[study\n"), "line 2", "invalid TOML"),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (text_, key, reason) in cases {
        let path = study_file(dir.path(), "bad.toml", &text_);
        let out = run_in(dir.path(), &["run", "bad.toml", "--out", "out"]);
        let msg = text(&out);
        assert_eq!(out.status.code(), Some(2), "{key}: {msg}");
        assert!(
            msg.contains("bad.toml") && msg.contains(key) && msg.contains(reason),
            "expected `{key}` / `{reason}` in: {msg}"
        );
        assert_eq!(msg.trim().lines().count(), 1, "one line: {msg}");
        assert!(!dir.path().join("out").exists(), "{key}: something was written");
        std::fs::remove_file(path).unwrap();
    }
    let missing = run_in(dir.path(), &["run", "nope.toml"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(text(&missing).contains("nope.toml") && text(&missing).contains("cannot read"));
}

#[test]
fn the_resolved_study_reloads_to_the_same_study() {
    for f in ["seed.toml", "robustness.toml", "ci.toml"] {
        let study = Study::load(&root().join("studies").join(f)).unwrap();
        let again = Study::parse(&study.resolved_toml(), "resolved.toml").unwrap();
        assert_eq!(study.hash(), again.hash(), "{f}");
        assert_eq!(Study { source: String::new(), ..study }, Study { source: String::new(), ..again });
    }
}

#[test]
fn existing_results_are_kept_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let study = study_file(dir.path(), "s.toml", &small_study("keep", 3, "random"));
    let out = dir.path().join("out");
    run(&study, &opts(&out, 1)).unwrap();
    let before = std::fs::read(out.join("runs.parquet")).unwrap();
    let second = run_in(dir.path(), &["run", "s.toml", "--out", "out", "--no-report", "--quiet"]);
    assert_eq!(second.status.code(), Some(2));
    assert!(text(&second).contains("--force"));
    assert_eq!(std::fs::read(out.join("runs.parquet")).unwrap(), before);
    let forced = run_in(dir.path(), &["run", "s.toml", "--out", "out", "--no-report", "--quiet", "--force"]);
    assert!(forced.status.success(), "{}", text(&forced));
}

#[test]
fn an_interrupted_run_leaves_no_table_that_looks_complete() {
    let dir = tempfile::tempdir().unwrap();
    study_file(
        dir.path(),
        "s.toml",
        &small_study("big", 20_000, "random").replace("duration = 2.0", "duration = 10.0"),
    );
    let mut child = crate::common::bin()
        .current_dir(dir.path())
        .args(["run", "s.toml", "--out", "out", "--quiet"])
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(400));
    child.kill().unwrap();
    child.wait().unwrap();
    let out = dir.path().join("out");
    let visible: Vec<String> = std::fs::read_dir(&out)
        .map(|d| {
            d.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).filter(|n| !n.starts_with('.')).collect()
        })
        .unwrap_or_default();
    assert!(!visible.iter().any(|n| n.ends_with(".parquet") || n == "manifest.json"), "left behind: {visible:?}");
}

/// The tables' columns and types are an interface: a change here must be
/// deliberate (update tests/data/schema.txt).
#[test]
fn table_schemas_match_the_snapshot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ci");
    run(&root().join("studies/ci.toml"), &opts(&out, 2)).unwrap();
    let mut snap = String::new();
    for t in ["runs.parquet", "summary.parquet"] {
        let df = read_parquet(&out.join(t)).unwrap();
        snap.push_str(&format!("# {t}\n"));
        for (name, dtype) in df.schema().iter() {
            snap.push_str(&format!("{name}: {dtype}\n"));
        }
    }
    let path = root().join("tests/data/schema.txt");
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        std::fs::write(&path, &snap).unwrap();
    }
    let want = std::fs::read_to_string(&path).expect("tests/data/schema.txt (create it with UPDATE_SNAPSHOTS=1)");
    assert_eq!(snap, want);
    // The Arrow schema hint in the files uses plain (large) strings, which
    // every Arrow reader handles, not string_view.
    // (pyarrow reads `gain_set` as large_string and can sort on it.)
    for t in ["runs.parquet", "summary.parquet"] {
        let mut f = std::fs::File::open(out.join(t)).unwrap();
        let meta = polars_parquet::read::read_metadata(&mut f).unwrap();
        let stored = meta.key_value_metadata.as_ref().unwrap().iter().find(|kv| kv.key == "ARROW:schema").unwrap();
        let schema = read_parquet(&out.join(t)).unwrap().schema().clone();
        let hint = |level| polars_parquet::write::schema_to_metadata_key(&schema.to_arrow(level)).value;
        assert_eq!(stored.value, hint(CompatLevel::oldest()), "{t}: not the large_string schema");
        assert_ne!(stored.value, hint(CompatLevel::newest()), "{t}");
    }
    // And the values read back typed.
    let df = read_parquet(&out.join("runs.parquet")).unwrap();
    assert_eq!(df.column("contact_losses").unwrap().dtype(), &DataType::UInt32);
    assert!(df.column("peak_force").unwrap().f64().unwrap().iter().all(|v| v.is_some_and(|x| x > 30.0)));
    let summary = read_parquet(&out.join("summary.parquet")).unwrap();
    assert_eq!(summary.height(), 1);
    let rate = summary.column("pass_rate").unwrap().f64().unwrap().get(0).unwrap();
    let lo = summary.column("pass_rate_lo").unwrap().f64().unwrap().get(0).unwrap();
    assert!(lo <= rate);
}

/// A diverged run is a row with `diverged = true` and null metrics, counted
/// in the summary, never dropped.
#[test]
fn diverged_runs_are_rows_with_null_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let text = StudyText::new("div")
        .sampler("grid")
        .scenario("duration", 3.0)
        .scenario("ss_window", 1.0)
        .scenario("wall_stiffness", 60000.0)
        .vary("control_period", "values = [0.001, 0.05]")
        .build();
    let study = study_file(dir.path(), "d.toml", &text);
    let out = dir.path().join("d");
    run(&study, &opts(&out, 2)).unwrap();
    let df = read_parquet(&out.join("runs.parquet")).unwrap();
    assert_eq!(df.height(), 2);
    let diverged: Vec<bool> = df.column("diverged").unwrap().bool().unwrap().iter().map(|x| x.unwrap()).collect();
    assert_eq!(diverged, [false, true]);
    let pass: Vec<bool> = df.column("pass").unwrap().bool().unwrap().iter().map(|x| x.unwrap()).collect();
    assert_eq!(pass, [true, false]);
    for m in forcesweep::metrics::METRIC_NAMES {
        assert!(df.column(m).unwrap().get(1).unwrap().is_null(), "{m} of the diverged run is not null");
        assert!(
            !df.column(m).unwrap().get(0).unwrap().is_null() || m == "settling_time",
            "{m} of the stable run is null"
        );
    }
    let summary = read_parquet(&out.join("summary.parquet")).unwrap();
    assert_eq!(summary.column("diverged").unwrap().u64().unwrap().get(0), Some(1));
}

/// Varying a trajectory parameter gives each run its own reference, and the
/// batch path still equals the scalar path run by run.
#[test]
fn studies_that_vary_the_trajectory_reproduce_run_by_run() {
    let text = StudyText::new("traj")
        .seed(5)
        .runs(5)
        .scenario("duration", 2.0)
        .scenario("ss_window", 0.5)
        .vary("a3", "normal = { mean = 1.0, std = 0.05, min = 0.9, max = 1.1 }")
        .vary("desired_force", "values = [30.0, 40.0]")
        .gains(SEED_GAINS)
        .gains(UNIT_KP_GAINS)
        .build();
    let study = Study::parse(&text, "traj.toml").unwrap();
    assert!(study.trajectory_varies());
    let plan = Plan::new(&study);
    let rows = forcesweep::study::run_range(&study, &plan, 0..10, 2, &forcesweep::study::NoProgress).unwrap();
    for r in &rows {
        let one = forcesweep::study::run_one(&study, &plan, r.run, None);
        assert_eq!(&one, r, "run {}", r.run);
    }
    assert!(rows.iter().all(|r| !r.outcome.diverged()));
}

#[test]
fn the_summary_counts_why_runs_fail_as_check_and_the_report_do() {
    // A short link (a3 below the model's) never reaches the wall; noise and
    // the seed gains break the force bound; a contact_losses bound too.
    let dir = tempfile::tempdir().unwrap();
    let study_text = small_study("why", 48, "lhs")
        .replace("[vary.wall_stiffness]", "[vary.a3]\nuniform = [0.995, 1.0]\n[vary.wall_stiffness]")
        .replace("[scenario]", "[scenario]\nmodel_a3 = 1.0")
        .replace("ss_error_max_abs = 0.5", "ss_error_max_abs = 0.5\ncontact_losses = 0");
    let file = study_file(dir.path(), "why.toml", &study_text);
    let out = run_in(dir.path(), &["run", file.to_str().unwrap(), "--no-report", "--quiet"]);
    assert!(out.status.success(), "{}", text(&out));
    let study = forcesweep::study::Study::load(&file).unwrap();
    let results = dir.path().join("results/why");
    let summary = read_parquet(&results.join("summary.parquet")).unwrap();
    let rows = forcesweep::commands::read_rows(&results, &study).unwrap();
    let u64s =
        |name: &str| -> Vec<u64> { summary.column(name).unwrap().u64().unwrap().iter().map(|x| x.unwrap()).collect() };
    let (runs, passed, diverged) = (u64s("runs"), u64s("passed"), u64s("diverged"));
    let (never, lost, broke) = (u64s("never_touched"), u64s("lost_contact"), u64s("broke_ss_error_max_abs"));
    let (broke_losses, early) = (u64s("broke_contact_losses"), u64s("engaged_before_contact"));
    let grazed = u64s("never_engaged");
    for (g, gain) in study.gains.iter().enumerate() {
        let mut want = forcesweep::study::tolerance::FailureCounts::default();
        for r in rows.iter().filter(|r| r.gain == g) {
            want.add(&study.tolerance, &r.outcome);
        }
        assert_eq!(study.gains[g].name, gain.name);
        // The summary's counts read back are the counts of the rows.
        let back = forcesweep::output::summary_failure_counts(&summary, &study).unwrap();
        assert_eq!(back[g], want, "gain set {}", gain.name);
        let broke_of = |m| want.broke.get(&m).copied().unwrap_or(0);
        assert_eq!(
            (runs[g], passed[g], diverged[g], never[g], grazed[g], lost[g], early[g]),
            (
                want.runs,
                want.runs - want.failing,
                want.diverged,
                want.never_touched,
                want.never_engaged,
                want.lost_contact,
                want.engaged_before_contact
            ),
            "{}",
            gain.name
        );
        assert_eq!((broke[g], broke_losses[g]), (broke_of(Metric::SsErrorMaxAbs), broke_of(Metric::ContactLosses)));
        // Each failing run is counted once.
        assert_eq!(
            diverged[g] + never[g] + grazed[g] + lost[g] + broke[g] + broke_losses[g],
            runs[g] - passed[g],
            "{}",
            gain.name
        );
    }
    assert!(never.iter().sum::<u64>() > 0, "a short link never touches: {never:?}");
    assert!(broke.iter().sum::<u64>() > 0, "the seed gains break the force bound: {broke:?}");
}

#[test]
fn a_run_that_touches_but_never_engages_is_a_graze_not_a_broken_bound() {
    // A contact threshold above any contact force: every run touches the
    // wall and the force loop never latches, so every failure is a graze,
    // in the summary, the run's verdict and check's list.
    let dir = tempfile::tempdir().unwrap();
    let body = small_study("graze", 6, "lhs")
        .replace("contact_threshold = 1.0", "contact_threshold = 500.0")
        .replace("ss_error_max_abs = 0.5", "ss_error_max_abs = 0.5\ncontact_losses = 0");
    let file = study_file(dir.path(), "graze.toml", &body);
    let out = run_in(dir.path(), &["run", file.to_str().unwrap(), "--quiet"]);
    assert!(out.status.success(), "{}", text(&out));
    // The trace figure shows the graze that pressed hardest, and no passing
    // run (there is none).
    let svg = std::fs::read_to_string(dir.path().join("report/graze/seed-traces.svg")).unwrap();
    assert!(svg.contains("grazed, never engaged: run"), "no graze in the traces");
    assert!(!svg.contains("passing: run"));
    let summary = read_parquet(&dir.path().join("results/graze/summary.parquet")).unwrap();
    let u64s =
        |name: &str| -> Vec<u64> { summary.column(name).unwrap().u64().unwrap().iter().map(|x| x.unwrap()).collect() };
    let runs = u64s("runs");
    assert_eq!(u64s("never_engaged"), runs, "every run grazes");
    for c in ["never_touched", "lost_contact", "broke_ss_error_max_abs", "broke_contact_losses"] {
        assert!(u64s(c).iter().all(|&n| n == 0), "{c}: {:?}", u64s(c));
    }
    let check = run_in(dir.path(), &["check", file.to_str().unwrap(), "--results", "results/graze"]);
    assert_eq!(check.status.code(), Some(1), "{}", text(&check));
    assert!(text(&check).contains("touched but never engaged"), "{}", text(&check));
}

#[test]
fn the_study_file_page_lists_every_metric_a_tolerance_can_bound() {
    let doc = std::fs::read_to_string(crate::common::root().join("docs/study-file.md")).unwrap();
    let outputs = std::fs::read_to_string(crate::common::root().join("docs/outputs.md")).unwrap();
    assert!(doc.contains("docs/outputs.md"), "docs/study-file.md links the metrics' definitions");
    for m in forcesweep::metrics::Metric::ALL {
        let name = format!("`{}`", m.name());
        assert!(doc.contains(&name), "docs/study-file.md does not list {name}");
        assert!(outputs.contains(m.name()), "docs/outputs.md does not define {name}");
    }
}
