//! The one error type of the results commands (`report`, `plot`,
//! `compare`, `ls`): every message is one line, what and where. Writing
//! and opening a results file fail with [`crate::StoreError`].

use crate::StoreError;
use std::io;
use std::path::PathBuf;

/// Why a results command could not read, draw or write.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The results file does not exist.
    #[error("{}: no such file", path.display())]
    NoSuchFile {
        /// The path given.
        path: PathBuf,
    },
    /// The file is not HDF5.
    #[error("{}: not an HDF5 file", path.display())]
    NotHdf5 {
        /// The file.
        path: PathBuf,
    },
    /// The file is HDF5 but not a capfarm results file.
    #[error("{}: not a capfarm results file ({what})", path.display())]
    NotCapfarm {
        /// The file.
        path: PathBuf,
        /// What was missing or wrong.
        what: String,
    },
    /// The file holds nothing to report yet.
    #[error("{}: empty sweep ({why})", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
        /// "no configuration in /configs" or "no trial done yet".
        why: &'static str,
    },
    /// No figure applies to the sweep.
    #[error("{}: nothing to plot", path.display())]
    NothingToPlot {
        /// The file.
        path: PathBuf,
    },
    /// Reading the results file (a damaged layout, an I/O error).
    #[error(transparent)]
    Store(#[from] StoreError),
    /// An option's value does not fit the file (`--by`, `--metric`,
    /// `--interval`), or two files cannot be compared; the message names
    /// the option or the files and what would be valid.
    #[error("{0}")]
    Invalid(String),
    /// A file or directory operation on an output.
    #[error("cannot {op} {}: {source}", path.display())]
    Io {
        /// What was being done ("create", "write", "list", …).
        op: &'static str,
        /// Where.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// Standard output failed (a closed pipe is not an error).
    #[error("cannot write to standard output: {0}")]
    Stdout(io::Error),
    /// A figure could not be drawn (plotters or the PDF converter).
    #[error("cannot draw {what}: {why}")]
    Draw {
        /// The figure's file or name.
        what: String,
        /// The renderer's message.
        why: String,
    },
}

impl ReportError {
    /// A closure for `map_err` of an I/O error `op` at `path`.
    pub(crate) fn io(op: &'static str, path: &std::path::Path) -> impl FnOnce(io::Error) -> Self {
        let path = path.to_path_buf();
        move |source| ReportError::Io { op, path, source }
    }
}
