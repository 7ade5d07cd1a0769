//! The shared-memory protocol between the coordinator and its workers,
//! defined once, over iceoryx2 (`ipc` services).
//!
//! * [`TablePublisher`] / [`TableSubscriber`]: one read-only segment with a
//!   header (bytes: the sweep plan) and the table block (`[f32]`), written
//!   once by the coordinator and borrowed zero-copy by every worker.
//! * [`CoordinatorLink`] / [`WorkerLink`]: the per-worker channels, units
//!   down ([`ToWorker`]), results up ([`FromWorker`], variable-length bytes).
//! * [`cleanup_dead_nodes`]: removes what a SIGKILLed process left behind
//!   (the only clean-up of dead nodes: iceoryx2's own ones are off).
//!
//! The crate knows nothing of tasks or methods: it moves bytes and `f32`.
//! The protocol is described in `docs/farm.md`.

mod channel;
mod error;
mod names;
mod service;
mod stale;
mod tables;

pub use capfarm_unit::UnitId;
pub use channel::{
    CoordinatorLink, CoordinatorNode, FromWorker, ToWorker, WorkerLink, RESULT_BUFFER, UNIT_BUFFER,
};
pub use error::ShmError;
pub use names::{new_sweep_id, ServiceNames};
pub use stale::{cleanup_dead_nodes, remove_abandoned_segments, CLEANUP_TIMEOUT, SHM_DIR};
pub use tables::{AttachedTables, TablePublisher, TableSubscriber};

use iceoryx2::prelude::*;
use std::sync::Once;

/// Result of this crate.
pub type Result<T> = std::result::Result<T, ShmError>;

static LOG_INIT: Once = Once::new();

/// Silences iceoryx2's own log (e.g. "No config file was loaded") unless
/// the user asks for it with `IOX2_LOG_LEVEL`. Called by every constructor
/// of this crate; calling it again is harmless.
pub fn init_logging() {
    LOG_INIT.call_once(|| set_log_level_from_env_or(LogLevel::Fatal));
}

/// Creates an iceoryx2 node that leaves signal handling and the clean-up
/// of dead nodes to capfarm (the [`stale`] module).
pub(crate) fn node(name: &str) -> Result<Node<ipc::Service>> {
    init_logging();
    let name = NodeName::new(name).map_err(|e| ShmError::new(format!("node name `{name}`"), e))?;
    NodeBuilder::new()
        .name(&name)
        .config(stale::config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| ShmError::new("creating an iceoryx2 node", e))
}
