//! `capfarm compare a.h5 b.h5`: per configuration present in both files
//! (matched by its attributes, not its id) and per metric and interval,
//! `mean(b) − mean(a)` with its 95 % Welch interval.

use super::format::{num, Format};
use super::load::Sweep;
use super::table::Interval;
use crate::stats::{welch_diff, Difference, LEVEL};
use crate::ReportError;
use serde_json::{json, Value};
use std::fmt::Write;

/// One difference.
#[derive(Clone, Debug)]
pub struct CompareRow {
    /// The configuration's factors, e.g. `navigation/q init=11 …`.
    pub config: String,
    /// Its id in `a`.
    pub id_a: String,
    /// Its id in `b`.
    pub id_b: String,
    /// Metric.
    pub metric: String,
    /// Interval.
    pub interval: Interval,
    /// Both configurations have every trial done.
    pub complete: bool,
    /// The difference and its interval.
    pub diff: Difference,
}

/// Every leaf of a TOML table as `a.b.c = value` (TOML text: a string
/// in quotes), sorted.
fn flatten(prefix: &str, v: &toml::Value, out: &mut Vec<(String, String)>) {
    flatten_with(prefix, v, out, &|v| v.to_string());
}

/// [`flatten`] with each leaf written by `text`.
fn flatten_with(
    prefix: &str,
    v: &toml::Value,
    out: &mut Vec<(String, String)>,
    text: &dyn Fn(&toml::Value) -> String,
) {
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten_with(&key, x, out, text);
            }
        }
        other => out.push((prefix.to_owned(), text(other))),
    }
}

/// A value as a configuration's extra-axis parameter is stored
/// (docs/results.md, `/configs/<id>` attributes): TOML text, a string without its quotes.
fn factor_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The parameters (the stored resolved grids, `grid_toml`) in which two
/// files differ, as `key: a vs b` (the grid's `name` aside); `None` where a
/// grid is not TOML.
pub fn parameter_differences(a: &Sweep, b: &Sweep) -> Option<Vec<String>> {
    let parse = |s: &Sweep| -> Option<Vec<(String, String)>> {
        let v: toml::Value = toml::from_str(&s.header.grid_toml).ok()?;
        let mut out = Vec::new();
        flatten("", &v, &mut out);
        out.retain(|(k, _)| k != "name");
        Some(out)
    };
    let (pa, pb) = (parse(a)?, parse(b)?);
    let mut keys: Vec<&String> = pa.iter().chain(&pb).map(|(k, _)| k).collect();
    keys.sort();
    keys.dedup();
    let get = |p: &[(String, String)], k: &str| {
        p.iter()
            .find(|(x, _)| x == k)
            .map(|(_, v)| v.clone())
            .unwrap_or_else(|| "(absent)".into())
    };
    Some(
        keys.into_iter()
            .filter_map(|k| {
                let (x, y) = (get(&pa, k), get(&pb, k));
                (x != y).then(|| format!("{k}: {x} vs {y}"))
            })
            .collect(),
    )
}

/// Compare two sweeps; an error where they share no configuration, where
/// their learning intervals differ (interval x would not mean the same
/// share of the episodes), or where their capabilities differ in name or
/// order (`true_capabilities` bit `i` and `belief_<capability>` would not
/// mean the same).
pub fn compare(a: &Sweep, b: &Sweep) -> Result<Vec<CompareRow>, ReportError> {
    if a.intervals != b.intervals {
        return Err(ReportError::Invalid(format!(
            "{} has {} learning intervals, {} has {}: interval x is not the same share of learning; compare files of one deploy.intervals",
            a.path.display(),
            a.intervals,
            b.path.display(),
            b.intervals
        )));
    }
    if a.capabilities != b.capabilities {
        return Err(ReportError::Invalid(format!(
            "{} has capabilities [{}], {} has [{}]: true_capabilities and the beliefs would not mean the same capability; compare files of the same capabilities in the same order",
            a.path.display(),
            a.capabilities.join(", "),
            b.path.display(),
            b.capabilities.join(", ")
        )));
    }
    let k = a.intervals;
    let metrics: Vec<String> = a
        .metric_names()
        .into_iter()
        .filter(|m| b.metric_names().contains(m))
        .collect();
    let (fa, fb) = (with_fixed_axes(a, b), with_fixed_axes(b, a));
    let mut rows = Vec::new();
    for (ca, ma) in a.configs.iter().zip(&fa) {
        let Some(cb) = b
            .configs
            .iter()
            .zip(&fb)
            .find(|(_, mb)| mb.same_factors(ma))
            .map(|(cb, _)| cb)
        else {
            continue;
        };
        for m in &metrics {
            let (Some(ma), Some(mb)) = (ca.metric(m), cb.metric(m)) else {
                continue;
            };
            for interval in Interval::all(k) {
                let i = interval.index(k);
                rows.push(CompareRow {
                    config: ca.meta.describe(),
                    id_a: ca.key(),
                    id_b: cb.key(),
                    metric: m.clone(),
                    interval,
                    complete: ca.is_complete() && cb.is_complete(),
                    diff: welch_diff(&ma.column(i), &mb.column(i), LEVEL),
                });
            }
        }
    }
    if rows.is_empty() {
        let factors = crate::store::factor_names(fa.iter().chain(&fb));
        return Err(ReportError::Invalid(format!(
            "{} and {} share no configuration (matched by {})",
            a.path.display(),
            b.path.display(),
            factors.join(", ")
        )));
    }
    Ok(rows)
}

