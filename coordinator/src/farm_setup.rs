//! What a sweep's pool needs from the rest of the coordinator, in one
//! place for the local sweep, the queue sweep and a cluster node's farm:
//! the plan cache, the stages and the worker header naming the plan, the
//! tables written into shared memory, and the results as the results file
//! stores them. (`crate::farm` itself knows only the worker crate: the
//! worker's tests compile it.)

use crate::farm::{self, PoolOptions, WorkerHeader, WorkerPool};
use crate::grid::Grid;
use crate::stages::{self, StageCache, Staged};
use anyhow::anyhow;
use capfarm_method::TrialSpec;
use capfarm_results::{ChunkLayout, EncodedUnit};
use capfarm_tasks::manipulation::PlanCache;
use capfarm_worker::wire::UnitResult;
use capfarm_worker::{PlanCacheChoice, SweepPlan};
use std::path::PathBuf;
use std::sync::Arc;

/// The plan cache of a sweep of `grid`: `wanted` when its task plans
/// (manipulation), none otherwise, connected, so that an unreachable Redis
/// is one line before anything is written.
pub fn plan_cache(
    grid: &Grid,
    wanted: &PlanCacheChoice,
) -> anyhow::Result<(PlanCacheChoice, Arc<PlanCache>)> {
    let choice = if grid.task.uses_plan_cache() {
        wanted.clone()
    } else {
        PlanCacheChoice::Off
    };
    let cache = choice
        .connect(grid.task.name())
        .map_err(|e| anyhow!("{e}"))?;
    Ok((choice, Arc::new(cache)))
}

/// What the workers of a pool need besides the plan.
pub struct WorkerSide {
    /// How they reach the plan cache (no password: docs/reliability.md).
    pub plan_cache: PlanCacheChoice,
    /// Where they keep their plan-cache statistics.
    pub stats_dir: Option<PathBuf>,
    /// The results file's chunk layout: workers encode their own series.
    pub chunks: ChunkLayout,
}

/// Runs (or finds cached) the stages of `part` (a sweep, or the variant
/// of its extra axes one pool serves, docs/grids.md), gives back the memory
/// they left freed, and names the plan the workers run: `specs` holds every
/// configuration of the whole sweep (units name configurations by id).
/// The tables are not assembled yet: [`start_staged`] writes them.
pub fn stage(
    part: &Grid,
    specs: Vec<TrialSpec>,
    cache: &mut dyn StageCache,
    plans: &Arc<PlanCache>,
    side: WorkerSide,
) -> anyhow::Result<(Staged, WorkerHeader)> {
    let staged = stages::stage(part, cache, plans)?;
    // Parsing the grid and the map, and running the stages, left freed
    // memory behind: give it back before the tables are assembled.
    capfarm_worker::release_freed_memory();
    let header = WorkerHeader {
        unit_code_version: capfarm_worker::UNIT_CODE_VERSION,
        plan: SweepPlan {
            task: part.task.clone(),
            dims: staged.dims,
            specs,
            dqn: staged.dqn_plan(),
        },
        plan_cache: side.plan_cache,
        stats_dir: side.stats_dir,
        chunks: Some(side.chunks),
    };
    Ok((staged, header))
}

/// [`farm::start_filled`] with the tables of `staged` (read from `cache`
/// where they are not in memory), assembled straight into shared memory:
/// they exist once in RAM while the pool runs.
pub fn start_staged(
    opts: PoolOptions,
    header: &WorkerHeader,
    staged: &Staged,
    cache: &mut dyn StageCache,
) -> Result<WorkerPool, String> {
    farm::start_filled(opts, header, |block| {
        staged
            .fill(cache, block)
            .map_err(|e| format!("{e:#}").into())
    })
}

/// Unit (`config`, `trial`)'s result as the results file stores it: the
/// episode series as the worker encoded them, and the metrics; `None` if
/// the worker sent no encoded series.
pub fn encoded_unit(config: u32, trial: u32, r: UnitResult) -> Option<EncodedUnit> {
    let o = r.output;
    Some(EncodedUnit {
        config: config as usize,
        trial: trial as usize,
        series: r.series?,
        accuracy: o.accuracy,
        precision: o.precision,
        recall: o.recall,
        hamming: o.hamming,
    })
}
