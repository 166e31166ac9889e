//! `compare` and `check --baseline`: paired counts and p-values against an
//! independent count of the runs table, unpaired detection, bad input.

use std::path::Path;

use forcesweep::output::read_parquet;
use forcesweep::study::Study;
use polars::prelude::DataType;

use crate::common::{SEED_GAINS, StudyText, UNIT_KP_GAINS, run_in, small_study, study_file, text};

/// A study over soft-to-medium walls, where the seed gains often miss ±0.5 N.
fn soft_study(name: &str, seed: u64, gains: &str) -> String {
    StudyText::new(name)
        .seed(seed)
        .runs(16)
        .sampler("lhs")
        .scenario("duration", 2.0)
        .scenario("ss_window", 0.5)
        .vary_uniform("wall_stiffness", 6000.0, 20000.0)
        .vary_uniform("stiffness_noise_std", 0.0, 1000.0)
        .gains(gains)
        .tolerance("ss_error_max_abs", 0.5)
        .build()
}

/// Exact two-sided binomial (p = 1/2) tail, in integers: 2 Σ_{k ≤ min} C(n, k) / 2^n.
fn binomial_two_sided(b: u64, c: u64) -> f64 {
    let n = b + c;
    if n == 0 || b == c {
        return 1.0;
    }
    let mut sum: u128 = 0;
    let mut comb: u128 = 1;
    for k in 0..=b.min(c) {
        sum += comb;
        comb = comb * (n - k) as u128 / (k + 1) as u128;
    }
    (2.0 * sum as f64 / 2f64.powi(n as i32)).min(1.0)
}

fn json(dir: &Path, args: &[&str]) -> serde_json::Value {
    let out = run_in(dir, args);
    assert!(out.status.success(), "{}", text(&out));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(&out)))
}

/// The stored `pass` of each gain set, by sample point.
fn passes(dir: &Path, gain_set: &str, gains: u64) -> Vec<(u64, bool)> {
    let df = read_parquet(&dir.join("runs.parquet")).unwrap();
    let run = df.column("run").unwrap().cast(&DataType::UInt64).unwrap();
    let g = df.column("gain_set").unwrap();
    let pass = df.column("pass").unwrap();
    let mut v: Vec<(u64, bool)> = (0..df.height())
        .filter(|&i| g.str().unwrap().get(i) == Some(gain_set))
        .map(|i| (run.u64().unwrap().get(i).unwrap() / gains, pass.bool().unwrap().get(i).unwrap()))
        .collect();
    v.sort_unstable();
    v
}

#[test]
fn a_gain_set_against_itself_has_no_discordant_pairs_and_p_one() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &small_study("self", 8, "lhs"));
    assert!(run_in(dir.path(), &["run", "s.toml", "--quiet", "--no-report"]).status.success());
    let j = json(dir.path(), &["compare", "results/self:seed", "results/self:seed", "--json"]);
    assert_eq!(j["paired"], true);
    assert_eq!(j["points"], 8);
    assert_eq!(j["base_only_pass"], 0);
    assert_eq!(j["candidate_only_pass"], 0);
    assert_eq!(j["p_value"], 1.0);
    assert_eq!(j["verdict"], "no_significant_difference");
    assert_eq!(j["base_pass_rate"], j["candidate_pass_rate"]);
    for key in ["base_interval", "candidate_interval", "difference", "difference_interval", "metrics", "test"] {
        assert!(j.get(key).is_some(), "no {key} in {j}");
    }
    let t = text(&run_in(dir.path(), &["compare", "results/self:seed", "results/self:seed"]));
    assert!(t.contains("paired by sample point: 8 points") && t.contains("verdict: no significant difference"), "{t}");
}

