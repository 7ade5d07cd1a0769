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
        let mut why = format!("{why:?}");
        if why.contains("InsufficientPermissions") {
            // Typically another user's sweep made iceoryx2's directory.
            let root = iceoryx2::config::Config::global_config()
                .global
                .root_path()
                .to_string();
            why.push_str(&format!(
                " (iceoryx2's files under {root} belong to another user: run capfarm as that user, or give this one write access there)"
            ));
        }
        ShmError {
            what: what.into(),
            why,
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
