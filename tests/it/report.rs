//! The report: every file exists, is a sensible PNG/SVG, and the page links
//! only files that exist; traces are re-simulated bit for bit.

use std::path::Path;

use forcesweep::commands::{FolderOptions, RunOptions, run};

use crate::common::{root, run_in, small_study, study_file, text};

fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{} is not a PNG", path.display());
    assert_eq!(&b[12..16], b"IHDR");
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

#[test]
fn the_report_holds_valid_figures_and_working_links() {
    let dir = tempfile::tempdir().unwrap();
    let study = study_file(dir.path(), "s.toml", &small_study("rep", 10, "lhs"));
    let out = dir.path().join("res");
    let rdir = dir.path().join("rep-report");
    run(
        &study,
        &RunOptions {
            folder: FolderOptions {
                out: Some(out),
                report_dir: Some(rdir.clone()),
                quiet: true,
                ..FolderOptions::default()
            },
            ..RunOptions::default()
        },
    )
    .unwrap();
    let html = std::fs::read_to_string(rdir.join("index.html")).unwrap();
    // An lhs study has no Sobol' indices, and the report says why.
    assert!(
        html.contains("No Sobol&#39; indices: they need Saltelli")
            || html.contains("No Sobol' indices: they need Saltelli"),
        "no word on the missing Sobol' indices"
    );
    assert!(std::fs::read_to_string(rdir.join("report.md")).unwrap().contains("## Summary"));
    let mut refs = Vec::new();
    for attr in ["src=\"", "href=\""] {
        for part in html.split(attr).skip(1) {
            refs.push(part.split('"').next().unwrap().to_string());
        }
    }
    assert!(refs.len() >= 16, "{refs:?}");
    // The contents link each section on the page.
    let (anchors, refs): (Vec<String>, Vec<String>) = refs.into_iter().partition(|r| r.starts_with('#'));
    assert!(anchors.len() >= 4, "{anchors:?}");
    for a in &anchors {
        assert!(html.contains(&format!(" id=\"{}\"", &a[1..])), "{a} is linked but no heading has it");
    }
    for r in &refs {
        assert!(!r.contains("://") && !r.starts_with('/'), "not relative: {r}");
        let p = rdir.join(r);
        assert!(p.exists(), "{r} is linked but missing");
        if r.ends_with(".png") {
            let (w, h) = png_size(&p);
            assert!(w >= 1000 && h >= 500, "{r}: {w}×{h}");
            assert!(std::fs::metadata(&p).unwrap().len() > 20_000, "{r} looks empty");
        } else if r.ends_with(".svg") {
            let s = std::fs::read_to_string(&p).unwrap();
            assert!(s.contains("<svg") && s.trim_end().ends_with("</svg>") && s.contains("<text"), "{r}");
        }
    }
    for g in ["seed", "unit-kp"] {
        for f in ["histograms", "scatter", "heatmap", "traces"] {
            assert!(refs.iter().any(|r| r == &format!("{g}-{f}.png")), "{g}-{f}.png not in the page");
        }
    }
    // Axis labels carry units and the summary is there.
    assert!(html.contains("pass rate [95 % CI]") && html.contains("Study parameters"));
    let svg = std::fs::read_to_string(rdir.join("seed-traces.svg")).unwrap();
    assert!(svg.contains("normal force (N)") && svg.contains("time (s)") && svg.contains("(mm)"));
    // No half-built report is left beside it.
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn the_report_refuses_tables_that_are_not_from_its_study() {
    let dir = tempfile::tempdir().unwrap();
    let study = study_file(dir.path(), "s.toml", &small_study("mix", 4, "lhs"));
    let out = dir.path().join("res");
    run(&study, &RunOptions::into_folder(out.clone())).unwrap();
    // Swap in another study's resolved file: the re-simulated traces no longer match.
    let other =
        forcesweep::study::Study::parse(&small_study("mix", 4, "lhs").replace("seed = 11", "seed = 12"), "x.toml")
            .unwrap();
    std::fs::write(out.join("study.toml"), other.resolved_toml()).unwrap();
    let err = forcesweep::report::write_report(&out, &dir.path().join("r")).unwrap_err();
    assert!(err.to_string().contains("has been changed since forcesweep wrote it"), "{err}");
    assert!(!dir.path().join("r").exists());
    // Even with the manifest forged to vouch for it, the re-simulated runs
    // give the swap away.
    let manifest_path = out.join("manifest.json");
    let mut m: forcesweep::commands::Manifest =
        serde_json::from_str(&std::fs::read_to_string(&manifest_path).unwrap()).unwrap();
    m.study_hash = other.hash();
    m.tables.insert("study.toml".into(), other.hash());
    std::fs::write(&manifest_path, serde_json::to_string(&m).unwrap()).unwrap();
    let err = forcesweep::report::write_report(&out, &dir.path().join("r")).unwrap_err();
    assert!(err.to_string().contains("re-simulated run"), "{err}");
    assert!(!dir.path().join("r").exists());
}

/// Significant digits of a printed number ("0.0370" → 3, "19500" → 3).
fn significant(s: &str) -> usize {
    let s = s.trim_start_matches('-');
    let mantissa = s.split('e').next().unwrap_or(s);
    let digits: String = mantissa.chars().filter(|c| c.is_ascii_digit()).collect();
    let digits = digits.trim_start_matches('0');
    let digits = if mantissa.contains('.') { digits } else { digits.trim_end_matches('0') };
    digits.len()
}

#[test]
fn the_report_opens_with_the_gain_sets_compared_at_three_significant_figures() {
    let dir = tempfile::tempdir().unwrap();
    let study = study_file(dir.path(), "s.toml", &small_study("cmp", 12, "lhs"));
    let rdir = dir.path().join("cmp-report");
    run(
        &study,
        &RunOptions {
            folder: FolderOptions {
                out: Some(dir.path().join("res")),
                report_dir: Some(rdir.clone()),
                quiet: true,
                ..FolderOptions::default()
            },
            ..RunOptions::default()
        },
    )
    .unwrap();
    let html = std::fs::read_to_string(rdir.join("index.html")).unwrap();
    let (open, summary) = (html.find(">Gain sets</h2>").unwrap(), html.find(">Summary</h2>").unwrap());
    assert!(open < summary, "the answer comes first");
    // The verdicts, up to the next section (where it breaks and why).
    let next = html[open + 1..].find("<h2").map_or(summary, |i| open + 1 + i);
    let opening = &html[open..next];
    let verdicts = &opening[opening.find("<ul class=\"answer\">").unwrap()..];
    let verdicts = &verdicts[..verdicts.find("</ul>").unwrap()];
    assert_eq!(verdicts.matches("<li>").count(), 2, "{opening}");
    assert!(opening.contains("<nav><b>Contents</b>"), "the contents follow the verdicts: {opening}");
    assert!(opening.contains("the best") && opening.contains("exact McNemar p "), "{opening}");
    assert!(opening.find("comparison.png").is_some(), "{opening}");
    assert_eq!(png_size(&rdir.join("comparison.png")), (1800, 620));
    assert!(std::fs::read_to_string(rdir.join("comparison.svg")).unwrap().contains("<svg"));
    // Then the pass rate against each varied factor, one panel each, three a row.
    assert!(opening.find("pass-rates.png") > opening.find("comparison.png"), "{opening}");
    let factors = std::fs::read_to_string(rdir.join("pass-rates.svg")).unwrap();
    for v in ["wall_stiffness, bins of equal width", "stiffness_noise_std, bins of equal width"] {
        assert!(factors.contains(v), "{v}");
    }
    // Every number in the summary and quantile tables has at most three significant figures.
    let tables = &html[summary..summary + html[summary..].find(">Gain set <code>").unwrap()];
    let mut seen = 0;
    for cell in tables.split("<td>").skip(1) {
        let cell = cell.split("</td>").next().unwrap();
        for tok in cell.split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e')) {
            let tok = tok.trim_matches(|c| c == '-' || c == 'e');
            if tok.chars().any(|c| c.is_ascii_digit()) {
                seen += 1;
                assert!(significant(tok) <= 3, "{tok} in {cell}");
            }
        }
    }
    assert!(seen > 100, "{seen} numbers checked");
}

