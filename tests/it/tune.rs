//! `forcesweep tune`: refusals before any work, the tuned study reproducing
//! the validation rows, and a killed tune resuming to the same result.

use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::common::{SEED_GAINS, StudyText, bin, run_in, study_file, text};

/// An admittance gain set, a second design beside the seed gains.
const ADM_GAINS: &str = r#"[[gains]]
name = "adm"
design = "admittance"
position_omega_n = 50.0
position_zeta = 1.0
admittance_mass = 20.0
admittance_damping = 1000.0
"#;

/// A small tuning study (64 points, 16 training, 48 fresh, 30 candidates).
fn tune_study(name: &str, tune_extra: &str) -> String {
    StudyText::new(name)
        .seed(7)
        .runs(64)
        .sampler("lhs")
        .scenario("duration", 1.5)
        .scenario("ss_window", 0.5)
        .vary_uniform("wall_stiffness", 6000.0, 60000.0)
        .vary_uniform("stiffness_noise_std", 0.0, 1000.0)
        .gains(SEED_GAINS)
        .gains(ADM_GAINS)
        .tolerance("ss_error_max_abs", 0.5)
        .tolerance("contact_losses", 0)
        .table(&format!(
            r#"[tune]
start = "seed"
budget = 30
train = 16
validate = 48
{tune_extra}
[tune.gains]
force_kp = [0.0, 3.0]
force_ki = {{ log_uniform = [0.1, 20.0] }}
"#
        ))
        .build()
}

