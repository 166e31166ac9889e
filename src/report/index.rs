//! `report/index.html`: every report in the default report folder, each
//! with its title, its verdict lines and a link, rebuilt whenever a report
//! is written there.
//!
//! Only the default folder (`report/` of the working directory) gets an
//! index: a report written anywhere else leaves its parent alone, and an
//! `index.html` there that this tool did not write is never replaced.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::doc::{CSS, escape, inline_html};
use super::{Doc, Result, io_at};
use crate::output::results;

/// The folder the commands write their reports into by default.
pub const REPORT_ROOT: &str = "report";

/// What a report folder says of itself for the index (`page.json`).
pub(crate) const PAGE_JSON: &str = "page.json";

/// The first line of an index this tool wrote (after the doctype).
const INDEX_MARK: &str = "<!-- forcesweep: the index of the reports in this folder, rebuilt with each report -->";

/// A report page as the index lists it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct PageSummary {
    /// The page's heading (inline marks allowed).
    pub heading: String,
    /// Its answer: the verdict lines, or the first paragraph.
    pub lines: Vec<String>,
    /// Its length with every fold closed, in screens of 1400 × 900 px
    /// (estimated: [`Doc::estimated_height`]).
    #[serde(default)]
    pub screens: f64,
}

/// The height of a screen [`PageSummary::screens`] counts in (CSS px).
pub(crate) const SCREEN_PX: f64 = 900.0;

impl PageSummary {
    /// What `doc` answers: its heading and its verdict lines (the first
    /// answer list), or its first paragraph when it has none; its length
    /// from its figures in `dir`.
    pub fn of(doc: &Doc, dir: &Path) -> PageSummary {
        use super::Block;
        let heading = doc
            .blocks
            .iter()
            .find_map(|b| match b {
                Block::Heading { level: 1, text } => Some(text.clone()),
                _ => None,
            })
            .unwrap_or_else(|| doc.title.clone());
        let answer = doc.blocks.iter().find_map(|b| match b {
            Block::List { items, answer: true } => Some(items.clone()),
            _ => None,
        });
        let lines = answer.unwrap_or_else(|| {
            doc.blocks
                .iter()
                .find_map(|b| match b {
                    Block::Paragraph(p) if !p.trim().is_empty() => Some(vec![p.clone()]),
                    _ => None,
                })
                .unwrap_or_default()
        });
        let screens = (doc.estimated_height(dir) / SCREEN_PX * 10.0).round() / 10.0;
        PageSummary { heading, lines, screens }
    }
}

/// The index folder of a report written to `out`: its parent, when that is
/// the default report folder (compared as real paths).
fn root_of(out: &Path) -> Option<PathBuf> {
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let (a, b) = (std::fs::canonicalize(parent).ok()?, std::fs::canonicalize(REPORT_ROOT).ok()?);
    (a == b).then(|| parent.to_path_buf())
}

/// Rebuilds the index beside the report just written to `out`, if `out`
/// lies in the default report folder (see the module docs). Writers of
/// different reports take turns on the folder's index lock, so the last
/// index written lists every report that was in place.
pub(crate) fn update(out: &Path) -> Result<()> {
    let Some(root) = root_of(out) else { return Ok(()) };
    let path = root.join("index.html");
    if std::fs::symlink_metadata(&path).is_ok_and(|m| !m.is_file()) {
        return Ok(());
    }
    if let Ok(text) = std::fs::read_to_string(&path)
        && !text.contains(INDEX_MARK)
    {
        return Ok(());
    }
    let lock_path = root.join(".forcesweep-index.lock");
    let lock = results::open_own(&lock_path)?;
    lock.lock().map_err(io_at(&lock_path))?;
    let html = index_html(&listed(&root));
    results::write_atomic(&path, html.as_bytes())?;
    drop(lock);
    Ok(())
}

/// The reports in `root`, by folder name: each folder carrying the report
/// marker and a page, with what its `page.json` says (a report written
/// before the index existed is listed by its name alone).
fn listed(root: &Path) -> Vec<(String, PageSummary)> {
    let mut out: Vec<(String, PageSummary)> = std::fs::read_dir(root)
        .map(|es| {
            es.flatten()
                .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
                .filter_map(|e| {
                    let dir = e.path();
                    let name = e.file_name().to_str()?.to_string();
                    if name.starts_with('.') || !dir.join(results::REPORT_MARKER).is_file() {
                        return None;
                    }
                    if !dir.join("index.html").is_file() {
                        return None;
                    }
                    let summary = std::fs::read_to_string(dir.join(PAGE_JSON))
                        .ok()
                        .and_then(|t| serde_json::from_str::<PageSummary>(&t).ok())
                        .unwrap_or_else(|| PageSummary {
                            heading: format!("`{name}`"),
                            lines: Vec::new(),
                            screens: 0.0,
                        });
                    Some((name, summary))
                })
                .collect()
        })
        .unwrap_or_default();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// The index page of `reports` (folder name, summary).
fn index_html(reports: &[(String, PageSummary)]) -> String {
    let mut out = String::new();
    let _ = write!(
        out,
        "<!DOCTYPE html>\n{INDEX_MARK}\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>forcesweep reports</title>\n\
         <style>{CSS}</style></head><body>\n<h1>forcesweep reports</h1>\n"
    );
    let n = reports.len();
    let _ = writeln!(
        out,
        "<p>{n} report{} in this folder, by name; each heading opens its page. This page is rebuilt whenever a \
         report is written here.</p>",
        if n == 1 { "" } else { "s" }
    );
    for (name, s) in reports {
        let href = format!("{}/index.html", escape(name));
        let _ = writeln!(out, "<h2><a href=\"{href}\">{}</a></h2>", inline_html(&s.heading));
        if !s.lines.is_empty() {
            out.push_str("<ul class=\"answer\">\n");
            for l in &s.lines {
                let _ = writeln!(out, "<li>{}</li>", inline_html(l));
            }
            out.push_str("</ul>\n");
        }
    }
    out.push_str("</body></html>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_page_is_summed_up_by_its_verdicts_or_its_first_paragraph() {
        let mut d = Doc::new("t", "Study `s`");
        d.paragraph("what it is");
        d.list(vec!["**a**: 9 of 10 pass".into()], true);
        let s = PageSummary::of(&d, Path::new("."));
        assert_eq!((s.heading.as_str(), &s.lines[..]), ("Study `s`", &["**a**: 9 of 10 pass".to_string()][..]));
        assert!(s.screens > 0.0 && s.screens < 1.0, "{s:?}");
        let mut d = Doc::new("t", "Worst case");
        d.paragraph("the worst point found");
        assert_eq!(PageSummary::of(&d, Path::new(".")).lines, vec!["the worst point found".to_string()]);
    }

    #[test]
    fn the_index_lists_each_report_with_its_lines_and_a_link() {
        let s = PageSummary { heading: "Study `a<b`".into(), lines: vec!["**x**: 1 of 2 pass".into()], screens: 3.0 };
        let b = PageSummary { heading: "B".into(), lines: vec![], screens: 1.0 };
        let html = index_html(&[("a".into(), s), ("b".into(), b)]);
        assert!(html.contains(INDEX_MARK));
        assert!(html.contains("<h2><a href=\"a/index.html\">Study <code>a&lt;b</code></a></h2>"), "{html}");
        assert!(html.contains("<li><b>x</b>: 1 of 2 pass</li>"), "{html}");
        assert!(html.contains("<p>2 reports in this folder"), "{html}");
    }
}
