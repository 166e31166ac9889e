//! The report's "Where it breaks and why" section: Sobol' indices per gain
//! set (a sentence per output and a bar chart) and the failure boxes as
//! sentences for a design note, read from `sensitivity.parquet` and
//! `regions.parquet`.

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;
use polars::prelude::DataFrame;

use super::{ReportError, Result, figures, floats, html_escape, slug};
use crate::output::analyses::{REGIONS_TABLE, SENSITIVITY_TABLE};
use crate::output::read_parquet;
use crate::study::Study;

fn strings(df: &DataFrame, name: &str) -> Result<Vec<String>> {
    Ok(df.column(name)?.str()?.iter().map(|s| s.unwrap_or("").to_string()).collect())
}

fn ints(df: &DataFrame, name: &str) -> Result<Vec<u64>> {
    Ok(floats(df, name)?.into_iter().map(|v| v.unwrap_or(0.0) as u64).collect())
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |x| format!("{:.0}", 100.0 * x))
}

/// A bound for prose: 11,900 rather than 11900.123.
fn num(x: f64) -> String {
    let a = x.abs();
    if a >= 1000.0 {
        let r = x.round() as i64;
        let digits = r.unsigned_abs().to_string();
        let mut out = String::new();
        for (i, ch) in digits.chars().enumerate() {
            if i > 0 && (digits.len() - i).is_multiple_of(3) {
                out.push(',');
            }
            out.push(ch);
        }
        if r < 0 { format!("-{out}") } else { out }
    } else if a >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.3}")
    }
}

/// Writes the section into `html` and `md`, its figures into `tmp`.
pub(super) fn section(results: &Path, study: &Study, tmp: &Path, html: &mut String, md: &mut String) -> Result<()> {
    let sens = results.join(SENSITIVITY_TABLE);
    let regions = results.join(REGIONS_TABLE);
    if !sens.exists() && !regions.exists() {
        return Ok(());
    }
    let _ = writeln!(html, "<h2>Where it breaks and why</h2>");
    let _ = writeln!(md, "## Where it breaks and why\n");
    if sens.exists() {
        let df = read_parquet(&sens).map_err(|source| ReportError::Table { path: sens.clone(), source })?;
        sensitivity(&df, study, tmp, html, md)?;
    }
    if regions.exists() {
        let df = read_parquet(&regions).map_err(|source| ReportError::Table { path: regions.clone(), source })?;
        boxes(&df, study, html, md)?;
    }
    Ok(())
}

fn sensitivity(df: &DataFrame, study: &Study, tmp: &Path, html: &mut String, md: &mut String) -> Result<()> {
    let (gain, metric, param) = (strings(df, "gain_set")?, strings(df, "metric")?, strings(df, "parameter")?);
    let col = |n: &str| floats(df, n);
    let (s1, s1_lo, s1_hi, st, st_lo, st_hi) =
        (col("s1")?, col("s1_lo")?, col("s1_hi")?, col("st")?, col("st_lo")?, col("st_hi")?);
    let used = ints(df, "base_points_used")?;
    let n = study.base_points().unwrap_or(0);
    let conf = 100.0 * study.sensitivity.confidence;
    let _ = writeln!(
        html,
        "<h3>Sensitivity (Sobol' indices)</h3>\n<p>Share of each output's variance that a factor explains alone \
         (S1) and with its interactions (ST), from {n} base points per gain set, {conf:.0} % bootstrap intervals in \
         brackets. <code>noise</code> is the sensor-noise realization.</p>"
    );
    let _ = writeln!(
        md,
        "### Sensitivity (Sobol' indices)\n\nShare of each output's variance that a factor explains alone (S1) and \
         with its interactions (ST), from {n} base points per gain set, {conf:.0} % bootstrap intervals in brackets. \
         `noise` is the sensor-noise realization.\n"
    );
    for g in &study.gains {
        let mut panels = Vec::new();
        let mut lines = Vec::new();
        for m in &study.sensitivity.metrics {
            let rows: Vec<usize> = (0..gain.len()).filter(|&i| gain[i] == g.name && metric[i] == *m).collect();
            if rows.is_empty() {
                continue;
            }
            let dropped = n.saturating_sub(used[rows[0]]);
            let warn = if n > 0 && dropped as f64 > 0.05 * n as f64 {
                format!(" ⚠ {dropped} of {n} base points dropped (the output is missing in one of their runs)")
            } else if dropped > 0 {
                format!(" ({dropped} of {n} base points dropped: output missing)")
            } else {
                String::new()
            };
            let best = rows
                .iter()
                .copied()
                .filter(|&i| st[i].is_some())
                .max_by(|&a, &b| st[a].unwrap_or(0.0).total_cmp(&st[b].unwrap_or(0.0)));
            lines.push(match best {
                None => format!("{m}: does not vary for this gain set, so no factor explains anything{warn}."),
                Some(i) => format!(
                    "{m}: {} explains {} % [{}, {}] of the variance alone, {} % [{}, {}] with interactions{warn}.",
                    param[i],
                    pct(s1[i]),
                    pct(s1_lo[i]),
                    pct(s1_hi[i]),
                    pct(st[i]),
                    pct(st_lo[i]),
                    pct(st_hi[i])
                ),
            });
            let bars = rows
                .iter()
                .map(|&i| (param[i].clone(), [s1[i], s1_lo[i], s1_hi[i]], [st[i], st_lo[i], st_hi[i]]))
                .collect();
            panels.push((m.clone(), bars));
        }
        let _ = writeln!(html, "<h4>Gain set <code>{}</code></h4>\n<ul>", html_escape(&g.name));
        let _ = writeln!(md, "#### Gain set `{}`\n", g.name);
        for l in &lines {
            let _ = writeln!(html, "<li>{}</li>", html_escape(l));
            let _ = writeln!(md, "- {l}");
        }
        html.push_str("</ul>\n");
        md.push('\n');
        if !panels.is_empty() {
            let height = 60 + 280 * panels.len() as u32;
            let file =
                both!(tmp, format!("{}-sobol", slug(&g.name)), (1200, height), figures::sobol_bars, &panels, &g.name);
            let svg = file.replace(".png", ".svg");
            let _ = writeln!(html, "<a href=\"{svg}\"><img src=\"{file}\" alt=\"Sobol' indices\"></a>");
            let _ = writeln!(md, "![Sobol' indices]({file})\n");
        }
    }
    Ok(())
}

