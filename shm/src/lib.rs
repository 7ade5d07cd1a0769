//! The shared-memory protocol between the coordinator and its workers,
//! defined once, over iceoryx2 (`ipc` services).
//!
//! * [`TablePublisher`] / [`TableSubscriber`]: one read-only segment with a
//!   header (bytes: the sweep plan) and the table block (`[f32]`), written
//!   once by the coordinator and borrowed zero-copy by every worker.
//! * [`CoordinatorLink`] / [`WorkerLink`]: the per-worker channels, units
//!   down ([`ToWorker`]), results up ([`FromWorker`], variable-length bytes).
//! * [`cleanup_dead_nodes`]: removes what a SIGKILLed process left behind.
//!
//! The crate knows nothing of tasks or methods: it moves bytes and `f32`.
//! The protocol is described in `docs/farm.md`.

mod channel;
mod error;
mod names;
mod service;
mod tables;

pub use channel::{
    CoordinatorLink, CoordinatorNode, FromWorker, ToWorker, UnitMsg, WorkerLink, RESULT_BUFFER,
    UNIT_BUFFER,
};
pub use error::ShmError;
pub use names::{new_sweep_id, ServiceNames};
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

/// Creates an iceoryx2 node that leaves signal handling to capfarm.
pub(crate) fn node(name: &str) -> Result<Node<ipc::Service>> {
    init_logging();
    let name = NodeName::new(name).map_err(|e| ShmError::new(format!("node name `{name}`"), e))?;
    NodeBuilder::new()
        .name(&name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| ShmError::new("creating an iceoryx2 node", e))
}

/// Removes the shared memory and other resources of every iceoryx2 node
/// whose process is dead (e.g. a SIGKILLed sweep or worker). Returns how
/// many dead nodes were cleaned up. Safe to call at any time.
///
/// Bounded by [`CLEANUP_TIMEOUT`]: iceoryx2 0.10 can wait without end while
/// opening a dead node's half-created connection (seen once in CI, in the
/// pool's clean-up at the end of a sweep). The clean-up then returns 0 and
/// leaves the rest to the next one; its thread stays parked until the
/// process exits.
pub fn cleanup_dead_nodes() -> Result<u64> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(cleanup_dead_nodes_unbounded());
    });
    rx.recv_timeout(CLEANUP_TIMEOUT).unwrap_or(Ok(0))
}

/// How long [`cleanup_dead_nodes`] may take.
pub const CLEANUP_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

fn cleanup_dead_nodes_unbounded() -> Result<u64> {
    init_logging();
    let mut cleaned = 0;
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ShmError::new("listing iceoryx2 nodes", e))?;
    Ok(cleaned)
}
