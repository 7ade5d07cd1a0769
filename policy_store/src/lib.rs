//! capfarm's cache of pre-trained tables: a Zarr v3 hierarchy on disk.
//!
//! A stage (pre-training, sampling) is stored once per key — a hash of
//! everything it depends on, computed by the caller — and reused by every
//! later sweep with the same key. This crate knows nothing of Q-tables: it
//! stores plain named `f32`/`u64` arrays with JSON attributes.
//!
//! Layout (see `docs/zarr-store.md`):
//!
//! ```text
//! policies.zarr/                   root group, attributes {"capfarm_policy_store": 1}
//!   <kind>/                        group ("pretrain", "sampling", ...)
//!     <key>/                       group: the caller's attributes + "capfarm_arrays"
//!       <array>/                   array: bytes (little endian) + zstd, ~1 MiB chunks
//!   .staging/                      entries being written (not part of the hierarchy)
//! ```
//!
//! Guarantees:
//! * **Atomic save.** An entry is written whole under `.staging/` and then
//!   renamed into place, so a reader sees either no entry or a complete one.
//!   Two savers of one key both succeed; the first rename wins and the other
//!   checks the winner and discards its own copy.
//! * **Damage is reported, not hidden.** [`PolicyStore::load`] of an entry
//!   with missing or corrupt metadata or chunks (zstd checksums are on) returns
//!   [`StoreError::DamagedEntry`] naming its path. [`PolicyStore::save`] of
//!   the same key replaces a damaged entry, so a caller may treat
//!   `DamagedEntry` as a miss: warn, recompute, save.
//! * **Foreign directories are never touched.** [`PolicyStore::open`] of a
//!   path that is not a capfarm store fails with [`StoreError::NotAStore`]
//!   before writing anything.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{Map, Value};

mod read;
mod store;
mod write;

pub use store::PolicyStore;

/// The root group attribute that marks a capfarm policy store, and its
/// layout version.
pub const STORE_MARKER: &str = "capfarm_policy_store";
/// The layout version this crate writes and reads.
pub const STORE_VERSION: u64 = 1;
/// The entry group attribute listing the entry's arrays, in order.
pub const ARRAYS_ATTRIBUTE: &str = "capfarm_arrays";
/// The zstd level of every chunk.
pub const ZSTD_LEVEL: i32 = 5;
/// The target size of one (uncompressed) chunk.
pub const CHUNK_TARGET_BYTES: u64 = 1 << 20;
/// The directory, inside the store, where entries are written before they
/// are renamed into place.
pub const STAGING_DIR: &str = ".staging";
/// Leftovers in [`STAGING_DIR`] older than this (a saver killed part-way)
/// are removed by [`PolicyStore::open`].
pub const STALE_STAGING: Duration = Duration::from_secs(24 * 3600);

/// The elements of one array.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    /// Zarr `float32`.
    F32(Vec<f32>),
    /// Zarr `uint64`.
    U64(Vec<u64>),
}

impl ArrayData {
    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            ArrayData::F32(v) => v.len(),
            ArrayData::U64(v) => v.len(),
        }
    }
    /// True if there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Bytes per element.
    pub fn element_size(&self) -> u64 {
        match self {
            ArrayData::F32(_) => 4,
            ArrayData::U64(_) => 8,
        }
    }
    /// Element bytes, uncompressed.
    pub fn raw_bytes(&self) -> u64 {
        self.len() as u64 * self.element_size()
    }
}

/// One array of a stage: a name, a C-order shape and its elements.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedArray {
    /// Name: ASCII letters, digits, `_` and `-`.
    pub name: String,
    /// Shape; the product must equal the number of elements.
    pub shape: Vec<u64>,
    /// Elements in C (row-major) order.
    pub data: ArrayData,
}

/// One cached stage.
#[derive(Debug, Clone, PartialEq)]
pub struct Stage {
    /// `"pretrain"` or `"sampling"` (any name of ASCII letters, digits, `_`, `-`).
    pub kind: String,
    /// The hash of what the stage depends on, computed by the caller
    /// (ASCII letters, digits, `_`, `-`; a hex string in practice).
    pub key: String,
    /// What it depends on, human-readable; stored as the entry's group attributes.
    pub attributes: Map<String, Value>,
    /// The arrays, in order.
    pub arrays: Vec<NamedArray>,
}

/// Size of a saved stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SavedSize {
    /// Element bytes of all arrays, uncompressed.
    pub raw_bytes: u64,
    /// Bytes on disk of the encoded chunks (metadata documents excluded).
    pub stored_bytes: u64,
}

impl SavedSize {
    /// Percentage saved against raw, `100 · (1 − stored/raw)` (0 for empty stages).
    pub fn percent_saved(&self) -> f64 {
        if self.raw_bytes == 0 {
            0.0
        } else {
            100.0 * (1.0 - self.stored_bytes as f64 / self.raw_bytes as f64)
        }
    }
}