#[test]
fn paired_counts_and_p_value_match_an_independent_count_of_the_table() {
    let dir = tempfile::tempdir().unwrap();
    let gains = format!("{SEED_GAINS}\n{UNIT_KP_GAINS}");
    study_file(dir.path(), "s.toml", &soft_study("pair", 5, &gains));
    assert!(run_in(dir.path(), &["run", "s.toml", "--quiet", "--no-report"]).status.success());
    let res = dir.path().join("results/pair");
    let (base, cand) = (passes(&res, "seed", 2), passes(&res, "unit-kp", 2));
    assert_eq!(base.len(), 16);
    let b = base.iter().zip(&cand).filter(|(x, y)| x.1 && !y.1).count() as u64;
    let c = base.iter().zip(&cand).filter(|(x, y)| !x.1 && y.1).count() as u64;
    assert!(b + c > 0, "the study should split the gain sets somewhere");
    let j = json(dir.path(), &["compare", "results/pair:seed", "results/pair:unit-kp", "--json"]);
    assert_eq!((j["base_only_pass"].as_u64(), j["candidate_only_pass"].as_u64()), (Some(b), Some(c)));
    let p = j["p_value"].as_f64().unwrap();
    let expect = binomial_two_sided(b, c);
    assert!((p - expect).abs() <= 1e-12 * expect, "{p} vs {expect}");
    let kb = base.iter().filter(|x| x.1).count() as f64;
    assert_eq!(j["base_pass_rate"].as_f64(), Some(kb / 16.0));
    // Judged by a looser tolerance, everything passes.
    let loose = soft_study("loose", 5, SEED_GAINS).replace("ss_error_max_abs = 0.5", "ss_error_max_abs = 1000.0");
    study_file(dir.path(), "loose.toml", &loose);
    let args = ["compare", "results/pair:seed", "results/pair:unit-kp", "--json", "--tolerance-from", "loose.toml"];
    let l = json(dir.path(), &args);
    assert_eq!((l["base_pass_rate"].as_f64(), l["candidate_pass_rate"].as_f64()), (Some(1.0), Some(1.0)));
    assert_eq!(l["p_value"], 1.0);
    // The same answer, bootstrap intervals included, on one thread or two.
    let on = |threads: &str| {
        let o = crate::common::bin()
            .current_dir(dir.path())
            .env("RAYON_NUM_THREADS", threads)
            .args(["compare", "results/pair:seed", "results/pair:unit-kp", "--json"])
            .output()
            .unwrap();
        assert!(o.status.success());
        o.stdout
    };
    assert_eq!(on("1"), on("2"));
    // Reversed, the discordant counts swap and the p-value stays.
    let r = json(dir.path(), &["compare", "results/pair:unit-kp", "results/pair:seed", "--json"]);
    assert_eq!((r["base_only_pass"].as_u64(), r["candidate_only_pass"].as_u64()), (Some(c), Some(b)));
    assert_eq!(r["p_value"], j["p_value"]);
}

#[test]
fn the_plan_hash_ignores_name_gains_and_tolerance_only() {
    let base = small_study("a", 8, "lhs");
    let hash = |text: &str| Study::parse(text, "x.toml").unwrap().plan_hash();
    let h = hash(&base);
    for s in [
        "name = \"a\"",
        "ss_error_max_abs = 0.5",
        "force_ki = 5.0",
        "seed = 11",
        "runs = 8",
        "[6000.0, 60000.0]",
        "duration = 2.0",
    ] {
        assert!(base.contains(s), "{s}");
    }
    assert_eq!(h, hash(&base.replace("name = \"a\"", "name = \"b\"")));
    assert_eq!(h, hash(&base.replace("ss_error_max_abs = 0.5", "ss_error_max_abs = 0.2")));
    assert_eq!(h, hash(&base.replace("force_ki = 5.0", "force_ki = 7.0")));
    assert_ne!(h, hash(&base.replace("seed = 11", "seed = 12")));
    assert_ne!(h, hash(&base.replace("runs = 8", "runs = 9")));
    assert_ne!(h, hash(&base.replace("sampler = \"lhs\"", "sampler = \"random\"")));
    assert_ne!(h, hash(&base.replace("[6000.0, 60000.0]", "[6000.0, 50000.0]")));
    assert_ne!(h, hash(&base.replace("duration = 2.0", "duration = 2.5")));
}

#[test]
fn folders_from_different_plans_are_unpaired_and_refuse_to_pair() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "a.toml", &soft_study("a", 5, SEED_GAINS));
    study_file(dir.path(), "b.toml", &soft_study("b", 6, SEED_GAINS));
    for s in ["a.toml", "b.toml"] {
        assert!(run_in(dir.path(), &["run", s, "--quiet", "--no-report"]).status.success());
    }
    // One gain set each: no need to name it.
    let j = json(dir.path(), &["compare", "results/a", "results/b", "--json"]);
    assert_eq!(j["paired"], false);
    assert_eq!(j["test"], "fisher_exact");
    assert!(j["points"].is_null() && j["base_only_pass"].is_null());
    let t = text(&run_in(dir.path(), &["compare", "results/a", "results/b"]));
    assert!(t.contains("unpaired") && t.contains("Fisher"), "{t}");
    let out = run_in(dir.path(), &["compare", "results/a", "results/b", "--paired"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("different sample plans"), "{}", text(&out));
}

