//! The report of a finished study, drawn from its tables alone:
//! `report/<study>/index.html` and `report.md` with PNG and SVG figures.
//!
//! Per gain set: histograms of the response metrics with the tolerance drawn
//! in, scatter plots against wall stiffness coloured by noise level with
//! failing runs marked, heat maps of pass rate and median steady-state error
//! over (stiffness × noise) bins, and the force and joint-error traces of
//! the best, median and worst run, re-simulated from their run index and
//! checked bit for bit against their rows. Text is drawn with the bundled
//! DejaVu Sans, so no system fonts are needed.

mod comparison;
mod figures;
mod model;

pub(crate) use model::{Model, Runs};

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use polars::prelude::{DataFrame, DataType, PolarsError};

use crate::analysis::GainSetVerdict;
use crate::metrics::Metric;
use crate::output::columns;
use crate::output::results::{self, ResultsError};
use crate::requirement::RequirementSet;
use crate::sim::TraceRow;
use crate::study::{Study, StudyError};

/// Why a report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The results folder is incomplete or changed, or `out` may not be replaced.
    #[error(transparent)]
    Results(#[from] ResultsError),
    /// The result folder's study file is unusable.
    #[error(transparent)]
    Study(#[from] StudyError),
    /// A table could not be read, or lacks a column.
    #[error("{path}: {source}")]
    Table {
        /// The table.
        path: PathBuf,
        /// What polars said.
        source: PolarsError,
    },
    /// A summary column is missing or mistyped.
    #[error("summary.parquet: {0}")]
    Summary(#[from] PolarsError),
    /// Writing the report's files failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// Drawing a figure failed.
    #[error("drawing {}: {source}", path.display())]
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// What the plotting backend said.
        source: figures::DrawError,
    },
    /// A JSON file the report reads does not parse.
    #[error("{}: {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        source: serde_json::Error,
    },
    /// A gain set the folder's files name is not in its study.
    #[error("{}: no gain set `{name}`", path.display())]
    NoGainSet {
        /// The study file.
        path: PathBuf,
        /// The gain set.
        name: String,
    },
    /// A re-simulated run does not reproduce its row.
    #[error(
        "re-simulated run {run} gives {metric} = {got:?}, its row says {row:?}: the tables do not come from this study"
    )]
    Mismatch {
        /// Run index.
        run: u64,
        /// The first metric that differs.
        metric: &'static str,
        /// Re-simulated value.
        got: Option<f64>,
        /// Value in the table.
        row: Option<f64>,
    },
}

type Result<T> = std::result::Result<T, ReportError>;

impl ReportError {
    /// The mismatch of re-simulated run `run` (see
    /// [`crate::sim::RunOutcome::rerun_matches`]).
    fn mismatch(run: u64, d: crate::sim::Difference) -> ReportError {
        ReportError::Mismatch { run, metric: d.metric.map_or("diverged", Metric::name), got: d.got, row: d.stored }
    }
}

/// Column `name` of `df` as floats (nulls kept).
fn floats(df: &DataFrame, name: &str) -> std::result::Result<Vec<Option<f64>>, PolarsError> {
    Ok(df.column(name)?.cast(&DataType::Float64)?.f64()?.iter().collect())
}

fn io_at(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |error| ReportError::Io { path: path.to_path_buf(), error }
}

/// Metrics drawn as histograms and scatter plots: (column, axis label).
pub const PLOTTED: [(Metric, &str); 5] = [
    (Metric::RiseTime, "rise time (s)"),
    (Metric::OvershootPct, "overshoot (%)"),
    (Metric::SettlingTime, "settling time (s)"),
    (Metric::SsErrorMaxAbs, "steady-state |error| max (N)"),
    (Metric::SsErrorRms, "steady-state error RMS (N)"),
];

/// A re-simulated run shown in the report.
pub(crate) struct Shown {
    pub label: String,
    /// What identifies it in its caption (`run 12`).
    pub tag: String,
    pub value: f64,
    pub trace: Vec<TraceRow>,
    /// The requirements marked on its force panel (see [`marks`]).
    pub marks: Vec<Mark>,
}