/// What can go wrong.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The path exists but is not a capfarm policy store (a file, a foreign
    /// directory, a corrupt root `zarr.json`, another program's Zarr
    /// hierarchy). Nothing was written.
    #[error("{}: not a capfarm policy store: {reason}", path.display())]
    NotAStore {
        /// The store path.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A capfarm store of a layout version this build does not read.
    #[error("{}: capfarm policy store of layout version {found}, this build reads version {STORE_VERSION}", path.display())]
    UnsupportedVersion {
        /// The store path.
        path: PathBuf,
        /// The version found.
        found: Value,
    },
    /// An entry that exists but cannot be read whole. Saving the same key
    /// again replaces it.
    #[error("{}: damaged policy-store entry {kind}/{key}: {reason} (delete it, or save the stage again to replace it)", path.display())]
    DamagedEntry {
        /// Stage kind.
        kind: String,
        /// Stage key.
        key: String,
        /// The entry's directory.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A stage, kind, key or array name that cannot be stored.
    #[error("invalid stage: {0}")]
    InvalidStage(String),
    /// A filesystem error.
    #[error("cannot {what} {} (Zarr store): {source}", path.display())]
    Io {
        /// What failed (`create the directory`, `read the directory`, …).
        what: &'static str,
        /// Where.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// An error of the Zarr library while writing.
    #[error("{}: zarr: {message}", path.display())]
    Zarr {
        /// Where.
        path: PathBuf,
        /// The error.
        message: String,
    },
}

impl StoreError {
    /// True for [`StoreError::DamagedEntry`]: the caller may recompute and save.
    pub fn is_damaged_entry(&self) -> bool {
        matches!(self, StoreError::DamagedEntry { .. })
    }
}

fn io_err<'a>(
    what: &'static str,
    path: &'a Path,
) -> impl FnOnce(std::io::Error) -> StoreError + 'a {
    move |source| StoreError::Io {
        what,
        path: path.to_path_buf(),
        source,
    }
}

fn zarr_err<E: std::fmt::Display>(path: &Path) -> impl FnOnce(E) -> StoreError + '_ {
    move |e| StoreError::Zarr {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Prefix of a `zarr.json` being written (then renamed into place).
const TMP_JSON_PREFIX: &str = ".tmp-zarr.json-";

/// Age past which a temporary `zarr.json` of a process that does not run
/// here is litter (see `PolicyStore::remove_dead_tmp_json`).
pub const TMP_JSON_STALE: std::time::Duration = std::time::Duration::from_secs(60);

/// Names of kinds, keys and arrays: they become directory names.
fn check_name(what: &str, name: &str) -> Result<(), StoreError> {
    let ok = !name.is_empty()
        && name.len() <= 128
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(StoreError::InvalidStage(format!(
            "{what} {name:?}: use 1 to 128 ASCII letters, digits, '_' or '-'"
        )))
    }
}

/// Chunk shape for ~[`CHUNK_TARGET_BYTES`] chunks: trailing dimensions whole
/// while they fit, one dimension split, leading dimensions 1. Every chunk is
/// then one contiguous run of the C-order data.
pub fn chunk_shape(shape: &[u64], element_size: u64) -> Vec<u64> {
    let target = (CHUNK_TARGET_BYTES / element_size).max(1);
    let mut chunk = vec![1u64; shape.len()];
    let mut inner = 1u64;
    for i in (0..shape.len()).rev() {
        let d = shape[i].max(1);
        if inner.saturating_mul(d) <= target {
            chunk[i] = d;
            inner *= d;
        } else {
            chunk[i] = (target / inner).max(1);
            break;
        }
    }
    chunk
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunk_shapes() {
        // [P, S, A] f32: one split dimension, ~1 MiB chunks.
        assert_eq!(chunk_shape(&[4, 1_680_000, 9], 4), vec![1, 29127, 9]);
        assert_eq!(chunk_shape(&[9, 300, 9], 4), vec![9, 300, 9]);
        assert_eq!(chunk_shape(&[4, 1_680_000], 8), vec![1, 131072]);
        assert_eq!(chunk_shape(&[], 4), Vec::<u64>::new());
        assert_eq!(chunk_shape(&[0, 5], 4), vec![1, 5]);
        assert_eq!(chunk_shape(&[3, 1 << 30], 4), vec![1, 1 << 18]);
    }

    #[test]
    fn names() {
        assert!(check_name("key", "00ff_a-b").is_ok());
        for bad in ["", ".staging", "a/b", "..", "zarr.json", "é"] {
            assert!(check_name("key", bad).is_err(), "{bad}");
        }
    }
}
