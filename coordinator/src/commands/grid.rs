//! `capfarm grid`: list a grid's configurations.

use super::GridSource;
use crate::grid::{combination_name, value_text, Grid};
use crate::out::outln;
use anyhow::Result;
use clap::Args;
use serde_json::{json, Value};

/// Arguments of `capfarm grid`.
#[derive(Args, Debug)]
pub struct GridArgs {
    #[command(flatten)]
    source: GridSource,
    /// Print only the number of configurations.
    #[arg(long, conflicts_with = "json")]
    count: bool,
    /// Print a JSON array.
    #[arg(long)]
    json: bool,
}

/// The configuration as JSON (names of the grid file; an extra axis by
/// its dotted key, e.g. `"deploy.kappa": 0.3`).
pub fn config_json(g: &Grid, id: usize) -> Value {
    let c = &g.configs[id];
    let caps: serde_json::Map<String, Value> = g
        .capabilities
        .iter()
        .enumerate()
        .map(|(i, n)| (n.clone(), json!((c.true_capabilities >> i) & 1)))
        .collect();
    let mut v = json!({
        "id": c.id,
        "init_policy": c.init_name,
        "true_capabilities": caps,
        "estimator": c.estimator.name(),
        "exploration": c.exploration.name(),
    });
    let o = v.as_object_mut().expect("an object");
    for (k, x) in g.params(c) {
        o.insert(k.clone(), serde_json::to_value(x).unwrap_or(Value::Null));
    }
    v
}

/// Runs `capfarm grid`.
pub fn run(a: &GridArgs) -> Result<()> {
    let g = a.source.load()?;
    if a.count {
        outln!("{}", g.configs.len());
    } else if a.json {
        let all: Vec<Value> = (0..g.configs.len()).map(|i| config_json(&g, i)).collect();
        outln!("{}", serde_json::to_string_pretty(&all)?);
    } else {
        outln!(
            "{} — {} configurations × {} trials",
            g.name,
            g.configs.len(),
            g.trials
        );
        let extra: String = g.axes.iter().map(|a| format!("  {}", a.key)).collect();
        let head = format!(
            "{:>4}  {:<8} {:<6} {:<13} {:<11}{extra}",
            "id", "init", "caps", "estimator", "exploration"
        );
        outln!("{}", head.trim_end());
        for c in &g.configs {
            let values: String = g
                .params(c)
                .iter()
                .map(|(k, v)| format!("  {:<w$}", value_text(v), w = k.len()))
                .collect();
            let row = format!(
                "{:>4}  {:<8} {:<6} {:<13} {:<11}{values}",
                c.id,
                c.init_name,
                combination_name(c.true_capabilities, g.capabilities.len()),
                c.estimator.name(),
                c.exploration.name()
            );
            outln!("{}", row.trim_end());
        }
        outln!("capabilities (bit order): {}", g.capabilities.join(", "));
    }
    Ok(())
}