fn boxes(df: &DataFrame, study: &Study, html: &mut String, md: &mut String) -> Result<()> {
    let (gain, param) = (
        strings(df, "gain_set")?,
        df.column("parameter")?.str()?.iter().map(|s| s.map(str::to_string)).collect::<Vec<_>>(),
    );
    let bx = ints(df, "box")?;
    let (lo, hi, cov, dens) = (floats(df, "lo")?, floats(df, "hi")?, floats(df, "coverage")?, floats(df, "density")?);
    let (runs_in, fails_in) = (ints(df, "runs_in_box")?, ints(df, "failures_in_box")?);
    let unit = |p: &str| crate::model::PARAMS.iter().find(|s| s.name == p).map_or("", |s| s.unit);
    let _ = writeln!(
        html,
        "<h3>Failure regions (PRIM)</h3>\n<p>Boxes in the varied parameters that hold most failing runs (patient rule \
         induction: peeling 5 % at a time, the box with the best balance of coverage and density, pasting; up to \
         three boxes, each among the runs outside the earlier ones). Coverage: share of all failures inside; density: \
         share of the runs inside that fail.</p>\n<ul>"
    );
    let _ = writeln!(
        md,
        "### Failure regions (PRIM)\n\nBoxes in the varied parameters that hold most failing runs (peeling 5 % at a \
         time, the box with the best balance of coverage and density, pasting; up to three boxes). Coverage: share \
         of all failures inside; density: share of the runs inside that fail.\n"
    );
    for g in &study.gains {
        let rows: Vec<usize> = (0..gain.len()).filter(|&i| gain[i] == g.name).collect();
        let mut said = Vec::new();
        if rows.is_empty() {
            said.push(format!("{}: no run fails, so there is no failure region.", g.name));
        }
        let mut b = 0;
        while let Some(&first) = rows.iter().find(|&&i| bx[i] > b) {
            b = bx[first];
            let of: Vec<usize> = rows.iter().copied().filter(|&i| bx[i] == b).collect();
            let conds: Vec<String> = of
                .iter()
                .filter_map(|&i| {
                    let p = param[i].as_deref()?;
                    let u = unit(p);
                    let u = if u.is_empty() || u == "1" { String::new() } else { format!(" {u}") };
                    Some(match (lo[i], hi[i]) {
                        (Some(l), Some(h)) => format!("{} ≤ {p} ≤ {}{u}", num(l), num(h)),
                        (Some(l), None) => format!("{p} ≥ {}{u}", num(l)),
                        (None, Some(h)) => format!("{p} ≤ {}{u}", num(h)),
                        (None, None) => p.to_string(),
                    })
                })
                .collect();
            let (c, d) = (pct(cov[first]), pct(dens[first]));
            said.push(if conds.is_empty() {
                format!(
                    "{}: failures are spread over the whole varied range ({} of {} runs fail, {d} %); no region isolates them.",
                    g.name, fails_in[first], runs_in[first]
                )
            } else {
                format!(
                    "{}: {c} % of failures lie where {}; {d} % of runs there fail ({} of {}).",
                    g.name,
                    conds.join(" and "),
                    fails_in[first],
                    runs_in[first]
                )
            });
        }
        for s in said {
            let _ = writeln!(html, "<li>{}</li>", html_escape(&s));
            let _ = writeln!(md, "- {s}");
        }
    }
    html.push_str("</ul>\n");
    md.push('\n');
    Ok(())
}
