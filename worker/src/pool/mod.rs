//! The coordinator's pool of worker processes.
//!
//! [`WorkerPool::start`] publishes the plan and tables once, creates each
//! worker's channels and spawns the processes; [`WorkerPool::run`] hands
//! out units (at most [`PoolOptions::max_in_flight`] per worker), sends
//! every result to the caller as a [`PoolEvent`] over a crossbeam channel,
//! re-queues the units of a worker that dies and respawns it, and stops
//! when the caller's flag is set. Dropping the pool shuts the workers down,
//! reaps them and releases the shared memory. The protocol and the fault
//! model are in `docs/farm.md`.
//!
//! A pool lives on one thread (iceoryx2 `ipc` ports are not `Send`): create
//! and run it on the IPC thread, consume the events on another.

mod error;
mod run;
mod slot;

pub use error::{FillError, PoolError};

use crate::wire::UnitResult;
use capfarm_shm::{
    cleanup_dead_nodes, new_sweep_id, CoordinatorNode, TablePublisher, UnitId, SHM_DIR,
};
use slot::Slot;
use std::path::PathBuf;
use std::time::Duration;

/// How to run the pool.
#[derive(Debug, Clone)]
pub struct PoolOptions {
    /// Number of worker processes (≥ 1).
    pub workers: usize,
    /// Services are named `<service_prefix>/<sweep id>/...`.
    pub service_prefix: String,
    /// The sweep id; `None` draws a fresh one (`<pid>-<random>`).
    pub sweep_id: Option<String>,
    /// The executable to spawn.
    pub exe: PathBuf,
    /// Arguments before the [`crate::WorkerSlot`] ones (e.g. `["worker"]`
    /// for `capfarm worker`).
    pub args_before: Vec<String>,
    /// Workers touch every page of the shared tables before their first
    /// unit (`--prefault`).
    pub prefault: bool,
    /// Units in flight per worker (2 hides the round trip).
    pub max_in_flight: usize,
    /// Respawn a worker that dies (otherwise go on with fewer).
    pub respawn: bool,
    /// A worker that is not ready this long after its start is killed.
    pub start_timeout: Duration,
    /// On stop, how long in-flight units may take before their workers are
    /// killed and the units dropped.
    pub stop_grace: Duration,
    /// A worker holding units that delivers nothing for `hang_factor` ×
    /// the slowest successful unit this pool has seen (and at least
    /// `hang_min`) is taken for hung (stopped, deadlocked, swapping):
    /// killed, replaced, its units re-run; the running unit's limit doubles
    /// on each retry, and it fails after its third hang. No limit applies
    /// before the first unit has succeeded.
    pub hang_factor: u32,
    /// The least time a busy worker may stay silent.
    pub hang_min: Duration,
    /// Environment variables set for every worker process (secrets that
    /// must not sit in shared memory, e.g. the Redis password).
    pub env: Vec<(String, String)>,
}

impl PoolOptions {
    /// Defaults for `workers` processes of `exe`.
    pub fn new(workers: usize, exe: impl Into<PathBuf>) -> Self {
        PoolOptions {
            workers,
            service_prefix: "capfarm".into(),
            sweep_id: None,
            exe: exe.into(),
            args_before: Vec::new(),
            prefault: false,
            max_in_flight: 2,
            respawn: true,
            start_timeout: Duration::from_secs(60),
            stop_grace: Duration::from_secs(30),
            env: Vec::new(),
            hang_factor: 20,
            hang_min: Duration::from_secs(10),
        }
    }
}

/// What the pool reports while it runs.
#[derive(Debug, Clone, PartialEq)]
pub enum PoolEvent {
    /// A unit finished (boxed: a result is large next to the other events).
    Done(UnitId, Box<UnitResult>),
    /// A unit failed in a way that would repeat anywhere (its message), or
    /// it killed two workers.
    Failed(UnitId, String),
    /// Worker `index` (process `pid`) died; `units` were in flight on it
    /// and are re-queued (or failed, after their second death).
    WorkerDied {
        /// Logical worker index.
        index: usize,
        /// Its process id.
        pid: u32,
        /// How it ended.
        status: String,
        /// The units it had in flight.
        units: Vec<u64>,
    },
}

