//! Sensitivity and failure regions on the real model: the saltelli design,
//! its tables, `forcesweep analyze`, and bad input.

use forcesweep::commands::{FolderOptions, RunOptions, analyze, run};
use forcesweep::output::read_parquet;
use forcesweep::study::{NoProgress, Plan, Study, run_one, run_range};

use crate::common::{SEED_GAINS, StudyText, UNIT_KP_GAINS, run_in, study_file, text};

/// A saltelli study of 16 base points over three parameters; one of them,
/// `joint_error_skip`, moves only the joint-error metrics, so it cannot
/// change `ss_error_max_abs`, `contact_losses` or `pass`.
fn saltelli(extra: &str) -> String {
    StudyText::new("salt")
        .seed(9)
        .runs(16)
        .sampler("saltelli")
        .scenario("duration", 2.0)
        .scenario("ss_window", 0.5)
        .scenario("force_noise_std", 0.05)
        .vary_uniform("wall_stiffness", 6000.0, 60000.0)
        .vary_uniform("stiffness_noise_std", 0.0, 1000.0)
        .vary_uniform("joint_error_skip", 0.2, 0.6)
        .gains(SEED_GAINS)
        .gains(UNIT_KP_GAINS)
        .tolerance("ss_error_max_abs", 0.5)
        .tolerance("contact_losses", 0)
        .table(extra)
        .build()
}

#[test]
fn every_saltelli_row_reruns_exactly() {
    let study = Study::parse(&saltelli(""), "s.toml").unwrap();
    assert_eq!(study.total_runs(), 16 * 6 * 2);
    let plan = Plan::new(&study);
    let rows = run_range(&study, &plan, 0..study.total_runs(), 2, &NoProgress).unwrap();
    for r in &rows {
        assert_eq!(&run_one(&study, &plan, r.run, None), r, "run {}", r.run);
    }
}

#[test]
fn tables_name_each_factor_and_an_inert_parameter_gets_exactly_zero() {
    let dir = tempfile::tempdir().unwrap();
    let path = study_file(dir.path(), "s.toml", &saltelli(""));
    let out = dir.path().join("res");
    let opts = RunOptions {
        folder: FolderOptions {
            out: Some(out.clone()),
            threads: 2,
            no_report: true,
            quiet: true,
            ..FolderOptions::default()
        },
        ..RunOptions::default()
    };
    run(&path, &opts).unwrap();
    let df = read_parquet(&out.join("sensitivity.parquet")).unwrap();
    let names: Vec<String> = df.get_column_names().iter().map(|c| c.to_string()).collect();
    assert_eq!(
        names,
        ["gain_set", "metric", "parameter", "s1", "s1_lo", "s1_hi", "st", "st_lo", "st_hi", "base_points_used"]
    );
    // (contact_losses, ss_error_max_abs, pass) × 2 gain sets × (3 parameters + noise).
    assert_eq!(df.height(), 3 * 2 * 4);
    let s = |c: &str| df.column(c).unwrap().str().unwrap().iter().map(|x| x.unwrap().to_string()).collect::<Vec<_>>();
    let f = |c: &str| df.column(c).unwrap().f64().unwrap().iter().collect::<Vec<_>>();
    let (param, metric, st, s1) = (s("parameter"), s("metric"), f("st"), f("s1"));
    assert_eq!(param[..4], ["wall_stiffness", "stiffness_noise_std", "joint_error_skip", "noise"]);
    let mut checked = 0;
    for i in 0..df.height() {
        if param[i] == "joint_error_skip" && st[i].is_some() {
            assert_eq!((s1[i], st[i], f("st_hi")[i]), (Some(0.0), Some(0.0), Some(0.0)), "{}", metric[i]);
            checked += 1;
        }
        if param[i] == "wall_stiffness" && metric[i] == "ss_error_max_abs" {
            assert!(st[i].unwrap() > 0.05, "stiffness matters: {:?}", st[i]);
        }
    }
    assert!(checked >= 2, "{checked}");
    // Regions: every row names its gain set and box, with consistent counts.
    let rg = read_parquet(&out.join("regions.parquet")).unwrap();
    let names: Vec<String> = rg.get_column_names().iter().map(|c| c.to_string()).collect();
    assert_eq!(
        names,
        [
            "gain_set",
            "box",
            "parameter",
            "lo",
            "hi",
            "coverage",
            "density",
            "runs_in_box",
            "failures_in_box",
            "lift",
            "quasi_p"
        ]
    );
    // `analyze` recomputes the same tables from the runs table alone.
    let before =
        (std::fs::read(out.join("sensitivity.parquet")).unwrap(), std::fs::read(out.join("regions.parquet")).unwrap());
    std::fs::remove_file(out.join("sensitivity.parquet")).unwrap();
    analyze(&out, true, None).unwrap();
    let after =
        (std::fs::read(out.join("sensitivity.parquet")).unwrap(), std::fs::read(out.join("regions.parquet")).unwrap());
    assert!(before == after, "analyze gives other tables than run");
}

