//! The report's document model: a page is a list of blocks (heading,
//! paragraph, list, table, figure, preformatted text, table of contents),
//! written once and rendered to both HTML (`index.html`) and Markdown
//! (`report.md`).
//!
//! Text uses two inline marks, the Markdown ones: `` `code` `` and
//! `**bold**`. Markdown gets the text as written; HTML gets it escaped, with
//! the marks turned into `<code>` and `<b>`.

use std::fmt::Write as _;

/// One block of a page.
#[derive(Clone, Debug, PartialEq)]
pub enum Block {
    /// A heading of `level` 1–4; level-2 headings are listed in the contents.
    Heading {
        /// 1 (the title) to 4.
        level: u8,
        /// Its text (inline marks allowed).
        text: String,
    },
    /// A paragraph.
    Paragraph(String),
    /// A bulleted list; `answer` sets it in the larger type of the verdicts.
    List {
        /// One entry per item.
        items: Vec<String>,
        /// Larger type (the first screen's verdicts).
        answer: bool,
    },
    /// A table: a header row and body rows (cells with inline marks). Wide
    /// tables scroll sideways instead of being clipped.
    Table {
        /// Column headers.
        head: Vec<String>,
        /// Body rows, each as long as `head`.
        rows: Vec<Vec<String>>,
    },
    /// A figure: the PNG shown, linked to its SVG when there is one.
    Figure {
        /// PNG file name, relative to the page.
        png: String,
        /// What it shows.
        alt: String,
        /// Whether the SVG beside it is linked (a figure of many thousand
        /// points is drawn as PNG only: its SVG would weigh megabytes).
        vector: bool,
    },
    /// Preformatted text (a command, a study file) in a `lang` code block.
    Pre {
        /// The text.
        text: String,
        /// The Markdown code-block language (`""`, `"toml"`, `"sh"`).
        lang: &'static str,
    },
    /// The table of contents: every level-2 heading after it.
    Contents,
    /// Blocks folded under a one-line summary (HTML `<details>`), opened by
    /// a click: the detail that would make a page too long to read.
    Details {
        /// The line shown while folded (inline marks allowed).
        summary: String,
        /// What unfolds.
        blocks: Vec<Block>,
    },
}

/// A page under construction.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Doc {
    /// The page's title (HTML `<title>`).
    pub title: String,
    /// Its blocks, in order.
    pub blocks: Vec<Block>,
}

impl Doc {
    /// A page titled `title`, opening with the level-1 `heading`.
    pub fn new(title: impl Into<String>, heading: impl Into<String>) -> Doc {
        Doc { title: title.into(), blocks: vec![Block::Heading { level: 1, text: heading.into() }] }
    }

    /// Appends a heading of `level`.
    pub fn heading(&mut self, level: u8, text: impl Into<String>) {
        self.blocks.push(Block::Heading { level, text: text.into() });
    }

    /// Appends a paragraph.
    pub fn paragraph(&mut self, text: impl Into<String>) {
        self.blocks.push(Block::Paragraph(text.into()));
    }

    /// Appends a list (`answer`: in the verdicts' larger type).
    pub fn list(&mut self, items: Vec<String>, answer: bool) {
        if !items.is_empty() {
            self.blocks.push(Block::List { items, answer });
        }
    }

    /// Appends a table.
    pub fn table(&mut self, head: Vec<String>, rows: Vec<Vec<String>>) {
        self.blocks.push(Block::Table { head, rows });
    }

    /// Appends a figure.
    pub fn figure(&mut self, png: impl Into<String>, alt: impl Into<String>) {
        self.blocks.push(Block::Figure { png: png.into(), alt: alt.into(), vector: true });
    }

    /// Links no SVG that is not in the page's folder `dir`.
    pub fn unlink_missing_vectors(&mut self, dir: &std::path::Path) {
        fn unlink(blocks: &mut [Block], dir: &std::path::Path) {
            for b in blocks {
                match b {
                    Block::Figure { png, vector, .. } => {
                        let svg = png.strip_suffix(".png").map(|s| format!("{s}.svg"));
                        *vector = svg.is_some_and(|f| dir.join(f).is_file());
                    }
                    Block::Details { blocks, .. } => unlink(blocks, dir),
                    _ => {}
                }
            }
        }
        unlink(&mut self.blocks, dir);
    }

    /// Appends preformatted text.
    pub fn pre(&mut self, text: impl Into<String>, lang: &'static str) {
        self.blocks.push(Block::Pre { text: text.into(), lang });
    }

