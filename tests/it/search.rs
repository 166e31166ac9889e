//! `forcesweep search`: the known answer on the real model, the command
//! line that repeats a worst point bit for bit, determinism across thread
//! counts, bad input and the folder rules.

use clap::Parser;
use forcesweep::cli::{Cli, Command};
use forcesweep::commands::{self, SearchOptions, metrics_table};
use forcesweep::output::search::{SEARCH_TABLE, read_search};
use forcesweep::search::{Method, SearchBox, simulate_command, worst_of};
use forcesweep::study::Study;

use crate::common::{SEED_GAINS, UNIT_KP_GAINS, run_in, study_file, text};

const WALL: &str = r#"
[study]
name = "wall"
seed = 5
runs = 1

[vary.wall_stiffness]
uniform = [6000.0, 60000.0]

[search]
noise_seeds = 1

[tolerance]
ss_error_max_abs = 0.5
"#;

fn options(dir: &std::path::Path, budget: u64, threads: usize) -> SearchOptions {
    SearchOptions {
        budget: Some(budget),
        folder: commands::FolderOptions {
            out: Some(dir.join("out")),
            threads,
            no_report: true,
            quiet: true,
            ..Default::default()
        },
    }
}

/// Runs the `forcesweep simulate` command line `cmd` in-process and returns
/// its metrics table.
fn simulate_line(cmd: &str) -> String {
    let cli = Cli::try_parse_from(cmd.split_whitespace()).expect("the printed command parses");
    let Command::Simulate(a) = cli.command else { panic!("not a simulate command: {cmd}") };
    commands::simulate(&a.scenario, &a.gains, a.seed, None, false, &[]).unwrap()
}

#[test]
fn the_worst_wall_for_the_seed_gains_is_the_softest_and_its_command_repeats_it() {
    let d = tempfile::tempdir().unwrap();
    let path = study_file(d.path(), "wall.toml", &format!("{WALL}\n{SEED_GAINS}"));
    let r = commands::search(&path, &options(d.path(), 40, 0)).unwrap();
    let study = Study::load(&path).unwrap();
    let sbox = SearchBox::of(&study).unwrap();
    let cm: Vec<_> = r.records.iter().filter(|x| x.method == Method::Cmaes.name()).cloned().collect();
    let w = worst_of(&cm).unwrap();
    let k = w.record.params[0];
    assert!((k - 6000.0) / 54_000.0 <= 0.01, "CMA-ES's worst wall is {k} N/m, not the softest");
    assert!(w.record.objective > 0.0, "the softest wall fails |e| ≤ 0.5 N with the seed gains");
    let json = &r.json["gain_sets"]["seed"];
    assert_eq!(json["method"], "cmaes");
    assert_eq!(json["violated"][0], "ss_error_max_abs");
    assert_eq!(json["parameters"]["wall_stiffness"].as_f64(), Some(k));
    // The printed command gives the evaluation's metrics bit for bit, for
    // both methods' worst points.
    let random: Vec<_> = r.records.iter().filter(|x| x.method == Method::Random.name()).cloned().collect();
    for rec in [w.record.clone(), worst_of(&random).unwrap().record] {
        let cmd = simulate_command(&study, &sbox, &study.gains[0], &rec);
        assert_eq!(simulate_line(&cmd), metrics_table(&rec.outcome), "{cmd}");
    }
    // The table holds every evaluation of both methods.
    let back = read_search(&d.path().join("out").join(SEARCH_TABLE), &sbox.names()).unwrap();
    assert_eq!(back, r.records);
    assert_eq!(back.len(), 80);
}

fn noisy(name: &str) -> String {
    format!(
        r#"
[study]
name = "{name}"
seed = 9
runs = 16

[scenario]
duration = 2.0
ss_window = 0.5
force_noise_std = 0.05
contact_threshold = 1.0
engage_samples = 2

[vary.wall_stiffness]
log_uniform = [6000.0, 60000.0]
[vary.stiffness_noise_std]
normal = {{ mean = 300.0, std = 300.0, min = 0.0, max = 1000.0 }}
[vary.substeps]
values = [2, 3]

[search]
noise_seeds = 3

{SEED_GAINS}
{UNIT_KP_GAINS}
[tolerance]
ss_error_max_abs = 0.5
contact_losses = 0
"#
    )
}

#[test]
fn a_search_is_the_same_for_any_thread_count_and_every_point_repeats() {
    let d = tempfile::tempdir().unwrap();
    let path = study_file(d.path(), "n.toml", &noisy("n"));
    let one = commands::search(&path, &options(&d.path().join("a"), 30, 1)).unwrap();
    let two = commands::search(&path, &options(&d.path().join("b"), 30, 2)).unwrap();
    assert_eq!(one.records, two.records);
    assert_eq!(one.json, two.json);
    assert_eq!(one.records.len(), 2 * 2 * 30);
    // Every evaluated point can be re-run exactly, with the fixed scenario
    // parameters and the discrete choice among the flags.
    let study = Study::load(&path).unwrap();
    let sbox = SearchBox::of(&study).unwrap();
    let sub = sbox.names().iter().position(|n| n == "substeps").unwrap();
    for rec in one.records.iter().step_by(17) {
        let g = study.gains.iter().find(|g| g.name == rec.gain_set).unwrap();
        let cmd = simulate_command(&study, &sbox, g, rec);
        let noise = sbox.names().iter().position(|n| n == "stiffness_noise_std").unwrap();
        // A value at the default (the box's edge, σ_k = 0) needs no flag.
        let noise_flag = rec.params[noise] != 0.0;
        assert!(cmd.contains("--duration 2 ") && cmd.contains("--stiffness-noise-std ") == noise_flag, "{cmd}");
        assert_eq!(cmd.contains("--substeps 3 "), rec.params[sub] == 3.0, "{cmd}");
        assert_eq!(simulate_line(&cmd), metrics_table(&rec.outcome), "{cmd}");
    }
}