#[test]
fn bad_sensitivity_input_exits_2_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (text_in, key) in [
        (saltelli("[sensitivity]\nmetrics = [\"ss_eror_max_abs\"]\n"), "sensitivity.metrics[0]"),
        (saltelli("").replace("runs = 16", "runs = 24"), "study.runs"),
        (
            saltelli("").replace(
                "[vary.stiffness_noise_std]\nuniform = [0.0, 1000.0]\n[vary.joint_error_skip]\nuniform = [0.2, 0.6]\n",
                "",
            ),
            "study.sampler",
        ),
    ] {
        study_file(dir.path(), "bad.toml", &text_in);
        let o = run_in(dir.path(), &["run", "bad.toml", "--no-report"]);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(text(&o).contains(key), "{key}: {}", text(&o));
    }
    let o = run_in(dir.path(), &["analyze", "nowhere"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}

#[test]
fn each_gain_set_s_failure_boxes_are_drawn_on_one_figure_over_the_parameters_they_restrict() {
    let dir = tempfile::tempdir().unwrap();
    let path = study_file(dir.path(), "s.toml", &saltelli(""));
    let (out, rep) = (dir.path().join("res"), dir.path().join("rep"));
    let opts = RunOptions {
        folder: FolderOptions {
            out: Some(out.clone()),
            report_dir: Some(rep.clone()),
            threads: 2,
            quiet: true,
            ..FolderOptions::default()
        },
        ..RunOptions::default()
    };
    run(&path, &opts).unwrap();
    let rg = read_parquet(&out.join("regions.parquet")).unwrap();
    let s = |c: &str| rg.column(c).unwrap().str().unwrap().iter().map(|x| x.map(str::to_string)).collect::<Vec<_>>();
    let (gain, param) = (s("gain_set"), s("parameter"));
    let md = std::fs::read_to_string(rep.join("report.md")).unwrap();
    let html = std::fs::read_to_string(rep.join("index.html")).unwrap();
    let mut drawn = 0;
    for g in gain.iter().flatten().collect::<std::collections::BTreeSet<_>>() {
        let restricted: std::collections::BTreeSet<String> = (0..rg.height())
            .filter(|&i| gain[i].as_deref() == Some(g.as_str()))
            .filter_map(|i| param[i].clone())
            .collect();
        let file = format!("{g}-boxes.png");
        if restricted.is_empty() {
            assert!(!rep.join(&file).exists(), "{file} drawn for a gain set whose boxes restrict nothing");
            continue;
        }
        // One figure per gain set, whatever its number of boxes; no figure per box.
        assert!(rep.join(&file).is_file() && rep.join(format!("{g}-boxes.svg")).is_file(), "{file}");
        assert!(!rep.join(format!("{g}-box-1.png")).exists());
        let line = md
            .lines()
            .find(|l| l.contains(&format!("]({file})")))
            .unwrap_or_else(|| panic!("{file} not in the report"));
        // `![the failure boxes of G: Y (unit) against X (unit)](file)`: both
        // axes are varied parameters the boxes restrict when they restrict
        // two or more, and every one they restrict when two or fewer.
        let alt = &line[line.find("![").unwrap() + 2..line.find("](").unwrap()];
        let axes: Vec<&str> =
            alt.split_once(": ").unwrap().1.split(" against ").map(|a| a.split(" (").next().unwrap()).collect();
        assert_eq!(axes.len(), 2, "{alt}");
        assert_ne!(axes[0], axes[1], "{alt}");
        for a in &axes {
            assert!(["wall_stiffness", "stiffness_noise_std", "joint_error_skip"].contains(a), "{alt}");
        }
        if restricted.len() <= 2 {
            for p in &restricted {
                assert!(axes.contains(&p.as_str()), "{p} restricted but not drawn: {alt}");
            }
        } else {
            assert!(axes.iter().all(|a| restricted.contains(*a)), "{alt} vs {restricted:?}");
        }
        drawn += 1;
    }
    assert!(drawn >= 1, "no failure box drawn:\n{md}");
    // The figures are folded under the sentences, which stay in view.
    let folded = html.find("<details><summary>The failure boxes drawn").expect("the box figures are folded");
    assert!(html[folded..].contains("-boxes.png"), "{html}");
    assert!(html[..folded].contains("of failures lie where"), "the sentences come first: {html}");
}