/// A requirement's deciding sample marked on a trace: the time of the
/// sample that decides its robustness and the window it was taken from.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Mark {
    /// The requirement's name.
    pub name: String,
    /// Its robustness, in its units.
    pub rho: f64,
    /// Its unit.
    pub unit: &'static str,
    /// The deciding sample's time (s).
    pub at: f64,
    /// The outermost operator's window holding it (s); `None`: decided at 0.
    pub window: Option<(f64, f64)>,
}

/// What a shown run's trace marks: the requirements it breaks, most broken
/// first (by `ρ / scale`), or, when it meets them all, its closest call; at
/// most two. `robust` is the run's robustness (empty when it did not
/// complete: nothing is marked), `t_end` its duration.
pub(crate) fn marks(reqs: &RequirementSet, robust: &[crate::requirement::Robustness], t_end: f64) -> Vec<Mark> {
    let mut order: Vec<(f64, usize)> =
        reqs.list().iter().zip(robust).enumerate().map(|(k, (q, r))| (r.rho / q.scale, k)).collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let broken = order.iter().take_while(|(n, _)| *n < 0.0).count();
    order.truncate(broken.clamp(1, 2).min(order.len()));
    order
        .into_iter()
        .map(|(_, k)| {
            let (q, r) = (&reqs.list()[k], &robust[k]);
            Mark {
                name: q.name.clone(),
                rho: r.rho,
                unit: q.unit(),
                at: r.at,
                window: q.formula.deciding_window(r.at, t_end),
            }
        })
        .collect()
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The bundled font parses; failure here would be a packaging bug.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
    });
}

/// Draws a figure as `<stem>.png` and `<stem>.svg` in `dir`.
macro_rules! both {
    ($dir:expr, $stem:expr, $size:expr, $draw:path, $($arg:expr),*) => {{
        let png = $dir.join(format!("{}.png", $stem));
        {
            let (w, h): (u32, u32) = $size;
            let mut pixels = vec![0u8; w as usize * h as usize * 3];
            {
                let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
                $draw(&root, $($arg),*).map_err(|source| $crate::report::ReportError::Draw { path: png.clone(), source })?;
                root.present().map_err(|x| $crate::report::ReportError::Draw { path: png.clone(), source: $crate::report::figures::e(x) })?;
            }
            $crate::report::figures::write_png(&png, (w, h), &pixels).map_err($crate::report::io_at(&png))?;
        }
        let svg = $dir.join(format!("{}.svg", $stem));
        {
            let root = SVGBackend::new(&svg, $size).into_drawing_area();
            $draw(&root, $($arg),*).map_err(|source| $crate::report::ReportError::Draw { path: svg.clone(), source })?;
            root.present().map_err(|x| $crate::report::ReportError::Draw { path: svg.clone(), source: $crate::report::figures::e(x) })?;
        }
        // A figure of many thousand points is a PNG only (the page then
        // links no SVG): its SVG would weigh megabytes.
        if std::fs::metadata(&svg).is_ok_and(|m| m.len() > $crate::report::MAX_SVG_BYTES) {
            std::fs::remove_file(&svg).map_err($crate::report::io_at(&svg))?;
        }
        format!("{}.png", $stem)
    }};
}

/// The largest SVG a report keeps beside its PNG (bytes).
pub(crate) const MAX_SVG_BYTES: u64 = 400_000;

mod analyses;
mod check;
mod doc;
mod estimate;
mod index;
mod search;
mod tune;

pub use doc::{Block, Doc};
pub use index::REPORT_ROOT;

pub use check::{CheckPage, CheckRun, Closest, write_check_report};
pub use estimate::write_estimate_report;
pub use search::write_search_report;
pub use tune::write_tune_report;

use crate::study::config::file_stem as slug;

/// Value `x` of the varied parameter `p` of `study` with the digits that
/// tell it from its neighbours (a thousandth of its varied range).
pub(crate) fn value_text(study: &Study, p: &str, x: f64) -> String {
    analyses::bound(study, p, x)
}

/// ` <unit>` after a number, nothing for a dimensionless one (`""`, `"1"`,
/// `"count"`).
pub(crate) fn unit_suffix(unit: &str) -> String {
    match unit {
        "" | "1" | "count" => String::new(),
        u => format!(" {u}"),
    }
}

/// A header or axis label: `name (unit)`, or `name` for a dimensionless one.
pub(crate) fn with_unit(name: &str, unit: &str) -> String {
    match unit {
        "" | "1" | "count" => name.to_string(),
        u => format!("{name} ({u})"),
    }
}

