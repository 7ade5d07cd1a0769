//! Past one machine (docs/cluster.md): what the Slurm job-array
//! path and the Redis Streams pull mode need besides the local farm.
//!
//! * [`sweep_dir`]: the sweep directory on the shared filesystem (unit
//!   manifest, submitted jobs, running-task markers);
//! * [`spool`]: per-unit result files written with atomic renames, grouped
//!   and checked for equal duplicates before the merge;
//! * [`slurm`]: sbatch scripts, `--array` values, MaxArraySize chunking,
//!   the array task's environment;
//! * [`queue`]: the Redis Streams work queue (consumer group, heartbeats,
//!   reaper, dead letters).
//!
//! The results file stays the single writer's (`capfarm_results::store`):
//! nothing here writes HDF5.

pub mod error;
pub mod params;
pub mod queue;
pub mod slurm;
pub mod spool;
pub mod sweep_dir;

pub use error::{ClusterError, Result};

/// Whether process `pid` of this host exists (a zombie counts).
pub fn process_alive(pid: u32) -> bool {
    std::path::Path::new(&format!("/proc/{pid}")).exists()
}

/// This machine's host name (`/proc/sys/kernel/hostname`; `?` when
/// unreadable): names a node in logs and tells apart the temporary files
/// of processes on different nodes of a shared filesystem.
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "?".into())
}
pub use spool::{Spool, UnitId};
pub use sweep_dir::{JobRecord, Manifest, Running, SweepDir};
