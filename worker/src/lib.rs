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
//! [`TrialSpec`]: capfarm_method::TrialSpec

mod plan;
pub mod pool;
mod run;
pub mod wire;

pub use capfarm_shm::UnitMsg;
pub use plan::{run_unit, SweepPlan};
pub use run::{worker_main, worker_main_with, WorkerOptions};
