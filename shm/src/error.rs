//! The crate's error type.

/// A failure of the shared-memory layer: what was being done, and why.
#[derive(Debug, thiserror::Error)]
#[error("shared memory: {what}: {why}")]
pub struct ShmError {
    /// What was being done.
    pub what: String,
    /// Why it failed.
    pub why: String,
}

impl ShmError {
    /// Wraps any iceoryx2 (or other) error.
    pub fn new(what: impl Into<String>, why: impl std::fmt::Debug) -> Self {
        ShmError {
            what: what.into(),
            why: format!("{why:?}"),
        }
    }
    /// An error with a plain message.
    pub fn msg(what: impl Into<String>, why: impl Into<String>) -> Self {
        ShmError {
            what: what.into(),
            why: why.into(),
        }
    }
}