#[test]
fn where_it_breaks_names_the_region_and_the_figures_follow_the_ranking() {
    // A link shorter than the model's never reaches the wall: the failures
    // lie where a3 is small, and the page must say so and plot over a3.
    let dir = tempfile::tempdir().unwrap();
    let text = small_study("brk", 400, "lhs")
        .replace("[vary.wall_stiffness]", "[vary.a3]\nuniform = [0.995, 1.0]\n[vary.wall_stiffness]")
        .replace("[scenario]", "[scenario]\nmodel_a3 = 1.0");
    let study = study_file(dir.path(), "brk.toml", &text);
    let rdir = dir.path().join("brk-report");
    let opts = RunOptions {
        folder: FolderOptions {
            out: Some(dir.path().join("res")),
            report_dir: Some(rdir.clone()),
            quiet: true,
            ..FolderOptions::default()
        },
        ..RunOptions::default()
    };
    run(&study, &opts).unwrap();
    let html = std::fs::read_to_string(rdir.join("index.html")).unwrap();
    let md = std::fs::read_to_string(rdir.join("report.md")).unwrap();
    let at = html.find(">Where it breaks and why</h2>").expect("the section");
    assert!(at < html.find(">Summary</h2>").unwrap(), "where it breaks comes before the tables");
    assert!(html.contains("<a href=\"#where-it-breaks-and-why\">"), "the contents link it");
    let section = &html[at..html.find(">Summary</h2>").unwrap()];
    assert!(section.contains("a3 ≤ 0.99"), "the box on a3 is named: {section}");
    // And the first screen says it: the verdict line names where it fails.
    let answer = &html[html.find("<ul class=\"answer\">").unwrap()..];
    let answer = &answer[..answer.find("</ul>").unwrap()];
    assert!(answer.contains("; where a3 ≤ 0.99") && answer.contains(" % of its failures, "), "{answer}");
    // The heat map is over the factors the analyses rank highest, a3 first.
    assert!(html.contains("<h3>Over a3 × "), "no heat map over a3");
    assert!(md.contains("## Where it breaks and why") && md.contains("### Over a3 × "));
    // Why runs fail, in the summary table too.
    assert!(html.contains("never touched"), "the summary says which runs never touched the wall");
}

