//! The worker side of the farm: what one unit (configuration × trial) is,
//! and how a process runs it against the shared tables.
//!
//! The coordinator serialises a [`SweepPlan`] (the task definition, the
//! table dimensions and every configuration's [`TrialSpec`]) into the header
//! of the shared table segment; a worker attaches, decodes the plan and runs
//! the units it is handed with [`run_unit`], which is also what `capfarm
//! trial` runs in-process.

mod plan;

pub use plan::{run_unit, SweepPlan};
