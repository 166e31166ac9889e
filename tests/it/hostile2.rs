//! The second hostile test: links where the tool expects its own files,
//! outputs over files it did not write, nested folders, search folders,
//! FIFOs, a killed `run --force`, a file-descriptor limit. Each case that is
//! a refusal exits 2 naming the path and the reason, and nothing outside the
//! tool's own files changes.

use std::os::unix::fs::symlink;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::common::{bin, run_in, small_study, study_file, text};

/// A finished results folder `out` of a small study `s.toml` in `dir`.
fn finished(dir: &Path, out: &str) {
    study_file(dir, "s.toml", &small_study("h2", 8, "random"));
    let o = run_in(dir, &["run", "s.toml", "--out", out, "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
}

fn refused(o: &std::process::Output, want: &[&str]) {
    let t = text(o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    for w in want {
        assert!(t.contains(w), "`{w}` in: {t}");
    }
    assert!(!t.contains("panicked"), "{t}");
}

#[test]
fn a_linked_lock_marker_or_chunks_folder_is_refused_and_its_target_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    finished(d, "r");
    std::fs::write(d.join("victim.txt"), "precious").unwrap();
    std::fs::remove_file(d.join("r/.forcesweep.lock")).unwrap();
    symlink(d.join("victim.txt"), d.join("r/.forcesweep.lock")).unwrap();
    for args in [
        vec!["analyze", "r", "--no-report"],
        vec!["run", "s.toml", "--out", "r", "--force", "--no-report"],
        vec!["check", "s.toml", "--out", "r"],
        vec!["merge", "r", "--no-report"],
        vec!["search", "s.toml", "--out", "r", "--budget", "20"],
    ] {
        refused(&run_in(d, &args), &["symbolic link", ".forcesweep.lock"]);
        assert_eq!(std::fs::read_to_string(d.join("victim.txt")).unwrap(), "precious", "{args:?}");
    }
    // A chunks folder that is a link to someone's folder: nothing in it is deleted.
    let theirs = d.join("theirs");
    std::fs::create_dir(&theirs).unwrap();
    std::fs::write(theirs.join("runs-000000000000-000000016384.rows"), "mine").unwrap();
    std::fs::write(theirs.join("notes.txt"), "mine").unwrap();
    finished(d, "r2");
    symlink(&theirs, d.join("r2/chunks")).unwrap();
    refused(&run_in(d, &["run", "s.toml", "--out", "r2", "--force", "--no-report"]), &["symbolic link", "chunks"]);
    assert_eq!(std::fs::read_dir(&theirs).unwrap().count(), 2);
    // A chunks "folder" that is a file, and a dangling --out link.
    finished(d, "r3");
    std::fs::write(d.join("r3/chunks"), "x").unwrap();
    refused(&run_in(d, &["run", "s.toml", "--out", "r3", "--force", "--no-report"]), &["chunks", "not a folder"]);
    symlink(d.join("nowhere"), d.join("dangling")).unwrap();
    refused(&run_in(d, &["run", "s.toml", "--out", "dangling", "--no-report"]), &["dangling", "link to nothing"]);
}

#[test]
fn outputs_never_replace_a_file_the_tool_did_not_write() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    finished(d, "r");
    let study = std::fs::read_to_string(d.join("s.toml")).unwrap();
    // The study file itself, any TOML, a folder, someone's document.
    refused(&run_in(d, &["check", "s.toml", "--results", "r", "--junit", "s.toml"]), &["--junit", "study file"]);
    std::fs::write(d.join("other.toml"), "[x]").unwrap();
    refused(&run_in(d, &["check", "--results", "r", "--junit", "other.toml", "--force"]), &["--junit", "other.toml"]);
    refused(&run_in(d, &["check", "--results", "r", "--junit", "/"]), &["--junit /", "is a folder"]);
    std::fs::write(d.join("notes.xml"), "my notes").unwrap();
    refused(&run_in(d, &["check", "--results", "r", "--junit", "notes.xml"]), &["--junit", "--force"]);
    assert_eq!(std::fs::read_to_string(d.join("s.toml")).unwrap(), study);
    assert_eq!(std::fs::read_to_string(d.join("notes.xml")).unwrap(), "my notes");
    // Its own JUnit report is replaced; --force replaces a foreign non-TOML file.
    assert!(run_in(d, &["check", "--results", "r", "--junit", "j.xml"]).status.code().is_some_and(|c| c <= 1));
    assert!(run_in(d, &["check", "--results", "r", "--junit", "j.xml"]).status.code().is_some_and(|c| c <= 1));
    assert!(
        run_in(d, &["check", "--results", "r", "--junit", "notes.xml", "--force"])
            .status
            .code()
            .is_some_and(|c| c <= 1)
    );
    // Traces: never over a TOML or a document; over its own trace, yes.
    refused(&run_in(d, &["rerun", "r", "--run", "1", "--trace", "s.toml"]), &["--trace", "s.toml"]);
    refused(&run_in(d, &["simulate", "--duration", "3", "--trace", "notes.xml"]), &["--trace", ".parquet or .csv"]);
    std::fs::write(d.join("notes.csv"), "my,notes").unwrap();
    refused(&run_in(d, &["simulate", "--duration", "3", "--trace", "notes.csv"]), &["--trace", "--force"]);
    assert_eq!(std::fs::read_to_string(d.join("notes.csv")).unwrap(), "my,notes");
    assert!(run_in(d, &["simulate", "--duration", "3", "--trace", "t.parquet"]).status.success());
    assert!(run_in(d, &["simulate", "--duration", "3", "--trace", "t.parquet"]).status.success());
    assert!(run_in(d, &["rerun", "r", "--run", "1", "--trace", "t.parquet"]).status.success());
}

#[test]
fn results_and_report_folders_never_nest_and_a_report_keeps_foreign_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    finished(d, "r");
    assert!(run_in(d, &["report", "r", "--out", "rep"]).status.success());
    refused(&run_in(d, &["run", "s.toml", "--out", "rep/results", "--no-report"]), &["inside the report folder"]);
    refused(&run_in(d, &["report", "r", "--out", "r/rep"]), &["inside the results folder"]);
    // A file someone put into a report folder stays, and the report says why it refuses.
    std::fs::write(d.join("rep/my-notes.txt"), "keep").unwrap();
    refused(&run_in(d, &["report", "r", "--out", "rep"]), &["my-notes.txt", "did not write"]);
    assert_eq!(std::fs::read_to_string(d.join("rep/my-notes.txt")).unwrap(), "keep");
    // A report path that is a link stays a link.
    std::fs::create_dir(d.join("real")).unwrap();
    symlink(d.join("real"), d.join("linked")).unwrap();
    refused(&run_in(d, &["report", "r", "--out", "linked"]), &["symbolic link"]);
    assert!(std::fs::symlink_metadata(d.join("linked")).unwrap().file_type().is_symlink());
    // merge writes only into a folder the tool made.
    let plain = d.join("plain");
    std::fs::create_dir(&plain).unwrap();
    std::fs::write(plain.join("summary.parquet"), "mine").unwrap();
    std::fs::copy(d.join("r/study.toml"), plain.join("study.toml")).unwrap();
    std::fs::write(plain.join("manifest-0-of-1.json"), "{}").unwrap();
    refused(&run_in(d, &["merge", "plain"]), &["not a results folder"]);
    assert_eq!(std::fs::read_to_string(plain.join("summary.parquet")).unwrap(), "mine");
}

