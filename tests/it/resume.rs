//! Rows streamed to disk in chunks, and resuming an interrupted study: the
//! tables of a resumed run are byte for byte those of an uninterrupted one.

use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use forcesweep::output::chunks::CHUNK_RUNS;
use forcesweep::output::{runs_frame, write_parquet_file};
use forcesweep::study::{NoProgress, Plan, Study, run_range};

use crate::common::{SEED_GAINS, StudyText, UNIT_KP_GAINS, bin, run_in, same_tables, study_file, text};

/// A study of `points` × 2 gain sets short runs over two random parameters.
fn short_study(name: &str, points: u64) -> String {
    StudyText::new(name)
        .seed(5)
        .runs(points)
        .sampler("lhs")
        .scenario("duration", 0.3)
        .scenario("joint_error_skip", 0.1)
        .scenario("ss_window", 0.1)
        .scenario("force_noise_std", 0.05)
        .scenario("contact_threshold", 1.0)
        .scenario("engage_samples", 2)
        .vary_uniform("wall_stiffness", 6000.0, 60000.0)
        .vary_uniform("stiffness_noise_std", 0.0, 1000.0)
        .gains(SEED_GAINS)
        .gains(UNIT_KP_GAINS)
        .tolerance("ss_error_max_abs", 0.5)
        .build()
}

fn spawn(dir: &Path, args: &[&str]) -> Child {
    bin().current_dir(dir).args(args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap()
}

fn chunk_records(out: &Path) -> Vec<PathBuf> {
    let Ok(es) = std::fs::read_dir(out.join("chunks")) else { return vec![] };
    let mut v: Vec<PathBuf> =
        es.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "json")).collect();
    v.sort();
    v
}

fn assembling(out: &Path) -> bool {
    std::fs::read_dir(out).is_ok_and(|es| {
        es.flatten().any(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            n.starts_with(".runs.parquet.") && n.ends_with(".tmp")
        })
    })
}