/// A table number at three significant figures; "–" when absent.
fn fmt_opt(v: Option<f64>) -> String {
    crate::analysis::sig3_opt(v)
}

/// A count (whole number), as is.
fn fmt_count(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |x| format!("{}", x as u64))
}

/// Ends `doc` with the study's resolved parameters (`study.toml` of
/// `results_dir`) and writes its HTML and Markdown into the report folder
/// `tmp`.
fn finish_pages(results_dir: &Path, tmp: &Path, mut doc: Doc) -> Result<()> {
    let study_path = results_dir.join(results::STUDY_FILE);
    let resolved = std::fs::read_to_string(&study_path).map_err(io_at(&study_path))?;
    doc.heading(2, "Study parameters");
    let mut file = Doc::default();
    file.pre(resolved, "toml");
    doc.details(format!("`{}` as resolved (every default written out)", results::STUDY_FILE), file);
    doc.unlink_missing_vectors(tmp);
    // What the index over the reports says of this one.
    let summary = index::PageSummary::of(&doc, tmp);
    let path = tmp.join(index::PAGE_JSON);
    let json =
        serde_json::to_string_pretty(&summary).map_err(|source| ReportError::Json { path: path.clone(), source })?;
    std::fs::write(&path, json).map_err(io_at(&path))?;
    for (file, text) in [("index.html", doc.html()), ("report.md", doc.markdown())] {
        let path = tmp.join(file);
        std::fs::write(&path, text).map_err(io_at(&path))?;
    }
    Ok(())
}

/// A new, empty report folder beside `out` under a unique temporary name,
/// carrying the report marker; [`results::replace_report_dir`] later swaps
/// it into place.
fn new_report_dir(out: &Path) -> Result<PathBuf> {
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io_at(parent))?;
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "report".into());
    let tmp = results::temp_path(&parent.join(&name));
    std::fs::create_dir_all(&tmp).map_err(io_at(&tmp))?;
    let marker = tmp.join(results::REPORT_MARKER);
    std::fs::write(&marker, "This folder is a forcesweep report; forcesweep replaces it whole.\n")
        .map_err(io_at(&marker))?;
    Ok(tmp)
}

/// Writes the report of the complete result folder `results_dir` into `out` (replacing
/// it whole: the new report is built beside it and renamed into place).
pub fn write_report(results_dir: &Path, out: &Path) -> Result<PathBuf> {
    write_report_with(results_dir, out, |_, _| Ok(()))
}

/// [`write_report`], with `front` adding its own section (and figures, in
/// the report folder it is handed) before the first section of the page.
pub(crate) fn write_report_with(
    results_dir: &Path,
    out: &Path,
    front: impl FnOnce(&Path, &mut Doc) -> Result<()>,
) -> Result<PathBuf> {
    results::check_report_target(out)?;
    results::remove_stale_report_temps(out);
    // Verified, and its study.toml the study the manifest records.
    let model = Model::load(results_dir)?;
    register_font();
    build_pages(results_dir, out, |tmp| {
        let mut doc = study_page(&model, tmp)?;
        let mut lead = Doc::default();
        front(tmp, &mut lead)?;
        doc.insert_front(lead);
        Ok(doc)
    })
}

