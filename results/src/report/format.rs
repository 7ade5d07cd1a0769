//! Writing a report as Markdown (readable tables), CSV or JSON.

use super::rliable::RliableRow;
use super::table::{Interval, Row};
use super::Report;
use serde_json::{json, Value};
use std::collections::HashMap;
use std::fmt::Write;

/// Output formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Markdown tables (the default).
    Md,
    /// Tidy comma-separated values: one observation a line, a column per
    /// factor.
    Csv,
    /// A JSON list of objects.
    Json,
}

/// A number shown with about four significant digits.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    let mag = if v == 0.0 {
        0
    } else {
        v.abs().log10().floor() as i32
    };
    let dec = (3 - mag).clamp(0, 4) as usize;
    format!("{v:.dec$}")
}

fn json_num(v: Option<f64>) -> Value {
    match v {
        Some(x) if x.is_finite() => json!(x),
        _ => Value::Null,
    }
}

fn csv_num(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x}"),
        _ => String::new(),
    }
}

/// The report in `format`.
pub fn render(r: &Report, format: Format) -> String {
    match format {
        Format::Md => markdown(r),
        Format::Csv => csv(r),
        Format::Json => serde_json::to_string_pretty(&json_value(r)).unwrap_or_default() + "\n",
    }
}

/// The JSON list: one object per mean row (`statistic` = `"mean"`), then
/// one per IQM / probability-of-improvement row (`"iqm"` / `"poi"`, the
/// estimate in `value`).
pub fn json_value(r: &Report) -> Value {
    let mut out: Vec<Value> = r.rows.iter().map(row_json).collect();
    out.extend(r.rliable.iter().map(rliable_json));
    Value::Array(out)
}

fn row_json(row: &Row) -> Value {
    json!({
        "statistic": "mean",
        "config": row.config,
        "metric": row.metric,
        "interval": row.interval.to_json(),
        "n": row.est.n,
        "trials": row.trials,
        "configs": row.configs,
        "complete": row.complete,
        "mean": json_num(row.est.mean),
        "ci_low": json_num(row.est.ci_low),
        "ci_high": json_num(row.est.ci_high),
        "clipped": row.clipped,
    })
}

fn rliable_json(row: &RliableRow) -> Value {
    json!({
        "statistic": row.statistic,
        "config": row.config,
        "metric": row.metric,
        "interval": "final",
        "versus": row.versus,
        "n": row.n,
        "strata": row.strata,
        "complete": row.complete,
        "value": json_num(row.ci.map(|c| c.value)),
        "ci_low": json_num(row.ci.map(|c| c.ci_low)),
        "ci_high": json_num(row.ci.map(|c| c.ci_high)),
        "resamples": row.ci.map(|c| c.resamples),
    })
}

/// The tidy CSV (long format, one observation a line, `docs/reports.md`):
/// a column per factor, then metric, interval (an integer), final (whether
/// it is the last interval), n, trials, mean, ci_low, ci_high, clipped.
/// Mean rows only (IQM and probability of improvement: JSON or Markdown).
fn csv(r: &Report) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut head = vec!["config"];
    head.extend(r.factors.iter().map(String::as_str));
    head.extend([
        "metric", "interval", "final", "n", "trials", "mean", "ci_low", "ci_high", "clipped",
    ]);
    let _ = w.write_record(&head);
    for row in r.rows.iter().filter(|x| x.interval != Interval::Final) {
        let Some(u) = r.units.iter().find(|u| u.key == row.config) else {
            continue;
        };
        let mut rec: Vec<String> = Vec::with_capacity(head.len());
        rec.push(if u.group.is_empty() {
            u.key.clone()
        } else {
            String::new()
        });
        for f in &r.factors {
            rec.push(u.factor(f).unwrap_or_default());
        }
        let i = row.interval.index(r.intervals);
        rec.push(row.metric.clone());
        rec.push(i.to_string());
        rec.push((i + 1 == r.intervals).to_string());
        rec.push(row.est.n.to_string());
        rec.push(row.trials.to_string());
        rec.push(csv_num(row.est.mean));
        rec.push(csv_num(row.est.ci_low));
        rec.push(csv_num(row.est.ci_high));
        rec.push(row.clipped.to_string());
        let _ = w.write_record(&rec);
    }
    String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default()
}

