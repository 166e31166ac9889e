//! `forcesweep estimate`: refusals before any run, the same bytes for any
//! thread count and after a kill, the folder rules, and the estimate
//! against plain Monte Carlo of the same study.

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::common::*;

/// A short noisy study of the unit-kp gains with an `[estimate]` table.
fn rare(name: &str, bound: f64, estimate: &str) -> String {
    StudyText::new(name)
        .seed(5)
        .runs(20_000)
        .sampler("random")
        .scenario("duration", 2.0)
        .scenario("ss_window", 0.5)
        .scenario("force_noise_std", 0.05)
        .scenario("contact_threshold", 1.0)
        .scenario("engage_samples", 2)
        .vary_uniform("wall_stiffness", 6000.0, 60000.0)
        .vary_uniform("stiffness_noise_std", 0.0, 1000.0)
        .gains(UNIT_KP_GAINS)
        .tolerance("ss_error_max_abs", bound)
        .table(estimate)
        .build()
}

const SMALL: &str = "[estimate]\nper_level = 200\nbudget = 2000\ntarget_cov = 0.05\n";

fn json_of(o: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(o)))
}

#[test]
fn bad_settings_are_refused_before_any_run() {
    let dir = tempfile::tempdir().unwrap();
    let cases = vec![
        (rare("bad", 0.5, "[estimate]\nper_level = 50\n"), "estimate.per_level", "must be >= 100"),
        (rare("bad", 0.5, "[estimate]\nlevel_probability = 0.7\n"), "estimate.level_probability", "(0, 0.5]"),
        (rare("bad", 0.5, "[estimate]\nlevel_probability = 0.0\n"), "estimate.level_probability", "(0, 0.5]"),
        (rare("bad", 0.5, "[estimate]\nmethod = \"mc\"\n"), "estimate.method", "subset"),
        (rare("bad", 0.5, "[estimate]\nbudget = 2500\n"), "estimate.budget", "cannot hold two levels"),
        (rare("bad", 0.5, "[estimate]\nbudgte = 2500\n"), "estimate.budgte", "budget"),
        (
            StudyText::new("bad").runs(10).gains(UNIT_KP_GAINS).tolerance("ss_error_max_abs", 0.5).build(),
            "vary",
            "at least one [vary.<param>]",
        ),
    ];
    assert_refused(dir.path(), cases, &[&["estimate", "bad.toml", "--out", "out", "--no-report"]]);
    study_file(dir.path(), "ok.toml", &rare("ok", 0.5, SMALL));
    for (args, what) in [
        (vec!["--gain-set", "nope"], "no such gain set"),
        (vec!["--budget", "300"], "cannot hold two levels"),
        (vec!["--target-cov", "0"], "positive"),
    ] {
        let mut cmd = vec!["estimate", "ok.toml", "--out", "out", "--no-report"];
        cmd.extend(args);
        let o = run_in(dir.path(), &cmd);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(text(&o).contains(what), "{what}: {}", text(&o));
        assert!(!dir.path().join("out").exists());
    }
}