/// What a [`WorkerPool::run`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunSummary {
    /// Units with a result.
    pub done: usize,
    /// Units failed.
    pub failed: usize,
    /// Worker deaths.
    pub deaths: usize,
    /// Units re-queued after a death.
    pub requeued: usize,
    /// Units not run because of a stop (never started, or dropped).
    pub not_run: usize,
    /// Whether the run ended on the stop flag.
    pub stopped: bool,
}

impl RunSummary {
    /// Adds the counts of `other` (a later pool's run) to these.
    pub fn add(&mut self, other: &RunSummary) {
        self.done += other.done;
        self.failed += other.failed;
        self.deaths += other.deaths;
        self.requeued += other.requeued;
        self.not_run += other.not_run;
        self.stopped |= other.stopped;
    }
}

/// The worker pool (see the module docs).
pub struct WorkerPool {
    opts: PoolOptions,
    base: String,
    slots: Vec<Slot>,
    next_slot: usize,
    respawns_left: usize,
    node: CoordinatorNode,
    tables: TablePublisher,
    /// The longest a busy worker took to deliver a successful result, over
    /// every run of this pool (the base of the hang limit).
    slowest: Option<Duration>,
}

/// Shared memory of one worker's channels (measured: two ~330 KB result
/// segments per worker slot, plus the unit channel), rounded up.
const SHM_PER_WORKER: u64 = 1 << 20;
/// Shared memory of the services that do not depend on the worker count.
const SHM_FIXED: u64 = 2 << 20;

/// Refuses to publish when `/dev/shm` cannot hold the tables and the
/// channels: iceoryx2 maps its segments sparse, so a full tmpfs would kill
/// the coordinator with SIGBUS on first touch (docs/reliability.md).
fn check_shm_space(len: usize, header: usize, workers: usize) -> Result<(), PoolError> {
    let need = (len as u64 * 4)
        .saturating_add(header as u64)
        .saturating_add(SHM_FIXED)
        .saturating_add(SHM_PER_WORKER.saturating_mul(workers as u64));
    let Some(free) = free_bytes(SHM_DIR) else {
        return Ok(());
    };
    if need > free {
        let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
        return Err(PoolError::NoShmSpace {
            dir: SHM_DIR,
            free_mib: mib(free),
            need_mib: mib(need),
            tables_mib: mib(len as u64 * 4),
            workers,
        });
    }
    Ok(())
}

/// Bytes available to an unprivileged writer on the file system at `path`.
fn free_bytes(path: &str) -> Option<u64> {
    let c = std::ffi::CString::new(path).ok()?;
    // SAFETY: statvfs fills the struct we own; `c` is a valid C string.
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
        return None;
    }
    Some(s.f_bavail as u64 * s.f_frsize as u64)
}

/// Most readers of the table segment at once beyond the workers (respawns
/// before the dead are cleaned up).
const SPARE_READERS: usize = 8;

impl WorkerPool {
    /// Cleans up what dead iceoryx2 processes left, publishes `plan_json`
    /// and `block`, and spawns the workers.
    pub fn start(opts: PoolOptions, plan_json: &[u8], block: &[f32]) -> Result<Self, PoolError> {
        Self::start_with(opts, plan_json, block.len(), |dst| {
            dst.copy_from_slice(block);
            Ok(())
        })
    }

