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
    #[error("HDF5 error while trying to {op} {}: {}", path.display(), brief(&source.to_string()))]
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

/// HDF5's message of a failed system call, without what only HDF5's
/// developers read: libhdf5 writes `…: file write failed: time = …,
/// filename = …, file descriptor = 4, errno = 28, error message = 'No
/// space left on device', buf = 0x…, total write size = …`, which becomes
/// `file write failed: No space left on device (os error 28)` (the wording
/// of Rust's I/O errors, which `capfarm` recognises a full disk by).
/// Any other message is kept whole.
fn brief(msg: &str) -> String {
    let field = |name: &str| -> Option<&str> {
        let rest = &msg[msg.find(name)? + name.len()..];
        Some(rest.split(',').next()?.trim().trim_matches('\''))
    };
    let (Some(cut), Some(errno), Some(text)) = (
        msg.find(": time = "),
        field("errno = "),
        field("error message = "),
    ) else {
        return msg.to_string();
    };
    let what = msg[..cut].rsplit(": ").next().unwrap_or_default();
    format!("{what}: {text} (os error {errno})")
}

#[cfg(test)]
mod tests {
    use super::brief;

    #[test]
    fn a_failed_system_call_is_told_in_a_few_words() {
        // As libhdf5 1.10 wrote it for a results file on a full tmpfs.
        let full = "H5C_dest(): disable slist on flush dest failure failed: file write failed: \
                    time = Fri Dec 25 00:40:12 2026 , filename = '/tmp/mnt/x.h5.tmp', file \
                    descriptor = 4, errno = 28, error message = 'No space left on device', \
                    buf = 0x561f2014d448, total write size = 2112, bytes this sub-write = 2112, \
                    bytes actually written = 18446744073709551615, offset = 0";
        assert_eq!(
            brief(full),
            "file write failed: No space left on device (os error 28)"
        );
        let other = "H5Fopen(): unable to open file: file signature not found";
        assert_eq!(brief(other), other);
    }
}