#[test]
fn bad_tune_tables_are_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let good = tune_study("t", "");
    let cases: Vec<(String, &str, &str)> = vec![
        (good.replace("force_kp = [0.0, 3.0]", "force_kq = [0.0, 3.0]"), "tune.gains.force_kq", "not a tunable gain"),
        (good.replace("force_kp = [0.0, 3.0]", "name = [0.0, 3.0]"), "tune.gains.name", "not a tunable gain"),
        (
            good.replace("force_kp = [0.0, 3.0]", "admittance_mass = [1.0, 3.0]"),
            "tune.gains.admittance_mass",
            "not a gain of the hybrid design",
        ),
        (good.replace("force_kp = [0.0, 3.0]", "force_kp = [3.0, 3.0]"), "tune.gains.force_kp", "empty or inverted"),
        (good.replace("force_kp = [0.0, 3.0]", "force_kp = [3.0, 1.0]"), "tune.gains.force_kp", "empty or inverted"),
        (good.replace("[0.1, 20.0]", "[0.0, 20.0]"), "tune.gains.force_ki.log_uniform", "0 < low"),
        (good.replace("[0.1, 20.0]", "[-1.0, 20.0]"), "tune.gains.force_ki.log_uniform", "0 < low"),
        (good.replace("train = 16", "train = 0"), "tune.train", "must be >= 1"),
        (good.replace("validate = 48", "validate = 0"), "tune.validate", "must be >= 1"),
        (good.replace("start = \"seed\"", "start = \"nope\""), "tune.start", "not a gain set"),
        (good.replace("[tolerance]\nss_error_max_abs = 0.5\ncontact_losses = 0", ""), "tune", "nothing to tune for"),
        (good.replace("budget = 30", "budget = 19"), "tune.budget", "at least 20"),
        (good.replace("budget = 30", "budget = 30\nbudgett = 3"), "tune.budgett", "did you mean `budget`"),
        (good.replace("force_kp = [0.0, 3.0]", "position_zeta = [-1.0, 3.0]"), "tune.gains.position_zeta", ">= 0"),
        // seek_start below the shortest duration the study runs, not only the fixed one.
        (
            good.replace("force_kp = [0.0, 3.0]", "seek_start = [0.5, 1.4]")
                .replace("[vary.wall_stiffness]", "[vary.duration]\nuniform = [1.0, 2.0]\n[vary.wall_stiffness]")
                .replace("duration = 1.5\n", ""),
            "tune.gains.seek_start",
            "below the shortest duration (1 s)",
        ),
    ];
    crate::common::assert_refused(dir.path(), cases, &[&["tune", "bad.toml", "--out", "out", "--no-report"]]);
    study_file(dir.path(), "ok.toml", &good);
    let o = run_in(dir.path(), &["tune", "ok.toml", "--budget", "5", "--out", "out"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--budget 5"), "{}", text(&o));
}

#[test]
fn the_tuned_study_reproduces_the_validation_rows_and_a_killed_tune_resumes_to_the_same_result() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    study_file(d, "t.toml", &tune_study("t", ""));
    let o = run_in(d, &["tune", "t.toml", "--out", "whole", "--no-report", "--search-budget", "20", "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    // Not on a terminal, the training still says how far it is.
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.lines().any(|l| l.starts_with("t: ") && l.ends_with(" candidates scored")), "{err}");
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in [
        "start",
        "tuned",
        "objective",
        "train_pass_rate",
        "validate_pass_rate",
        "validate_interval",
        "start_validate_pass_rate",
        "p_value",
        "worst",
    ] {
        assert!(j.get(k).is_some(), "--json lacks `{k}`: {j}");
    }
    // A worst point inside tolerance while fresh points fail is said to be milder.
    let (margin, rate) = (j["worst"]["margin"].as_f64().unwrap(), j["validate_pass_rate"].as_f64().unwrap());
    let cert = j["certificate"].as_str().unwrap();
    assert_eq!(cert.contains("inside tolerance though"), margin <= 0.0 && rate < 1.0, "{cert}");
    // tuned.toml runs, and its rows are the validation rows, byte for byte.
    let o = run_in(d, &["run", "whole/tuned.toml", "--out", "again", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    crate::common::same_tables(&d.join("whole"), &d.join("again"));
    // The folder is a results folder: compare, rerun and check work on it.
    let o = run_in(d, &["compare", "whole:seed", "whole:tuned"]);
    assert!(o.status.success() && text(&o).contains("paired by sample point"), "{}", text(&o));
    assert!(run_in(d, &["rerun", "whole", "--run", "2"]).status.success());
    // A second tune into the same folder needs --force.
    let o = run_in(d, &["tune", "t.toml", "--out", "whole", "--no-report", "--search-budget", "20"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    // Killed after some generations, the same command resumes to the same bytes.
    let mut resumed = false;
    for _ in 0..3 {
        let _ = std::fs::remove_dir_all(d.join("part"));
        let gens = || std::fs::read_dir(d.join("part/tune-cache")).map(|es| es.count()).unwrap_or(0) >= 2;
        let args = ["tune", "t.toml", "--out", "part", "--no-report", "--search-budget", "20", "--threads", "1"];
        kill_when(d, &args, gens, Duration::from_secs(120));
        if !d.join("part/manifest.json").exists() {
            let o = run_in(d, &["tune", "t.toml", "--out", "part", "--no-report", "--search-budget", "20"]);
            assert!(o.status.success(), "{}", text(&o));
            assert!(text(&o).contains("resuming:"), "{}", text(&o));
            resumed = true;
            break;
        }
    }
    assert!(resumed, "no kill landed before the tune finished");
    same_tune_files(&d.join("whole"), &d.join("part"));
    assert!(!d.join("part/tune-cache").exists(), "the cache is removed after the commit");
}

#[test]
fn the_tune_is_the_same_on_any_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    study_file(d, "t.toml", &tune_study("t", "objective = \"worst\"\n"));
    for (out, threads) in [("one", "1"), ("two", "2")] {
        let o =
            run_in(d, &["tune", "t.toml", "--out", out, "--no-report", "--search-budget", "20", "--threads", threads]);
        assert!(o.status.success(), "{}", text(&o));
    }
    for f in ["tune.parquet", "tune.json", "runs.parquet"] {
        assert!(std::fs::read(d.join("one").join(f)).unwrap() == std::fs::read(d.join("two").join(f)).unwrap(), "{f}");
    }
}

/// A tune from `unit-kp` over `force_kd` within `range` (16 training points).
fn tune_from_unit_kp(kd_range: &str) -> String {
    StudyText::new("s")
        .seed(3)
        .runs(64)
        .sampler("lhs")
        .scenario("duration", 1.5)
        .scenario("ss_window", 0.5)
        .vary_uniform("wall_stiffness", 6000.0, 60000.0)
        .vary_uniform("stiffness_noise_std", 0.0, 1000.0)
        .gains(crate::common::UNIT_KP_GAINS)
        .tolerance("ss_error_max_abs", 0.5)
        .table(&format!(
            "[tune]\nstart = \"unit-kp\"\nbudget = 12\ntrain = 16\nvalidate = 16\n\n[tune.gains]\nforce_kd = {kd_range}\n"
        ))
        .build()
}

/// The start is scored as evaluation 0 on the training points (the
/// objective printed and stored is the start's own, computed here
/// independently), and a tune whose candidates are all worse keeps the
/// start: it says so, and the tuned set is the start's gains.
#[test]
fn tune_scores_the_start_and_never_crowns_a_worse_candidate() {
    use forcesweep::search::tune::{evaluate, training_sample};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (case, range) in [("around", "[100.0, 300.0]"), ("away", "[0.0, 1.0]")] {
        let path = study_file(d, &format!("{case}.toml"), &tune_from_unit_kp(range));
        let out = format!("out-{case}");
        let o = run_in(d, &["tune", path.to_str().unwrap(), "--out", &out, "--no-report", "--search-budget", "20"]);
        assert!(o.status.success(), "{}", text(&o));
        let j: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join(&out).join("tune.json")).unwrap()).unwrap();
        let study = forcesweep::study::Study::load(&path).unwrap();
        let t = study.tune.as_ref().unwrap();
        let sample = training_sample(&study, t.train);
        let (start, _) = evaluate(&study, &sample, std::slice::from_ref(&study.gains[t.start]), 1).unwrap()[0];
        let stored = j["objective"]["start"].as_f64().unwrap();
        assert_eq!(stored.to_bits(), start.to_bits(), "{case}: tune.json's start objective is the start's: {j}");
        let tuned = j["objective"]["tuned"].as_f64().unwrap();
        assert!(tuned <= start, "{case}: tuned {tuned} is worse than the start {start}");
        let log = text(&o);
        if case == "away" {
            // kd in [0, 1] instead of 200: every candidate is worse.
            assert_eq!(j["objective"]["beat_start"], false, "{j}");
            assert!(log.contains("no candidate beat the start"), "{log}");
            assert_eq!(j["tuned"]["gains"]["force_kd"], 200.0, "the tuned set is the start: {j}");
        }
    }
}

/// Two spellings of one study path tune to the same validation study (the
/// same study hash), so `check` and `compare` see one study.
#[test]
fn two_spellings_of_a_study_path_are_one_study() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    study_file(d, "t.toml", &tune_from_unit_kp("[100.0, 300.0]"));
    let mut hashes = Vec::new();
    for (path, out) in [("t.toml", "a"), ("./t.toml", "b")] {
        let o = run_in(d, &["tune", path, "--out", out, "--no-report", "--search-budget", "20"]);
        assert!(o.status.success(), "{}", text(&o));
        let m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join(out).join("manifest.json")).unwrap()).unwrap();
        hashes.push(m["study_hash"].as_str().unwrap().to_string());
    }
    assert_eq!(hashes[0], hashes[1]);
}