#[test]
fn search_folders_follow_the_folder_rules() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    study_file(d, "a.toml", &small_study("a", 4, "random"));
    study_file(d, "b.toml", &small_study("b", 4, "random").replace("seed = 11", "seed = 12"));
    let o = run_in(d, &["search", "a.toml", "--out", "sr", "--budget", "20", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    refused(
        &run_in(d, &["search", "b.toml", "--out", "sr", "--budget", "20", "--no-report", "--quiet"]),
        &["search of another study", "--force"],
    );
    refused(&run_in(d, &["search", "a.toml", "--out", "sr", "--budget", "20", "--no-report"]), &["--force"]);
    let o = run_in(d, &["search", "b.toml", "--out", "sr", "--budget", "20", "--no-report", "--quiet", "--force"]);
    assert!(o.status.success(), "{}", text(&o));
    refused(&run_in(d, &["report", "sr", "--out", "rp"]), &["is a search folder"]);
    refused(&run_in(d, &["run", "b.toml", "--out", "sr", "--no-report"]), &["results of `forcesweep search`"]);
}

#[test]
fn a_fifo_named_like_a_chunk_record_never_blocks_a_resume() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    finished(d, "r");
    std::fs::remove_file(d.join("r/manifest.json")).unwrap();
    std::fs::create_dir_all(d.join("r/chunks")).unwrap();
    let fifo = d.join("r/chunks/runs-000000000000-000000000016.json");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    let mut child = bin()
        .current_dir(d)
        .args(["run", "s.toml", "--out", "r", "--no-report", "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("the resume hung on a FIFO");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(child.wait().unwrap().success());
    assert!(d.join("r/manifest.json").is_file());
}

#[test]
fn a_killed_run_force_is_resumed_by_the_same_command() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Enough runs for more than one chunk, short enough to be quick.
    let body = small_study("k", 9000, "random")
        .replace("duration = 2.0", "duration = 0.3")
        .replace("ss_window = 0.5", "ss_window = 0.1");
    let body = body.replace("[scenario]", "[scenario]\njoint_error_skip = 0.1");
    study_file(d, "s.toml", &body);
    assert!(run_in(d, &["run", "s.toml", "--out", "r", "--no-report", "--quiet"]).status.success());
    let mut landed = false;
    for _ in 0..5 {
        let mut child = bin()
            .current_dir(d)
            .args(["run", "s.toml", "--out", "r", "--no-report", "--quiet", "--force", "--threads", "1"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let start = Instant::now();
        loop {
            let record = std::fs::read_dir(d.join("r/chunks"))
                .is_ok_and(|es| es.flatten().any(|e| e.file_name().to_string_lossy().ends_with(".json")));
            if record || child.try_wait().unwrap().is_some() || start.elapsed() > Duration::from_secs(60) {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = child.kill();
        let _ = child.wait();
        if std::fs::read_dir(d.join("r/chunks")).is_ok_and(|es| es.count() > 0) {
            landed = true;
            break;
        }
    }
    if !landed {
        skipped!("the kill never landed between a chunk and the commit on this machine");
        return;
    }
    refused(
        &run_in(d, &["run", "s.toml", "--out", "r", "--no-report"]),
        &["interrupted `run --force`", "--force again"],
    );
    let o = run_in(d, &["run", "s.toml", "--out", "r", "--no-report", "--force"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("resum"), "it resumed its own chunks: {}", text(&o));
}

#[test]
fn a_file_descriptor_limit_is_an_error_with_its_cause_and_leaves_no_temporary_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    study_file(d, "s.toml", &small_study("fd", 8, "random"));
    let exe = env!("CARGO_BIN_EXE_forcesweep");
    let o = std::process::Command::new("sh")
        .current_dir(d)
        .arg("-c")
        .arg(format!("ulimit -n 5 && exec '{exe}' run s.toml --out r --no-report --quiet"))
        .env_remove("RUST_BACKTRACE")
        .output()
        .unwrap();
    let t = text(&o);
    if o.status.success() {
        skipped!("this machine ran with 5 file descriptors");
        return;
    }
    assert_eq!(o.status.code(), Some(3), "{t}");
    assert!(t.contains("Too many open files") && t.contains("ulimit"), "{t}");
    assert!(!t.contains("panicked") && !t.contains("stack backtrace"), "{t}");
    let leftovers: Vec<String> = std::fs::read_dir(d.join("r"))
        .map(|es| {
            es.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).filter(|n| n.ends_with(".tmp")).collect()
        })
        .unwrap_or_default();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn merged_counts_come_from_the_rows_and_rows_of_another_study_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    study_file(d, "a.toml", &small_study("a", 12, "random"));
    for s in ["0/2", "1/2"] {
        let o = run_in(d, &["run", "a.toml", "--out", "sh", "--shard", s, "--quiet"]);
        assert!(o.status.success(), "{}", text(&o));
    }
    // A shard manifest that claims counts its table does not hold.
    let m = d.join("sh/manifest-0-of-2.json");
    let forged = std::fs::read_to_string(&m).unwrap().replace("\"passed\": ", "\"passed\": 122000");
    std::fs::write(&m, forged).unwrap();
    let o = run_in(d, &["merge", "sh", "--no-report"]);
    assert!(o.status.success(), "{}", text(&o));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("sh/manifest.json")).unwrap()).unwrap();
    let check = text(&run_in(d, &["check", "--results", "sh"]));
    let passed = manifest["passed"].as_u64().unwrap();
    assert!(passed <= 24 && check.contains(&format!("{passed} of 24 runs pass")), "{passed}: {check}");
    // A shard of another study (another seed) under this study's hash.
    study_file(d, "b.toml", &small_study("a", 12, "random").replace("seed = 11", "seed = 99"));
    assert!(run_in(d, &["run", "b.toml", "--out", "other", "--shard", "0/1", "--quiet"]).status.success());
    let a_hash = forcesweep::study::Study::load(&d.join("a.toml")).unwrap().hash();
    let b = d.join("other/manifest-0-of-1.json");
    let b_hash = forcesweep::study::Study::load(&d.join("b.toml")).unwrap().hash();
    let text_b = std::fs::read_to_string(&b).unwrap().replace(&b_hash, &a_hash);
    std::fs::write(&b, text_b).unwrap();
    std::fs::copy(d.join("sh/study.toml"), d.join("other/study.toml")).unwrap();
    refused(&run_in(d, &["merge", "other", "--no-report"]), &["seed rule", "not this study's"]);
}

#[test]
fn the_baseline_gate_says_what_failed_and_a_killed_report_leaves_no_temporary_folder() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // unit-kp against the seed gains: a significant regression.
    let body = small_study("g", 40, "random");
    study_file(d, "s.toml", &body);
    assert!(run_in(d, &["run", "s.toml", "--out", "r", "--no-report", "--quiet"]).status.success());
    let o = run_in(d, &["check", "--results", "r", "--baseline", "r:unit-kp"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    let last = t.lines().last().unwrap();
    assert!(
        last.starts_with("gate: FAIL: ") && last.contains("seed is significantly worse than baseline unit-kp"),
        "{last}"
    );
    // A report folder left by a killed report (this host, a process that is gone) is removed.
    let stale = d.join(format!(".rep.{}.999999999.abcdefabcdef.tmp", forcesweep::output::results::host_name()));
    std::fs::create_dir(&stale).unwrap();
    std::fs::write(stale.join(forcesweep::output::results::REPORT_MARKER), "x").unwrap();
    std::fs::write(stale.join("big.png"), vec![0u8; 1 << 20]).unwrap();
    assert!(run_in(d, &["report", "r", "--out", "rep"]).status.success());
    assert!(!stale.exists(), "the stale temporary report folder is gone");
}

/// A study path that never ends (`/dev/zero`) is refused with exit 2 after
/// at most the size cap, for every command that reads a study.
#[test]
fn an_endless_study_file_is_refused_not_read_without_bound() {
    if !std::path::Path::new("/dev/zero").exists() {
        skipped!("endless study file: no /dev/zero");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for cmd in [&["run", "/dev/zero", "--out", "o"][..], &["tune", "/dev/zero"], &["check", "/dev/zero"]] {
        let o = crate::common::run_in(dir.path(), cmd);
        let msg = crate::common::text(&o);
        assert_eq!(o.status.code(), Some(2), "{cmd:?}: {msg}");
        assert!(msg.contains("/dev/zero") && msg.contains("larger than 64 MiB"), "{cmd:?}: {msg}");
    }
}