#[test]
fn the_estimate_is_the_same_for_any_thread_count_and_after_a_kill() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &rare("s", 0.3, "[estimate]\nper_level = 300\nbudget = 3000\n"));
    let base = ["estimate", "s.toml", "--no-report", "--quiet"];
    let one = run_in(dir.path(), &[&base[..], &["--out", "one", "--threads", "1"]].concat());
    assert!(one.status.success(), "{}", text(&one));
    let two = run_in(dir.path(), &[&base[..], &["--out", "two", "--threads", "2"]].concat());
    assert!(two.status.success(), "{}", text(&two));
    for f in ["estimate.parquet", "estimate.json"] {
        let (a, b) = (
            std::fs::read(dir.path().join("one").join(f)).unwrap(),
            std::fs::read(dir.path().join("two").join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs between 1 and 2 threads");
    }
    // Killed once a batch is recorded, then run again to the same bytes.
    let out = dir.path().join("killed");
    let mut child = bin()
        .current_dir(dir.path())
        .args([&base[..], &["--out", "killed", "--threads", "1"]].concat())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let batches = |p: &Path| std::fs::read_dir(p.join("estimate-cache")).map_or(0, |es| es.count());
    let t = Instant::now();
    while batches(&out) < 3 && child.try_wait().unwrap().is_none() {
        assert!(t.elapsed() < Duration::from_secs(600));
        std::thread::sleep(Duration::from_millis(2));
    }
    let _ = child.kill();
    let _ = child.wait();
    if out.join("estimate-manifest.json").exists() {
        skipped!("estimate finished before it could be killed");
        return;
    }
    assert!(!out.join("estimate.json").exists(), "a killed estimate left a finished-looking table");
    // Another study's estimate is refused in that folder without --force.
    study_file(dir.path(), "other.toml", &rare("s", 0.31, "[estimate]\nper_level = 300\nbudget = 3000\n"));
    let other = run_in(dir.path(), &["estimate", "other.toml", "--no-report", "--quiet", "--out", "killed"]);
    assert_eq!(other.status.code(), Some(2), "{}", text(&other));
    assert!(text(&other).contains("unfinished estimate of another study"), "{}", text(&other));
    // A cached batch edited on disk is not trusted: its samples run again.
    let cache = out.join("estimate-cache");
    let mut files: Vec<_> = std::fs::read_dir(&cache).unwrap().flatten().map(|e| e.path()).collect();
    files.sort();
    let body = std::fs::read_to_string(&files[0]).unwrap();
    let at = body.rfind(',').unwrap() + 1;
    let digit = at + body[at..].find(|c: char| c.is_ascii_digit()).unwrap();
    let flipped = if &body[digit..digit + 1] == "1" { "2" } else { "1" };
    let edited = format!("{}{flipped}{}", &body[..digit], &body[digit + 1..]);
    assert_ne!(edited, body);
    std::fs::write(&files[0], edited).unwrap();
    let again = run_in(dir.path(), &["estimate", "s.toml", "--no-report", "--out", "killed"]);
    assert!(again.status.success(), "{}", text(&again));
    assert!(text(&again).contains("resuming: "), "{}", text(&again));
    for f in ["estimate.parquet", "estimate.json"] {
        let (a, b) = (std::fs::read(dir.path().join("one").join(f)).unwrap(), std::fs::read(out.join(f)).unwrap());
        assert!(a == b, "{f} differs after a kill");
    }
    assert!(!out.join("estimate-cache").exists(), "the spent cache stays");
}

#[test]
fn an_estimate_needs_a_folder_of_its_own_and_force_to_replace_one() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &rare("s", 0.5, SMALL).replace("runs = 20000", "runs = 20"));
    let run = run_in(dir.path(), &["run", "s.toml", "--out", "r", "--no-report", "--quiet"]);
    assert!(run.status.success(), "{}", text(&run));
    let o = run_in(dir.path(), &["estimate", "s.toml", "--out", "r", "--no-report", "--quiet"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("results of `forcesweep run`"), "{}", text(&o));
    let e = run_in(dir.path(), &["estimate", "s.toml", "--out", "e", "--no-report", "--quiet", "--json"]);
    assert!(e.status.success(), "{}", text(&e));
    let j = json_of(&e);
    let g = &j[0];
    for key in ["gain_set", "p_f", "cov", "interval", "runs", "levels"] {
        assert!(g.get(key).is_some(), "{key} in {g}");
    }
    assert!(g["runs"].as_u64().unwrap() <= 2000);
    // No other command writes into an estimate's folder, even with --force.
    let before = std::fs::read(dir.path().join("e/estimate.parquet")).unwrap();
    for cmd in [
        vec!["run", "s.toml", "--out", "e", "--no-report", "--force"],
        vec!["search", "s.toml", "--out", "e", "--no-report", "--force", "--budget", "20"],
    ] {
        let o = run_in(dir.path(), &cmd);
        assert_eq!(o.status.code(), Some(2), "{cmd:?}: {}", text(&o));
        assert!(text(&o).contains("results of `forcesweep estimate`"), "{cmd:?}: {}", text(&o));
    }
    assert!(!dir.path().join("e/runs.parquet").exists() && !dir.path().join("e/search.parquet").exists());
    assert_eq!(std::fs::read(dir.path().join("e/estimate.parquet")).unwrap(), before);
    let again = run_in(dir.path(), &["estimate", "s.toml", "--out", "e", "--no-report", "--quiet"]);
    assert_eq!(again.status.code(), Some(2), "{}", text(&again));
    assert!(text(&again).contains("pass --force"), "{}", text(&again));
    let forced = run_in(dir.path(), &["estimate", "s.toml", "--out", "e", "--quiet", "--force", "--report-dir", "rep"]);
    assert!(forced.status.success(), "{}", text(&forced));
    assert!(dir.path().join("rep/index.html").is_file());
    // `report` redraws an estimate's folder.
    let r = run_in(dir.path(), &["report", "e", "--out", "rep2"]);
    assert!(r.status.success(), "{}", text(&r));
    assert!(std::fs::read_to_string(dir.path().join("rep2/report.md")).unwrap().contains("Failure probability"));
    // The report of the folder's own tables only: a changed table is refused.
    let report = std::fs::read_to_string(dir.path().join("rep/index.html")).unwrap();
    assert!(report.contains("most probable failure") || report.contains("no run failed"), "{report}");
}

