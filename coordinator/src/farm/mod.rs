//! The coordinator's side of the farm: the worker pool, wired to this
//! binary. The pool itself lives in `capfarm_worker::pool` (so its tests
//! can spawn real `capfarm-worker` processes); this module adds what only
//! the `capfarm` binary knows: that its workers are `capfarm worker ...`.
//!
//! Use (on the IPC thread; the pool is not `Send`):
//! ```ignore
//! let mut pool = farm::start_filled(farm::options(workers)?, &header, |block| fill(block))?;
//! let summary = pool.run(units, &events_tx, &stop)?; // PoolEvent on events_tx
//! drop(pool); // workers shut down and reaped, shared memory released
//! ```
//! and for the subcommand: `capfarm worker --service NAME --index I
//! [--prefault]` → [`capfarm_worker::worker_main`]. Protocol and fault
//! model: `docs/farm.md`.

pub use capfarm_worker::pool::{FillError, PoolEvent, PoolOptions, WorkerPool};
pub use capfarm_worker::WorkerHeader;

/// Pool options whose workers are this executable's `worker` subcommand.
pub fn options(workers: usize) -> Result<PoolOptions, String> {
    let exe = std::env::current_exe()
        .map_err(|e| format!("cannot find the capfarm executable to spawn workers: {e}"))?;
    let mut opts = PoolOptions::new(workers, exe);
    opts.args_before = vec!["worker".into()];
    Ok(opts)
}

/// Publishes `header` (the plan, and what else workers need) and a table
/// block of the plan's length written by `fill` straight into shared
/// memory, and spawns the workers of `opts`.
pub fn start_filled(
    opts: PoolOptions,
    header: &WorkerHeader,
    fill: impl FnOnce(&mut [f32]) -> Result<(), FillError>,
) -> Result<WorkerPool, String> {
    WorkerPool::start_with(opts, &header.to_json(), header.plan.block_len(), fill)
        .map_err(|e| e.to_string())
}

/// A worker's death in one line (`None` for the other events), for the
/// progress display and a cluster task's log.
pub fn describe_death(ev: &PoolEvent) -> Option<String> {
    match ev {
        PoolEvent::WorkerDied {
            index,
            pid,
            status,
            units,
        } => Some(format!(
            "worker {index} (pid {pid}) died ({status}); its units {units:?} go back to the queue (the one it was running fails after its second crash or third hang)"
        )),
        _ => None,
    }
}
