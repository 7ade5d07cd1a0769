//! The cluster crate's errors: one line each, naming what and where.

use std::path::{Path, PathBuf};

/// What can go wrong preparing, running or merging a cluster sweep.
#[derive(Debug, thiserror::Error)]
pub enum ClusterError {
    /// A file or directory could not be read or written.
    #[error("cannot {op} `{}`: {source}", path.display())]
    Io {
        /// What was being done.
        op: &'static str,
        /// On what.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file of the sweep directory is not what capfarm wrote.
    #[error("`{}`: {what}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        what: String,
    },
    /// Two result copies of one unit differ (a unit's numbers must depend
    /// only on its seed).
    #[error("unit {unit}: the copies `{}` and `{}` differ; results must not depend on where a unit ran, so this is a bug (keep both files and report it)", a.display(), b.display())]
    Differs {
        /// The unit id.
        unit: u64,
        /// One copy.
        a: PathBuf,
        /// The other.
        b: PathBuf,
    },
    /// A Slurm command failed or is missing.
    #[error("{0}")]
    Slurm(String),
    /// Not inside what the command needs (e.g. an array task).
    #[error("{0}")]
    Env(String),
    /// The Redis server cannot be reached (refused, dropped, timed out): a
    /// restarted server or a partition, worth a retry on a new connection.
    #[error("redis queue {url}: {what}")]
    Unreachable {
        /// The server's URL (without password).
        url: String,
        /// What failed.
        what: String,
    },
    /// The Redis queue failed.
    #[error("redis queue {url}: {what}")]
    Queue {
        /// The server's URL (without password).
        url: String,
        /// What failed.
        what: String,
    },
    /// A parameter of configs/cluster.toml is out of its range.
    #[error("{0}")]
    Config(String),
}

impl ClusterError {
    /// Whether this is [`ClusterError::Unreachable`].
    pub fn is_unreachable(&self) -> bool {
        matches!(self, ClusterError::Unreachable { .. })
    }

    /// An I/O error constructor for `map_err`.
    pub fn io(op: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> ClusterError {
        let path = path.to_path_buf();
        move |source| ClusterError::Io { op, path, source }
    }
}

/// The crate's result type.
pub type Result<T, E = ClusterError> = std::result::Result<T, E>;
