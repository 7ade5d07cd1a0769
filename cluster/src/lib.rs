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
pub use spool::{Spool, UnitId};
pub use sweep_dir::{JobRecord, Manifest, Running, SweepDir};
