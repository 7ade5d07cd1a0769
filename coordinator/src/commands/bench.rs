//! `capfarm bench`: benchmarks (speed goals are measured here, never
//! asserted in tests).

use crate::grid::Grid;
use crate::out::outln;
use crate::stages;
use anyhow::{anyhow, Result};
use capfarm_method::{run_trial, Estimator, Exploration, InitPolicy};
use clap::{Args, ValueEnum};
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// What to measure.
#[derive(ValueEnum, Clone, Copy, Debug)]
pub enum Target {
    /// The deployment loop (env step + Q update + estimation), one core.
    Navigation,
    /// The same loop on the Scavenger Hunt (4 capabilities, 16
    /// combinations; give `--grid configs/scavenger_q_wide.toml`).
    Scavenger,
    /// The farm: full sweep, 1 vs 2 workers, PSS on a large map, per-unit
    /// overhead (`--only` picks parts).
    Farm,
    /// A whole manipulation sweep with the plan cache off / memory / Redis, side by side, and hit rates.
    PlanCache,
    /// DQN updates/s of both networks at batch 2048, deployment env steps/s,
    /// projected grid wall times (feature `dqn`).
    #[cfg(feature = "dqn")]
    Dqn,
    /// Fault injection: a sweep SIGKILLed `--kills` times at random
    /// moments (stages and checkpoints included) and resumed; the results
    /// must equal an uninterrupted sweep bit for bit.
    Soak,
    /// The cluster paths next to the local farm: `capfarm submit --slurm`
    /// (`--bench-slurm`) and `capfarm sweep --queue` (`--bench-queue URL`);
    /// units/s, time to the first result, per-unit overhead.
    Cluster,
}

/// Arguments of `capfarm bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// What to measure.
    target: Target,
    /// The grid whose task and parameters are used.
    #[arg(long, default_value = "configs/navigation_q.toml")]
    grid: PathBuf,
    /// Override grid values (`--set key=value`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Deployment episodes per measured trial.
    #[arg(long, default_value_t = 3000)]
    episodes: usize,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// The Zarr store of pre-trained tables (computed once, then reused).
    #[arg(long, default_value = "runs/policies.zarr")]
    store: PathBuf,
    #[command(flatten)]
    farm: super::bench_farm::FarmArgs,
    #[cfg(feature = "dqn")]
    #[command(flatten)]
    dqn: super::bench_dqn::DqnBenchArgs,
    #[command(flatten)]
    soak: super::bench_soak::SoakArgs,
    #[command(flatten)]
    cluster: super::bench_cluster::ClusterBenchArgs,
}

/// The soak's schedule when no `--set` is given: all 108 navigation
/// configurations, 4 trials, short stages (a few seconds per sweep).
const SOAK_SETS: &[&str] = &[
    "trials=4",
    "deploy.episodes=4000",
    "pretrain.episodes=30000",
    "sampling.episodes=3000",
];

/// Runs `capfarm bench`.
pub fn run(a: &BenchArgs) -> Result<()> {
    match a.target {
        Target::Navigation | Target::Scavenger => navigation(a),
        Target::Farm => super::bench_farm::run(&a.grid, &a.sets, a.json, &a.farm),
        Target::PlanCache => super::bench_plan_cache::run(&a.grid, &a.sets, None, a.json),
        #[cfg(feature = "dqn")]
        Target::Dqn => super::bench_dqn::run(&a.grid, &a.sets, a.json, &a.dqn),
        Target::Soak => {
            let sets: Vec<String> = if a.sets.is_empty() {
                SOAK_SETS.iter().map(|s| s.to_string()).collect()
            } else {
                a.sets.clone()
            };
            super::bench_soak::run(&a.grid, &sets, &a.soak, a.json)
        }
        Target::Cluster => {
            super::bench_cluster::run(&a.grid, &a.sets, &a.store, a.json, &a.cluster)
        }
    }
}

fn navigation(a: &BenchArgs) -> Result<()> {
    let g = Grid::load(&a.grid, &a.sets)?;
    super::ensure_parent(&a.store)?;
    let tables = stages::prepare(&g, &mut crate::stage_store::ZarrCache::open(&a.store)?)?;
    let view = tables.view();
    let mut rates = serde_json::Map::new();
    for &est in Estimator::ALL {
        let config = g
            .configs
            .iter()
            .find(|c| {
                c.estimator == est
                    && c.exploration == Exploration::RlcPolicy
                    && c.init_policy == InitPolicy::Random
            })
            .or_else(|| g.configs.iter().find(|c| c.estimator == est))
            .ok_or_else(|| {
                anyhow!(
                    "grid `{}` has no configuration with estimator {}",
                    g.name,
                    est.name()
                )
            })?;
        let mut spec = g.spec(config);
        spec.deploy.episodes = a.episodes;
        let best = match a.target {
            Target::Scavenger => best_rate(g.task.scavenger(), &view, &spec)?,
            _ => best_rate(g.task.navigation(), &view, &spec)?,
        };
        if !a.json {
            outln!(
                "{:<13} {:>8.2} M env steps/s (one core)",
                est.name(),
                best / 1e6
            );
        }
        rates.insert(est.name().into(), json!(best));
    }
    if a.json {
        outln!("{}", json!({ "steps_per_sec": rates }));
    }
    Ok(())
}

/// Env steps per second of one trial: a warm-up, then the best of three.
fn best_rate<E: capfarm_tasks::Env>(
    env: Result<E, capfarm_tasks::ParamError>,
    view: &capfarm_method::TablesView<'_>,
    spec: &capfarm_method::TrialSpec,
) -> Result<f64> {
    let mut env = env.map_err(|e| anyhow!(e))?;
    run_trial(&mut env, view, spec, 1);
    let mut best = 0f64;
    for rep in 0..3 {
        let t = Instant::now();
        let out = run_trial(&mut env, view, spec, 2 + rep);
        best = best.max(out.env_steps as f64 / t.elapsed().as_secs_f64());
    }
    Ok(best)
}

/// Every dataset of every configuration of the results file at `path`, as
/// raw bits: what the benchmarks compare to find a determinism bug.
pub fn result_bits(path: &std::path::Path) -> Result<Vec<capfarm_results::DatasetBits>> {
    capfarm_results::ResultsFile::open(path)
        .and_then(|f| f.all_bits())
        .map_err(|e| anyhow!("{}: {e}", path.display()))
}