/// Intervals shown in the Markdown tables besides the final one (CSV and
/// JSON have all): the first and the last of each quarter but the last
/// (`0, 4, 9, 14` of 20).
fn md_intervals(k: usize) -> Vec<usize> {
    let mut v = vec![0];
    for q in 1..4 {
        let i = (k * q / 4).max(1) - 1;
        if !v.contains(&i) && i + 1 < k {
            v.push(i);
        }
    }
    v
}

/// Decimals of a Markdown column: 3 for a bounded metric, else enough
/// for about four significant digits of its largest value.
fn decimals(metric: &str, values: impl Iterator<Item = f64>) -> usize {
    if super::table::bounds(metric).is_some() {
        return 3;
    }
    let max = values
        .filter(|v| v.is_finite())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let mag = if max > 0.0 {
        max.log10().floor() as i32
    } else {
        0
    };
    (3 - mag).clamp(0, 3) as usize
}

fn cell(e: &crate::stats::Estimate, clipped: bool, dec: usize) -> String {
    let f = |v: f64| format!("{v:.dec$}");
    let mark = if clipped { "‡" } else { "" };
    match (e.mean, e.ci_low, e.ci_high) {
        (Some(m), Some(lo), Some(hi)) => format!("{} [{}, {}]{mark}", f(m), f(lo), f(hi)),
        (Some(m), _, _) => format!("{} [—]", f(m)),
        _ => "—".into(),
    }
}

/// The metrics of the report's rows, in report order.
fn metrics_of(r: &Report) -> Vec<&str> {
    let mut m: Vec<&str> = Vec::new();
    for row in &r.rows {
        if !m.contains(&row.metric.as_str()) {
            m.push(&row.metric);
        }
    }
    m
}

/// One precision per metric column.
fn decimals_of(r: &Report, metrics: &[&str]) -> Vec<usize> {
    metrics
        .iter()
        .map(|m| {
            decimals(
                m,
                r.rows
                    .iter()
                    .filter(|x| x.metric == *m)
                    .filter_map(|x| x.est.mean),
            )
        })
        .collect()
}

type RowIndex<'a> = HashMap<(&'a str, &'a str, Interval), &'a Row>;

fn index_of(r: &Report) -> RowIndex<'_> {
    r.rows
        .iter()
        .map(|x| ((x.config.as_str(), x.metric.as_str(), x.interval), x))
        .collect()
}

/// A unit's name in tables: `0007 <factors>` or the group key; ` *` when
/// it has trials not done.
fn unit_label(u: &super::table::Unit) -> String {
    let mark = if u.complete { "" } else { " *" };
    if u.group.is_empty() {
        format!("{} {}{mark}", u.key, u.label)
    } else {
        format!("{}{mark}", u.key)
    }
}

/// The interval the summary shows: the final one, or where `--interval`
/// left it out, the latest one kept (`None`: no rows at all).
pub fn summary_interval(r: &Report) -> Option<Interval> {
    r.rows.iter().map(|x| x.interval).max_by_key(|i| match i {
        Interval::Final => usize::MAX,
        Interval::At(i) => *i,
    })
}

/// The summary table (one interval, [`summary_interval`]; every metric a
/// column) as text cells, shared by the Markdown and HTML reports.
#[derive(Clone, Debug)]
pub struct SummaryTable {
    /// The interval shown.
    pub at: Interval,
    /// Column names: `unit`, `n`, then the metrics.
    pub head: Vec<String>,
    /// One row per unit with a row at that interval: label, `n/trials`,
    /// then `mean [lo, hi]` per metric (`‡`: clipped to the bounds).
    pub rows: Vec<Vec<String>>,
}

impl SummaryTable {
    /// What the table shows, e.g. `final interval (x = 19 of 20)` or
    /// `interval x = 9 of 20`.
    pub fn title(&self, intervals: usize) -> String {
        match self.at {
            Interval::Final => format!(
                "final interval (x = {} of {intervals})",
                intervals.saturating_sub(1)
            ),
            Interval::At(i) => format!("interval x = {i} of {intervals}"),
        }
    }
}