    /// Appends `inner`'s blocks (without its title heading) folded under
    /// `summary`; nothing when `inner` has no other block.
    pub fn details(&mut self, summary: impl Into<String>, inner: Doc) {
        let blocks: Vec<Block> =
            inner.blocks.into_iter().filter(|b| !matches!(b, Block::Heading { level: 1, .. })).collect();
        if !blocks.is_empty() {
            self.blocks.push(Block::Details { summary: summary.into(), blocks });
        }
    }

    /// Appends the table of contents (of the level-2 headings after it).
    pub fn contents(&mut self) {
        self.blocks.push(Block::Contents);
    }

    /// Inserts `other`'s blocks (without its title heading) before the first
    /// level-2 heading, or at the end.
    pub fn insert_front(&mut self, other: Doc) {
        let at = self.blocks.iter().position(|b| matches!(b, Block::Heading { level: 2, .. }));
        let at = at.unwrap_or(self.blocks.len());
        let blocks = other.blocks.into_iter().filter(|b| !matches!(b, Block::Heading { level: 1, .. }));
        self.blocks.splice(at..at, blocks);
    }

    /// How tall the page is in a 1400 px wide browser window with every
    /// fold closed (CSS pixels), estimated from its blocks: text by its
    /// length in the page's type, tables by their rows, figures by their
    /// PNGs' size in `dir` scaled to the page width. Within a tenth of what
    /// headless Chromium measures on the bundled studies' reports; a check
    /// that a page stays readable, not a layout engine.
    pub fn estimated_height(&self, dir: &std::path::Path) -> f64 {
        // Body width at 1400 px: the window less the 2em margins.
        const WIDTH: f64 = 1400.0 - 2.0 * 16.0 * 2.0;
        let lines = |chars: usize, char_px: f64, width: f64| ((chars as f64 * char_px) / width).ceil().max(1.0);
        let text_len = |t: &str| t.replace("**", "").replace('`', "").chars().count();
        self.blocks
            .iter()
            .map(|b| match b {
                Block::Heading { level, .. } => [0.0, 75.0, 60.0, 45.0, 40.0][usize::from(*level).min(4)],
                Block::Paragraph(t) => lines(text_len(t), 8.0, WIDTH) * 18.5 + 16.0,
                Block::List { items, answer } => {
                    let (px, lh) = if *answer { (8.8, 26.5) } else { (8.0, 18.5) };
                    items.iter().map(|i| lines(text_len(i), px, WIDTH - 40.0) * lh).sum::<f64>() + 32.0
                }
                Block::Table { rows, .. } => {
                    let row = |r: &[String]| {
                        r.iter()
                            .map(|c| {
                                let n = text_len(c);
                                if n > TEXT_CELL { (n as f64 / 32.0).ceil() } else { 1.0 }
                            })
                            .fold(1.0, f64::max)
                            * 18.5
                            + 7.0
                    };
                    // The header row wraps its longer titles onto two lines.
                    32.0 + 44.0 + rows.iter().map(|r| row(r)).sum::<f64>()
                }
                Block::Figure { png, .. } => match png_size(&dir.join(png)) {
                    Some((w, h)) => f64::from(h) * (WIDTH / f64::from(w)).min(1.0) + 18.0,
                    None => 0.0,
                },
                Block::Pre { text, .. } => text.lines().count() as f64 * 17.0 + 48.0,
                Block::Contents => 48.0,
                Block::Details { .. } => 46.0,
            })
            .sum::<f64>()
            + 64.0
    }

    /// The level-2 headings after the contents block and outside any fold,
    /// with their anchors (numbered over every level-2 heading, folded ones
    /// too, in page order, as the HTML numbers them).
    fn sections(&self) -> Vec<(String, String)> {
        let flat = flatten(&self.blocks, 0);
        let start = flat.iter().position(|(_, b)| **b == Block::Contents).unwrap_or(0);
        let mut seen = Vec::new();
        flat.iter()
            .enumerate()
            .filter_map(|(i, (depth, b))| match b {
                Block::Heading { level: 2, text } => Some((i, *depth, text.clone(), anchor(text, &mut seen))),
                _ => None,
            })
            .filter(|(i, depth, _, _)| *i > start && *depth == 0)
            .map(|(_, _, text, id)| (text, id))
            .collect()
    }

    /// The page as HTML.
    pub fn html(&self) -> String {
        let mut out = String::new();
        let _ = write!(
            out,
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title>\n<style>{CSS}</style></head><body>\n",
            escape(&self.title)
        );
        let sections = self.sections();
        html_blocks(&self.blocks, &sections, &mut Vec::new(), &mut out);
        out.push_str("</body></html>\n");
        out
    }