/// Builds a report into a new folder beside `out` (`page` draws its figures
/// there and returns the page), ends the page with the study parameters of
/// `results_dir`, and swaps the folder into place; on any error the new
/// folder is removed and `out` is left as it was.
fn build_pages(results_dir: &Path, out: &Path, page: impl FnOnce(&Path) -> Result<Doc>) -> Result<PathBuf> {
    let tmp = new_report_dir(out)?;
    let built = (|| {
        let doc = page(&tmp)?;
        finish_pages(results_dir, &tmp, doc)?;
        results::replace_report_dir(&tmp, out).map_err(ReportError::from)
    })();
    if let Err(e) = built {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    index::update(out)?;
    Ok(out.join("index.html"))
}

/// The page of a complete results folder, drawn from its model, its
/// figures drawn into `tmp`.
fn study_page(m: &Model, tmp: &Path) -> Result<Doc> {
    let (study, runs, summary) = (&m.study, &m.runs, &m.summary);

    let mut doc = Doc::new(format!("forcesweep: {}", study.name), format!("Study `{}`", study.name));
    doc.paragraph(study.description.clone());

    // What passing means.
    let total = runs.run.len();
    let tol = study.tolerance.describe("≤", ", ");
    let gate = if tol.is_empty() { "not diverged".to_string() } else { format!("not diverged, {tol}") };
    doc.paragraph(format!("{total} runs. A run passes when: {gate}."));

    // The answer first: one line per gain set, best first, and the comparison figure.
    let mut verdicts = None;
    if let Some(o) = comparison::overview(study, runs) {
        let best = o.lines[0].name.clone();
        let mut items = Vec::new();
        for l in &o.lines {
            let tail = comparison::line_text(l, &best, o.lines.len() == 1);
            let v = GainSetVerdict::new(&l.name, runs.failures(study, &l.name), &study.tolerance);
            let place = analyses::where_line(m, &l.name)?.map_or(String::new(), |w| format!("; {w}"));
            items.push(format!("**{}**: {}{place}; {tail}", l.name, v.text()));
            if let Some(w) = v.counts.warning() {
                items.push(format!("⚠ `{}`: {w}", l.name));
            }
        }
        let figure =
            if o.lines.len() > 1 { Some(both!(tmp, "comparison", (1800, 620), comparison::figure, &o)) } else { None };
        verdicts = Some((items, figure));
    }
    if let Some((items, _)) = &verdicts {
        doc.heading(2, "Gain sets");
        doc.list(items.clone(), true);
    }
    doc.contents();
    if let Some((_, Some(file))) = verdicts {
        doc.figure(file, "gain sets compared");
    }
    // Where each gain set passes: its pass rate against every varied factor.
    let factors = comparison::factor_rates(study, runs);
    if !factors.is_empty() && !runs.run.is_empty() {
        let rows = factors.len().div_ceil(3) as u32;
        let size = (1800, 100 + 400 * rows);
        let conf = study.tolerance.confidence;
        let file = both!(tmp, "pass-rates", size, comparison::factors_figure, &factors, conf);
        doc.figure(file, "pass rate against each varied factor");
    }
    // Whether the runs were enough: each pass rate as the runs accumulate.
    if runs.run.len() >= 2 * study.gains.len() {
        let c = comparison::convergence(study, runs);
        let file = both!(tmp, "convergence", (1400, 500), comparison::convergence_figure, &c);
        doc.figure(file, "pass rate as the runs accumulate");
    }

    // Where it breaks and why, right after the verdicts.
    analyses::section(m, tmp, &mut doc)?;

    let gain_names = summary_section(&mut doc, study, summary)?;
    requirements_section(&mut doc, study, runs, summary, &gain_names)?;
    let mut quantiles = Doc::default();
    quantile_tables(&mut quantiles, study, summary, &gain_names)?;
    doc.details("Every metric's mean and quantiles, per gain set", quantiles);
    gain_set_sections(&mut doc, m, tmp)?;
    Ok(doc)
}

/// The summary table: per summary row its gain set, group cells, runs,
/// diverged, pass rate with its interval, the plotted metrics' p50 / p95
/// and why its failing runs fail; returns the rows' gain-set names.
fn summary_section(doc: &mut Doc, study: &Study, summary: &DataFrame) -> Result<Vec<String>> {
    // Summary table.
    let sum_cols = |name: &str| -> Result<Vec<Option<f64>>> { Ok(floats(summary, name)?) };
    let gain_names: Vec<String> =
        summary.column(columns::GAIN_SET)?.str()?.iter().map(|s| s.unwrap_or("").to_string()).collect();
    // One column per group_by parameter: its value, or its bin as "lo–hi"; "all" on the overall rows.
    let mut groups: Vec<(String, Vec<String>)> = Vec::new();
    for name in &study.group_by {
        let cells = match (sum_cols(&format!("{name}_bin_lo")), sum_cols(&format!("{name}_bin_hi"))) {
            (Ok(l), Ok(h)) => l
                .iter()
                .zip(&h)
                .map(|(l, h)| match (l, h) {
                    (Some(l), Some(h)) => format!("{}–{}", fmt_opt(Some(*l)), fmt_opt(Some(*h))),
                    _ => "all".into(),
                })
                .collect(),
            // A whole number (a delay in samples, a count) prints as one.
            _ => sum_cols(name)?
                .iter()
                .map(|v| {
                    v.map_or_else(
                        || "all".to_string(),
                        |x| if x.fract() == 0.0 && x.abs() < 1e15 { format!("{}", x as i64) } else { fmt_opt(Some(x)) },
                    )
                })
                .collect(),
        };
        groups.push((name.clone(), cells));
    }
    let (n_runs, n_div, rate, lo, hi) = (
        sum_cols(columns::RUNS)?,
        sum_cols(columns::DIVERGED)?,
        sum_cols(columns::PASS_RATE)?,
        sum_cols(columns::PASS_RATE_LO)?,
        sum_cols(columns::PASS_RATE_HI)?,
    );
    let conf = study.tolerance.confidence * 100.0;
    let mut head = vec!["gain set".to_string()];
    head.extend(groups.iter().map(|(n, _)| n.clone()));
    head.extend(["runs".into(), "diverged".into(), format!("pass rate [{conf:.0} % CI]")]);
    for (m, _) in PLOTTED {
        head.push(format!("{m} p50 / p95 ({})", m.unit()));
    }
    // A summary written before it counted why runs fail has no such column.
    let why = why_columns(summary, study).ok();
    if why.is_some() {
        head.push("why failing runs fail".into());
    }
    let p50: Vec<Vec<Option<f64>>> =
        PLOTTED.iter().map(|(m, _)| sum_cols(&format!("{m}_p50"))).collect::<Result<_>>()?;
    let p95: Vec<Vec<Option<f64>>> =
        PLOTTED.iter().map(|(m, _)| sum_cols(&format!("{m}_p95"))).collect::<Result<_>>()?;
    let mut rows = Vec::new();
    for i in 0..summary.height() {
        let mut cells = vec![gain_names[i].clone()];
        cells.extend(groups.iter().map(|(_, c)| c[i].clone()));
        cells.push(fmt_count(n_runs[i]));
        cells.push(fmt_count(n_div[i]));
        cells.push(format!("{} [{}, {}]", fmt_opt(rate[i]), fmt_opt(lo[i]), fmt_opt(hi[i])));
        for j in 0..PLOTTED.len() {
            cells.push(format!("{} / {}", fmt_opt(p50[j][i]), fmt_opt(p95[j][i])));
        }
        if let Some(why) = &why {
            cells.push(why[i].clone());
        }
        rows.push(cells);
    }
    doc.heading(2, "Summary");
    // Each gain set's overall row in view (without the group columns, all
    // "all" there); the rows per group folded beneath.
    let overall = |cells: &[String]| groups.is_empty() || cells[1..=groups.len()].iter().all(|c| c == "all");
    let (whole, grouped): (Vec<Vec<String>>, Vec<Vec<String>>) = rows.into_iter().partition(|r| overall(r));
    let drop_groups = |r: &[String]| -> Vec<String> {
        r.iter().enumerate().filter(|(k, _)| *k == 0 || *k > groups.len()).map(|(_, c)| c.clone()).collect()
    };
    doc.table(drop_groups(&head), whole.iter().map(|r| drop_groups(r)).collect());
    if !grouped.is_empty() {
        let mut per_group = Doc::default();
        per_group.table(head, grouped);
        let by = study.group_by.join(", ");
        doc.details(format!("The same per group of {by}"), per_group);
    }
    Ok(gain_names)
}

/// Every metric's mean and quantiles per gain set (its ungrouped row).
fn quantile_tables(doc: &mut Doc, study: &Study, summary: &DataFrame, gain_names: &[String]) -> Result<()> {
    let sum_cols = |name: &str| -> Result<Vec<Option<f64>>> { Ok(floats(summary, name)?) };
    // Full quantiles per gain set (first summary row of each gain set when grouped).
    doc.heading(2, "Metric quantiles");
    for g in &study.gains {
        // The first row of a gain set is its ungrouped one.
        let Some(i) = gain_names.iter().position(|n| *n == g.name) else {
            continue;
        };
        doc.heading(3, format!("`{}`", g.name));
        let mut rows = Vec::new();
        for m in Metric::ALL {
            let mut cells = vec![format!("{m} ({})", m.unit())];
            for q in ["mean", "p5", "p50", "p95", "max"] {
                cells.push(fmt_opt(sum_cols(&format!("{m}_{q}"))?[i]));
            }
            rows.push(cells);
        }
        doc.table(["metric", "mean", "p5", "p50", "p95", "max"].map(String::from).to_vec(), rows);
    }

    Ok(())
}

/// Per gain set: its design, distributions, requirements, metrics against
/// the wall, the heat map over the factors ranked highest and the traces of
/// the runs by how they end.
fn gain_set_sections(doc: &mut Doc, m: &Model, tmp: &Path) -> Result<()> {
    let (study, runs, plan) = (&m.study, &m.runs, &m.plan);
    // Figures per gain set.
    let k_varies = runs.stiffness.iter().any(|k| k.to_bits() != runs.stiffness[0].to_bits());
    let ranked = analyses::ranked_factors(m)?;
    let bounds = &study.tolerance.bounds;
    for g in &study.gains {
        let idx = runs.of(&g.name);
        if idx.is_empty() {
            continue;
        }
        let s = slug(&g.name);
        doc.heading(2, format!("Gain set `{}`", g.name));
        doc.paragraph(format!("Design {}", g.describe()));
        let mut figs = Vec::new();
        figs.push((
            "Distributions".to_string(),
            both!(tmp, format!("{s}-histograms"), (1500, 900), figures::histograms, &runs, &idx, bounds, &g.name),
        ));
        let reqs = study.tolerance.requirements.list();
        if !reqs.is_empty() {
            let rows = reqs.len().min(6).div_ceil(3) as u32;
            figs.push((
                "Requirements".to_string(),
                both!(
                    tmp,
                    format!("{s}-requirements"),
                    (1500, 80 + 420 * rows),
                    figures::requirement_histograms,
                    &runs,
                    &idx,
                    reqs,
                    &g.name
                ),
            ));
        }
        // A study that fixes the wall has no stiffness axis to plot against.
        if k_varies {
            figs.push((
                "Against wall stiffness".into(),
                both!(tmp, format!("{s}-scatter"), (1500, 900), figures::scatter, &runs, &idx, bounds, &g.name),
            ));
        }
        // The pass rate over the two factors the analyses rank highest for
        // this gain set; without a ranking, over stiffness × noise.
        let top = ranked.iter().find(|(n, _)| *n == g.name).map(|(_, r)| r.as_slice()).unwrap_or(&[]);
        let heat = if top.len() >= 2 {
            let label = |p: &str| with_unit(p, crate::model::param_unit(p));
            let (xv, yv) = (runs.values(study, &top[0]).to_vec(), runs.values(study, &top[1]).to_vec());
            Some((
                format!("Over {} × {}, ranked highest by the analyses", top[0], top[1]),
                label(&top[0]),
                label(&top[1]),
                xv,
                yv,
            ))
        } else {
            None
        };
        let axes = match &heat {
            Some((_, lx, ly, xv, yv)) => Some(figures::HeatAxes {
                x: (lx.clone(), xv),
                y: (ly.clone(), yv),
                what: format!("{} × {} (ranked highest)", top[0], top[1]),
            }),
            None => k_varies.then(|| figures::HeatAxes::stiffness_noise(runs)),
        };
        if let Some(axes) = axes {
            let title = heat.as_ref().map_or_else(|| "Over stiffness × noise".to_string(), |h| h.0.clone());
            figs.push((
                title,
                both!(
                    tmp,
                    format!("{s}-heatmap"),
                    (1500, 650),
                    figures::heatmap,
                    &runs,
                    &idx,
                    bounds.get(&Metric::SsErrorMaxAbs).copied(),
                    &g.name,
                    &axes
                ),
            ));
        }

        // Traces by how runs end: the best and median passing run by
        // steady-state error, then the worst run of each failure category
        // the gain set has (a run that never touched is a flat line: the
        // verdicts count those), re-simulated and checked against its row.
        let picks = trace_picks(study, runs, &idx);
        if !picks.is_empty() {
            let (mut shown, mut scen) = (Vec::new(), Vec::new());
            for (label, i) in picks {
                let run = runs.run[i];
                let (trace, robust) = m.resimulate(i)?;
                let value = runs.metric(Metric::SsErrorMaxAbs)[i].unwrap_or(f64::NAN);
                let s = plan.scenario(run / study.gains.len() as u64);
                let marks = marks(&study.tolerance.requirements, &robust, s.duration);
                shown.push(Shown { label, tag: format!("run {run}"), value, trace, marks });
                scen.push(s);
            }
            let height = 130 + 340 * shown.len() as u32;
            figs.push((
                "Runs by how they end".to_string(),
                both!(
                    tmp,
                    format!("{s}-traces"),
                    (1500, height),
                    figures::traces,
                    &shown,
                    &scen,
                    &format!(
                        "gain set {}: best and median passing run, and the worst run of each way it fails",
                        g.name
                    ),
                    &figures::TraceContext::of(study)
                ),
            ));
        }
        // Folded: the page stays short enough to read, a click opens them.
        let what: Vec<String> = figs.iter().map(|(t, _)| t.to_lowercase()).collect();
        let mut inner = Doc::default();
        for (title, file) in figs {
            inner.heading(3, title.clone());
            inner.figure(file, title);
        }
        doc.details(format!("Its figures: {}", what.join("; ")), inner);
    }
    Ok(())
}

/// The runs a gain set's trace figure shows, of its runs `idx`: the best
/// and median passing run by steady-state |error| max, then, in the order
/// of [`crate::study::tolerance::Failure`], the worst run of each failure
/// category it has: the first that diverged, the graze that pressed
/// hardest, the run that lost contact most often, the run furthest past
/// each bound (by |value| / bound), the run furthest below each
/// requirement. A run that never touched the wall is not drawn (a flat
/// line); the verdicts count them.
fn trace_picks(study: &Study, runs: &Runs, idx: &[usize]) -> Vec<(String, usize)> {
    use crate::study::tolerance::{Failure, RunFacts};
    let tol = &study.tolerance;
    let ss = runs.metric(Metric::SsErrorMaxAbs);
    let mut passing: Vec<(f64, usize)> =
        idx.iter().filter(|&&i| runs.pass[i]).filter_map(|&i| ss[i].map(|v| (v, i))).collect();
    passing.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut picks = Vec::new();
    if let Some(&(_, best)) = passing.first() {
        picks.push(("best passing".to_string(), best));
    }
    if passing.len() > 2 {
        picks.push(("median passing".to_string(), passing[passing.len() / 2].1));
    }
    // Per category: (order, label) → (how bad, run); the first run wins a tie.
    let mut worst: std::collections::BTreeMap<(usize, String), (f64, usize)> = std::collections::BTreeMap::new();
    let peak = runs.metric(Metric::PeakForce);
    let losses = runs.metric(Metric::ContactLosses);
    for &i in idx.iter().filter(|&&i| !runs.pass[i]) {
        let outcome = runs.outcome(i);
        let facts = RunFacts::of(tol, &outcome);
        let (key, bad) = match facts.failure(tol) {
            None | Some(Failure::NeverTouched) => continue,
            Some(Failure::Diverged) => ((0, "diverged".to_string()), 0.0),
            Some(Failure::NeverEngaged) => ((1, "grazed, never engaged".to_string()), peak[i].unwrap_or(0.0)),
            Some(Failure::LostContact) => ((2, "lost contact".to_string()), losses[i].unwrap_or(0.0)),
            Some(Failure::Broke(m)) => {
                let order = 3 + tol.bounds.keys().position(|k| *k == m).unwrap_or(0);
                ((order, format!("worst {m}")), facts.worst.map_or(0.0, |w| w.0))
            }
            Some(Failure::BrokeRequirement(k)) => {
                let name = &tol.requirements.list()[k].name;
                ((3 + tol.bounds.len() + k, format!("worst {name}")), -outcome.requirements[k])
            }
        };
        let e = worst.entry(key).or_insert((bad, i));
        if bad > e.0 {
            *e = (bad, i);
        }
    }
    picks.extend(worst.into_iter().map(|((_, label), (_, i))| (label, i)));
    picks
}

/// Per summary row, why its failing runs fail (`12 never touched, 3 broke
/// ss_error_max_abs`; `–` when none fail), from the summary's own counts.
/// One table per requirement: its formula, then per gain set how many runs
/// meet it (a verdict line with the Wilson interval), how many fail on it
/// first, and the least, p5 and median robustness in its units.
fn requirements_section(
    doc: &mut Doc,
    study: &Study,
    runs: &Runs,
    summary: &DataFrame,
    gain_names: &[String],
) -> Result<()> {
    let reqs = study.tolerance.requirements.list();
    if reqs.is_empty() {
        return Ok(());
    }
    doc.heading(2, "Requirements");
    doc.paragraph(
        "Each requirement's robustness ρ says by how much a run meets it (ρ ≥ 0) or breaks it, in the units of its \
         formula (docs/requirements.md). \"fails first\" counts the failing runs this requirement explains, each \
         run once: runs that diverged, never touched the wall or broke a bound are counted there."
            .to_string(),
    );
    let conf = study.tolerance.confidence;
    for (k, r) in reqs.iter().enumerate() {
        doc.heading(3, format!("`{}`", r.name));
        doc.paragraph(format!("`{}` (ρ in {}, margin ρ / {})", r.text, r.unit(), crate::model::short(r.scale)));
        let col = r.column();
        let stat = |q: &str| -> Result<Vec<Option<f64>>> { Ok(floats(summary, &format!("{col}_{q}"))?) };
        let (min, p5, p50) = (stat("min")?, stat("p5")?, stat("p50")?);
        let first = floats(summary, &format!("broke_{col}"))?;
        let mut rows = Vec::new();
        for g in &study.gains {
            let Some(i) = gain_names.iter().position(|n| *n == g.name) else { continue };
            let idx = runs.of(&g.name);
            let held = idx.iter().filter(|&&j| runs.requirements[k][j].is_some_and(|x| x >= 0.0)).count() as u64;
            let n = idx.len() as u64;
            let (lo, hi) = crate::analysis::wilson(held, n, conf);
            rows.push(vec![
                format!("`{}`", g.name),
                format!("{held} of {n} [{}, {}]", fmt_opt(Some(lo)), fmt_opt(Some(hi))),
                fmt_count(first[i]),
                fmt_opt(min[i]),
                fmt_opt(p5[i]),
                fmt_opt(p50[i]),
            ]);
        }
        let u = r.unit();
        doc.table(
            vec![
                "gain set".into(),
                format!("meet it [{:.0} % CI]", conf * 100.0),
                "fails first".into(),
                format!("ρ min ({u})"),
                format!("ρ p5 ({u})"),
                format!("ρ p50 ({u})"),
            ],
            rows,
        );
    }
    Ok(())
}

/// Why each summary row's failing runs fail ([`FailureCounts::describe`]
/// of the counts the summary keeps), `–` when none fail.
///
/// [`FailureCounts::describe`]: crate::study::tolerance::FailureCounts::describe
fn why_columns(summary: &DataFrame, study: &Study) -> Result<Vec<String>> {
    let counts = crate::output::summary_failure_counts(summary, study)?;
    Ok(counts
        .iter()
        .map(|c| {
            let d = c.describe();
            if d.is_empty() { "–".into() } else { d }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trace_marks_the_broken_requirements_most_broken_first_or_the_closest_call() {
        use crate::requirement::{Requirement, Robustness};
        let reqs = RequirementSet::new(vec![
            Requirement::new("hold", "always[1.5, 2] abs(e) <= 0.5", None).unwrap(),
            Requirement::new("touch", "eventually[0, 1.2] f > 1", Some(1.0)).unwrap(),
            Requirement::new("peak", "always f <= 80", None).unwrap(),
        ]);
        let r = |rho: f64, at: f64| Robustness { rho, at };
        // hold broken by 0.1 / 0.5 = 0.2 of its scale, peak by 8 / 80 = 0.1, touch met.
        let m = marks(&reqs, &[r(-0.1, 1.7), r(3.0, 0.6), r(-8.0, 0.9)], 2.0);
        assert_eq!(m.iter().map(|m| m.name.as_str()).collect::<Vec<_>>(), ["hold", "peak"]);
        assert_eq!((m[0].at, m[0].window, m[0].unit), (1.7, Some((1.5, 2.0)), "N"));
        assert_eq!(m[1].window, Some((0.0, 2.0)));
        // All met: the closest call by ρ / scale (touch 0.5, hold 0.8, peak 0.875).
        let m = marks(&reqs, &[r(0.4, 1.5), r(0.5, 0.6), r(70.0, 0.9)], 2.0);
        assert_eq!(m.iter().map(|m| m.name.as_str()).collect::<Vec<_>>(), ["touch"]);
        assert_eq!(m[0].window, Some((0.0, 1.2)));
        // A run that did not complete has no robustness: nothing is marked.
        assert!(marks(&reqs, &[], 2.0).is_empty());
        assert!(marks(&RequirementSet::default(), &[], 2.0).is_empty());
    }
}