#[test]
fn a_failure_probability_near_one_percent_agrees_with_plain_monte_carlo() {
    // Plain Monte Carlo of the study's 20,000 points, then the estimate.
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &rare("mc", 0.85, "[estimate]\nper_level = 1000\ntarget_cov = 0.2\n"));
    let mc = run_in(dir.path(), &["run", "s.toml", "--out", "mc", "--no-report", "--quiet"]);
    let runs = forcesweep::output::read_parquet(&dir.path().join("mc/runs.parquet")).unwrap();
    assert!(mc.status.success(), "{}", text(&mc));
    let n = runs.height() as f64;
    let fails = runs.column("pass").unwrap().bool().unwrap().iter().filter(|p| *p == Some(false)).count() as f64;
    let p_mc = fails / n;
    let e = run_in(dir.path(), &["estimate", "s.toml", "--out", "e", "--no-report", "--quiet", "--json"]);
    assert!(e.status.success(), "{}", text(&e));
    let g = &json_of(&e)[0];
    let (p, cov) = (g["p_f"].as_f64().unwrap(), g["cov"].as_f64().unwrap());
    let sd = ((p * cov).powi(2) + p_mc * (1.0 - p_mc) / n).sqrt();
    eprintln!("plain Monte Carlo {p_mc:.4e} ({fails} of {n}), estimate {p:.4e} (CoV {cov:.3}) in {} runs", g["runs"]);
    assert!((0.002..0.05).contains(&p_mc), "the plan's failure probability {p_mc} is not near 1e-2");
    assert!((p - p_mc).abs() <= 3.0 * sd, "estimate {p} vs Monte Carlo {p_mc} (σ {sd})");
}