/// The report's summary table.
pub fn summary_table(r: &Report) -> SummaryTable {
    let at = summary_interval(r).unwrap_or(Interval::Final);
    let metrics = metrics_of(r);
    let decs = decimals_of(r, &metrics);
    let index = index_of(r);
    let mut head = vec!["unit".to_string(), "n".to_string()];
    head.extend(metrics.iter().map(|m| m.to_string()));
    let mut rows = Vec::new();
    for u in &r.units {
        let cells: Vec<Option<&&Row>> = metrics
            .iter()
            .map(|m| index.get(&(u.key.as_str(), *m, at)))
            .collect();
        let Some(first) = cells.iter().flatten().next() else {
            continue;
        };
        let mut row = vec![unit_label(u), format!("{}/{}", first.est.n, first.trials)];
        for (x, d) in cells.iter().zip(&decs) {
            row.push(x.map(|x| cell(&x.est, x.clipped, *d)).unwrap_or_default());
        }
        rows.push(row);
    }
    SummaryTable { at, head, rows }
}

/// The line that says which swept axes a grouped report kept apart
/// ([`super::grouping`]), where it kept any.
pub fn kept_apart_note(r: &Report) -> Option<String> {
    if r.kept_apart.is_empty() {
        return None;
    }
    let (noun, pron) = if r.kept_apart.len() == 1 {
        ("axis", "its")
    } else {
        ("axes", "their")
    };
    Some(format!(
        "Not averaged over: the swept {noun} {} not named in --by; each of {pron} values is a group of its own (a report, like a figure, never averages over a swept parameter; docs/reports.md).",
        r.kept_apart.join(", ")
    ))
}

fn markdown(r: &Report) -> String {
    let mut s = String::new();
    let k = r.intervals;
    let _ = writeln!(s, "# Report: {}\n", r.grid);
    let _ = writeln!(s, "Source: {}.\n", r.source);
    let how = match &r.by {
        Some(by) => format!(
            "Grouped by {}: per trial, the mean over the group's configurations; then mean and 95 % CI (Student t, n − 1 d.o.f.) over trials",
            by.join(", ")
        ),
        None => "Per configuration: mean and 95 % CI (Student t, n − 1 d.o.f.) over trials".into(),
    };
    let _ = writeln!(
        s,
        "{how}. `‡` = the interval reached past the metric's bounds [0, 1] and was clipped to them (docs/reports.md); `—` = undefined (n < 2).\n"
    );
    if let Some(note) = kept_apart_note(r) {
        let _ = writeln!(s, "{note}\n");
    }
    if r.incomplete.is_empty() {
        let _ = writeln!(s, "All trials done.\n");
    } else {
        let list: Vec<String> = r
            .incomplete
            .iter()
            .map(|(k, d, t)| format!("{k} ({d}/{t})"))
            .collect();
        let _ = writeln!(
            s,
            "**Interrupted sweep**: {} configuration(s) incomplete (trials done/total): {}. Rows marked `*` include them; n counts only done trials.\n",
            r.incomplete.len(),
            list.join(", ")
        );
    }
    let metrics = metrics_of(r);
    let decs = decimals_of(r, &metrics);
    let index = index_of(r);
    let label = |u: &super::table::Unit| unit_label(u);
    // The summary: one interval, every metric a column.
    let table = summary_table(r);
    let _ = writeln!(
        s,
        "## Summary: {}\n\nmean [95 % CI]; n = trials done/total.\n",
        table.title(k)
    );
    let _ = writeln!(s, "| {} |", table.head.join(" | "));
    let _ = writeln!(s, "|{}", "---|".repeat(table.head.len()));
    for row in &table.rows {
        let _ = writeln!(s, "| {} |", row.join(" | "));
    }
    s.push('\n');
    if !r.details {
        let _ = writeln!(
            s,
            "Per-interval tables, interquartile means and probabilities of improvement: `--details`; every interval: `--format csv` or `json`.\n"
        );
        return s;
    }
    // The columns: a few intervals of every quarter and the final one;
    // where `--interval` chose, exactly the intervals it kept.
    let present: std::collections::HashSet<Interval> = r.rows.iter().map(|x| x.interval).collect();
    let with_final = present.contains(&Interval::Final);
    let kept: Vec<usize> = (0..k)
        .filter(|&i| present.contains(&Interval::At(i)))
        .collect();
    let shown: Vec<usize> = if kept.len() == k {
        md_intervals(k)
    } else {
        kept.into_iter()
            .filter(|&i| !(with_final && i + 1 == k))
            .collect()
    };
    let mut columns: Vec<Interval> = shown.iter().map(|&i| Interval::At(i)).collect();
    if with_final {
        columns.push(Interval::Final);
    }
    let _ = writeln!(s, "## Learning curves\n\nmean [95 % CI] at interval x of {k} (x = 0 is the first {} % of episodes).\n", 100.0 / k as f64);
    for (m, dec) in metrics.iter().zip(&decs) {
        let _ = writeln!(s, "### {m}\n");
        let mut head = String::from("| unit | n |");
        for c in &columns {
            let _ = match c {
                Interval::At(i) => write!(head, " x={i} |"),
                Interval::Final => write!(head, " final (x={}) |", k - 1),
            };
        }
        let _ = writeln!(s, "{head}");
        let _ = writeln!(s, "|{}", "---|".repeat(columns.len() + 2));
        for u in &r.units {
            let found: Vec<Option<&&Row>> = columns
                .iter()
                .map(|&iv| index.get(&(u.key.as_str(), *m, iv)))
                .collect();
            // n of the latest column the unit has.
            let Some(last) = found.iter().rev().flatten().next() else {
                continue;
            };
            let _ = write!(s, "| {} | {}/{} |", label(u), last.est.n, last.trials);
            for x in &found {
                let c = x.map(|x| cell(&x.est, x.clipped, *dec)).unwrap_or_default();
                let _ = write!(s, " {c} |");
            }
            s.push('\n');
        }
        s.push('\n');
    }
    rliable_md(r, &mut s);
    s
}

