//! Shared helpers.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A fixed RNG for single runs.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Relative-or-absolute closeness.
pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

/// Writes a study file into `dir`.
pub fn study_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The seed report's gain set, as a study-file table.
pub const SEED_GAINS: &str = r#"[[gains]]
name = "seed"
position_omega_n = 50.0
position_zeta = 1.0
force_kp = 0.5
force_ki = 0.5
force_kd = 50.0
"#;

/// The tuned gain set of studies/ci.toml, as a study-file table.
pub const UNIT_KP_GAINS: &str = r#"[[gains]]
name = "unit-kp"
position_omega_n = 50.0
position_zeta = 1.0
force_kp = 1.0
force_ki = 5.0
force_kd = 200.0
"#;

/// A small noisy study over both random parameters with two gain sets.
pub fn small_study(name: &str, runs: u32, sampler: &str) -> String {
    format!(
        r#"
[study]
name = "{name}"
seed = 11
runs = {runs}
sampler = "{sampler}"

[scenario]
duration = 2.0
ss_window = 0.5
force_noise_std = 0.05
contact_threshold = 1.0
engage_samples = 2

[vary.wall_stiffness]
uniform = [6000.0, 60000.0]
[vary.stiffness_noise_std]
uniform = [0.0, 1000.0]

{SEED_GAINS}
{UNIT_KP_GAINS}
[tolerance]
ss_error_max_abs = 0.5
"#
    )
}

/// The binary.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_forcesweep"))
}

/// Runs the binary in `dir` with `args`.
pub fn run_in(dir: &Path, args: &[&str]) -> Output {
    bin().current_dir(dir).args(args).output().unwrap()
}

/// Text of an output's stdout and stderr.
pub fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Asserts that two results folders hold byte-identical `runs.parquet` and
/// `summary.parquet`.
pub fn same_tables(a: &Path, b: &Path) {
    for t in ["runs.parquet", "summary.parquet"] {
        let (x, y) = (std::fs::read(a.join(t)).unwrap(), std::fs::read(b.join(t)).unwrap());
        assert!(x == y, "{t} of {} and {} differ", a.display(), b.display());
    }
}

/// Reports a check this machine cannot run: on stderr, and as a line of
/// `skipped.txt` in cargo's test scratch folder, which `.ci/run` prints after
/// the tests so a skip is never only in captured output.
pub fn skipped(what: &str) {
    use std::io::Write as _;
    eprintln!("SKIPPED: {what}");
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("skipped.txt");
    if let Ok(mut f) = std::fs::OpenOptions::new().create(true).append(true).open(path) {
        let _ = writeln!(f, "SKIPPED: {what}");
    }
}

/// Writes each case's study text to `bad.toml` in `dir` and runs every
/// command of `commands` (which name `bad.toml` and `--out out`): each must
/// exit 2 with one line naming the file, the case's key and reason, print no
/// number in a long form, and write nothing.
pub fn assert_refused(dir: &Path, cases: Vec<(String, &str, &str)>, commands: &[&[&str]]) {
    for (i, (body, key, reason)) in cases.into_iter().enumerate() {
        study_file(dir, "bad.toml", &body);
        for cmd in commands {
            let o = run_in(dir, cmd);
            let msg = text(&o);
            assert_eq!(o.status.code(), Some(2), "case {i} ({key}), {cmd:?}: {msg}");
            assert!(
                msg.contains("bad.toml") && msg.contains(key) && msg.contains(reason),
                "case {i}: `{key}` / `{reason}` in: {msg}"
            );
            assert_eq!(msg.trim().lines().count(), 1, "case {i}: one line: {msg}");
            assert!(!msg.contains("00000000000000000000"), "case {i}: a number in long form: {msg}");
            assert!(!dir.join("out").exists(), "case {i}: something was written");
        }
    }
}