#[test]
fn bad_search_input_exits_2_with_the_reason() {
    let d = tempfile::tempdir().unwrap();
    let cases = [
        (WALL.replace("[tolerance]\nss_error_max_abs = 0.5", ""), vec![], "tolerance"),
        (WALL.replace("[vary.wall_stiffness]\nuniform = [6000.0, 60000.0]", ""), vec![], "at least one [vary"),
        (WALL.replace("uniform = [6000.0, 60000.0]", "normal = { mean = 30000.0, std = 5000.0 }"), vec![], "unbounded"),
        (WALL.to_string(), vec!["--budget", "9"], "under 10 × the 1 searched"),
    ];
    for (i, (body, extra, want)) in cases.into_iter().enumerate() {
        let f = format!("bad{i}.toml");
        study_file(d.path(), &f, &body);
        let mut args = vec!["search", f.as_str()];
        args.extend(extra);
        let o = run_in(d.path(), &args);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(2), "case {i}: {t}");
        assert!(t.contains(want) && t.contains(&f), "case {i}: {t}");
        assert!(!d.path().join("results").exists(), "case {i} wrote results before refusing");
    }
}

#[test]
fn a_search_writes_only_into_a_folder_of_its_own() {
    let d = tempfile::tempdir().unwrap();
    study_file(d.path(), "wall.toml", &format!("{WALL}\n{SEED_GAINS}"));
    std::fs::create_dir(d.path().join("docs")).unwrap();
    std::fs::write(d.path().join("docs/notes.txt"), "mine").unwrap();
    let o = run_in(d.path(), &["search", "wall.toml", "--budget", "10", "--out", "docs"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert_eq!(std::fs::read_dir(d.path().join("docs")).unwrap().count(), 1);
    // A run's results folder is not a search folder.
    let o = run_in(d.path(), &["run", "wall.toml", "--no-report", "--quiet"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let o = run_in(d.path(), &["search", "wall.toml", "--budget", "10", "--out", "results/wall"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(!d.path().join("results/wall/search.parquet").exists());
    // The default folder and report; a second search replaces the first
    // with --force (without, it is refused: see tests/it/hostile2.rs).
    for force in [None, Some("--force")] {
        let mut args = vec!["search", "wall.toml", "--budget", "10", "--quiet"];
        args.extend(force);
        let o = run_in(d.path(), &args);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
        assert!(text(&o).contains("forcesweep simulate --wall-stiffness"), "{}", text(&o));
    }
    for f in ["search.parquet", "search.json", "search-manifest.json", "study.toml"] {
        assert!(d.path().join("results/wall-search").join(f).is_file(), "{f}");
    }
    for f in ["index.html", "search-progress.png", "search-seed-traces.png"] {
        assert!(d.path().join("report/wall-search").join(f).is_file(), "{f}");
    }
    let html = std::fs::read_to_string(d.path().join("report/wall-search/index.html")).unwrap();
    assert!(html.contains("Worst case") && html.contains("forcesweep simulate"));
    // Beside the margin, the error that decides it in its units, and the
    // point with the digits its range needs.
    assert!(html.contains("<th>what decides it, in its units</th>"), "{html}");
    assert!(html.contains("<th>wall_stiffness (N/m)</th>"), "{html}");
    assert!(html.contains("| = ") && html.contains(" against ≤ "), "{html}");
}

#[test]
fn the_reproduce_line_sets_every_scenario_parameter_to_its_own_value() {
    use forcesweep::control::Gains;
    use forcesweep::model::{PARAMS, ParamKind, Scenario};
    // Each parameter away from its default (per-joint ones with three
    // different values), one at a time and all at once: the printed line
    // parses back to exactly that scenario.
    let value = |i: usize, d: f64| if d == 0.0 { 0.25 + i as f64 } else { d * 1.037 + 0.001 * i as f64 };
    let mut all = Scenario::default();
    for (i, p) in PARAMS.iter().enumerate() {
        let mut s = Scenario::default();
        match p.kind {
            ParamKind::PerJoint => {
                let v = [11.0 + i as f64, 12.5, 13.25];
                s.set_joints(p.name, v);
                all.set_joints(p.name, v);
            }
            ParamKind::Count => {
                let v = s.get(p.name).unwrap() + 1.0;
                s.set(p.name, v);
                all.set(p.name, v);
            }
            ParamKind::Real => {
                let v = value(i, s.get(p.name).unwrap());
                s.set(p.name, v);
                all.set(p.name, v);
            }
        }
        let args = forcesweep::search::simulate_args(&s, &Gains::default(), 3);
        let cli = Cli::try_parse_from(&args).unwrap_or_else(|e| panic!("{}: {e}", p.name));
        let Command::Simulate(a) = cli.command else { panic!() };
        assert_eq!(a.scenario, s, "{}: {}", p.name, args.join(" "));
    }
    let args = forcesweep::search::simulate_args(&all, &Gains::default(), 3);
    let Command::Simulate(a) = Cli::try_parse_from(&args).unwrap().command else { panic!() };
    assert_eq!(a.scenario, all, "{}", args.join(" "));
}