    /// The page as Markdown.
    pub fn markdown(&self) -> String {
        let mut out = String::new();
        markdown_blocks(&self.blocks, &self.sections(), &mut out);
        out
    }
}

/// The width and height of the PNG at `path`, from its header.
fn png_size(path: &std::path::Path) -> Option<(u32, u32)> {
    use std::io::Read as _;
    let mut head = [0u8; 24];
    std::fs::File::open(path).ok()?.read_exact(&mut head).ok()?;
    let word = |at: usize| u32::from_be_bytes([head[at], head[at + 1], head[at + 2], head[at + 3]]);
    (head[..8] == *b"\x89PNG\r\n\x1a\n" && head[12..16] == *b"IHDR").then(|| (word(16), word(20)))
}

/// `blocks` and the blocks folded in them, in page order, with their depth
/// of folding.
fn flatten(blocks: &[Block], depth: usize) -> Vec<(usize, &Block)> {
    let mut out = Vec::new();
    for b in blocks {
        out.push((depth, b));
        if let Block::Details { blocks, .. } = b {
            out.extend(flatten(blocks, depth + 1));
        }
    }
    out
}

/// Appends `blocks` as HTML to `out` (`seen`: the anchors given so far).
fn html_blocks(blocks: &[Block], sections: &[(String, String)], seen: &mut Vec<String>, out: &mut String) {
    for b in blocks {
        match b {
            Block::Heading { level, text } => {
                let id = if *level == 2 { format!(" id=\"{}\"", anchor(text, seen)) } else { String::new() };
                let _ = writeln!(out, "<h{level}{id}>{}</h{level}>", inline_html(text));
            }
            Block::Paragraph(t) => {
                let _ = writeln!(out, "<p>{}</p>", inline_html(t));
            }
            Block::List { items, answer } => {
                let class = if *answer { " class=\"answer\"" } else { "" };
                let _ = writeln!(out, "<ul{class}>");
                for i in items {
                    let _ = writeln!(out, "<li>{}</li>", inline_html(i));
                }
                out.push_str("</ul>\n");
            }
            Block::Table { head, rows } => {
                out.push_str("<div class=\"wide\"><table>\n<tr>");
                for h in head {
                    let _ = write!(out, "<th>{}</th>", inline_html(h));
                }
                out.push_str("</tr>\n");
                for r in rows {
                    out.push_str("<tr>");
                    for c in r {
                        // Prose wraps; numbers and short cells keep to one line.
                        let words = c.split_whitespace().filter(|w| w.starts_with(char::is_alphabetic)).count();
                        let class = if c.chars().count() > TEXT_CELL {
                            " class=\"text\""
                        } else if words >= 2 {
                            " class=\"words\""
                        } else {
                            ""
                        };
                        let _ = write!(out, "<td{class}>{}</td>", inline_html(c));
                    }
                    out.push_str("</tr>\n");
                }
                out.push_str("</table></div>\n");
            }
            Block::Figure { png, alt, vector } => {
                let svg = png.strip_suffix(".png").map_or_else(|| png.clone(), |s| format!("{s}.svg"));
                let img = format!("<img src=\"{}\" alt=\"{}\" loading=\"lazy\">", escape(png), escape(alt));
                if *vector {
                    let _ = writeln!(out, "<figure><a href=\"{}\">{img}</a></figure>", escape(&svg));
                } else {
                    let _ = writeln!(out, "<figure>{img}</figure>");
                }
            }
            Block::Pre { text, .. } => {
                let _ = writeln!(out, "<pre>{}</pre>", escape(text));
            }
            Block::Contents => {
                if sections.len() > 1 {
                    out.push_str("<nav><b>Contents</b><ul>\n");
                    for (text, id) in sections {
                        let _ = writeln!(out, "<li><a href=\"#{id}\">{}</a></li>", inline_html(text));
                    }
                    out.push_str("</ul></nav>\n");
                }
            }
            Block::Details { summary, blocks } => {
                let _ = writeln!(out, "<details><summary>{}</summary>", inline_html(summary));
                html_blocks(blocks, sections, seen, out);
                out.push_str("</details>\n");
            }
        }
    }
}