#[test]
fn a_chunked_table_is_byte_identical_to_one_frame_written_at_once() {
    let dir = tempfile::tempdir().unwrap();
    // 2 × 9001 runs: more than one chunk and not a multiple of it.
    let points = 9001;
    assert!(2 * points > CHUNK_RUNS && (2 * points) % CHUNK_RUNS != 0);
    let path = study_file(dir.path(), "s.toml", &short_study("chunked", points));
    let o = run_in(dir.path(), &["run", "s.toml", "--out", "out", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let study = Study::load(&path).unwrap();
    let plan = Plan::new(&study);
    let rows = run_range(&study, &plan, 0..study.total_runs(), 0, &NoProgress).unwrap();
    let mut df = runs_frame(&study, &plan, &rows).unwrap();
    let once = dir.path().join("once.parquet");
    write_parquet_file(&mut df, &once).unwrap();
    assert!(std::fs::read(&once).unwrap() == std::fs::read(dir.path().join("out/runs.parquet")).unwrap());
    assert!(!dir.path().join("out/chunks").exists(), "spent chunks are removed");
}

/// Runs `s.toml` in `dir` into `out` on one thread, kills it when `when`
/// holds for the folder, runs the same command again (which must resume
/// from any chunk left) and compares its tables with `whole`'s; whether the
/// kill landed while the run was still going.
fn kill_then_resume(dir: &Path, out: &str, stage: &str, when: fn(&Path) -> bool) -> bool {
    let o_path = dir.join(out);
    let mut child = spawn(dir, &["run", "s.toml", "--out", out, "--no-report", "--threads", "1"]);
    let t = Instant::now();
    let mut hit = false;
    while t.elapsed() < Duration::from_secs(300) && child.try_wait().unwrap().is_none() {
        if when(&o_path) {
            hit = child.try_wait().unwrap().is_none();
            let _ = child.kill();
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = child.kill();
    let _ = child.wait();
    let chunks_before = chunk_records(&o_path).len();
    let o = run_in(dir, &["run", "s.toml", "--out", out, "--no-report"]);
    assert!(o.status.success(), "{stage}: {}", text(&o));
    if chunks_before > 0 {
        assert!(text(&o).contains("resuming: "), "{stage}: {}", text(&o));
    }
    same_tables(&dir.join("whole"), &o_path);
    hit
}

/// Kills the run at a moment `when` picks (polled on the folder), resumes it
/// with the same command, and compares the tables with an uninterrupted run.
#[test]
fn sigkill_at_any_stage_then_the_same_command_resumes_to_identical_tables() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &short_study("resume", 3 * CHUNK_RUNS / 2 + 77));
    let o = run_in(dir.path(), &["run", "s.toml", "--out", "whole", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    type Stage = (&'static str, fn(&Path) -> bool);
    let stages: [Stage; 4] = [
        ("before the first chunk", |o| o.join("study.toml").exists()),
        ("mid-chunk", |o| chunk_records(o).is_empty() && o.join("chunks").exists()),
        ("between chunks", |o| !chunk_records(o).is_empty()),
        ("while assembling", assembling),
    ];
    let mut killed = 0;
    for (i, (stage, when)) in stages.iter().enumerate() {
        let out = format!("k{i}");
        killed += kill_then_resume(dir.path(), &out, stage, *when) as u32;
        let v = run_in(dir.path(), &["check", "--results", &out]);
        assert!(v.status.code() != Some(2), "{stage}: {}", text(&v));
    }
    eprintln!("{killed} of {} kills landed on their stage", stages.len());
}

#[test]
fn a_spoiled_chunk_is_run_again_never_merged() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &short_study("spoil", 3 * CHUNK_RUNS / 2 + 5));
    let o = run_in(dir.path(), &["run", "s.toml", "--out", "whole", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let out = dir.path().join("part");
    let mut child = spawn(dir.path(), &["run", "s.toml", "--out", "part", "--no-report", "--threads", "1"]);
    let t = Instant::now();
    while chunk_records(&out).len() < 2 && child.try_wait().unwrap().is_none() {
        assert!(t.elapsed() < Duration::from_secs(600));
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = child.kill();
    let _ = child.wait();
    if out.join("manifest.json").exists() {
        eprintln!("the run finished before it could be killed");
        return;
    }
    let recs = chunk_records(&out);
    assert!(recs.len() >= 2, "{recs:?}");
    // Truncate one chunk (a power cut) and flip a byte of the other (bad disk).
    let first = recs[0].with_extension("rows");
    let len = std::fs::metadata(&first).unwrap().len();
    std::fs::OpenOptions::new().write(true).open(&first).unwrap().set_len(len / 2).unwrap();
    let second = recs[1].with_extension("rows");
    let mut bytes = std::fs::read(&second).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x55;
    std::fs::write(&second, bytes).unwrap();
    let o = run_in(dir.path(), &["run", "s.toml", "--out", "part", "--no-report"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!text(&o).contains("resuming: "), "spoiled chunks must not count as done: {}", text(&o));
    same_tables(&dir.path().join("whole"), &out);
}

#[test]
fn another_study_or_a_finished_one_is_refused_and_force_starts_over() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "a.toml", &short_study("a", CHUNK_RUNS / 2 + 10));
    study_file(dir.path(), "b.toml", &short_study("a", CHUNK_RUNS / 2 + 11));
    let o = run_in(dir.path(), &["run", "a.toml", "--out", "o", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let again = run_in(dir.path(), &["run", "a.toml", "--out", "o", "--no-report", "--quiet"]);
    assert_eq!(again.status.code(), Some(2), "{}", text(&again));
    assert!(text(&again).contains("finished results of this study"), "{}", text(&again));
    // An interrupted run of a (a chunk, no manifest) and then study b.
    std::fs::remove_file(dir.path().join("o/manifest.json")).unwrap();
    let b = run_in(dir.path(), &["run", "b.toml", "--out", "o", "--no-report", "--quiet"]);
    assert_eq!(b.status.code(), Some(2), "{}", text(&b));
    assert!(text(&b).contains("unfinished results of another study"), "{}", text(&b));
    let f = run_in(dir.path(), &["run", "b.toml", "--out", "o", "--no-report", "--force"]);
    assert!(f.status.success(), "{}", text(&f));
    assert!(!text(&f).contains("resuming"), "{}", text(&f));
}

#[test]
fn a_killed_shard_resumes_and_merge_gives_the_whole_run() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &short_study("sh", 2 * CHUNK_RUNS));
    let o = run_in(dir.path(), &["run", "s.toml", "--out", "whole", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let out = dir.path().join("sh");
    let mut child = spawn(dir.path(), &["run", "s.toml", "--out", "sh", "--shard", "0/2", "--threads", "1"]);
    let t = Instant::now();
    while chunk_records(&out).is_empty() && child.try_wait().unwrap().is_none() {
        assert!(t.elapsed() < Duration::from_secs(600));
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = child.kill();
    let _ = child.wait();
    for s in ["0/2", "1/2"] {
        let o = run_in(dir.path(), &["run", "s.toml", "--out", "sh", "--shard", s, "--quiet"]);
        assert!(o.status.success(), "{s}: {}", text(&o));
    }
    let m = run_in(dir.path(), &["merge", "sh", "--no-report"]);
    assert!(m.status.success(), "{}", text(&m));
    same_tables(&dir.path().join("whole"), &out);
    assert!(!out.join("chunks").exists(), "merge removes the spent chunks");
}

/// Mounts a tmpfs of `bytes` at `at`, or says why not (not root, no mount).
fn mount_tmpfs(at: &Path, bytes: u64) -> Result<(), String> {
    let o = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
        .arg(at)
        .output()
        .map_err(|e| format!("cannot run mount: {e}"))?;
    if o.status.success() { Ok(()) } else { Err(String::from_utf8_lossy(&o.stderr).trim().to_string()) }
}

/// Unmounts `at` when dropped.
struct Mounted(PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_names_the_folder_and_keeps_the_chunks_for_a_resume() {
    let dir = tempfile::tempdir().unwrap();
    let toml = short_study("full", 3 * CHUNK_RUNS / 2);
    let path = study_file(dir.path(), "s.toml", &toml);
    // A filesystem with room for the first chunk and not the second.
    let study = Study::load(&path).unwrap();
    let plan = Plan::new(&study);
    let rows = run_range(&study, &plan, 0..CHUNK_RUNS, 0, &NoProgress).unwrap();
    let chunk = forcesweep::output::chunks::encode_rows(&rows).unwrap().len() as u64;
    let disk = dir.path().join("disk");
    std::fs::create_dir(&disk).unwrap();
    if let Err(why) = mount_tmpfs(&disk, chunk + chunk / 2 + 64 * 1024) {
        eprintln!("skipped: cannot mount a small tmpfs to fill ({why}); needs root");
        return;
    }
    let _mounted = Mounted(disk.clone());
    let out = disk.join("out");
    let o = run_in(dir.path(), &["run", "s.toml", "--out", out.to_str().unwrap(), "--no-report", "--quiet"]);
    assert!(!o.status.success(), "a full disk must fail the run");
    let err = text(&o);
    assert!(err.contains(&out.display().to_string()), "the folder is named: {err}");
    assert!(err.contains("disk is full"), "the cause is said: {err}");
    assert_eq!(chunk_records(&out).len(), 1, "the first chunk is kept: {err}");
    // With room again, the same command resumes from the kept chunk.
    let o = std::process::Command::new("mount").args(["-o", "remount,size=256m"]).arg(&disk).status().unwrap();
    assert!(o.success());
    let o = run_in(dir.path(), &["run", "s.toml", "--out", out.to_str().unwrap(), "--no-report"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(CHUNK_RUNS, 16_384);
    assert!(text(&o).contains("resuming: 16,384 of"), "{}", text(&o));
    let o = run_in(dir.path(), &["run", "s.toml", "--out", "whole", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    same_tables(&dir.path().join("whole"), &out);
}

/// A study with requirements (their `req_` columns travel in the chunks and
/// the merged shards): killed between chunks and while assembling, the same
/// command resumes to the tables of an uninterrupted run; four shards run
/// at once into one folder merge to the same tables.
#[test]
fn a_requirement_study_resumes_after_sigkill_and_its_concurrent_shards_merge_to_the_whole() {
    let dir = tempfile::tempdir().unwrap();
    // The runs end before the wall: `quiet` reads the sensor's noise, met in
    // about half the runs.
    let reqs = "\n[[requirement]]\nname = \"touch\"\nformula = \"eventually[0, 0.2] f > 1\"\n\n\
                [[requirement]]\nname = \"quiet\"\nformula = \"always[0.1, 0.3] abs(fhat) <= 0.15\"\n";
    study_file(dir.path(), "s.toml", &(short_study("reqs", 3 * CHUNK_RUNS / 4 + 11) + reqs));
    let o = run_in(dir.path(), &["run", "s.toml", "--out", "whole", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let runs = forcesweep::output::read_parquet(&dir.path().join("whole/runs.parquet")).unwrap();
    let quiet = runs.column("req_quiet").unwrap().f64().unwrap().clone();
    assert!(quiet.iter().any(|r| r.is_some_and(|r| r < 0.0)) && quiet.iter().any(|r| r.is_some_and(|r| r >= 0.0)));
    type Stage = (&'static str, fn(&Path) -> bool);
    let stages: [Stage; 2] = [("between chunks", |o| !chunk_records(o).is_empty()), ("while assembling", assembling)];
    for (i, (stage, when)) in stages.iter().enumerate() {
        kill_then_resume(dir.path(), &format!("k{i}"), stage, *when);
    }
    // Four shards at once into one folder, then merged.
    let children: Vec<Child> = (0..4)
        .map(|i| {
            let shard = format!("{i}/4");
            spawn(dir.path(), &["run", "s.toml", "--out", "shared", "--shard", &shard, "--threads", "1", "--quiet"])
        })
        .collect();
    for c in children {
        let out = c.wait_with_output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let m = run_in(dir.path(), &["merge", "shared", "--no-report"]);
    assert!(m.status.success(), "{}", text(&m));
    same_tables(&dir.path().join("whole"), &dir.path().join("shared"));
}