    /// [`WorkerPool::start`] with a block of `len` values that `fill`
    /// writes straight into shared memory (no copy in this process).
    pub fn start_with(
        opts: PoolOptions,
        plan_json: &[u8],
        len: usize,
        fill: impl FnOnce(&mut [f32]) -> Result<(), FillError>,
    ) -> Result<Self, PoolError> {
        if opts.workers == 0 {
            return Err(PoolError::NoWorkers);
        }
        cleanup_dead_nodes()?;
        check_shm_space(len, plan_json.len(), opts.workers)?;
        let id = opts.sweep_id.clone().unwrap_or_else(new_sweep_id);
        let base = format!("{}/{id}", opts.service_prefix);
        // An error of `fill` (e.g. a damaged stage store) reaches the
        // caller as it is, not as a shared-memory failure.
        let tables = TablePublisher::publish_with::<PoolError>(
            &base,
            plan_json,
            len,
            opts.workers + SPARE_READERS,
            |dst| fill(dst).map_err(PoolError::Fill),
        )?;
        let node = CoordinatorNode::new()?;
        let respawns_left = if opts.respawn {
            3 * opts.workers + 2
        } else {
            0
        };
        let mut pool = WorkerPool {
            opts,
            base,
            slots: Vec::new(),
            next_slot: 0,
            respawns_left,
            node,
            tables,
            slowest: None,
        };
        for index in 0..pool.opts.workers {
            pool.spawn(index)?;
        }
        Ok(pool)
    }

    fn spawn(&mut self, index: usize) -> Result<(), PoolError> {
        let slot = Slot::spawn(&self.node, &self.base, index, self.next_slot, &self.opts)?;
        self.next_slot += 1;
        self.slots.push(slot);
        Ok(())
    }

    /// The service base name the workers are given (`--service`).
    pub fn service(&self) -> &str {
        &self.base
    }

    /// `(logical index, pid)` of every live worker.
    pub fn worker_pids(&self) -> Vec<(usize, u32)> {
        self.slots.iter().map(|s| (s.index, s.pid())).collect()
    }

    /// Lets workers that are still starting attach to the tables (they get
    /// them only when the publisher updates its connections) and takes
    /// their `Ready`, outside [`WorkerPool::run`]: a caller that spends time
    /// between runs (a queue worker waiting for units) calls it, or a
    /// replacement started near the end of a run would give up attaching.
    pub fn serve_connections(&mut self) -> Result<(), PoolError> {
        if self.slots.iter().all(|s| s.ready) {
            return Ok(());
        }
        self.tables.update_connections()?;
        for s in self.slots.iter_mut().filter(|s| !s.ready) {
            // A worker that is not ready holds no unit: `Ready` is all it sends.
            while let Some(m) = s.link.try_recv()? {
                if matches!(m, capfarm_shm::FromWorker::Ready { .. }) {
                    s.ready = true;
                }
            }
        }
        Ok(())
    }

    /// Waits until every worker is ready (attached); mostly for tests and
    /// measurements, [`WorkerPool::run`] does not need it.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<(), PoolError> {
        let deadline = std::time::Instant::now() + timeout;
        while self.slots.iter().any(|s| !s.ready) {
            if std::time::Instant::now() > deadline {
                return Err(PoolError::NotReady);
            }
            self.tables.update_connections()?;
            for s in &mut self.slots {
                while let Some(m) = s.link.try_recv()? {
                    if matches!(m, capfarm_shm::FromWorker::Ready { .. }) {
                        s.ready = true;
                    }
                }
                if let Some(st) = s.exited() {
                    return Err(PoolError::ExitedEarly {
                        index: s.index,
                        status: st.to_string(),
                    });
                }
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        Ok(())
    }

    /// Tells every worker to finish, waits for them (killing those that
    /// take longer than `grace`) and reaps them.
    pub fn shutdown(&mut self, grace: Duration) {
        for s in &mut self.slots {
            s.shutdown();
        }
        // One deadline for all: shutting down is as quick for 64 workers
        // as for one (docs/reliability.md).
        let deadline = std::time::Instant::now() + grace;
        while std::time::Instant::now() < deadline {
            self.slots.retain_mut(|s| s.exited().is_none());
            if self.slots.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        for s in &mut self.slots {
            s.reap(Duration::ZERO);
        }
        self.slots.clear();
    }
}

impl Drop for WorkerPool {
    fn drop(&mut self) {
        self.shutdown(Duration::from_secs(5));
        let _ = cleanup_dead_nodes();
    }
}