/// Appends `blocks` as Markdown to `out`.
fn markdown_blocks(blocks: &[Block], sections: &[(String, String)], out: &mut String) {
    for b in blocks {
        match b {
            Block::Heading { level, text } => {
                let _ = writeln!(out, "{} {text}\n", "#".repeat(usize::from(*level)));
            }
            Block::Paragraph(t) => {
                let _ = writeln!(out, "{t}\n");
            }
            Block::List { items, .. } => {
                for i in items {
                    let _ = writeln!(out, "- {i}");
                }
                out.push('\n');
            }
            Block::Table { head, rows } => {
                let cells = |r: &[String]| r.iter().map(|c| c.replace('|', "\\|")).collect::<Vec<_>>().join(" | ");
                let _ = writeln!(out, "| {} |\n|{}", cells(head), "---|".repeat(head.len()));
                for r in rows {
                    let _ = writeln!(out, "| {} |", cells(r));
                }
                out.push('\n');
            }
            Block::Figure { png, alt, .. } => {
                let _ = writeln!(out, "![{alt}]({png})\n");
            }
            Block::Pre { text, lang } => {
                let nl = if text.ends_with('\n') { "" } else { "\n" };
                let _ = writeln!(out, "```{lang}\n{text}{nl}```\n");
            }
            Block::Contents => {
                if sections.len() > 1 {
                    out.push_str("Contents:\n\n");
                    for (text, id) in sections {
                        let _ = writeln!(out, "- [{}](#{id})", text.replace('`', ""));
                    }
                    out.push('\n');
                }
            }
            Block::Details { summary, blocks } => {
                // GitHub and most Markdown viewers fold a details element;
                // the blank lines let the Markdown inside it render.
                let _ = writeln!(out, "<details><summary>{}</summary>\n", inline_html(summary));
                markdown_blocks(blocks, sections, out);
                out.push_str("</details>\n\n");
            }
        }
    }
}

/// A table cell longer than this many characters is prose: it wraps.
const TEXT_CELL: usize = 40;

/// The page style: readable at 1400 px, wide tables scroll, figures fit.
pub(crate) const CSS: &str = "body{font-family:sans-serif;margin:2em;max-width:1500px} \
table{border-collapse:collapse;margin:1em 0} td,th{border:1px solid #bbb;padding:3px 8px;text-align:right} \
td{white-space:nowrap} td.text{white-space:normal;min-width:14em;text-align:left} td.words{text-align:left} th{background:#eee} td:first-child{text-align:left} \
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0} figure{margin:0} .wide{overflow-x:auto;max-width:100%} \
pre{background:#f6f6f6;padding:1em;overflow:auto;white-space:pre-wrap} code{overflow-wrap:anywhere} \
ul.answer{font-size:1.1em;line-height:1.5} nav{background:#f6f6f6;padding:0.4em 1em;margin:0.5em 0} \
nav ul{display:inline;margin:0;padding:0} nav li{display:inline;margin-left:1.2em} \
details{margin:0.6em 0;padding:0.3em 0.8em;border:1px solid #ddd;border-radius:4px} \
summary{cursor:pointer;font-weight:bold;color:#234}";

/// `s` with `&`, `<`, `>` and `"` escaped.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// `t` as HTML: escaped, `` `code` `` and `**bold**` turned into tags (an
/// unpaired mark stays as it is).
pub(crate) fn inline_html(t: &str) -> String {
    let mut out = String::new();
    let mut rest = t;
    while !rest.is_empty() {
        let code = rest.find('`');
        let bold = rest.find("**");
        let (at, mark, tag) = match (code, bold) {
            (Some(c), Some(b)) if b < c => (b, "**", "b"),
            (Some(c), _) => (c, "`", "code"),
            (None, Some(b)) => (b, "**", "b"),
            (None, None) => break,
        };
        let after = &rest[at + mark.len()..];
        let Some(end) = after.find(mark) else { break };
        out.push_str(&escape(&rest[..at]));
        // Bold may hold code; code holds text as is.
        let inner = &after[..end];
        let inner = if tag == "b" { inline_html(inner) } else { escape(inner) };
        let _ = write!(out, "<{tag}>{inner}</{tag}>");
        rest = &after[end + mark.len()..];
    }
    out.push_str(&escape(rest));
    out
}

