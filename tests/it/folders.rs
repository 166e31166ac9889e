//! Results folders under concurrency, kills and hostile use: complete or
//! visibly incomplete, and nothing deleted that the tool did not make.

use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use forcesweep::output::{read_parquet, write_parquet};
use polars::prelude::*;

use crate::common::{bin, run_in, same_tables, small_study, study_file, text};

fn spawn(dir: &Path, args: &[&str]) -> Child {
    bin().current_dir(dir).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

/// Waits until a process holds the folder's lock (it wrote its name into
/// the lock file), so a second one is sure to overlap with it.
fn wait_for_lock(dir: &Path) {
    let lock = dir.join(".forcesweep.lock");
    let t = Instant::now();
    while std::fs::read_to_string(&lock).map_or(true, |s| s.is_empty()) {
        assert!(t.elapsed() < Duration::from_secs(60), "no process took the lock");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// A study that takes a while (for overlap and kills), `runs` runs of 2 s.
fn slow_study(name: &str, runs: u32) -> String {
    small_study(name, runs, "random")
}

#[test]
fn eight_shards_started_at_once_merge_to_the_single_run_every_time() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &small_study("burst", 40, "lhs"));
    let o = run_in(dir.path(), &["run", "s.toml", "--out", "single", "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    for rep in 0..10 {
        let out = format!("shared{rep}");
        let kids: Vec<Child> = (0..8)
            .map(|i| {
                let shard = format!("{i}/8");
                spawn(dir.path(), &["run", "s.toml", "--out", &out, "--shard", &shard, "--threads", "1", "--quiet"])
            })
            .collect();
        for k in kids {
            let o = k.wait_with_output().unwrap();
            assert!(o.status.success(), "rep {rep}: {}", text(&o));
        }
        let m = run_in(dir.path(), &["merge", &out, "--no-report"]);
        assert!(m.status.success(), "rep {rep}: {}", text(&m));
        same_tables(&dir.path().join("single"), &dir.path().join(&out));
        let temps: Vec<String> = std::fs::read_dir(dir.path().join(&out))
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect();
        assert!(temps.is_empty(), "leftover temporaries {temps:?}");
    }
}

#[test]
fn a_second_writer_into_one_folder_is_refused_at_once_and_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "f.toml", &slow_study("f", 3000));
    study_file(dir.path(), "g.toml", &small_study("g", 6, "random"));
    let first = spawn(dir.path(), &["run", "f.toml", "--out", "x", "--no-report", "--quiet"]);
    wait_for_lock(&dir.path().join("x"));
    for args in [
        vec!["run", "f.toml", "--out", "x", "--no-report", "--quiet"],
        vec!["run", "g.toml", "--out", "x", "--no-report", "--quiet", "--force"],
        vec!["run", "f.toml", "--out", "x", "--shard", "0/2", "--quiet"],
        vec!["merge", "x", "--no-report"],
    ] {
        let o = run_in(dir.path(), &args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        let t = text(&o);
        assert!(t.contains("another forcesweep process is writing this folder") && t.contains("pid"), "{t}");
    }
    let o = first.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let c = run_in(dir.path(), &["check", "--results", "x", "--max-lines", "0"]);
    assert_ne!(c.status.code(), Some(2), "the first run's folder is complete: {}", text(&c));
    assert!(text(&c).contains("of 6000 runs"), "{}", text(&c));
}

#[test]
fn another_study_never_replaces_results_without_force() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "f.toml", &small_study("f", 6, "random"));
    study_file(dir.path(), "g.toml", &small_study("g", 6, "random").replace("seed = 11", "seed = 5"));
    assert!(run_in(dir.path(), &["run", "f.toml", "--out", "x", "--no-report", "--quiet"]).status.success());
    let before = std::fs::read(dir.path().join("x/runs.parquet")).unwrap();
    let o = run_in(dir.path(), &["run", "g.toml", "--out", "x", "--no-report", "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("finished results of another study"), "{}", text(&o));
    for shard in ["0/2", "1/2"] {
        let o = run_in(dir.path(), &["run", "g.toml", "--out", "x", "--shard", shard, "--quiet"]);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(text(&o).contains("another study"), "{}", text(&o));
    }
    let m = run_in(dir.path(), &["merge", "x", "--no-report"]);
    assert_eq!(m.status.code(), Some(2), "{}", text(&m));
    assert_eq!(std::fs::read(dir.path().join("x/runs.parquet")).unwrap(), before);
    assert!(run_in(dir.path(), &["check", "--results", "x"]).status.code() != Some(2));
    // With --force the other study replaces it whole.
    let o = run_in(dir.path(), &["run", "g.toml", "--out", "x", "--no-report", "--quiet", "--force"]);
    assert!(o.status.success(), "{}", text(&o));
    let r = run_in(dir.path(), &["check", "g.toml", "--results", "x", "--max-lines", "0"]);
    assert_ne!(r.status.code(), Some(2), "{}", text(&r));
}

#[test]
fn no_output_folder_replaces_what_the_tool_did_not_make() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    study_file(d, "s.toml", &small_study("s", 4, "random"));
    assert!(run_in(d, &["run", "s.toml", "--out", "r", "--quiet", "--report-dir", "rep"]).status.success());
    let tables = |p: &str| std::fs::read(d.join(p).join("runs.parquet")).unwrap();
    let runs = tables("r");
    std::fs::create_dir(d.join("mydocs")).unwrap();
    std::fs::write(d.join("mydocs/thesis.tex"), "years of work").unwrap();
    let cases: Vec<Vec<&str>> = vec![
        vec!["report", "r", "--out", "r"],
        vec!["report", "r", "--out", "mydocs"],
        vec!["report", "r", "--out", "."],
        vec!["run", "s.toml", "--out", "r", "--force", "--quiet", "--report-dir", "r"],
        vec!["run", "s.toml", "--out", "r2", "--quiet", "--report-dir", "mydocs"],
        vec!["run", "s.toml", "--out", "mydocs", "--quiet", "--force"],
        vec!["run", "s.toml", "--out", ".", "--quiet", "--force"],
        vec!["run", "s.toml", "--out", "s.toml", "--quiet"],
        vec!["rerun", "r", "--run", "1", "--trace", "r/runs.parquet"],
        vec!["check", "--results", "r", "--junit", "r/summary.parquet"],
    ];
    for args in &cases {
        let o = run_in(d, args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        assert!(
            text(&o).contains("refusing")
                || text(&o).contains("inside the results folder")
                || text(&o).contains("is a file"),
            "{args:?}: {}",
            text(&o)
        );
    }
    assert_eq!(tables("r"), runs);
    assert_eq!(std::fs::read_to_string(d.join("mydocs/thesis.tex")).unwrap(), "years of work");
    assert!(d.join("s.toml").is_file() && !d.join("r2/runs.parquet").exists());
    // The tool's own report folder is replaced.
    let o = run_in(d, &["report", "r", "--out", "rep"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(d.join("rep/index.html").is_file() && d.join("rep/.forcesweep-report").is_file());
    // A shard and a merge refuse a report folder they did not make too.
    let m = run_in(d, &["merge", "r", "--report-dir", "r"]);
    assert_eq!(m.status.code(), Some(2), "{}", text(&m));
    assert_eq!(tables("r"), runs);
}

/// A way to damage a results folder.
type Spoil = Box<dyn Fn(&Path)>;

/// Rewrites `r/runs.parquet` through `edit`, as a hand edit would.
fn edit_runs(dir: &Path, edit: impl Fn(DataFrame) -> DataFrame) {
    let p = dir.join("runs.parquet");
    let mut df = edit(read_parquet(&p).unwrap());
    write_parquet(&mut df, &p).unwrap();
}

#[test]
fn check_rerun_and_report_refuse_tables_that_are_not_what_the_tool_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = small_study("judge", 40, "random");
    study_file(d, "s.toml", &base);
    assert!(run_in(d, &["run", "s.toml", "--out", "ok", "--no-report", "--quiet"]).status.success());
    let c = run_in(d, &["check", "--results", "ok", "--max-lines", "0"]);
    assert_eq!(c.status.code(), Some(1), "the seed gains fail some soft walls: {}", text(&c));
    let copy = |name: &str| {
        let to = d.join(name);
        std::fs::create_dir(&to).unwrap();
        for e in std::fs::read_dir(d.join("ok")).unwrap().flatten() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
        to
    };
    let failing = |df: &DataFrame| df.column("pass").unwrap().bool().unwrap().iter().flatten().any(|p| !p);
    assert!(failing(&read_parquet(&d.join("ok/runs.parquet")).unwrap()));
    let cases: Vec<(&str, Spoil)> = vec![
        (
            "no-failures",
            Box::new(|p| edit_runs(p, |df| df.filter(df.column("pass").unwrap().bool().unwrap()).unwrap())),
        ),
        (
            "edited",
            Box::new(|p| {
                edit_runs(p, |mut df| {
                    let n = df.height();
                    df.replace("ss_error_max_abs", Column::new("ss_error_max_abs".into(), vec![0.01f64; n])).unwrap();
                    df
                })
            }),
        ),
        ("empty", Box::new(|p| edit_runs(p, |df| df.head(Some(0))))),
        (
            "duplicated",
            Box::new(|p| {
                edit_runs(p, |mut df| {
                    let again = df.clone();
                    df.vstack_mut(&again).unwrap();
                    df
                })
            }),
        ),
        (
            "loosened",
            Box::new(|p| {
                let s = std::fs::read_to_string(p.join("study.toml")).unwrap();
                std::fs::write(p.join("study.toml"), s.replace("ss_error_max_abs = 0.5", "ss_error_max_abs = 50.0"))
                    .unwrap();
            }),
        ),
        ("no-table", Box::new(|p| std::fs::remove_file(p.join("runs.parquet")).unwrap())),
        ("no-manifest", Box::new(|p| std::fs::remove_file(p.join("manifest.json")).unwrap())),
    ];
    for (name, spoil) in &cases {
        let p = copy(name);
        spoil(&p);
        for args in [
            vec!["check", "--results", name],
            vec!["check", "s.toml", "--results", name],
            vec!["rerun", name, "--run", "3"],
            vec!["report", name, "--out", "rep-x"],
        ] {
            let o = run_in(d, &args);
            assert_eq!(o.status.code(), Some(2), "{name} {args:?}: {}", text(&o));
            assert!(text(&o).contains(name), "{name}: the message names the folder: {}", text(&o));
        }
    }
    // A smaller study cannot judge a bigger study's table.
    study_file(d, "small.toml", &base.replace("runs = 40", "runs = 10"));
    let o = run_in(d, &["check", "small.toml", "--results", "ok"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("another study"), "{}", text(&o));
    // The same study with another tolerance may judge it.
    study_file(d, "lax.toml", &base.replace("ss_error_max_abs = 0.5", "ss_error_max_abs = 100.0"));
    let o = run_in(d, &["check", "lax.toml", "--results", "ok"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
}

/// After a kill, the folder is either complete and verifies, or visibly
/// incomplete (no manifest) and every reader refuses it.
fn complete_or_visibly_incomplete(d: &Path, out: &str, hashes: &[String]) -> bool {
    let o = run_in(d, &["check", "--results", out, "--max-lines", "0"]);
    let complete = d.join(out).join("manifest.json").exists();
    if complete {
        assert_ne!(o.status.code(), Some(2), "a folder with a manifest must verify: {}", text(&o));
        let m: forcesweep::commands::Manifest =
            serde_json::from_str(&std::fs::read_to_string(d.join(out).join("manifest.json")).unwrap()).unwrap();
        assert!(hashes.contains(&m.study_hash), "the manifest is one of the studies'");
    } else {
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(text(&o).contains("incomplete") || text(&o).contains("no such results folder"), "{}", text(&o));
    }
    complete
}

#[test]
fn sigkill_at_any_moment_leaves_a_complete_or_visibly_incomplete_folder() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let f = study_file(d, "f.toml", &slow_study("kf", 400));
    let g = study_file(d, "g.toml", &slow_study("kg", 400).replace("seed = 11", "seed = 4"));
    let hash = |p: &Path| forcesweep::study::Study::load(p).unwrap().hash();
    let hashes = [hash(&f), hash(&g)];
    // How long a whole run takes here, to spread the kills over it.
    let t = Instant::now();
    assert!(run_in(d, &["run", "f.toml", "--out", "timing", "--quiet"]).status.success());
    let span = t.elapsed();
    let (mut complete, mut incomplete) = (0, 0);
    for i in 0..24u32 {
        let out = format!("k{i}");
        // Every other kill replaces an existing complete folder with --force.
        if i % 2 == 1 {
            assert!(run_in(d, &["run", "f.toml", "--out", &out, "--no-report", "--quiet"]).status.success());
        }
        let study = if i % 2 == 1 { "g.toml" } else { "f.toml" };
        let mut child = spawn(d, &["run", study, "--out", &out, "--quiet", "--force"]);
        std::thread::sleep(span.mul_f64(f64::from(i) / 20.0));
        let _ = child.kill();
        let _ = child.wait();
        if complete_or_visibly_incomplete(d, &out, &hashes) {
            complete += 1;
        } else {
            incomplete += 1;
        }
        // The same command again completes the folder.
        let o = run_in(d, &["run", study, "--out", &out, "--no-report", "--quiet", "--force"]);
        assert!(o.status.success(), "{}", text(&o));
        assert!(complete_or_visibly_incomplete(d, &out, &hashes));
    }
    eprintln!("kills: {complete} left a complete folder, {incomplete} a visibly incomplete one");
}