fn rliable_md(r: &Report, s: &mut String) {
    let iqm: Vec<&RliableRow> = r.rliable.iter().filter(|x| x.statistic == "iqm").collect();
    let poi: Vec<&RliableRow> = r.rliable.iter().filter(|x| x.statistic == "poi").collect();
    let (n, seed) = r.bootstrap;
    if !iqm.is_empty() {
        let _ = writeln!(
            s,
            "## Interquartile mean, final interval\n\nIQM over all done trials of the unit's configurations (each configuration a stratum); 95 % stratified-bootstrap percentile CI, {n} resamples, seed {seed} (Agarwal et al., NeurIPS 2021).\n"
        );
        let _ = writeln!(
            s,
            "| unit | metric | scores | IQM | 95 % CI |\n|---|---|---|---|---|"
        );
        for x in iqm {
            let mark = if x.complete { "" } else { " *" };
            let (v, lo, hi) = ci3(x);
            let _ = writeln!(
                s,
                "| {}{mark} | {} | {} | {v} | [{lo}, {hi}] |",
                x.config, x.metric, x.n
            );
        }
        s.push('\n');
    }
    if !poi.is_empty() {
        let _ = writeln!(
            s,
            "## Probability of improvement of RLC-Policy, final interval\n\nP(RLC-Policy > baseline): per pair of configurations equal but for exploration, the share of (RLC-Policy trial, baseline trial) pairs won (ties ½), averaged over pairs; 95 % stratified-bootstrap CI, {n} resamples, seed {seed}.\n"
        );
        if r.poi_ties > 0 {
            let _ = writeln!(
                s,
                "{} comparison(s) left out: every score of both sides is the same value (P = ½, CI [½, ½], no information).\n",
                r.poi_ties
            );
        }
        let _ = writeln!(s, "| group | metric | over | pairs | P(improvement) | 95 % CI |\n|---|---|---|---|---|---|");
        for x in poi {
            let mark = if x.complete { "" } else { " *" };
            let (v, lo, hi) = ci3(x);
            let _ = writeln!(
                s,
                "| {}{mark} | {} | {} | {} | {v} | [{lo}, {hi}] |",
                x.config,
                x.metric,
                x.versus.as_deref().unwrap_or(""),
                x.n
            );
        }
        s.push('\n');
    }
}

fn ci3(x: &RliableRow) -> (String, String, String) {
    match x.ci {
        Some(c) => (num(c.value), num(c.ci_low), num(c.ci_high)),
        None => ("—".into(), "—".into(), "—".into()),
    }
}