#[test]
fn a_run_replacing_a_tune_folder_leaves_no_certificate_behind_and_an_edited_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    study_file(d, "t.toml", &tune_study("t", ""));
    let o = run_in(d, &["tune", "t.toml", "--out", "T", "--no-report", "--search-budget", "20", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let r = run_in(d, &["report", "T", "--out", "rep"]);
    assert!(r.status.success(), "{}", text(&r));
    let page = std::fs::read_to_string(d.join("rep/report.md")).unwrap();
    assert!(page.to_lowercase().contains("certificate"), "the tune's report has its certificate");
    // The certificate as a table: start and tuned side by side, gains at
    // four significant figures, the training and validation rates, the
    // paired comparison and the worst point.
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("T/tune.json")).unwrap()).unwrap();
    let (start, tuned) = (j["start"]["name"].as_str().unwrap(), j["tuned"]["name"].as_str().unwrap());
    assert!(page.contains(&format!("|  | start `{start}` | tuned `{tuned}` |")), "{page}");
    for row in [
        "| `force_kp` | ",
        "| training pass rate of ",
        "| validation pass rate on ",
        "| paired on the fresh points |",
        "| worst point found",
    ] {
        assert!(page.contains(row), "{row} not in {page}");
    }
    let kp = page.lines().find(|l| l.starts_with("| `force_kp` | ")).unwrap();
    let tuned_kp = kp.split(" | ").nth(2).unwrap().split(' ').next().unwrap();
    let digits = tuned_kp.trim_start_matches(['0', '.', '-']).chars().filter(char::is_ascii_digit).count();
    assert!(digits <= 4, "a gain printed with more than four significant figures: {kp}");
    let exact = j["tuned"]["gains"]["force_kp"].as_f64().unwrap();
    assert!((tuned_kp.parse::<f64>().unwrap() - exact).abs() <= 5e-4 * exact.abs(), "{kp} against {exact}");
    // An edited certificate is not drawn.
    let cert = d.join("T/tune.json");
    let body = std::fs::read_to_string(&cert).unwrap();
    std::fs::write(&cert, body.replacen("\"passes\"", "\"passes \"", 1) + " ").unwrap();
    let r = run_in(d, &["report", "T", "--out", "rep"]);
    assert_eq!(r.status.code(), Some(2), "{}", text(&r));
    std::fs::write(&cert, body).unwrap();
    // A run with --force into the tune's folder: its tables, without the tune's files.
    let run = run_in(d, &["run", "t.toml", "--out", "T", "--no-report", "--quiet", "--force"]);
    assert!(run.status.success(), "{}", text(&run));
    for f in ["tune.json", "tune.parquet", "tuned.toml"] {
        assert!(!d.join("T").join(f).exists(), "{f} left behind");
    }
    let r = run_in(d, &["report", "T", "--out", "rep"]);
    assert!(r.status.success(), "{}", text(&r));
    let page = std::fs::read_to_string(d.join("rep/report.md")).unwrap();
    assert!(!page.to_lowercase().contains("certificate"), "a certificate was drawn");
}

