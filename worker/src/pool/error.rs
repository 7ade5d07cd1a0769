//! Why the pool could not start or run.

use capfarm_shm::ShmError;
use std::path::PathBuf;

/// Why the caller's `fill` of the table block failed: the caller's own
/// error (e.g. a damaged stage store), whatever its type.
pub type FillError = Box<dyn std::error::Error + Send + Sync>;

/// A failure of the pool itself (a unit's own failure is a
/// [`super::PoolEvent::Failed`], not an error).
#[derive(Debug, thiserror::Error)]
pub enum PoolError {
    /// `workers = 0`.
    #[error("--workers must be at least 1")]
    NoWorkers,
    /// `/dev/shm` cannot hold the tables and the channels
    /// (docs/reliability.md: a full tmpfs would be a SIGBUS).
    #[error(
        "{dir} has {free_mib:.1} MiB free, this sweep's shared memory needs about {need_mib:.1} MiB (tables {tables_mib:.1} MiB, channels of {workers} workers); free space there (stale iox2_* files of dead sweeps go at the next start) or enlarge it (mount -o remount,size=… {dir})"
    )]
    NoShmSpace {
        /// The tmpfs.
        dir: &'static str,
        /// Free there, MiB.
        free_mib: f64,
        /// Needed, MiB.
        need_mib: f64,
        /// Of which the tables, MiB.
        tables_mib: f64,
        /// Workers whose channels count.
        workers: usize,
    },
    /// The caller's `fill` of the table block failed, with its own error
    /// (e.g. a damaged stage store).
    #[error("{0}")]
    Fill(FillError),
    /// Shared memory (iceoryx2).
    #[error(transparent)]
    Shm(#[from] ShmError),
    /// A worker process could not be started.
    #[error("cannot start worker `{}`: {source}", exe.display())]
    Spawn {
        /// The executable.
        exe: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// [`super::WorkerPool::wait_ready`] ran out of time.
    #[error("workers were not ready in time")]
    NotReady,
    /// A worker exited before it attached.
    #[error("worker {index} exited before it was ready ({status})")]
    ExitedEarly {
        /// The worker's logical index.
        index: usize,
        /// Its exit status.
        status: String,
    },
    /// Every worker died and none may be respawned.
    #[error("every worker died and none may be respawned; the last: {last}")]
    AllDead {
        /// How the last one died.
        last: String,
    },
    /// The receiver of the pool's events was dropped.
    #[error("the pool's event receiver is gone")]
    EventsGone,
}