/// A unique anchor for heading `text`: lower-case letters and digits joined
/// by `-` (`-2`, `-3` … for repeats).
fn anchor(text: &str, seen: &mut Vec<String>) -> String {
    let mut a = String::new();
    for ch in text.chars() {
        if ch.is_alphanumeric() {
            a.extend(ch.to_lowercase());
        } else if !a.ends_with('-') && !a.is_empty() {
            a.push('-');
        }
    }
    let base = a.trim_end_matches('-').to_string();
    let mut id = if base.is_empty() { "section".to_string() } else { base.clone() };
    let mut n = 1;
    while seen.contains(&id) {
        n += 1;
        id = format!("{base}-{n}");
    }
    seen.push(id.clone());
    id
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marks_become_tags_and_everything_else_is_escaped() {
        assert_eq!(inline_html("a `<b>` **x `y`** & z"), "a <code>&lt;b&gt;</code> <b>x <code>y</code></b> &amp; z");
        assert_eq!(inline_html("|e| ≤ 0.5, unpaired ` mark"), "|e| ≤ 0.5, unpaired ` mark");
    }

    #[test]
    fn a_figure_links_its_svg_only_when_the_folder_has_it() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("light.svg"), "<svg></svg>").unwrap();
        let mut d = Doc::new("t", "t");
        d.figure("light.png", "kept");
        d.figure("heavy.png", "png only");
        d.unlink_missing_vectors(dir.path());
        let html = d.html();
        assert!(html.contains("<a href=\"light.svg\"><img src=\"light.png\""), "{html}");
        assert!(html.contains("<figure><img src=\"heavy.png\" alt=\"png only\" loading=\"lazy\"></figure>"), "{html}");
        assert!(!html.contains("heavy.svg"));
    }

    #[test]
    fn both_renderings_hold_every_block_and_the_contents_link_each_section() {
        let mut d = Doc::new("t", "Study `s`");
        d.paragraph("1000 runs.");
        d.heading(2, "Summary");
        d.contents();
        d.heading(2, "Gain sets");
        d.list(vec!["**a**: 0.9".into()], true);
        d.heading(2, "Summary");
        d.table(vec!["x".into(), "|e|".into()], vec![vec!["1".into(), "2".into()]]);
        d.figure("f.png", "a figure");
        d.heading(2, "Summary");
        d.pre("a = 1", "toml");
        let html = d.html();
        for want in [
            "<h1>Study <code>s</code></h1>",
            "<a href=\"#gain-sets\">Gain sets</a>",
            "<h2 id=\"summary-3\">Summary</h2>",
            "<a href=\"#summary-2\">Summary</a>",
            "<ul class=\"answer\">\n<li><b>a</b>: 0.9</li>",
            "<div class=\"wide\"><table>",
            "<a href=\"f.svg\"><img src=\"f.png\" alt=\"a figure\" loading=\"lazy\"></a>",
            "<pre>a = 1</pre>",
        ] {
            assert!(html.contains(want), "{want} not in {html}");
        }
        let md = d.markdown();
        for want in [
            "# Study `s`\n",
            "- [Gain sets](#gain-sets)",
            "| x | \\|e\\| |",
            "![a figure](f.png)",
            "```toml\na = 1\n```",
        ] {
            assert!(md.contains(want), "{want} not in {md}");
        }
    }

    #[test]
    fn folded_blocks_render_inside_details_and_stay_out_of_the_contents() {
        let mut d = Doc::new("t", "T");
        d.contents();
        d.heading(2, "Summary");
        let mut inner = Doc::new("ignored", "ignored");
        inner.heading(2, "Summary");
        inner.table(
            vec!["why".into()],
            vec![vec!["4,316 never touched the wall, 120 touched but never engaged".into()]],
        );
        inner.figure("f.png", "a figure");
        d.details("More `x`", inner);
        d.heading(2, "After");
        d.details("nothing", Doc::new("empty", "empty"));
        let html = d.html();
        for want in [
            "<details><summary>More <code>x</code></summary>\n<h2 id=\"summary-2\">Summary</h2>",
            "<td class=\"text\">4,316 never touched",
            "</figure>\n</details>\n<h2 id=\"after\">After</h2>",
            "<a href=\"#summary\">Summary</a>",
            "<a href=\"#after\">After</a>",
        ] {
            assert!(html.contains(want), "{want} not in {html}");
        }
        assert!(!html.contains("#summary-2") && !html.contains("ignored") && !html.contains("nothing"), "{html}");
        let md = d.markdown();
        assert!(md.contains("<details><summary>More <code>x</code></summary>\n\n## Summary\n"), "{md}");
        assert!(md.contains("![a figure](f.png)\n\n</details>\n"), "{md}");
    }

    #[test]
    fn a_section_inserted_in_front_goes_before_the_first_section() {
        let mut d = Doc::new("t", "T");
        d.paragraph("intro");
        d.heading(2, "Later");
        let mut s = Doc::new("s", "S");
        s.heading(2, "First");
        d.insert_front(s);
        let kinds: Vec<String> = d.blocks.iter().map(|b| format!("{b:?}")).collect();
        assert!(kinds[2].contains("First") && kinds[3].contains("Later"), "{kinds:?}");
    }
}
