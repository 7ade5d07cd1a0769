//! The HDF5 results file of one sweep.
//!
//! One writer ([`ResultsStore`]) per file; any number of readers
//! ([`ResultsFile`], [`read_header`]). Layout and crash-safety design are
//! documented in `docs/results.md`; in short:
//!
//! * `<file>` is only ever replaced whole, by `rename(2)` of a finished and
//!   fsync'd `<file>.tmp`, so it is always a complete HDF5 file;
//! * [`ResultsStore::write_unit`] appends the unit to `<file>.journal`
//!   (length-prefixed, CRC-32-checked, fdatasync'd) and returns: the unit is
//!   durable and counts as done from then on;
//! * [`ResultsStore::checkpoint`] copies `<file>` to `<file>.tmp`, writes the
//!   journal's units into the copy, fsyncs it, renames it over `<file>` and
//!   empties the journal;
//! * [`ResultsStore::open`] on an existing file merges a journal left by a
//!   killed run (ignoring a torn last record) before anything else.
//!
//! A unit's values go to its own rows only, so the datasets do not depend on
//! the order units arrive in or on when checkpoints happen.
mod attrs;
mod error;
mod files;
mod header;
pub(crate) mod journal;
mod layout;
mod merge;
mod open;
mod provenance;
mod read;
#[cfg(test)]
mod test_header;
#[cfg(test)]
mod test_open;
mod write;

use std::collections::HashMap;
use std::fs;
use std::path::PathBuf;

pub use attrs::AttrValue;
pub use capfarm_chunk_codec::{ChunkLayout, EncodedSeries};
pub use error::StoreError;
pub use header::{factor_names, ConfigMeta, SweepHeader, FACTORS};
pub use layout::DATASETS;
pub use provenance::{Provenance, SourceFile};
pub use read::{read_header, Data, DatasetBits, ResultsFile};
pub use write::{EncodedUnit, UnitRecord};

/// The single writer of a sweep's results file. See the module docs.
///
/// Dropping it without [`finish`](Self::finish) loses nothing: written units
/// stay in the journal and are merged by the next [`open`](Self::open).
#[derive(Debug)]
pub struct ResultsStore {
    path: PathBuf,
    tmp: PathBuf,
    journal_path: PathBuf,
    lock_path: PathBuf,
    header: SweepHeader,
    n_caps: usize,
    index: HashMap<usize, usize>,
    /// `[config position][trial]`: in the file or in the journal.
    done: Vec<Vec<bool>>,
    journal: fs::File,
    journal_len: u64,
    journal_units: usize,
    _lock: fs::File,
    buf: Vec<u8>,
    /// Root attributes set since the last checkpoint.
    attrs: Vec<(String, AttrValue)>,
    /// Whether this open created the file (none was there, or `fresh`).
    created: bool,
}
