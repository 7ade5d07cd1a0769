//! The coordinator's side of the farm: the worker pool, wired to this
//! binary. The pool itself lives in `capfarm_worker::pool` (so its tests
//! can spawn real `capfarm-worker` processes); this module adds what only
//! the `capfarm` binary knows: that its workers are `capfarm worker ...`.
//!
//! Use (on the IPC thread; the pool is not `Send`):
//! ```ignore
//! let mut pool = farm::start(&plan, &block, workers)?;
//! let summary = pool.run(units, &events_tx, &stop)?; // PoolEvent on events_tx
//! drop(pool); // workers shut down and reaped, shared memory released
//! ```
//! and for the subcommand: `capfarm worker --service NAME --index I
//! [--prefault]` → [`worker`]. Protocol and fault model: `docs/farm.md`.

pub use capfarm_worker::pool::{PoolEvent, PoolOptions, WorkerPool};
pub use capfarm_worker::{SweepPlan, UnitMsg};

/// Pool options whose workers are this executable's `worker` subcommand.
pub fn options(workers: usize) -> Result<PoolOptions, String> {
    let exe = std::env::current_exe()
        .map_err(|e| format!("cannot find the capfarm executable to spawn workers: {e}"))?;
    let mut opts = PoolOptions::new(workers, exe);
    opts.args_before = vec!["worker".into()];
    Ok(opts)
}

/// Publishes `plan` and `block` and spawns `workers` worker processes.
pub fn start(plan: &SweepPlan, block: &[f32], workers: usize) -> Result<WorkerPool, String> {
    start_with(options(workers)?, plan, block)
}

/// [`start`] with explicit options.
pub fn start_with(
    opts: PoolOptions,
    plan: &SweepPlan,
    block: &[f32],
) -> Result<WorkerPool, String> {
    if block.len() != plan.dims.block_len() {
        return Err(format!(
            "the table block holds {} values, the plan's dimensions need {}",
            block.len(),
            plan.dims.block_len()
        ));
    }
    let json =
        serde_json::to_vec(plan).map_err(|e| format!("cannot encode the sweep plan: {e}"))?;
    WorkerPool::start(opts, &json, block)
}

/// The `capfarm worker` subcommand: `--service NAME --index I`, with
/// `prefault` for `--prefault`.
pub fn worker(service: &str, index: usize, prefault: bool) -> Result<(), String> {
    capfarm_worker::worker_main_with(service, index, &capfarm_worker::WorkerOptions { prefault })
}
