//! `capfarm report FILE --format html --out DIR`: one self-contained page
//! per results file (`docs/reports.md`): the summary table, every figure
//! of `capfarm plot` as inline SVG, the sweep's provenance (root
//! attributes and stored source files) and the resolved grid, with links
//! between the sections. Nothing is fetched: no scripts, styles or fonts
//! from elsewhere. A short script at the end of the page counts the
//! figures the browser laid out and shows it in the footer (and in the
//! `data-figures-shown` attribute of `<body>`, which the browser test
//! reads).

use crate::plot::{self, draw};
use crate::report::{format, Report, Sweep};
use crate::ReportError;
use std::fmt::Write;

/// Escapes text for HTML element content and attribute values.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

const STYLE: &str = "body{font-family:'DejaVu Sans',Verdana,sans-serif;margin:0 auto;max-width:1320px;padding:0 1.5em;color:#111;line-height:1.4}
nav{position:sticky;top:0;background:#fff;border-bottom:1px solid #ccc;padding:.4em 0;z-index:1}
nav a{margin-right:1.2em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0 1.5em}
th,td{border:1px solid #ccc;padding:.2em .5em;text-align:left;white-space:nowrap}
td.num{text-align:right;font-variant-numeric:tabular-nums}
thead th{background:#f1f1f1;position:sticky;top:2.2em}
figure{margin:1.5em 0;border-top:1px solid #ddd;padding-top:.8em}
figure svg{max-width:100%;height:auto;display:block}
figcaption{font-size:.9em;color:#333}
pre{background:#f7f7f7;border:1px solid #ddd;padding:.6em;overflow:auto;font-size:.8em;max-height:40em}
.toc{columns:3;font-size:.9em}
.wide{overflow-x:auto}
footer{border-top:1px solid #ccc;margin-top:2em;padding:.6em 0;color:#555}";

/// The script that counts the figures laid out with a size.
const SCRIPT: &str = "(function(){var f=document.querySelectorAll('figure.figure svg');var n=0;f.forEach(function(s){var r=s.getBoundingClientRect();if(r.width>0&&r.height>0){n++;}});document.body.setAttribute('data-figures-shown',String(n));document.getElementById('status').textContent=n+' of '+f.length+' figures shown.';})();";

/// The page of `sweep` with the report `r` (its rows decide the summary
/// table); every figure is drawn.
pub fn page(r: &Report, sweep: &Sweep) -> Result<String, ReportError> {
    let figures = plot::figures(sweep, false)?;
    let svgs = {
        use rayon::prelude::*;
        figures
            .par_iter()
            .map(draw::render_svg)
            .collect::<Result<Vec<String>, ReportError>>()?
    };
    let mut o = String::new();
    let title = format!("capfarm report: {}", r.grid);
    let _ = write!(
        o,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>{}</title>\n<style>\n{STYLE}\n</style>\n</head>\n<body data-figures=\"{}\">\n",
        escape(&title),
        figures.len()
    );
    let _ = writeln!(o, "<h1 id=\"top\">Report: {}</h1>", escape(&r.grid));
    let _ = writeln!(o, "<p>Source: {}.</p>", escape(&r.source));
    let _ = writeln!(
        o,
        "<nav><a href=\"#summary\">Summary</a><a href=\"#figures\">Figures ({})</a><a href=\"#provenance\">Provenance</a><a href=\"#grid\">Grid</a></nav>",
        figures.len()
    );
    summary(&mut o, r);
    let _ = writeln!(
        o,
        "<section id=\"figures\">\n<h2>Figures</h2>\n<p>Mean over trials with the 95 % t interval as a band (clipped to a bounded metric's range; docs/reports.md). The same figures as files: <code>capfarm plot</code>.</p>\n<ul class=\"toc\">"
    );
    for f in &figures {
        let _ = writeln!(
            o,
            "<li><a href=\"#fig-{}\">{}</a></li>",
            escape(&f.name),
            escape(&f.name)
        );
    }
    let _ = writeln!(o, "</ul>");
    for (f, svg) in figures.iter().zip(&svgs) {
        let _ = writeln!(
            o,
            "<figure class=\"figure\" id=\"fig-{}\">\n{}\n<figcaption><b>{}</b>: {} <a href=\"#figures\">↑ figures</a></figcaption>\n</figure>",
            escape(&f.name),
            strip_prolog(svg),
            escape(&f.name),
            escape(&f.title)
        );
    }
    let _ = writeln!(o, "</section>");
    provenance(&mut o, sweep);
    let _ = writeln!(
        o,
        "<section id=\"grid\">\n<h2>Resolved grid</h2>\n<p>The grid as the sweep ran it (includes and <code>--set</code> overrides applied), as stored in the file's <code>grid_toml</code> attribute; its hash is <code>{}</code>.</p>\n<pre>{}</pre>\n</section>",
        escape(&sweep.header.grid_hash),
        escape(&sweep.header.grid_toml)
    );
    let _ = writeln!(
        o,
        "<footer><p id=\"status\">Figures not counted (scripts are off).</p><p>Written by capfarm {}.</p></footer>\n<script>{SCRIPT}</script>\n</body>\n</html>",
        escape(env!("CARGO_PKG_VERSION"))
    );
    Ok(o)
}

/// An SVG document without an XML prolog, to sit inside HTML.
fn strip_prolog(svg: &str) -> &str {
    match svg.find("<svg") {
        Some(i) => &svg[i..],
        None => svg,
    }
}

fn summary(o: &mut String, r: &Report) {
    let t = format::summary_table(r);
    let how = match &r.by {
        Some(by) => format!(
            "Grouped by {}: per trial, the mean over the group's configurations; then mean and 95 % CI (Student t) over trials.",
            by.join(", ")
        ),
        None => "Per configuration: mean and 95 % CI (Student t) over trials.".into(),
    };
    let _ = writeln!(
        o,
        "<section id=\"summary\">\n<h2>Summary: {}</h2>\n<p>{} mean [95 % CI]; n = trials done/total; ‡ = the interval was clipped to the metric's bounds [0, 1]; — = undefined (n &lt; 2). Every interval: <code>--format csv</code> or <code>json</code>.</p>",
        escape(&t.title(r.intervals)),
        escape(&how)
    );
    if let Some(note) = format::kept_apart_note(r) {
        let _ = writeln!(o, "<p class=\"note\">{}</p>", escape(&note));
    }
    if !r.incomplete.is_empty() {
        let _ = writeln!(
            o,
            "<p><b>Interrupted sweep</b>: {} configuration(s) incomplete; rows marked * include them.</p>",
            r.incomplete.len()
        );
    }
    let _ = writeln!(o, "<div class=\"wide\"><table>\n<thead><tr>");
    for h in &t.head {
        let _ = write!(o, "<th>{}</th>", escape(h));
    }
    let _ = writeln!(o, "</tr></thead>\n<tbody>");
    for row in &t.rows {
        let _ = write!(o, "<tr>");
        for (i, c) in row.iter().enumerate() {
            let class = if i == 0 { "" } else { " class=\"num\"" };
            let _ = write!(o, "<td{class}>{}</td>", escape(c));
        }
        let _ = writeln!(o, "</tr>");
    }
    let _ = writeln!(o, "</tbody>\n</table></div>\n</section>");
}

fn provenance(o: &mut String, sweep: &Sweep) {
    let h = &sweep.header;
    let done = sweep.n_done();
    let total: usize = sweep.configs.iter().map(|c| c.trials()).sum();
    let mut rows: Vec<(String, String)> = vec![
        ("file".into(), sweep.path.display().to_string()),
        ("grid".into(), h.grid.clone()),
        ("grid hash".into(), h.grid_hash.clone()),
        ("capfarm version".into(), h.capfarm_version.clone()),
        ("units done".into(), format!("{done} of {total}")),
        ("configurations".into(), h.configs.len().to_string()),
        ("trials".into(), h.trials.to_string()),
        ("episodes (at most)".into(), h.episodes.to_string()),
        ("intervals".into(), h.intervals.to_string()),
        ("capabilities".into(), h.capabilities.join(", ")),
    ];
    rows.extend(sweep.attributes.iter().cloned());
    if let Some(p) = &sweep.provenance {
        if !p.overrides.is_empty() {
            rows.push(("--set overrides".into(), p.overrides.join(" ")));
        }
    }
    let _ = writeln!(
        o,
        "<section id=\"provenance\">\n<h2>Provenance</h2>\n<p>The file's root attributes (docs/results.md).</p>\n<table>\n<tbody>"
    );
    for (k, v) in &rows {
        let _ = writeln!(o, "<tr><th>{}</th><td>{}</td></tr>", escape(k), escape(v));
    }
    let _ = writeln!(o, "</tbody>\n</table>");
    match &sweep.provenance {
        Some(p) if !p.files.is_empty() => {
            let _ = writeln!(
                o,
                "<h3>Source files</h3>\n<p>The files the grid was read from, as stored in the results file.</p>\n<ul>"
            );
            for (i, f) in p.files.iter().enumerate() {
                let _ = writeln!(
                    o,
                    "<li><a href=\"#source-{i}\">{}: {}</a></li>",
                    escape(&f.role),
                    escape(&f.path)
                );
            }
            let _ = writeln!(o, "</ul>");
            for (i, f) in p.files.iter().enumerate() {
                let _ = writeln!(
                    o,
                    "<h4 id=\"source-{i}\">{}: <code>{}</code> ({} lines)</h4>\n<pre>{}</pre>",
                    escape(&f.role),
                    escape(&f.path),
                    f.text.lines().count(),
                    escape(&f.text)
                );
            }
        }
        _ => {
            let _ = writeln!(
                o,
                "<p>This file stores no source files (written before capfarm kept them); the resolved grid below is what it has.</p>"
            );
        }
    }
    let _ = writeln!(o, "</section>");
}

#[cfg(test)]
mod tests {
    #[test]
    fn escape_leaves_no_markup() {
        assert_eq!(
            super::escape("<a href=\"x\">&'</a>"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;&lt;/a&gt;"
        );
    }
}