/// The bundled studies that `run` writes a study report for.
const BUNDLED_RUNS: [&str; 8] =
    ["ci", "seed", "robustness", "uncertainty", "designs", "requirements", "rare", "sensitivity"];

#[test]
fn every_bundled_study_s_page_fits_ten_screens_and_opens_with_its_answer() {
    // Each bundled study with 64 points instead of thousands: the page's
    // length comes from its structure (gain sets, factors, requirements,
    // groups), which the points do not change.
    let dir = tempfile::tempdir().unwrap();
    for name in BUNDLED_RUNS {
        let original = std::fs::read_to_string(root().join("studies").join(format!("{name}.toml"))).unwrap();
        let small: String = original
            .lines()
            .map(|l| if l.trim_start().starts_with("runs =") { "runs = 64".to_string() } else { l.to_string() })
            .collect::<Vec<_>>()
            .join("\n");
        let study = study_file(dir.path(), &format!("{name}.toml"), &small);
        let rdir = dir.path().join(format!("{name}-report"));
        let opts = RunOptions {
            folder: FolderOptions {
                out: Some(dir.path().join(format!("{name}-res"))),
                report_dir: Some(rdir.clone()),
                quiet: true,
                ..FolderOptions::default()
            },
            ..RunOptions::default()
        };
        run(&study, &opts).unwrap();
        let page: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(rdir.join("page.json")).unwrap()).unwrap();
        let screens = page["screens"].as_f64().unwrap();
        assert!(screens > 1.0 && screens <= 10.0, "{name}: {screens} screens");
        let html = std::fs::read_to_string(rdir.join("index.html")).unwrap();
        // The answer opens the page: one verdict line per gain set before
        // the contents and every figure.
        let verdicts = html.find("<ul class=\"answer\">").unwrap_or_else(|| panic!("{name}: no verdicts"));
        let first_figure = html.find("<figure>").unwrap_or(html.len());
        assert!(verdicts < html.find("<nav>").unwrap_or(html.len()) && verdicts < first_figure, "{name}");
        let gains = small.matches("[[gains]]").count();
        let lines = &html[verdicts..verdicts + html[verdicts..].find("</ul>").unwrap()];
        assert_eq!(lines.matches("<li><b>").count(), gains, "{name}: {lines}");
        assert_eq!(page["lines"].as_array().unwrap().len(), gains, "{name}: page.json");
        // Detail is folded, not dropped: each gain set's traces are on the page.
        for g in small.lines().filter_map(|l| l.trim().strip_prefix("name = \"")).skip(1) {
            let g = g.trim_end_matches('"');
            let slug: String = g.chars().map(|c| if c.is_alphanumeric() || c == '-' { c } else { '_' }).collect();
            let traces = format!("{slug}-traces.png");
            if rdir.join(&traces).is_file() {
                let at = html.find(&traces).unwrap_or_else(|| panic!("{name}: {traces} not linked"));
                assert!(html[..at].rfind("<details>") > html[..at].rfind("</details>"), "{name}: {traces} not folded");
            }
        }
        // Tables are never clipped: a cell of prose is one that wraps.
        for cell in html.split("<td>").skip(1) {
            let cell = &cell[..cell.find("</td>").unwrap()];
            assert!(
                cell.chars().count() <= 40 || cell.contains("<code>"),
                "{name}: a long cell keeps to one line: {cell}"
            );
        }
    }
}