/// `s`'s configurations, each with the value its grid fixes for every
/// extra axis (docs/grids.md) that only `other` sweeps: a file run at
/// `deploy.kappa = 0.5` matches the `deploy.kappa=0.5` configurations of a
/// file that sweeps it.
fn with_fixed_axes(s: &Sweep, other: &Sweep) -> Vec<crate::store::ConfigMeta> {
    let fixed: Vec<(String, String)> = toml::from_str::<toml::Value>(&s.header.grid_toml)
        .map(|v| {
            let mut out = Vec::new();
            flatten_with("", &v, &mut out, &factor_text);
            out
        })
        .unwrap_or_default();
    let axes = crate::store::factor_names(other.configs.iter().map(|c| &c.meta));
    s.configs
        .iter()
        .map(|c| {
            let mut meta = c.meta.clone();
            for key in &axes[crate::store::FACTORS.len()..] {
                if meta.params.iter().all(|(k, _)| k != key) {
                    if let Some((_, v)) = fixed.iter().find(|(k, _)| k == key) {
                        meta.params.push((key.clone(), v.clone()));
                    }
                }
            }
            meta
        })
        .collect()
}

fn jn(v: Option<f64>) -> Value {
    v.filter(|x| x.is_finite())
        .map(Value::from)
        .unwrap_or(Value::Null)
}

fn cn(v: Option<f64>) -> String {
    v.filter(|x| x.is_finite())
        .map(|x| x.to_string())
        .unwrap_or_default()
}

/// The comparison in `format` (Markdown shows the final interval; CSV and
/// JSON every interval).
pub fn render(rows: &[CompareRow], a: &Sweep, b: &Sweep, format: Format) -> String {
    match format {
        Format::Json => {
            let v: Vec<Value> = rows
                .iter()
                .map(|r| {
                    json!({
                        "config": r.config, "id_a": r.id_a, "id_b": r.id_b,
                        "metric": r.metric, "interval": r.interval.to_json(),
                        "complete": r.complete,
                        "n_a": r.diff.n_a, "n_b": r.diff.n_b,
                        "mean_a": jn(r.diff.mean_a), "mean_b": jn(r.diff.mean_b),
                        "diff": jn(r.diff.diff), "ci_low": jn(r.diff.ci_low),
                        "ci_high": jn(r.diff.ci_high), "dof": jn(r.diff.dof),
                    })
                })
                .collect();
            serde_json::to_string_pretty(&v).unwrap_or_default() + "\n"
        }
        Format::Csv => {
            let mut s = String::from("config,id_a,id_b,metric,interval,complete,n_a,n_b,mean_a,mean_b,diff,ci_low,ci_high,dof\n");
            for r in rows {
                let d = &r.diff;
                let _ = writeln!(
                    s,
                    "\"{}\",{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    r.config,
                    r.id_a,
                    r.id_b,
                    r.metric,
                    r.interval,
                    r.complete,
                    d.n_a,
                    d.n_b,
                    cn(d.mean_a),
                    cn(d.mean_b),
                    cn(d.diff),
                    cn(d.ci_low),
                    cn(d.ci_high),
                    cn(d.dof)
                );
            }
            s
        }
        Format::Md => {
            let mut s = format!(
                "# Compare\n\na = {}, b = {}. Per shared configuration (matched by its factors): mean(b) − mean(a) in the final interval, 95 % Welch CI. `*` = a side has trials not done; `—` = undefined (n < 2).\n\n",
                a.path.display(),
                b.path.display()
            );
            match parameter_differences(a, b) {
                Some(d) if d.is_empty() => s.push_str("Parameters: the same in both files.\n\n"),
                Some(d) => {
                    let _ = writeln!(s, "**Parameters differ** ({}):\n", d.len());
                    for x in d {
                        let _ = writeln!(s, "* {x}");
                    }
                    s.push('\n');
                }
                None => s.push_str("Parameters: not comparable (a stored grid is not TOML).\n\n"),
            }
            s.push_str("| configuration (ids a/b) | metric | n a/b | mean a | mean b | b − a | 95 % CI |\n|---|---|---|---|---|---|---|\n");
            for r in rows.iter().filter(|r| r.interval == Interval::Final) {
                let d = &r.diff;
                let o = |v: Option<f64>| v.map(num).unwrap_or_else(|| "—".into());
                let _ = writeln!(
                    s,
                    "| {} ({}/{}){} | {} | {}/{} | {} | {} | {} | [{}, {}] |",
                    r.config,
                    r.id_a,
                    r.id_b,
                    if r.complete { "" } else { " *" },
                    r.metric,
                    d.n_a,
                    d.n_b,
                    o(d.mean_a),
                    o(d.mean_b),
                    o(d.diff),
                    o(d.ci_low),
                    o(d.ci_high)
                );
            }
            s
        }
    }
}
