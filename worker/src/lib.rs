//! The worker side of the farm: what one unit (configuration × trial) is,
//! how a process runs it against the shared tables, and the pool of worker
//! processes the coordinator drives.
//!
//! The coordinator serialises a [`SweepPlan`] (the task definition, the
//! table dimensions and every configuration's [`TrialSpec`]) into the header
//! of the shared table segment; a worker ([`worker_main`]) attaches, decodes
//! the plan and runs the units it is handed with [`run_unit`], which is also
//! what `capfarm trial` runs in-process. Results travel back in the
//! [`wire`] encoding. [`pool::WorkerPool`] is the coordinator's end.
//!
//! Tasks that plan (manipulation) get their motion plans from one plan
//! cache per process ([`UnitRunner`]), chosen by the coordinator
//! ([`PlanCacheChoice`], published in the [`WorkerHeader`]); its statistics
//! reach the coordinator through [`stats`].
//!
//! [`TrialSpec`]: capfarm_method::TrialSpec

#[cfg(feature = "dqn")]
mod dqn;
mod error;
mod plan;
pub mod pool;
mod run;
mod slot_args;
pub mod stats;
pub mod wire;

pub use capfarm_planner::CacheStats;
pub use capfarm_shm::UnitId;
pub use error::{HeaderError, StatsError, UnitError, WorkerError};
pub use plan::{
    run_unit, DqnPlan, PlanCacheChoice, SweepPlan, UnitRunner, WorkerHeader,
    DEFAULT_LOCAL_CAPACITY, NO_DQN, PASSWORD_ENV, UNIT_CODE_VERSION,
};
pub use run::worker_main;
pub use slot_args::{usage_error_line, WorkerSlot};

/// Sends warnings of the libraries (e.g. the plan cache's "lost Redis") to
/// standard error, one line each; does nothing if a subscriber is set.
pub fn init_warnings() {
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(tracing::Level::WARN)
        .with_target(false)
        .without_time()
        // Colour only on a terminal: a log file gets plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}

/// Returns memory freed by the allocator to the operating system (glibc's
/// `malloc_trim`), after one-off work such as parsing a large map, so that
/// a long-running process's resident memory reflects what it still uses.
pub fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only releases free heap pages; it has no
    // preconditions.
    unsafe {
        libc::malloc_trim(0);
    }
}
