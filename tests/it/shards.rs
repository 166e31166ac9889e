//! A study split into shards and merged equals the single-process run.

use forcesweep::commands::{FolderOptions, RunOptions, Shard, merge, run};

use crate::common::{run_in, small_study, study_file, text};

#[test]
fn merged_shards_are_byte_identical_to_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let study = study_file(dir.path(), "s.toml", &small_study("sh", 13, "lhs"));
    let single = dir.path().join("single");
    run(
        &study,
        &RunOptions {
            folder: FolderOptions {
                out: Some(single.clone()),
                no_report: true,
                quiet: true,
                ..FolderOptions::default()
            },
            ..RunOptions::default()
        },
    )
    .unwrap();
    let shared = dir.path().join("shared");
    for i in [2, 0, 3, 1] {
        let o = RunOptions {
            shard: Some(Shard { index: i, count: 4 }),
            folder: FolderOptions { out: Some(shared.clone()), threads: 1, quiet: true, ..FolderOptions::default() },
            ..RunOptions::default()
        };
        run(&study, &o).unwrap();
    }
    assert!(shared.join("runs-3-of-4.parquet").exists() && !shared.join("runs.parquet").exists());
    merge(&shared, true, None).unwrap();
    for t in ["runs.parquet", "summary.parquet"] {
        assert_eq!(std::fs::read(single.join(t)).unwrap(), std::fs::read(shared.join(t)).unwrap(), "{t} differs");
    }
}

#[test]
fn merge_names_missing_and_foreign_shards_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &small_study("mm", 6, "random"));
    study_file(dir.path(), "t.toml", &small_study("mm", 6, "random").replace("seed = 11", "seed = 99"));
    for i in ["0/3", "2/3"] {
        let o = run_in(dir.path(), &["run", "s.toml", "--out", "d", "--shard", i, "--quiet"]);
        assert!(o.status.success(), "{}", text(&o));
    }
    let m = run_in(dir.path(), &["merge", "d", "--no-report"]);
    assert_ne!(m.status.code(), Some(0));
    assert!(text(&m).contains("shard(s) 1 of 3 missing"), "{}", text(&m));
    assert!(!dir.path().join("d/runs.parquet").exists());
    // A shard of another study in the same folder is refused by its hash.
    let o = bin_shard(dir.path(), "t.toml", "1/3");
    assert!(o.status.success(), "{}", text(&o));
    std::fs::copy(dir.path().join("e/runs-1-of-3.parquet"), dir.path().join("d/runs-1-of-3.parquet")).unwrap();
    std::fs::copy(dir.path().join("e/manifest-1-of-3.json"), dir.path().join("d/manifest-1-of-3.json")).unwrap();
    let m = run_in(dir.path(), &["merge", "d", "--no-report"]);
    assert!(text(&m).contains("shard of another study"), "{}", text(&m));
    assert!(!dir.path().join("d/runs.parquet").exists());
    // With the right shard it merges.
    let o = run_in(dir.path(), &["run", "s.toml", "--out", "d", "--shard", "1/3", "--quiet", "--force"]);
    assert!(o.status.success(), "{}", text(&o));
    let m = run_in(dir.path(), &["merge", "d", "--no-report"]);
    assert!(m.status.success(), "{}", text(&m));
}

fn bin_shard(dir: &std::path::Path, study: &str, shard: &str) -> std::process::Output {
    run_in(dir, &["run", study, "--out", "e", "--shard", shard, "--quiet"])
}

#[test]
fn auto_shards_read_the_array_index_from_the_environment() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &small_study("env", 4, "random"));
    let o = crate::common::bin()
        .current_dir(dir.path())
        .env("SGE_TASK_ID", "2")
        .args(["run", "s.toml", "--out", "d", "--shard", "auto/2", "--quiet"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(dir.path().join("d/runs-1-of-2.parquet").exists(), "SGE_TASK_ID is 1-based");
    let mut cmd = crate::common::bin();
    for (var, _) in forcesweep::commands::SCHEDULER_VARS {
        cmd.env_remove(var);
    }
    let none = cmd.current_dir(dir.path()).args(["run", "s.toml", "--out", "d", "--shard", "auto/2"]).output().unwrap();
    assert_eq!(none.status.code(), Some(2), "{}", text(&none));
}
