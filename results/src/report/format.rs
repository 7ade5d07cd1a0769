//! Writing a report as Markdown (readable tables), CSV or JSON.

use super::rliable::RliableRow;
use super::table::{Interval, Row};
use super::Report;
use serde_json::{json, Value};
use std::fmt::Write;

/// Output formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Markdown tables (the default).
    Md,
    /// Comma-separated values, one row per line.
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

fn opt(v: Option<f64>) -> String {
    v.map(num).unwrap_or_else(|| "—".into())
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

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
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

fn csv(r: &Report) -> String {
    let mut s = String::from(
        "statistic,config,metric,interval,versus,n,trials,complete,mean,value,ci_low,ci_high\n",
    );
    for row in &r.rows {
        let _ = writeln!(
            s,
            "mean,{},{},{},,{},{},{},{},,{},{}",
            csv_field(&row.config),
            row.metric,
            row.interval,
            row.est.n,
            row.trials,
            row.complete,
            csv_num(row.est.mean),
            csv_num(row.est.ci_low),
            csv_num(row.est.ci_high)
        );
    }
    for row in &r.rliable {
        let _ = writeln!(
            s,
            "{},{},{},final,{},{},,{},,{},{},{}",
            row.statistic,
            csv_field(&row.config),
            row.metric,
            row.versus.as_deref().unwrap_or(""),
            row.n,
            row.complete,
            csv_num(row.ci.map(|c| c.value)),
            csv_num(row.ci.map(|c| c.ci_low)),
            csv_num(row.ci.map(|c| c.ci_high))
        );
    }
    s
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

fn markdown(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Report: {}\n", r.grid);
    let _ = writeln!(s, "Source: {}.\n", r.source);
    match &r.by {
        Some(by) => {
            let _ = writeln!(
                s,
                "Grouped by {}: per trial, the mean over the group's configurations; then mean and 95 % CI (Student t, n − 1 d.o.f.) over trials.\n",
                by.join(", ")
            );
        }
        None => {
            let _ = writeln!(
                s,
                "Per configuration: mean and 95 % CI (Student t, n − 1 d.o.f.) over trials.\n"
            );
        }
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
    let k = r.intervals;
    let shown = md_intervals(k);
    let _ = writeln!(s, "Cells: mean ± half-width of the 95 % CI at interval x of {k} (x = 0 is the first {} % of episodes); `—` = undefined (n < 2). CSV and JSON list all {k} intervals.\n", 100.0 / k as f64);
    let metrics: Vec<&str> = {
        let mut m: Vec<&str> = Vec::new();
        for row in &r.rows {
            if !m.contains(&row.metric.as_str()) {
                m.push(&row.metric);
            }
        }
        m
    };
    for m in metrics {
        let _ = writeln!(s, "## {m}\n");
        let mut head = String::from("| unit | n |");
        for i in &shown {
            let _ = write!(head, " x={i} |");
        }
        let _ = write!(head, " final (x={}) | 95 % CI (final) |", k - 1);
        let _ = writeln!(s, "{head}");
        let _ = writeln!(s, "|{}", "---|".repeat(shown.len() + 4));
        for u in &r.units {
            let find = |iv: Interval| {
                r.rows
                    .iter()
                    .find(|x| x.config == u.key && x.metric == m && x.interval == iv)
            };
            let Some(fin) = find(Interval::Final) else {
                continue;
            };
            let mark = if u.complete { "" } else { " *" };
            let label = if u.group.is_empty() {
                format!("{} {}", u.key, u.label)
            } else {
                u.key.clone()
            };
            let _ = write!(s, "| {label}{mark} | {}/{} |", fin.est.n, fin.trials);
            for &i in &shown {
                let cell = find(Interval::At(i))
                    .map(|x| pm(&x.est))
                    .unwrap_or_default();
                let _ = write!(s, " {cell} |");
            }
            let _ = writeln!(
                s,
                " {} | [{}, {}] |",
                pm(&fin.est),
                opt(fin.est.ci_low),
                opt(fin.est.ci_high)
            );
        }
        s.push('\n');
    }
    rliable_md(r, &mut s);
    s
}

fn pm(e: &crate::stats::Estimate) -> String {
    match (e.mean, e.half_width()) {
        (Some(m), Some(h)) => format!("{} ± {}", num(m), num(h)),
        (Some(m), None) => format!("{} ± —", num(m)),
        _ => "—".into(),
    }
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
