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

/// A value as a study file writes it: floats with their decimal point
/// (`2.0`, so a test may replace `duration = 2.0`), whole numbers without,
/// strings quoted, arrays of them.
pub trait Toml {
    /// The TOML text of the value.
    fn toml(&self) -> String;
}

impl Toml for f64 {
    fn toml(&self) -> String {
        format!("{self:?}")
    }
}

macro_rules! whole_toml {
    ($($t:ty),*) => {
        $(impl Toml for $t {
            fn toml(&self) -> String {
                self.to_string()
            }
        })*
    };
}
whole_toml!(i32, i64, u32, u64, usize);

impl Toml for &str {
    fn toml(&self) -> String {
        format!("{self:?}")
    }
}

impl<T: Toml, const N: usize> Toml for [T; N] {
    fn toml(&self) -> String {
        format!("[{}]", self.iter().map(Toml::toml).collect::<Vec<_>>().join(", "))
    }
}

/// The text of a small study file, built key by key in the order the
/// tests' files have always listed them: `[study]` (name, seed, runs,
/// sampler, then any other key), `[scenario]`, one `[vary.<param>]` table per
/// varied parameter, the `[[gains]]` tables as given, `[tolerance]`, then any
/// further tables as given. Tests edit the text with `replace`, so each key
/// is one line `key = value`.
#[derive(Clone, Debug, Default)]
pub struct StudyText {
    study: Vec<String>,
    scenario: Vec<String>,
    vary: Vec<String>,
    gains: Vec<String>,
    tolerance: Vec<String>,
    tables: Vec<String>,
}

impl StudyText {
    /// A study named `name` (`[study] name`).
    pub fn new(name: &str) -> StudyText {
        StudyText::default().study("name", name)
    }

    /// `[study] seed`.
    pub fn seed(self, seed: u64) -> StudyText {
        self.study("seed", seed)
    }

    /// `[study] runs`.
    pub fn runs(self, runs: impl Toml) -> StudyText {
        self.study("runs", runs)
    }

    /// `[study] sampler`.
    pub fn sampler(self, sampler: &str) -> StudyText {
        self.study("sampler", sampler)
    }

    /// Any `[study]` key.
    pub fn study(mut self, key: &str, value: impl Toml) -> StudyText {
        self.study.push(format!("{key} = {}", value.toml()));
        self
    }

    /// A fixed scenario value.
    pub fn scenario(mut self, key: &str, value: impl Toml) -> StudyText {
        self.scenario.push(format!("{key} = {}", value.toml()));
        self
    }

    /// `param` varied over `dist`, one line of TOML (`values = [0, 2]`,
    /// `normal = { mean = 1.0, std = 0.1 }`).
    pub fn vary(mut self, param: &str, dist: &str) -> StudyText {
        self.vary.push(format!("[vary.{param}]\n{dist}"));
        self
    }

    /// `param` varied uniformly over `[a, b]`.
    pub fn vary_uniform(self, param: &str, a: f64, b: f64) -> StudyText {
        self.vary(param, &format!("uniform = {}", [a, b].toml()))
    }

    /// A `[[gains]]` table, as its TOML text (e.g. [`SEED_GAINS`]).
    pub fn gains(mut self, table: &str) -> StudyText {
        self.gains.push(table.to_string());
        self
    }

    /// A `[tolerance]` bound or setting.
    pub fn tolerance(mut self, key: &str, value: impl Toml) -> StudyText {
        self.tolerance.push(format!("{key} = {}", value.toml()));
        self
    }

    /// Any further table (`[tune]`, `[search]`, ...), as its TOML text.
    pub fn table(mut self, text: &str) -> StudyText {
        self.tables.push(text.to_string());
        self
    }

    /// The study file's text.
    pub fn build(&self) -> String {
        let lines = |v: &[String]| v.iter().map(|l| format!("{l}\n")).collect::<String>();
        let mut t = format!("\n[study]\n{}", lines(&self.study));
        if !self.scenario.is_empty() {
            t += &format!("\n[scenario]\n{}", lines(&self.scenario));
        }
        if !self.vary.is_empty() {
            t += &format!("\n{}", lines(&self.vary));
        }
        if !self.gains.is_empty() {
            t.push('\n');
            for g in &self.gains {
                t += &format!("{g}\n");
            }
        }
        if !self.tolerance.is_empty() {
            t += &format!("[tolerance]\n{}", lines(&self.tolerance));
        }
        for table in &self.tables {
            t += &format!("\n{table}");
        }
        t
    }
}

/// A small noisy study over both random parameters with two gain sets.
pub fn small_study(name: &str, runs: u32, sampler: &str) -> String {
    StudyText::new(name)
        .seed(11)
        .runs(runs)
        .sampler(sampler)
        .scenario("duration", 2.0)
        .scenario("ss_window", 0.5)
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