#[test]
fn the_default_report_folder_gets_an_index_of_every_report_in_it() {
    let dir = tempfile::tempdir().unwrap();
    study_file(dir.path(), "a.toml", &small_study("alpha", 8, "lhs"));
    study_file(dir.path(), "b.toml", &small_study("beta", 8, "lhs"));
    for s in ["a.toml", "b.toml"] {
        let o = run_in(dir.path(), &["run", s, "--quiet"]);
        assert!(o.status.success(), "{}", text(&o));
    }
    let index = dir.path().join("report").join("index.html");
    let html = std::fs::read_to_string(&index).unwrap();
    assert!(html.contains("<p>2 reports in this folder"), "{html}");
    for (study, folder) in [("alpha", "alpha"), ("beta", "beta")] {
        let link = format!("<h2><a href=\"{folder}/index.html\">Study <code>{study}</code></a></h2>");
        let at = html.find(&link).unwrap_or_else(|| panic!("{link} not in {html}"));
        // Its verdict lines follow, as its own page gives them.
        let own = std::fs::read_to_string(dir.path().join("report").join(folder).join("index.html")).unwrap();
        let own_lines = &own[own.find("<ul class=\"answer\">").unwrap()..];
        let own_lines = &own_lines[..own_lines.find("</ul>").unwrap()];
        assert!(html[at..].starts_with(&format!("{link}\n{own_lines}")), "{html}");
    }
    // A report written elsewhere leaves its folder without an index.
    let o = run_in(dir.path(), &["run", "a.toml", "--quiet", "--force", "--report-dir", "elsewhere/a"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(dir.path().join("elsewhere/a/index.html").is_file() && !dir.path().join("elsewhere/index.html").exists());
    // An index.html in report/ that this tool did not write is never replaced.
    std::fs::write(&index, "my own page").unwrap();
    let o = run_in(dir.path(), &["run", "b.toml", "--quiet", "--force"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&index).unwrap(), "my own page");
}
