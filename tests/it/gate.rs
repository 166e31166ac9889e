//! `check` gates on tolerances; `rerun` reproduces rows bit for bit.

use forcesweep::commands::{CheckOptions, FolderOptions, RunOptions, check, rerun, run};

use crate::common::{StudyText, root, run_in, small_study, study_file, text};

/// The seed gains (the default gain set) on soft walls miss ±0.5 N
/// (MODEL.md): `check` must fail and name the runs.
#[test]
fn a_study_known_to_fail_makes_check_exit_1_and_names_the_runs() {
    let dir = tempfile::tempdir().unwrap();
    let soft = StudyText::new("soft")
        .seed(3)
        .runs(6)
        .sampler("lhs")
        .vary_uniform("wall_stiffness", 6000.0, 9000.0)
        .vary_uniform("stiffness_noise_std", 0.0, 1000.0)
        .tolerance("ss_error_max_abs", 0.5)
        .build();
    study_file(dir.path(), "soft.toml", &soft);
    let out = run_in(dir.path(), &["check", "soft.toml", "--quiet", "--junit", "junit.xml", "--max-lines", "4"]);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(t.contains("0 of 6 runs pass"), "{t}");
    // The bounds as the report writes them.
    assert!(t.contains("(|ss_error_max_abs| ≤ 0.5; not diverged)") && !t.contains("<="), "{t}");
    assert_eq!(t.matches("FAIL run ").count(), 4, "{t}");
    assert!(t.contains("... and 2 more failing runs (6 of 6 fail in all)"), "{t}");
    assert!(t.contains("ss_error_max_abs = ") && t.contains("exceeds 0.5"), "{t}");
    assert!(t.contains("wall_stiffness=") && t.contains("stiffness_noise_std=") && t.contains("seed "), "{t}");
    assert!(t.contains("reproduce: forcesweep rerun results/soft --run "), "{t}");
    // Sorted worst first.
    let sev: Vec<f64> = t.lines().filter_map(|l| l.split('(').next_back()?.strip_suffix("x)")?.parse().ok()).collect();
    assert!(sev.windows(2).all(|w| w[0] >= w[1]) && sev.len() == 4, "{sev:?}");
    // The printed command reproduces a failing row.
    let first = t.lines().find_map(|l| l.trim().strip_prefix("reproduce: forcesweep ")).unwrap();
    let args: Vec<&str> = first.split_whitespace().collect();
    let re = run_in(dir.path(), &args);
    assert!(re.status.success() && text(&re).contains("identical, bit for bit"), "{}", text(&re));
    let junit = std::fs::read_to_string(dir.path().join("junit.xml")).unwrap();
    let report = quick_junit::Report::deserialize_from_str(&junit).unwrap();
    assert_eq!((report.tests, report.failures), (6, 6), "{junit}");
    assert_eq!(junit.matches("<failure ").count(), 6, "{junit}");
    assert!(junit.contains("reproduce: forcesweep rerun results/soft --run "), "{junit}");
    // Each test case is named by its gain set and varied parameters, with units.
    let case = report.test_suites[0].test_cases.iter().find(|c| c.name.as_str().ends_with("(run 0)")).unwrap();
    let name = case.name.as_str();
    assert!(name.starts_with("seed: wall_stiffness = ") && name.contains(" N/m, stiffness_noise_std = "), "{name}");
    assert!(junit.contains("exceeds 0.5 N by "), "the failure names the bound and the margin: {junit}");
    // `check` wrote its own page, not the study's report.
    assert!(dir.path().join("report/soft-check/index.html").is_file() && !dir.path().join("report/soft").exists());
    // The same results judged through --results, without a page.
    std::fs::remove_dir_all(dir.path().join("report/soft-check")).unwrap();
    let again = run_in(dir.path(), &["check", "--results", "results/soft", "--no-report"]);
    assert_eq!(again.status.code(), Some(1));
    assert!(!dir.path().join("report/soft-check").exists(), "--no-report wrote a page");
}

#[test]
fn check_s_page_lists_the_failing_runs_worst_first_and_the_closest_calls() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &small_study("gate", 24, "lhs"));
    let out = run_in(dir.path(), &["check", "s.toml", "--quiet", "--report-dir", "page"]);
    let t = text(&out);
    assert!(t.contains("report: page/index.html"), "{t}");
    let html = std::fs::read_to_string(dir.path().join("page/index.html")).unwrap();
    // The gate's verdict first, one line per gain set and the gate's own.
    let answer = &html[html.find("<ul class=\"answer\">").unwrap()..html.find("</ul>").unwrap()];
    assert!(answer.contains("<b>seed</b>: ") && answer.contains("<b>unit-kp</b>: "), "{answer}");
    assert!(answer.contains("<b>gate: "), "{answer}");
    let (failing, closest) = (html.find(">Failing runs</h2>").unwrap(), html.find(">Closest calls</h2>").unwrap());
    assert!(failing < closest);
    // The failing runs as `check` prints them, in its order (worst first).
    let printed: Vec<&str> =
        t.lines().filter_map(|l| l.strip_prefix("FAIL run ")).map(|l| l.split(' ').next().unwrap()).collect();
    assert!(!printed.is_empty(), "{t}");
    let rows: Vec<&str> =
        html[failing..closest].split("<tr><td>").skip(1).map(|r| r.split("</td>").next().unwrap()).collect();
    assert_eq!(rows[..printed.len()], printed[..], "{t}");
    // The passing runs with the least margin on the bound, least first.
    let section = &html[closest..];
    assert!(section.contains("<code>|ss_error_max_abs|</code> ≤ 0.5 N"), "{section}");
    let margins: Vec<f64> =
        section.split(": margin ").skip(1).map(|m| m.split(' ').next().unwrap().parse().unwrap()).collect();
    assert!(!margins.is_empty() && margins.windows(2).all(|w| w[0] <= w[1]), "{margins:?}");
    assert!(margins.iter().all(|m| *m >= 0.0), "a passing run has a margin ≥ 0: {margins:?}");
    // The worst failure and the closest call are drawn, re-simulated.
    assert!(dir.path().join("page/check-traces.png").is_file());
}