#[test]
fn bad_input_exits_2_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "s.toml", &small_study("bad", 4, "lhs"));
    assert!(run_in(dir.path(), &["run", "s.toml", "--quiet", "--no-report"]).status.success());
    std::fs::create_dir_all(dir.path().join("empty")).unwrap();
    std::fs::create_dir_all(dir.path().join("notables")).unwrap();
    std::fs::copy(dir.path().join("results/bad/study.toml"), dir.path().join("notables/study.toml")).unwrap();
    let cases: [(&[&str], &str); 6] = [
        (
            &["compare", "results/bad:seed", "results/bad:nope"],
            "no gain set `nope` in this study (it has: seed, unit-kp)",
        ),
        (&["compare", "results/bad", "results/bad:seed"], "name one as results/bad:GAIN_SET"),
        (&["compare", "results/bad:seed", "notables:seed"], "notables: incomplete results, no manifest.json"),
        (&["compare", "empty", "results/bad:seed"], "empty: incomplete results"),
        (&["compare", "missing:seed", "results/bad:seed"], "missing: no such results folder"),
        (&["compare", "results/bad:seed", "results/bad:unit-kp", "--alpha", "1.5"], "--alpha 1.5"),
    ];
    for (args, why) in cases {
        let out = run_in(dir.path(), args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
        assert!(text(&out).contains(why), "{args:?}: {}", text(&out));
    }
    let out = run_in(dir.path(), &["check", "--results", "results/bad", "--baseline", "results/bad:nope"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
}

#[test]
fn the_baseline_gate_fails_a_regression_and_names_the_new_failures() {
    let dir = tempfile::tempdir().unwrap();
    // The same plan twice; the gain set `g` is the tuned one on main and
    // the seed gains on the branch.
    let named =
        |g: &str| g.replacen("name = \"seed\"", "name = \"g\"", 1).replacen("name = \"unit-kp\"", "name = \"g\"", 1);
    study_file(dir.path(), "main.toml", &soft_study("main", 5, &named(UNIT_KP_GAINS)));
    study_file(dir.path(), "branch.toml", &soft_study("branch", 5, &named(SEED_GAINS)));
    assert!(run_in(dir.path(), &["run", "main.toml", "--quiet", "--no-report"]).status.success());
    // A run that would write over its own baseline is refused before it starts.
    let before = std::fs::read(dir.path().join("results/main/runs.parquet")).unwrap();
    let own = run_in(dir.path(), &["check", "main.toml", "--quiet", "--baseline", "results/main"]);
    assert_eq!(own.status.code(), Some(2), "{}", text(&own));
    assert!(text(&own).contains("this is where the run writes its results"), "{}", text(&own));
    assert_eq!(std::fs::read(dir.path().join("results/main/runs.parquet")).unwrap(), before);
    let out = run_in(
        dir.path(),
        &["check", "branch.toml", "--quiet", "--baseline", "results/main", "--max-lines", "3", "--junit", "j.xml"],
    );
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(t.contains("paired on 16 points") && t.contains("NEW FAIL run ") && t.contains("→ FAIL"), "{t}");
    let sev: Vec<f64> = t
        .lines()
        .filter(|l| l.contains("NEW FAIL"))
        .filter_map(|l| l.split('(').next_back()?.strip_suffix("x)")?.parse().ok())
        .collect();
    assert!(!sev.is_empty() && sev.windows(2).all(|w| w[0] >= w[1]), "{sev:?}\n{t}");
    let junit = std::fs::read_to_string(dir.path().join("j.xml")).unwrap();
    let report = quick_junit::Report::deserialize_from_str(&junit).unwrap();
    assert_eq!((report.tests, report.failures), (1, 1), "{junit}");
    assert!(junit.contains("NEW FAIL run "), "{junit}");
    let first = t.lines().find_map(|l| l.trim().strip_prefix("reproduce: forcesweep ")).unwrap();
    let args: Vec<&str> = first.split_whitespace().collect();
    let re = run_in(dir.path(), &args);
    assert!(re.status.success() && text(&re).contains("identical, bit for bit"), "{}", text(&re));
    // The branch against itself: not every run passes, but nothing regressed.
    assert_eq!(run_in(dir.path(), &["check", "--results", "results/branch"]).status.code(), Some(1));
    let same = run_in(dir.path(), &["check", "--results", "results/branch", "--baseline", "results/branch"]);
    assert_eq!(same.status.code(), Some(0), "{}", text(&same));
    assert!(text(&same).contains("newly failing points 0") && text(&same).contains("→ PASS"), "{}", text(&same));
    // main against the branch as baseline: better, so it passes.
    let better = run_in(dir.path(), &["check", "--results", "results/main", "--baseline", "results/branch:g"]);
    assert_eq!(better.status.code(), Some(0), "{}", text(&better));
}

/// docs/ci.md quotes `compare` on studies/robustness.toml: the quote is what
/// the tool prints (the numbers, the plan hash, the wording), line for line.
#[test]
fn the_compare_quoted_in_docs_ci_is_what_compare_prints() {
    let doc = std::fs::read_to_string(crate::common::root().join("docs/ci.md")).unwrap();
    let quote: Vec<&str> = doc
        .split("```\n")
        .find(|block| block.starts_with("base       results/robustness:seed"))
        .expect("docs/ci.md quotes compare")
        .lines()
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results/robustness");
    let study = crate::common::root().join("studies/robustness.toml");
    let o =
        run_in(dir.path(), &["run", study.to_str().unwrap(), "--out", out.to_str().unwrap(), "--no-report", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = run_in(dir.path(), &["compare", "results/robustness:seed", "results/robustness:unit-kp"]);
    assert!(o.status.success(), "{}", text(&o));
    let printed = String::from_utf8_lossy(&o.stdout).into_owned();
    for line in quote {
        assert!(
            printed.lines().any(|l| l == line),
            "docs/ci.md quotes\n{line}\nwhich compare does not print:\n{printed}"
        );
    }
}

/// Each requirement is compared on its own: its rate of being met on each
/// side (counted here from the `req_` columns) and its paired discordant
/// counts, in `compare --json` and the text; `check --baseline` gates on it
/// and names it; a side whose study lacks the requirement is refused.
#[test]
fn each_requirement_is_compared_and_gated_on_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let named =
        |g: &str| g.replacen("name = \"seed\"", "name = \"g\"", 1).replacen("name = \"unit-kp\"", "name = \"g\"", 1);
    let req = "[[requirement]]\nname = \"hold\"\nformula = \"always[1.5, 2] abs(e) <= 0.3\"\nscale = 0.3\n";
    let with_req = |name: &str, gains: &str| format!("{}\n{req}", soft_study(name, 5, &named(gains)));
    study_file(dir.path(), "main.toml", &with_req("main", UNIT_KP_GAINS));
    study_file(dir.path(), "branch.toml", &with_req("branch", SEED_GAINS));
    study_file(dir.path(), "plain.toml", &soft_study("plain", 5, &named(SEED_GAINS)));
    for s in ["main.toml", "branch.toml", "plain.toml"] {
        let o = run_in(dir.path(), &["run", s, "--quiet", "--no-report"]);
        assert!(o.status.success(), "{}", text(&o));
    }
    let met = |folder: &str| -> Vec<bool> {
        let df = read_parquet(&dir.path().join(folder).join("runs.parquet")).unwrap();
        df.column("req_hold").unwrap().f64().unwrap().iter().map(|v| v.is_some_and(|r| r >= 0.0)).collect()
    };
    let (base, cand) = (met("results/main"), met("results/branch"));
    let j = json(dir.path(), &["compare", "results/main:g", "results/branch:g", "--json"]);
    let r = &j["requirements"][0];
    assert_eq!(r["requirement"], "hold", "{j}");
    let count = |v: &[bool]| v.iter().filter(|&&m| m).count() as u64;
    assert_eq!(r["base_passes"].as_u64(), Some(count(&base)), "{r}");
    assert_eq!(r["candidate_passes"].as_u64(), Some(count(&cand)), "{r}");
    let b = base.iter().zip(&cand).filter(|(b, c)| **b && !**c).count() as u64;
    let c = base.iter().zip(&cand).filter(|(b, c)| !**b && **c).count() as u64;
    assert_eq!((r["base_only_pass"].as_u64(), r["candidate_only_pass"].as_u64()), (Some(b), Some(c)), "{r}");
    assert!(b > c, "the seed gains hold ±0.3 N less often on soft walls: {b} against {c}");
    let p = r["p_value"].as_f64().unwrap();
    assert!((p - binomial_two_sided(b, c)).abs() < 1e-12, "{p} against {}", binomial_two_sided(b, c));
    let t = text(&run_in(dir.path(), &["compare", "results/main:g", "results/branch:g"]));
    let row = t.lines().find(|l| l.starts_with("hold ")).unwrap_or_else(|| panic!("a row for hold:\n{t}"));
    assert!(row.contains("McNemar") || t.contains("McNemar p"), "{t}");
    // The gate: the branch meets `hold` less often, and says so by name.
    let out = run_in(dir.path(), &["check", "--results", "results/branch", "--baseline", "results/main:g"]);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(t.contains("requirement hold: met ") && t.contains("WORSE"), "{t}");
    assert!(
        t.contains("met less often: hold") && t.contains("g meets requirement hold less often than baseline g"),
        "{t}"
    );
    // main against itself: nothing met less often.
    let same = run_in(dir.path(), &["check", "--results", "results/main", "--baseline", "results/main"]);
    assert!(text(&same).contains("no requirement met less often"), "{}", text(&same));
    // A side whose study lacks the requirement holds no robustness for it.
    let o = run_in(dir.path(), &["compare", "results/plain:g", "results/main:g"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("results/plain:g: its study has no requirement `hold`"), "{}", text(&o));
}