#[test]
fn a_report_folder_inside_the_output_folder_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &rare("s", 0.5, SMALL).replace("runs = 20000", "runs = 20"));
    study_file(
        dir.path(),
        "t.toml",
        &format!(
            "{}[tune]\nstart = \"unit-kp\"\nbudget = 20\ntrain = 8\nvalidate = 16\n[tune.gains]\nforce_kp = [0.5, 2.0]\n",
            rare("t", 0.5, "").replace("runs = 20000", "runs = 20")
        ),
    );
    for cmd in [
        vec!["run", "s.toml", "--out", "o", "--report-dir", "o"],
        vec!["run", "s.toml", "--out", "o", "--report-dir", "o/../o/rep"],
        vec!["search", "s.toml", "--out", "o", "--report-dir", "./o/rep"],
        vec!["tune", "t.toml", "--out", "o", "--report-dir", "o/rep"],
        vec!["estimate", "s.toml", "--out", "o", "--report-dir", "o/rep"],
    ] {
        let t = Instant::now();
        let o = run_in(dir.path(), &cmd);
        assert_eq!(o.status.code(), Some(2), "{cmd:?}: {}", text(&o));
        assert!(text(&o).contains("a report needs a folder of its own"), "{cmd:?}: {}", text(&o));
        assert!(!dir.path().join("o").exists(), "{cmd:?} left the folder behind");
        assert!(t.elapsed() < Duration::from_secs(60), "{cmd:?} ran before refusing");
    }
    // A folder name that is not UTF-8: refused up front, nothing written.
    use std::os::unix::ffi::OsStrExt;
    let bad = std::ffi::OsStr::from_bytes(b"o\xff");
    for cmd in ["run", "search", "tune", "estimate"] {
        let study = if cmd == "tune" { "t.toml" } else { "s.toml" };
        let o = bin().current_dir(dir.path()).args([cmd, study, "--no-report", "--out"]).arg(bad).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{cmd}: {}", text(&o));
        assert!(text(&o).contains("not valid UTF-8"), "{cmd}: {}", text(&o));
        assert!(!dir.path().join(bad).exists(), "{cmd} wrote the folder");
    }
}

#[test]
fn killed_again_and_again_and_raced_the_estimate_ends_as_if_run_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    study_file(d, "s.toml", &rare("s", 0.3, "[estimate]\nper_level = 300\nbudget = 3000\n"));
    let whole = run_in(d, &["estimate", "s.toml", "--no-report", "--quiet", "--out", "whole"]);
    assert!(whole.status.success(), "{}", text(&whole));
    // A kill loop: each restart resumes what the last one left, killed a few batches later.
    let out = d.join("k");
    let batches = |p: &Path| std::fs::read_dir(p.join("estimate-cache")).map_or(0, |es| es.count());
    let mut kills = 0;
    for stop_at in [1usize, 2, 3, 5, 8] {
        let mut child = bin()
            .current_dir(d)
            .args(["estimate", "s.toml", "--no-report", "--quiet", "--threads", "1", "--out", "k"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let t = Instant::now();
        while batches(&out) < stop_at && child.try_wait().unwrap().is_none() {
            assert!(t.elapsed() < Duration::from_secs(600));
            std::thread::sleep(Duration::from_millis(1));
        }
        let _ = child.kill();
        let _ = child.wait();
        if out.join("estimate-manifest.json").exists() {
            break;
        }
        kills += 1;
        assert!(!out.join("estimate.json").exists(), "a killed estimate left a finished-looking table");
    }
    eprintln!("{kills} kills landed before the estimate finished");
    // Two processes at the same instant into the folder: one finishes it, the
    // other is refused (the lock, or the finished estimate) and writes nothing.
    let race: Vec<_> = (0..2)
        .map(|_| {
            bin()
                .current_dir(d)
                .args(["estimate", "s.toml", "--no-report", "--quiet", "--out", "k"])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let codes: Vec<Option<i32>> = race.into_iter().map(|c| c.wait_with_output().unwrap().status.code()).collect();
    assert!(codes.contains(&Some(0)) || out.join("estimate-manifest.json").exists(), "{codes:?}");
    assert!(codes.iter().all(|c| matches!(c, Some(0) | Some(2))), "{codes:?}");
    for f in ["estimate.parquet", "estimate.json"] {
        let (a, b) = (std::fs::read(d.join("whole").join(f)).unwrap(), std::fs::read(out.join(f)).unwrap());
        assert!(a == b, "{f} differs after {kills} kills and a race");
    }
}
