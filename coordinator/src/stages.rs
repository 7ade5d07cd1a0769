//! The stages before deployment: pre-training (thesis §4.5.2) and sampling
//! (§4.5.3), each computed once per task definition and cached, and the
//! assembly of the deployment tables (log-policies at the deployment τ).

use crate::grid::Grid;
use anyhow::Result;
use capfarm_method::pretrain::{build_tables, pretrain_all, sample_all, SampleCounts};
use capfarm_method::seed::fnv1a;
use capfarm_method::tables::TableDims;
use capfarm_method::PolicyTables;
use capfarm_tasks::manipulation::PlanCache;
use capfarm_tasks::task_def::WithEnv;
use capfarm_tasks::Env;
use capfarm_worker::DEFAULT_LOCAL_CAPACITY;
use std::sync::Arc;
use std::time::Instant;

/// Bump when pre-training's code changes what it computes.
pub const PRETRAIN_CODE_VERSION: u32 = 1;
/// Bump when sampling's code changes what it computes.
pub const SAMPLING_CODE_VERSION: u32 = 1;

/// Cache keys of a grid's stages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StageKeys {
    /// Hash of task, map, pre-training parameters, seed, code version.
    pub pretrain: String,
    /// Hash of the pre-training key, sampling parameters, code version.
    pub sampling: String,
}

impl StageKeys {
    /// The keys of `grid`'s stages.
    pub fn of(grid: &Grid) -> StageKeys {
        let task = serde_json::to_string(&grid.task).expect("task serialises");
        let pre = serde_json::to_string(&grid.pretrain).expect("params serialise");
        let pretrain = format!(
            "{:016x}",
            fnv1a(&format!(
                "pretrain v{PRETRAIN_CODE_VERSION}\0{task}\0{pre}\0{}",
                grid.seed
            ))
        );
        let samp = serde_json::to_string(&grid.sampling).expect("params serialise");
        let sampling = format!(
            "{:016x}",
            fnv1a(&format!(
                "sampling v{SAMPLING_CODE_VERSION}\0{pretrain}\0{samp}"
            ))
        );
        StageKeys { pretrain, sampling }
    }
}

/// What the stages produced, and where it came from.
pub struct Prepared {
    /// The deployment tables.
    pub tables: PolicyTables,
    /// Whether pre-training came from the cache.
    pub pretrain_cached: bool,
    /// Whether sampling came from the cache.
    pub sampling_cached: bool,
    /// Seconds spent computing (not loading).
    pub compute_secs: f64,
}

/// Runs (or loads) the stages of `grid` and assembles its tables; a task
/// that plans uses a fresh in-process plan cache.
pub fn prepare(grid: &Grid, cache: &mut dyn StageCache) -> Result<Prepared> {
    prepare_with(
        grid,
        cache,
        &Arc::new(PlanCache::in_process(DEFAULT_LOCAL_CAPACITY)),
    )
}

/// [`prepare`] with the plan cache `plans` (of tasks that plan; the
/// stages' numbers do not depend on it).
pub fn prepare_with(
    grid: &Grid,
    cache: &mut dyn StageCache,
    plans: &Arc<PlanCache>,
) -> Result<Prepared> {
    grid.task
        .with_env(plans, Stages { grid, cache })
        .map_err(anyhow::Error::msg)?
}

/// The stages as work generic over the task's environment type.
struct Stages<'a> {
    grid: &'a Grid,
    cache: &'a mut dyn StageCache,
}

impl WithEnv for Stages<'_> {
    type Output = Result<Prepared>;

    fn run<E: Env + Send, F: Fn() -> E + Sync>(self, make_env: F) -> Result<Prepared> {
        let Stages { grid, cache } = self;
        let keys = StageKeys::of(grid);
        let env = make_env();
        let dims = TableDims {
            n_states: env.n_states(),
            n_actions: env.n_actions(),
            n_caps: env.n_capabilities(),
        };
        let started = Instant::now();
        let (q, pretrain_cached) = match cache.load_q(&keys.pretrain, dims)? {
            Some(q) => (q, true),
            None => {
                let (q, _) = pretrain_all(&make_env, &grid.pretrain, grid.seed);
                cache.save_q(&keys.pretrain, dims, &q, grid)?;
                (q, false)
            }
        };
        let (counts, sampling_cached) = match cache.load_counts(&keys.sampling, dims)? {
            Some(c) => (c, true),
            None => {
                let c = sample_all(&make_env, &q, &grid.sampling, grid.seed);
                cache.save_counts(&keys.sampling, dims, &c, grid)?;
                (c, false)
            }
        };
        let compute_secs = started.elapsed().as_secs_f64();
        let tables = build_tables(dims, &q, &counts, grid.sampling.laplace, grid.deploy.tau);
        Ok(Prepared {
            tables,
            pretrain_cached,
            sampling_cached,
            compute_secs,
        })
    }
}

/// Where stage outputs are kept between runs.
pub trait StageCache {
    /// Pre-trained Q-tables `[K+1][S][A]` under `key`, if cached.
    fn load_q(&mut self, key: &str, dims: TableDims) -> Result<Option<Vec<f32>>>;
    /// Keeps pre-trained Q-tables.
    fn save_q(&mut self, key: &str, dims: TableDims, q: &[f32], grid: &Grid) -> Result<()>;
    /// Sampling counts under `key`, if cached.
    fn load_counts(&mut self, key: &str, dims: TableDims) -> Result<Option<SampleCounts>>;
    /// Keeps sampling counts.
    fn save_counts(
        &mut self,
        key: &str,
        dims: TableDims,
        c: &SampleCounts,
        grid: &Grid,
    ) -> Result<()>;
}