/// The validation study is the study on fresh points: it keeps the study's
/// `group_by`, so its summary has the same rows per group as a run's.
#[test]
fn the_validation_study_keeps_the_studys_group_by() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let text_ = tune_study("g", "").replace("[study]\n", "[study]\ngroup_by = [\"wall_stiffness\"]\ngroup_bins = 2\n");
    study_file(d, "g.toml", &text_);
    let o = run_in(d, &["tune", "g.toml", "--out", "v", "--no-report", "--search-budget", "20", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let resolved = std::fs::read_to_string(d.join("v/study.toml")).unwrap();
    assert!(resolved.contains("group_by = [\"wall_stiffness\"]"), "{resolved}");
    let summary = forcesweep::output::read_parquet(&d.join("v/summary.parquet")).unwrap();
    // Three gain sets (seed, admittance, tuned), each overall and in 2 stiffness bins.
    assert_eq!(summary.height(), 3 * 3, "{summary}");
    assert!(summary.column("wall_stiffness_bin_lo").is_ok(), "{summary}");
}

/// The validation streams its rows to chunks as `run` does: a tune killed
/// after a validation chunk resumes from it (the training from its cache)
/// to the same bytes, the validation's progress is in a log, and the spent
/// chunks go at the commit.
#[test]
fn a_tune_killed_in_its_validation_resumes_from_its_chunks() {
    use forcesweep::output::chunks::CHUNK_RUNS;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Short runs; seed and the tuned set on 3/4 of a chunk's points each: two chunks.
    let points = 3 * CHUNK_RUNS / 4;
    let study = StudyText::new("v")
        .seed(3)
        .runs(64)
        .sampler("lhs")
        .scenario("duration", 0.3)
        .scenario("joint_error_skip", 0.1)
        .scenario("ss_window", 0.1)
        .scenario("contact_threshold", 1.0)
        .scenario("engage_samples", 2)
        .vary_uniform("wall_stiffness", 6000.0, 60000.0)
        .gains(SEED_GAINS)
        .tolerance("ss_error_max_abs", 0.5)
        .table(&format!(
            "[tune]\nstart = \"seed\"\nbudget = 10\ntrain = 8\nvalidate = {points}\n\n[tune.gains]\nforce_kp = [0.0, 3.0]\n"
        ))
        .build();
    study_file(d, "v.toml", &study);
    let args = ["tune", "v.toml", "--no-report", "--search-budget", "10", "--out"];
    let o = run_in(d, &[&args[..], &["whole"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    let total = 2 * points;
    assert!(err.lines().any(|l| l.starts_with(&format!("v-tune: {total}/{total} runs (100 %)"))), "{err}");
    assert!(!d.join("whole/chunks").exists(), "spent chunks are removed");
    let mut resumed = false;
    for _ in 0..3 {
        let _ = std::fs::remove_dir_all(d.join("part"));
        let record = || {
            std::fs::read_dir(d.join("part/chunks"))
                .is_ok_and(|es| es.flatten().any(|e| e.file_name().to_string_lossy().ends_with(".json")))
        };
        kill_when(d, &[&args[..], &["part", "--threads", "1"]].concat(), record, Duration::from_secs(300));
        if !d.join("part/manifest.json").exists() {
            let o = run_in(d, &[&args[..], &["part"]].concat());
            assert!(o.status.success(), "{}", text(&o));
            let want = format!(
                "resuming: {} of {} runs already done",
                forcesweep::model::thousands(CHUNK_RUNS),
                forcesweep::model::thousands(total)
            );
            assert!(text(&o).contains(&want), "{want}\n{}", text(&o));
            resumed = true;
            break;
        }
    }
    assert!(resumed, "no kill landed in the validation");
    same_tune_files(&d.join("whole"), &d.join("part"));
    assert!(!d.join("part/chunks").exists() && !d.join("part/tune-cache").exists());
}

/// Runs `forcesweep args` in `d` (no output), polling until `when` holds,
/// it exits or `limit` passes, then kills it.
fn kill_when(d: &std::path::Path, args: &[&str], when: impl Fn() -> bool, limit: Duration) {
    let mut child = bin().current_dir(d).args(args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let start = Instant::now();
    while !when() && child.try_wait().unwrap().is_none() && start.elapsed() < limit {
        std::thread::sleep(Duration::from_millis(2));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// A tune folder's files, byte for byte the same in `a` and `b`.
fn same_tune_files(a: &std::path::Path, b: &std::path::Path) {
    for f in ["tune.parquet", "tune.json", "runs.parquet", "summary.parquet", "tuned.toml"] {
        let (x, y) = (std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap());
        assert!(x == y, "{f} differs after a resume");
    }
}