#[test]
fn the_ci_study_passes_with_its_gain_set() {
    let dir = tempfile::tempdir().unwrap();
    let opts = CheckOptions {
        max_lines: 10,
        folder: FolderOptions {
            out: Some(dir.path().join("ci")),
            quiet: true,
            no_report: true,
            ..FolderOptions::default()
        },
        ..CheckOptions::default()
    };
    let r = check(Some(&root().join("studies/ci.toml")), &opts).unwrap();
    assert!(r.ok, "{}", r.text);
    assert!(r.text.contains("32 of 32 runs pass"), "{}", r.text);
}

#[test]
fn the_statistical_gate_uses_the_wilson_lower_bound() {
    let dir = tempfile::tempdir().unwrap();
    let base = small_study("rate", 12, "lhs");
    let out = dir.path().join("r");
    let study = study_file(dir.path(), "r.toml", &base);
    run(&study, &RunOptions::into_folder(out.clone())).unwrap();
    let judge = |extra: &str| {
        let p = study_file(
            dir.path(),
            "gate.toml",
            &base.replace("ss_error_max_abs = 0.5", &format!("ss_error_max_abs = 0.5\n{extra}")),
        );
        check(Some(&p), &CheckOptions { results: Some(out.clone()), max_lines: 0, ..CheckOptions::default() }).unwrap()
    };
    let strict = judge("min_pass_rate = 0.99");
    assert!(!strict.ok && strict.text.contains("Wilson"), "{}", strict.text);
    let lax = judge("min_pass_rate = 0.05\nconfidence = 0.9");
    assert!(lax.ok, "{}", lax.text);
    assert!(lax.text.contains("90 % Wilson interval"), "{}", lax.text);
    // The gate is per gain set: the seed gains (2 of 12, lower 90 % bound
    // 0.057) fail 0.1 although the pooled 13 of 24 (lower bound 0.38) would
    // clear it; the verdict names them.
    let per_gain = judge("min_pass_rate = 0.1\nconfidence = 0.9");
    assert!(!per_gain.ok, "{}", per_gain.text);
    assert!(per_gain.text.contains("→ FAIL (not: seed)"), "{}", per_gain.text);
}

#[test]
fn rerun_reproduces_rows_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let study = study_file(dir.path(), "s.toml", &small_study("re", 9, "random"));
    let out = dir.path().join("re");
    run(&study, &RunOptions::into_folder(out.clone())).unwrap();
    for n in [0, 3, 8, 13, 17] {
        let (t, same) = rerun(&out, n, None, false).unwrap();
        assert!(same, "run {n}:\n{t}");
        assert!(t.contains("identical, bit for bit"), "{t}");
        assert!(t.contains("peak_force") && t.contains("stiffness_noise_std"), "{t}");
    }
    // The printed values are the row's, in shortest round-trip form.
    let df = forcesweep::output::read_parquet(&out.join("runs.parquet")).unwrap();
    let peak = df.column("peak_force").unwrap().f64().unwrap().get(13).unwrap();
    let (t, _) = rerun(&out, 13, Some(&dir.path().join("trace.parquet")), false).unwrap();
    let line = t.lines().find(|l| l.starts_with("peak_force")).unwrap();
    assert_eq!(line.split_whitespace().nth(1).unwrap().parse::<f64>().unwrap().to_bits(), peak.to_bits());
    let trace = forcesweep::output::read_parquet(&dir.path().join("trace.parquet")).unwrap();
    assert_eq!(trace.height(), 2000);
    assert!(rerun(&out, 99, None, false).is_err());
}

