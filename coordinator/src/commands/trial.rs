//! `capfarm trial`: run one unit in this process.

use super::GridSource;
use crate::exit::BadInput;
use crate::out::outln;
use crate::stages;
use anyhow::{anyhow, Result};
use capfarm_worker::{PlanCacheChoice, UnitRunner};
use clap::Args;
use serde_json::json;
use std::sync::Arc;

/// Arguments of `capfarm trial`.
#[derive(Args, Debug)]
pub struct TrialArgs {
    #[command(flatten)]
    source: GridSource,
    /// Configuration id (see `capfarm grid`).
    #[arg(long)]
    config: usize,
    /// Trial number.
    #[arg(long, default_value_t = 0)]
    trial: usize,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Where motion plans come from (tasks that plan): `off`, `memory` or
    /// `redis://[user:password@]host:port/db`. Never changes results.
    #[arg(long, value_name = "off|memory|redis://...", default_value = "memory", value_parser = PlanCacheChoice::parse)]
    plan_cache: PlanCacheChoice,
    /// The Zarr store of pre-trained tables (computed once, then reused).
    #[arg(long, default_value = "runs/policies.zarr")]
    store: std::path::PathBuf,
}

/// Runs `capfarm trial`.
pub fn run(a: &TrialArgs) -> Result<()> {
    let g = a.source.load()?;
    let c = g.config(a.config).map_err(BadInput::wrap)?.clone();
    if a.trial >= g.trials {
        return Err(BadInput::wrap(anyhow!(
            "--trial {} is out of range: grid `{}` has trials 0..={}",
            a.trial,
            g.name,
            g.trials - 1
        )));
    }
    let plans = g.task.uses_plan_cache();
    if plans {
        capfarm_worker::init_warnings();
    }
    let (choice, cache) = crate::farm_setup::plan_cache(&g, &a.plan_cache)?;
    super::ensure_parent(&a.store)?;
    let mut store = crate::stage_store::ZarrCache::open(&a.store)?;
    // The block a sweep publishes (tables, and DQN weights), so the unit
    // runs exactly as in a worker.
    let part = g.at_variant(c.variant);
    let prepared = stages::prepare_block(&part, &mut store, &cache)?;
    let plan = capfarm_worker::SweepPlan {
        task: part.task.clone(),
        dims: prepared.dims,
        specs: g.configs.iter().map(|c| g.spec(c)).collect(),
        dqn: prepared.dqn,
    };
    let seed = g.unit_seed(&c, a.trial);
    let runner = UnitRunner::new(&plan, Arc::clone(&cache)).map_err(|e| anyhow!("{e}"))?;
    let out = runner
        .run_block(&prepared.block, c.id, seed)
        .map_err(|e| anyhow!("{e}"))?;
    let cache_line = plans.then(|| super::sweep::describe_stats(&choice, &cache.stats()));
    let n = g.capabilities.len();
    let finals = out.final_beliefs(n);
    let mean_last = mean_return_last_interval(&g, &out);
    if a.json {
        let mut v = super::grid::config_json(&g, c.id);
        let o = v.as_object_mut().expect("object");
        o.insert("trial".into(), json!(a.trial));
        o.insert("seed".into(), json!(seed));
        o.insert(
            "final_beliefs".into(),
            g.capabilities
                .iter()
                .zip(finals)
                .map(|(n, &b)| (n.clone(), json!(b)))
                .collect::<serde_json::Map<_, _>>()
                .into(),
        );
        o.insert("mean_return_last_interval".into(), json!(mean_last));
        o.insert("episodes".into(), json!(out.returns.len()));
        o.insert("env_steps".into(), json!(out.env_steps));
        for (k, v) in [
            ("accuracy", &out.accuracy),
            ("precision", &out.precision),
            ("recall", &out.recall),
            ("hamming", &out.hamming),
        ] {
            o.insert(k.into(), json!(v));
        }
        if plans {
            o.insert("plan_cache".into(), json!(cache.stats()));
        }
        outln!("{}", serde_json::to_string(&v)?);
    } else {
        outln!(
            "{} config {} (init {}, caps {}, {}, {}) trial {} seed {seed:#x}",
            g.name,
            c.id,
            c.init_name,
            crate::grid::combination_name(c.true_capabilities, n),
            c.estimator.name(),
            c.exploration.name(),
            a.trial
        );
        outln!(
            "  episodes {}  env steps {}  mean return (last interval) {mean_last:.2}",
            out.returns.len(),
            out.env_steps
        );
        for (name, b) in g.capabilities.iter().zip(finals) {
            outln!("  belief {name} = {b:.4}");
        }
        outln!(
            "  accuracy per interval: {}",
            out.accuracy
                .iter()
                .map(|x| format!("{x:.2}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
        if let Some(line) = cache_line {
            outln!("  {line}");
        }
    }
    Ok(())
}

/// The mean return of the last learning interval, as the report reads it:
/// the last share of the episodes, or for DQN (intervals of steps,
/// docs/dqn.md) of the episodes that end in the last share of the steps
/// (NaN where none does).
fn mean_return_last_interval(g: &crate::grid::Grid, out: &capfarm_method::TrialOutput) -> f64 {
    let k = g.deploy.intervals;
    #[cfg(feature = "dqn")]
    if matches!(g.algo, crate::grid::Algo::Dqn(_)) {
        let returns: Vec<f64> = out.returns.iter().map(|&r| r as f64).collect();
        let ends: Vec<u64> = out
            .steps
            .iter()
            .scan(0u64, |t, &s| {
                *t += s as u64;
                Some(*t)
            })
            .collect();
        let means = capfarm_dqn::trial::interval_means_by_steps(&returns, &ends, out.env_steps, k);
        return means.last().map_or(f64::NAN, |&m| m as f64);
    }
    let last = capfarm_method::metrics::interval_range(k - 1, k, out.returns.len());
    out.returns[last.clone()]
        .iter()
        .map(|&r| r as f64)
        .sum::<f64>()
        / last.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use crate::stages;
    use capfarm_method::seed::fnv1a;
    use capfarm_worker::{PlanCacheChoice, SweepPlan, UnitRunner, UNIT_CODE_VERSION};
    use std::sync::Arc;

    /// What units compute on small grids of every task model, pinned to
    /// [`UNIT_CODE_VERSION`], which a results file records: a change in
    /// the deployment (trial, estimators, exploration, metrics) or in a
    /// task's environment fails here until the version is bumped and the
    /// new fingerprint recorded, so that no file is continued by code that
    /// computes its units otherwise. The DQN trial is versioned by the
    /// same constant but not fingerprinted here: libtorch's kernels differ
    /// by CPU, and DQN trajectories with them.
    const UNITS_FINGERPRINT: (u32, u64) = (UNIT_CODE_VERSION, 0x3352_0689_c476_cee1);

    #[test]
    fn what_a_unit_computes_is_pinned_to_the_unit_code_version() {
        // Every third configuration (every estimator, exploration and
        // init appear), two trials each.
        // navigation_q with the collaborators it had when the fingerprint
        // was recorded (a grid's choice, not the code's).
        let cases: [(&str, &[&str]); 3] = [
            (
                "navigation_q.toml",
                &[
                    "pretrain.episodes=2000",
                    "sampling.episodes=200",
                    "deploy.episodes=40",
                    "pretrain.random_capabilities=uniform",
                ],
            ),
            (
                "manipulation_q.toml",
                &[
                    "pretrain.episodes=300",
                    "sampling.episodes=30",
                    "deploy.episodes=60",
                ],
            ),
            (
                "scavenger_q_wide.toml",
                &[
                    "pretrain.episodes=400",
                    "sampling.episodes=40",
                    "deploy.episodes=20",
                ],
            ),
        ];
        let dir = std::env::temp_dir().join(format!("capfarm-unit-print-{}", std::process::id()));
        let mut bits = String::new();
        for (grid, sets) in cases {
            let (g, mut store) = stages::small_grid(grid, sets, &dir);
            let cache = Arc::new(PlanCacheChoice::Memory.connect(g.task.name()).unwrap());
            let prepared = stages::prepare_block(&g, &mut store, &cache).unwrap();
            let plan = SweepPlan {
                task: g.task.clone(),
                dims: prepared.dims,
                specs: g.configs.iter().map(|c| g.spec(c)).collect(),
                dqn: prepared.dqn,
            };
            let runner = UnitRunner::new(&plan, cache).unwrap();
            for c in g.configs.iter().step_by(3) {
                for trial in 0..2 {
                    let seed = g.unit_seed(c, trial);
                    let o = runner.run_block(&prepared.block, c.id, seed).unwrap();
                    let floats = [
                        &o.returns,
                        &o.beliefs,
                        &o.accuracy,
                        &o.precision,
                        &o.recall,
                        &o.hamming,
                    ];
                    for v in floats.into_iter().flatten() {
                        bits.push_str(&format!("{:08x}", v.to_bits()));
                    }
                    for s in &o.steps {
                        bits.push_str(&format!("{s:x},"));
                    }
                    let counts = [o.env_steps, o.estimator_updates, o.estimated_steps];
                    bits.push_str(&format!("{counts:?}"));
                }
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
        let got = (UNIT_CODE_VERSION, fnv1a(&bits));
        assert_eq!(
            got, UNITS_FINGERPRINT,
            "units compute something else: bump capfarm_worker::UNIT_CODE_VERSION and record {:#018x}",
            got.1
        );
    }
}
