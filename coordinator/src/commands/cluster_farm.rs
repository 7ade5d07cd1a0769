//! The small local farm of a cluster node (an array task, a queue worker):
//! the grid's stages loaded from the Zarr store (computed there by
//! `capfarm submit` / `capfarm sweep --queue` beforehand), published once
//! into this node's shared memory, one worker process per core, as a local
//! sweep does (docs/farm.md, docs/cluster.md).

use crate::farm::{self, WorkerPool};
use crate::farm_setup::{self, WorkerSide};
use crate::grid::Grid;
use crate::stage_store::ZarrCache;
use crate::stages;
use anyhow::{anyhow, bail, Result};
use capfarm_cluster::UnitId;
use capfarm_results::ChunkLayout;
use capfarm_worker::PlanCacheChoice;
use std::path::Path;

/// Rebuilds the grid a manifest (or a queue's header) describes and checks
/// its hash.
pub fn grid_of(origin: &Path, toml: &str, configs: &Path, hash: &str) -> Result<Grid> {
    let grid = Grid::from_resolved(origin, toml, configs)?;
    if grid.hash != hash {
        bail!(
            "{}: the grid no longer matches its hash (the map under `{}` changed?); submit the sweep again",
            origin.display(),
            configs.display()
        );
    }
    Ok(grid)
}

/// Every unit of `grid`, in the results file's order (config id, trial).
pub fn all_units(grid: &Grid) -> Vec<UnitId> {
    grid.configs
        .iter()
        .flat_map(|c| (0..grid.trials).map(move |t| grid.unit(c.id, t)))
        .collect()
}

/// Runs (or finds cached) the stages of `grid` in `store`, every table
/// block's (one per group of [`stages::block_groups`]), so that every node
/// finds them there.
pub fn prepare_stages(grid: &Grid, store: &Path) -> Result<()> {
    crate::commands::ensure_parent(store)?;
    let mut cache = ZarrCache::open(store)?;
    for group in stages::block_groups(grid) {
        let part = grid.at_variant(group[0]);
        let (_, plans) = farm_setup::plan_cache(&part, &PlanCacheChoice::Memory)?;
        let staged = stages::stage(&part, &mut cache, &plans)?;
        drop(staged);
        capfarm_worker::release_freed_memory();
    }
    Ok(())
}

/// Starts `workers` worker processes on this node with the tables of the
/// table block `group` (variants of [`stages::block_groups`]) from
/// `store`; workers encode their series with `chunks`.
pub fn start(
    grid: &Grid,
    group: &[usize],
    store: &Path,
    chunks: ChunkLayout,
    workers: usize,
) -> Result<WorkerPool> {
    let part = grid.at_variant(group[0]);
    let mut cache = ZarrCache::open(store)?;
    let (plan_cache, plans) = farm_setup::plan_cache(&part, &PlanCacheChoice::Memory)?;
    let side = WorkerSide {
        plan_cache,
        stats_dir: None,
        chunks,
    };
    // Every configuration's spec (a unit message names its configuration),
    // each with its own variant's deployment parameters.
    let specs = grid.configs.iter().map(|c| grid.spec(c)).collect();
    let (staged, header) = farm_setup::stage(&part, specs, &mut cache, &plans, side)?;
    let opts = farm::options(workers).map_err(|e| anyhow!(e))?;
    let pool = farm_setup::start_staged(opts, &header, &staged, &mut cache).map_err(|e| anyhow!(e));
    drop(staged);
    capfarm_worker::release_freed_memory();
    pool
}

/// The payload a pool's `Done` carries, re-encoded as a worker sent it.
pub fn payload(r: &capfarm_worker::wire::UnitResult) -> Vec<u8> {
    capfarm_worker::wire::encode_result(&r.output, r.series.as_ref())
}