#[test]
fn simulate_prints_named_metrics_and_writes_a_trace() {
    let dir = tempfile::tempdir().unwrap();
    let out = run_in(dir.path(), &["simulate", "--wall-stiffness", "30000", "--duration", "2", "--trace", "t.parquet"]);
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    for m in forcesweep::metrics::METRIC_NAMES {
        assert!(t.lines().any(|l| l.starts_with(m)), "{m} missing: {t}");
    }
    let df = forcesweep::output::read_parquet(&dir.path().join("t.parquet")).unwrap();
    let names: Vec<String> = df.get_column_names().iter().map(|s| s.to_string()).collect();
    for c in ["t", "theta1", "d2", "theta3", "theta1_dot", "theta1_ref", "f_n", "fhat_x", "engaged"] {
        assert!(names.iter().any(|n| n == c), "{c} not in {names:?}");
    }
    // The same run as CSV: the same values, bit for bit, and its own CSV it
    // replaces; an extension that names no format is refused before the run.
    for _ in 0..2 {
        let csv = run_in(dir.path(), &["simulate", "--wall-stiffness", "30000", "--duration", "2", "--trace", "t.csv"]);
        assert!(csv.status.success(), "{}", text(&csv));
    }
    let body = std::fs::read_to_string(dir.path().join("t.csv")).unwrap();
    let mut lines = body.lines();
    assert_eq!(lines.next().unwrap().split(',').collect::<Vec<_>>(), forcesweep::output::TRACE_COLUMNS);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), df.height());
    for (j, name) in forcesweep::output::TRACE_COLUMNS.iter().enumerate() {
        let col = df.column(name).unwrap();
        for (i, row) in rows.iter().enumerate() {
            let want = match col.dtype() {
                polars::prelude::DataType::Boolean => col.bool().unwrap().get(i).unwrap().to_string(),
                _ => format!("{:?}", col.f64().unwrap().get(i).unwrap()),
            };
            assert_eq!(row[j], want, "{name} at sample {i}");
            if *name != "engaged" {
                assert_eq!(row[j].parse::<f64>().unwrap().to_bits(), col.f64().unwrap().get(i).unwrap().to_bits());
            }
        }
    }
    let other = run_in(dir.path(), &["simulate", "--duration", "2", "--trace", "t.txt"]);
    assert_eq!(other.status.code(), Some(2), "{}", text(&other));
    assert!(text(&other).contains("--trace t.txt: the extension names the trace's format: .parquet or .csv"));
    assert!(!dir.path().join("t.txt").exists());
    let bad = run_in(dir.path(), &["simulate", "--m2", "-3"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(text(&bad).contains("--m2"), "{}", text(&bad));
}

/// `check STUDY.toml` replaces another study's results (same name, other
/// gains) only with `--force`, as `run` does; its own study's folder it
/// re-runs freely.
#[test]
fn check_refuses_to_overwrite_another_studys_results_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let a = crate::common::small_study("same", 4, "random");
    let b = a.replace("force_kd = 50.0", "force_kd = 60.0");
    assert_ne!(a, b);
    crate::common::study_file(d, "a.toml", &a);
    crate::common::study_file(d, "b.toml", &b);
    let o = crate::common::run_in(d, &["run", "a.toml", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", crate::common::text(&o));
    let before = std::fs::read(d.join("results/same/runs.parquet")).unwrap();
    let o = crate::common::run_in(d, &["check", "b.toml", "--quiet"]);
    assert_eq!(o.status.code(), Some(2), "{}", crate::common::text(&o));
    assert!(crate::common::text(&o).contains("holds the results of another study"), "{}", crate::common::text(&o));
    assert_eq!(
        std::fs::read(d.join("results/same/runs.parquet")).unwrap(),
        before,
        "nothing of the other study's touched"
    );
    // Its own folder: check re-runs it (exit 0 or 1 by the gate, never 2).
    let o = crate::common::run_in(d, &["check", "a.toml", "--quiet"]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", crate::common::text(&o));
    let o = crate::common::run_in(d, &["check", "b.toml", "--quiet", "--force"]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", crate::common::text(&o));
    assert_ne!(std::fs::read(d.join("results/same/runs.parquet")).unwrap(), before, "--force replaces them");
}

/// A gain set's verdict is said one way: the lines `run` prints from the
/// summary are the lines `check` prints from the rows it judged, and the
/// report opens each gain set with the same text.
#[test]
fn run_check_and_the_report_say_a_gain_sets_verdict_the_same_way() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "two.toml", &small_study("two", 24, "lhs"));
    let ran = run_in(dir.path(), &["run", "two.toml", "--report-dir", "rep"]);
    assert!(ran.status.success(), "{}", text(&ran));
    let lines = |t: &str| -> Vec<String> {
        t.lines().filter(|l| l.contains(" pass (") && l.contains("% Wilson), ")).map(str::to_string).collect()
    };
    let from_run = lines(&text(&ran));
    assert_eq!(from_run.len(), 2, "{}", text(&ran));
    assert!(from_run[0].trim_start().starts_with("seed ") && from_run[1].contains("unit-kp"), "{from_run:?}");
    let checked = run_in(dir.path(), &["check", "--results", "results/two"]);
    assert_eq!(lines(&text(&checked)), from_run, "{}", text(&checked));
    let html = std::fs::read_to_string(dir.path().join("rep/index.html")).unwrap();
    for l in &from_run {
        let body = l.trim_start().split_once("  ").unwrap().1.trim_start();
        let body = body.split("; fails:").next().unwrap();
        assert!(html.contains(body), "{body} not in the report");
    }
}
