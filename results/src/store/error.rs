//! The store's one error type. Every message is one line: what, where, what
//! would be valid.

use std::io;
use std::path::PathBuf;

/// Everything that can go wrong opening, writing or reading a results file.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// A file-system operation failed (create, write, fsync, rename, …).
    #[error("cannot {op} {}: {source}", path.display())]
    Io {
        /// What was being done, e.g. "create the results file".
        op: &'static str,
        /// The file or directory it was done to.
        path: PathBuf,
        /// The operating system's reason.
        source: io::Error,
    },
    /// The path exists but is not an HDF5 file; it was left untouched.
    #[error(
        "{} exists and is not an HDF5 file; capfarm left it untouched",
        path.display()
    )]
    NotHdf5 {
        /// The offending file.
        path: PathBuf,
    },
    /// The path is an HDF5 file but not a capfarm results file; it was left untouched.
    #[error(
        "{} is an HDF5 file but not a capfarm results file ({what}); capfarm left it untouched",
        path.display()
    )]
    NotCapfarm {
        /// The offending file.
        path: PathBuf,
        /// What was missing or wrong.
        what: String,
    },
    /// The file holds the results of another grid (or another version of it).
    #[error(
        "{} holds results of grid `{file_grid}` (hash {file_hash}), not of grid `{grid}` (hash {hash})",
        path.display()
    )]
    GridMismatch {
        /// The results file.
        path: PathBuf,
        /// Grid name stored in the file.
        file_grid: String,
        /// Grid hash stored in the file.
        file_hash: String,
        /// Grid name of this sweep.
        grid: String,
        /// Grid hash of this sweep.
        hash: String,
    },
    /// Another process holds the results file open for writing.
    #[error(
        "{} is being written by another capfarm process (lock {} is held); wait for it to finish",
        path.display(), lock.display()
    )]
    Locked {
        /// The results file.
        path: PathBuf,
        /// The lock file.
        lock: PathBuf,
    },
    /// The HDF5 library reported an error.
    #[error("HDF5 error while trying to {op} {}: {source}", path.display())]
    Hdf5 {
        /// What was being done.
        op: &'static str,
        /// The file.
        path: PathBuf,
        /// HDF5's message.
        source: hdf5::Error,
    },
    /// A capfarm results file whose structure does not match its header (or
    /// this sweep), e.g. a dataset of the wrong shape.
    #[error("{} is a damaged capfarm results file: {what}", path.display())]
    Layout {
        /// The results file.
        path: PathBuf,
        /// What does not match.
        what: String,
    },
    /// A [`SweepHeader`](super::SweepHeader) that cannot be stored.
    #[error("invalid sweep header: {0}")]
    BadHeader(String),
    /// A [`UnitRecord`](super::UnitRecord) that does not fit the sweep.
    #[error("invalid unit record: {0}")]
    BadRecord(String),
    /// An extra root attribute that cannot be set
    /// ([`ResultsStore::set_root_attributes`](super::ResultsStore::set_root_attributes)).
    #[error("invalid root attribute: {0}")]
    BadAttribute(String),
}

impl StoreError {
    pub(crate) fn io(op: &'static str, path: impl Into<PathBuf>) -> impl FnOnce(io::Error) -> Self {
        let path = path.into();
        move |source| StoreError::Io { op, path, source }
    }

    pub(crate) fn h5(
        op: &'static str,
        path: impl Into<PathBuf>,
    ) -> impl FnOnce(hdf5::Error) -> Self {
        let path = path.into();
        move |source| StoreError::Hdf5 { op, path, source }
    }
}
