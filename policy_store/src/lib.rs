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

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde_json::{json, Map, Value};
use zarrs::array::codec::{BytesCodec, ZstdCodec};
use zarrs::array::{data_type, Array, ArrayBuilder, ArrayMetadataOptions, CodecOptions};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::GroupBuilder;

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
    #[error("{}: {source}", path.display())]
    Io {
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

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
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

/// The store: a directory holding a Zarr v3 hierarchy.
#[derive(Debug)]
pub struct PolicyStore {
    root: PathBuf,
    zarr: Arc<FilesystemStore>,
}

/// The root group document.
fn root_document() -> Value {
    json!({"zarr_format": 3, "node_type": "group", "attributes": {STORE_MARKER: STORE_VERSION}})
}

/// A group document without attributes (the kind groups).
fn plain_group_document() -> Value {
    json!({"zarr_format": 3, "node_type": "group", "attributes": {}})
}

/// Prefix of a `zarr.json` being written (then renamed into place).
const TMP_JSON_PREFIX: &str = ".tmp-zarr.json-";

/// Age past which a temporary `zarr.json` of a process that does not run
/// here is litter (see `PolicyStore::remove_dead_tmp_json`).
pub const TMP_JSON_STALE: std::time::Duration = std::time::Duration::from_secs(60);

static UNIQUE: AtomicU64 = AtomicU64::new(0);

/// A name no other saver (thread or process) uses.
fn unique_name(prefix: &str) -> String {
    let n = UNIQUE.fetch_add(1, Ordering::Relaxed);
    let t = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    format!("{prefix}{}-{n}-{t}", std::process::id())
}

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

/// Writes `value` to `path` atomically (temporary file beside it, fsync, rename).
fn write_json_atomic(path: &Path, value: &Value) -> Result<(), StoreError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let tmp = dir.join(unique_name(TMP_JSON_PREFIX));
    let text = serde_json::to_string_pretty(value).expect("JSON value serialises");
    let write = || -> std::io::Result<()> {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        fs::rename(&tmp, path)?;
        sync_dir(dir)
    };
    write().map_err(|e| {
        let _ = fs::remove_file(&tmp);
        StoreError::Io {
            path: path.to_path_buf(),
            source: e,
        }
    })
}

fn sync_dir(dir: &Path) -> std::io::Result<()> {
    fs::File::open(dir)?.sync_all()
}

/// Bytes of the files under `dir`, recursively; and fsync of every directory.
fn walk_sizes_and_sync(dir: &Path) -> std::io::Result<u64> {
    let mut total = 0;
    for e in fs::read_dir(dir)? {
        let e = e?;
        let ft = e.file_type()?;
        if ft.is_dir() {
            total += walk_sizes_and_sync(&e.path())?;
        } else {
            total += e.metadata()?.len();
        }
    }
    sync_dir(dir)?;
    Ok(total)
}

/// Decodes a float32 array into `out` chunk by chunk. Chunks laid out by
/// [`chunk_shape`] are contiguous runs of the C-order data, read in order;
/// an array chunked otherwise (written by another tool) is read whole.
fn read_f32_chunks(array: &Array<FilesystemStore>, out: &mut [f32]) -> Result<(), String> {
    let shape = array.shape().to_vec();
    let ours = chunk_shape(&shape, 4);
    let chunk: Vec<u64> = array
        .chunk_shape(&vec![0; shape.len()])
        .map_err(|e| e.to_string())?
        .iter()
        .map(|c| c.get())
        .collect();
    if chunk != ours {
        let all = array
            .retrieve_array_subset::<Vec<f32>>(&array.subset_all())
            .map_err(|e| e.to_string())?;
        out.copy_from_slice(&all);
        return Ok(());
    }
    let grid = array.chunk_grid_shape().to_vec();
    let mut at = 0;
    for i in 0..grid.iter().product::<u64>() {
        let idx = zarrs::array::unravel_index(i, &grid).ok_or("bad chunk grid")?;
        let subset = array
            .chunk_subset_bounded(&idx)
            .map_err(|e| e.to_string())?;
        let part = array
            .retrieve_array_subset::<Vec<f32>>(&subset)
            .map_err(|e| e.to_string())?;
        out.get_mut(at..at + part.len())
            .ok_or("the chunks hold more values than the array")?
            .copy_from_slice(&part);
        at += part.len();
    }
    if at != out.len() {
        return Err(format!("the chunks hold {at} of {} values", out.len()));
    }
    Ok(())
}

fn read_json(path: &Path) -> Result<Result<Value, String>, std::io::Error> {
    let bytes = fs::read(path)?;
    Ok(serde_json::from_slice(&bytes)
        .map_err(|e| format!("{} is not valid JSON ({e})", path.display())))
}

impl PolicyStore {
    /// Opens the store at `path`, creating it (and its parents) if the path
    /// does not exist or is an empty directory. A file, a non-empty
    /// directory without `zarr.json`, an unreadable root `zarr.json` or a
    /// Zarr hierarchy that is not capfarm's gives [`StoreError::NotAStore`]
    /// and leaves the path untouched.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let root = path.to_path_buf();
        let not_store = |reason: String| StoreError::NotAStore {
            path: root.clone(),
            reason,
        };
        match fs::metadata(&root) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                fs::create_dir_all(&root).map_err(io_err(&root))?;
                write_json_atomic(&root.join("zarr.json"), &root_document())?;
            }
            Err(e) => {
                return Err(StoreError::Io {
                    path: root,
                    source: e,
                })
            }
            Ok(m) if !m.is_dir() => return Err(not_store("it is a file, not a directory".into())),
            Ok(_) => {
                let meta = root.join("zarr.json");
                match read_json(&meta) {
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                        if root.join(".zgroup").exists() || root.join(".zarray").exists() {
                            return Err(not_store(
                                "a Zarr v2 hierarchy (.zgroup/.zarray), a capfarm store is Zarr v3"
                                    .into(),
                            ));
                        }
                        // Empty but for another opener's zarr.json on its way in: ours too.
                        let mut entries = fs::read_dir(&root).map_err(io_err(&root))?.filter(|e| {
                            !e.as_ref().is_ok_and(|e| {
                                e.file_name().to_string_lossy().starts_with(TMP_JSON_PREFIX)
                            })
                        });
                        if entries.next().is_some() {
                            // Another opener may have renamed its zarr.json in
                            // since we read (and begun to save): then it is a
                            // store after all.
                            match read_json(&meta) {
                                Ok(Ok(doc)) => Self::check_root(&root, &doc)?,
                                Ok(Err(reason)) => return Err(not_store(reason)),
                                Err(_) => return Err(not_store(
                                    "the directory is not empty and has no zarr.json (not a Zarr v3 store)".into(),
                                )),
                            }
                        } else {
                            write_json_atomic(&meta, &root_document())?;
                        }
                    }
                    Err(e) => {
                        return Err(StoreError::Io {
                            path: meta,
                            source: e,
                        })
                    }
                    Ok(Err(reason)) => return Err(not_store(reason)),
                    Ok(Ok(doc)) => Self::check_root(&root, &doc)?,
                }
            }
        }
        let zarr = FilesystemStore::new(&root).map_err(zarr_err(&root))?;
        let store = PolicyStore {
            root,
            zarr: Arc::new(zarr),
        };
        store.remove_stale_staging();
        Ok(store)
    }

    fn check_root(root: &Path, doc: &Value) -> Result<(), StoreError> {
        let not_store = |reason: &str| StoreError::NotAStore {
            path: root.to_path_buf(),
            reason: reason.to_string(),
        };
        if let Some(v) = doc.get("zarr_format").filter(|v| **v != json!(3)) {
            return Err(not_store(&format!(
                "zarr.json has zarr_format {v}, a capfarm store is Zarr v3"
            )));
        }
        if doc.get("zarr_format").is_none() {
            return Err(not_store(
                "zarr.json is not Zarr v3 metadata (no zarr_format)",
            ));
        }
        if doc.get("node_type") != Some(&json!("group")) {
            return Err(not_store("the root of the Zarr store is not a group"));
        }
        match doc.get("attributes").and_then(|a| a.get(STORE_MARKER)) {
            None => Err(not_store(&format!(
                "a Zarr v3 group without the {STORE_MARKER:?} attribute (another program's store)"
            ))),
            Some(v) if *v == json!(STORE_VERSION) => Ok(()),
            Some(v) => Err(StoreError::UnsupportedVersion {
                path: root.to_path_buf(),
                found: v.clone(),
            }),
        }
    }

    /// Best effort: removes leftovers of savers killed part-way.
    fn remove_stale_staging(&self) {
        self.remove_dead_tmp_json();
        let staging = self.root.join(STAGING_DIR);
        let Ok(rd) = fs::read_dir(&staging) else {
            return;
        };
        for e in rd.flatten() {
            let old = e
                .metadata()
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok())
                .is_some_and(|age| age > STALE_STAGING);
            if old {
                let _ = fs::remove_dir_all(e.path()).or_else(|_| fs::remove_file(e.path()));
            }
        }
    }

    /// Removes `.tmp-zarr.json-<pid>-…` files that a killed process left
    /// (in the root and the kind directories, where `zarr.json` files are
    /// written): only those whose writer `pid` does not run here and that
    /// are older than [`TMP_JSON_STALE`], so another live saver's file is
    /// never touched — also one on another node of a shared filesystem,
    /// whose pid this node cannot check (a writer renames its file within
    /// milliseconds; docs/reliability.md).
    fn remove_dead_tmp_json(&self) {
        let mut dirs = vec![self.root.clone()];
        if let Ok(rd) = fs::read_dir(&self.root) {
            dirs.extend(
                rd.flatten()
                    .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
                    .map(|e| e.path()),
            );
        }
        for dir in dirs {
            let Ok(rd) = fs::read_dir(&dir) else { continue };
            for e in rd.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let Some(rest) = name.strip_prefix(TMP_JSON_PREFIX) else {
                    continue;
                };
                let pid = rest.split('-').next().and_then(|p| p.parse::<u32>().ok());
                let old = e
                    .metadata()
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age > TMP_JSON_STALE);
                let dead = old
                    && pid.is_some_and(|pid| {
                        pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists()
                    });
                if dead {
                    let _ = fs::remove_file(e.path());
                }
            }
        }
    }

    /// The store's directory.
    pub fn path(&self) -> &Path {
        &self.root
    }

    /// The directory of entry `kind`/`key`.
    pub fn entry_path(&self, kind: &str, key: &str) -> PathBuf {
        self.root.join(kind).join(key)
    }

    /// Loads entry `kind`/`key`: `None` if absent; [`StoreError::DamagedEntry`]
    /// if it exists but cannot be read whole (see the crate docs).
    pub fn load(&self, kind: &str, key: &str) -> Result<Option<Stage>, StoreError> {
        check_name("kind", kind)?;
        check_name("key", key)?;
        if !self.entry_exists(kind, key)? {
            return Ok(None);
        }
        self.read_entry(kind, key)
            .map(Some)
            .map_err(|reason| self.damaged(kind, key, reason))
    }

    fn read_entry(&self, kind: &str, key: &str) -> Result<Stage, String> {
        let (attributes, names) = self.read_group(kind, key)?;
        let mut arrays = Vec::with_capacity(names.len());
        for name in names {
            arrays.push(
                self.read_array(kind, key, &name)
                    .map_err(|e| format!("array {name}: {e}"))?,
            );
        }
        Ok(Stage {
            kind: kind.to_string(),
            key: key.to_string(),
            attributes,
            arrays,
        })
    }

    /// Whether entry `kind`/`key` exists (as anything: a damaged entry too).
    fn entry_exists(&self, kind: &str, key: &str) -> Result<bool, StoreError> {
        let dir = self.entry_path(kind, key);
        match fs::symlink_metadata(&dir) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
            Err(e) => Err(StoreError::Io {
                path: dir,
                source: e,
            }),
            Ok(_) => Ok(true),
        }
    }

    /// The entry group's attributes (less the array list) and array names.
    fn read_group(
        &self,
        kind: &str,
        key: &str,
    ) -> Result<(Map<String, Value>, Vec<String>), String> {
        let dir = self.entry_path(kind, key);
        if !dir.is_dir() {
            return Err("not a directory".into());
        }
        let doc = read_json(&dir.join("zarr.json")).map_err(|e| format!("zarr.json: {e}"))??;
        if doc.get("zarr_format") != Some(&json!(3))
            || doc.get("node_type") != Some(&json!("group"))
        {
            return Err("zarr.json is not a Zarr v3 group".into());
        }
        let mut attributes = match doc.get("attributes") {
            Some(Value::Object(m)) => m.clone(),
            None => Map::new(),
            Some(_) => return Err("group attributes are not a JSON object".into()),
        };
        let names: Vec<String> = match attributes.remove(ARRAYS_ATTRIBUTE) {
            Some(Value::Array(v)) => v
                .into_iter()
                .map(|n| {
                    n.as_str()
                        .map(str::to_string)
                        .ok_or_else(|| format!("{ARRAYS_ATTRIBUTE} holds a non-string"))
                })
                .collect::<Result<_, _>>()?,
            _ => {
                return Err(format!(
                    "group attribute {ARRAYS_ATTRIBUTE} (the list of arrays) is missing"
                ))
            }
        };
        for name in &names {
            check_name("array", name).map_err(|e| e.to_string())?;
        }
        Ok((attributes, names))
    }

    /// Whether entry `kind`/`key` holds float32 array `name` of shape
    /// `shape`, every chunk present (nothing is decoded). `Ok(false)`: the
    /// entry does not exist. A damaged entry, or an array of another type
    /// or shape, is an error.
    pub fn has_f32(
        &self,
        kind: &str,
        key: &str,
        name: &str,
        shape: &[u64],
    ) -> Result<bool, StoreError> {
        Ok(self.open_f32(kind, key, name, shape)?.is_some())
    }

    /// [`Self::has_f32`], and every chunk decodes (one chunk in memory at a
    /// time): a damaged entry is found here, where the caller can still
    /// recompute it, rather than while loading it.
    pub fn verify_f32(
        &self,
        kind: &str,
        key: &str,
        name: &str,
        shape: &[u64],
    ) -> Result<bool, StoreError> {
        let Some(array) = self.open_f32(kind, key, name, shape)? else {
            return Ok(false);
        };
        let grid = array.chunk_grid_shape().to_vec();
        for i in 0..grid.iter().product::<u64>() {
            let decoded = zarrs::array::unravel_index(i, &grid)
                .ok_or_else(|| "bad chunk grid".to_string())
                .and_then(|idx| {
                    array
                        .retrieve_chunk::<Vec<f32>>(&idx)
                        .map(drop)
                        .map_err(|e| e.to_string())
                });
            decoded.map_err(|e| self.damaged(kind, key, format!("array {name}: {e}")))?;
        }
        Ok(true)
    }

    /// Reads float32 array `name` of entry `kind`/`key`, whose shape must
    /// be `shape`, straight into `out` (`out.len()` = the shape's product),
    /// one ~1 MiB chunk at a time: the array never exists twice in memory,
    /// so a caller can load it directly into shared memory. `Ok(false)`:
    /// the entry does not exist (`out` untouched). Errors as [`Self::has_f32`].
    pub fn load_f32_into(
        &self,
        kind: &str,
        key: &str,
        name: &str,
        shape: &[u64],
        out: &mut [f32],
    ) -> Result<bool, StoreError> {
        if shape.iter().product::<u64>() != out.len() as u64 {
            return Err(StoreError::InvalidStage(format!(
                "array {name}: shape {shape:?} does not hold {} values",
                out.len()
            )));
        }
        let Some(array) = self.open_f32(kind, key, name, shape)? else {
            return Ok(false);
        };
        read_f32_chunks(&array, out)
            .map_err(|e| self.damaged(kind, key, format!("array {name}: {e}")))?;
        Ok(true)
    }

    fn damaged(&self, kind: &str, key: &str, reason: String) -> StoreError {
        StoreError::DamagedEntry {
            kind: kind.to_string(),
            key: key.to_string(),
            path: self.entry_path(kind, key),
            reason,
        }
    }

    /// Array `name` of entry `kind`/`key`, checked to be float32 of
    /// `shape` with every chunk present; `None`: no such entry.
    fn open_f32(
        &self,
        kind: &str,
        key: &str,
        name: &str,
        shape: &[u64],
    ) -> Result<Option<Array<FilesystemStore>>, StoreError> {
        check_name("kind", kind)?;
        check_name("key", key)?;
        check_name("array", name)?;
        if !self.entry_exists(kind, key)? {
            return Ok(None);
        }
        let (_, names) = self
            .read_group(kind, key)
            .map_err(|e| self.damaged(kind, key, e))?;
        if !names.iter().any(|n| n == name) {
            return Err(self.damaged(kind, key, format!("it has no array {name}")));
        }
        let (array, dtype) = self
            .open_array(kind, key, name)
            .map_err(|e| self.damaged(kind, key, format!("array {name}: {e}")))?;
        if dtype != "float32" || array.shape() != shape {
            return Err(StoreError::InvalidStage(format!(
                "{kind}/{key} array {name} is {dtype} {:?}, expected float32 {shape:?}",
                array.shape()
            )));
        }
        Ok(Some(array))
    }

    /// Opens array `name` of an entry after checking that every chunk
    /// exists (a missing chunk would read as fill values); returns it and
    /// its data type name.
    fn open_array(
        &self,
        kind: &str,
        key: &str,
        name: &str,
    ) -> Result<(Array<FilesystemStore>, String), String> {
        let node = format!("/{kind}/{key}/{name}");
        let meta = self.root.join(kind).join(key).join(name).join("zarr.json");
        let doc = read_json(&meta).map_err(|e| format!("zarr.json: {e}"))??;
        let dtype = doc
            .get("data_type")
            .and_then(Value::as_str)
            .unwrap_or("")
            .to_string();
        let array = Array::open(self.zarr.clone(), &node).map_err(|e| e.to_string())?;
        let grid = array.chunk_grid_shape().to_vec();
        let n_chunks: u64 = grid.iter().product();
        for i in 0..n_chunks {
            let idx = zarrs::array::unravel_index(i, &grid).ok_or("bad chunk grid")?;
            let key = array.chunk_key(&idx);
            let file = self.root.join(key.as_str());
            if !file.is_file() {
                return Err(format!("chunk {} is missing", key.as_str()));
            }
        }
        Ok((array, dtype))
    }

    fn read_array(&self, kind: &str, key: &str, name: &str) -> Result<NamedArray, String> {
        let (array, dtype) = self.open_array(kind, key, name)?;
        let shape = array.shape().to_vec();
        let all = array.subset_all();
        let data = match dtype.as_str() {
            "float32" => ArrayData::F32(
                array
                    .retrieve_array_subset::<Vec<f32>>(&all)
                    .map_err(|e| e.to_string())?,
            ),
            "uint64" => ArrayData::U64(
                array
                    .retrieve_array_subset::<Vec<u64>>(&all)
                    .map_err(|e| e.to_string())?,
            ),
            other => return Err(format!("data type {other:?}, expected float32 or uint64")),
        };
        Ok(NamedArray {
            name: name.to_string(),
            shape,
            data,
        })
    }

    /// Saves `stage` atomically (see the crate docs). If a complete entry of
    /// the same kind and key already exists (another saver was first), it is
    /// kept and this call succeeds; a damaged one is replaced. Returns the
    /// sizes of what this call encoded.
    pub fn save(&self, stage: &Stage) -> Result<SavedSize, StoreError> {
        validate(stage)?;
        let (kind, key) = (stage.kind.as_str(), stage.key.as_str());
        let kind_dir = self.root.join(kind);
        if !kind_dir.join("zarr.json").is_file() {
            fs::create_dir_all(&kind_dir).map_err(io_err(&kind_dir))?;
            write_json_atomic(&kind_dir.join("zarr.json"), &plain_group_document())?;
        }
        let staging = self.root.join(STAGING_DIR);
        let tmp = staging.join(unique_name(&format!("{kind}-{key}-")));
        // Another saver may remove the (empty) staging directory between
        // our create_dir_all and create_dir: try again.
        let mut made = Err(std::io::Error::other("unreachable"));
        for _ in 0..10 {
            made = fs::create_dir_all(&staging).and_then(|_| fs::create_dir(&tmp));
            match &made {
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                _ => break,
            }
        }
        made.map_err(io_err(&tmp))?;
        let result = self.save_into(stage, &tmp, &kind_dir);
        if tmp.exists() {
            let _ = fs::remove_dir_all(&tmp);
        }
        // Leave no staging directory behind when no other save is under way
        // (it fails, harmlessly, when one is).
        let _ = fs::remove_dir(&staging);
        result
    }

    fn save_into(
        &self,
        stage: &Stage,
        tmp: &Path,
        kind_dir: &Path,
    ) -> Result<SavedSize, StoreError> {
        let size = write_entry(stage, tmp)?;
        let dest = kind_dir.join(&stage.key);
        for attempt in 0..3 {
            match fs::rename(tmp, &dest) {
                Ok(()) => {
                    sync_dir(kind_dir).map_err(io_err(kind_dir))?;
                    return Ok(size);
                }
                Err(e) if dest.exists() => {
                    // Another saver was first (or a damaged entry is in the way).
                    match self.load(&stage.kind, &stage.key) {
                        Ok(Some(_)) => return Ok(size),
                        Ok(None) => continue, // it vanished: try again
                        Err(err) if err.is_damaged_entry() && attempt < 2 => {
                            let trash = self.root.join(STAGING_DIR).join(unique_name("trash-"));
                            if fs::rename(&dest, &trash).is_ok() {
                                let _ =
                                    fs::remove_dir_all(&trash).or_else(|_| fs::remove_file(&trash));
                            }
                        }
                        Err(err) if err.is_damaged_entry() => {
                            return Err(StoreError::Io {
                                path: dest,
                                source: e,
                            });
                        }
                        Err(err) => return Err(err),
                    }
                }
                Err(e) => {
                    return Err(StoreError::Io {
                        path: dest,
                        source: e,
                    })
                }
            }
        }
        Err(StoreError::Io {
            path: dest,
            source: std::io::Error::other("could not move the entry into place"),
        })
    }

    /// Every entry, as `(kind, key)`, sorted.
    pub fn entries(&self) -> Result<Vec<(String, String)>, StoreError> {
        let mut out = Vec::new();
        for kind in list_dirs(&self.root)? {
            let kind_dir = self.root.join(&kind);
            if !kind_dir.join("zarr.json").is_file() {
                continue;
            }
            for key in list_dirs(&kind_dir)? {
                out.push((kind.clone(), key));
            }
        }
        out.sort();
        Ok(out)
    }
}

/// Sub-directories whose names are valid store names (so not `.staging`).
fn list_dirs(dir: &Path) -> Result<Vec<String>, StoreError> {
    let mut out = Vec::new();
    for e in fs::read_dir(dir).map_err(io_err(dir))? {
        let e = e.map_err(io_err(dir))?;
        if !e.file_type().map_err(io_err(dir))?.is_dir() {
            continue;
        }
        if let Some(name) = e.file_name().to_str() {
            if check_name("", name).is_ok() {
                out.push(name.to_string());
            }
        }
    }
    Ok(out)
}

fn validate(stage: &Stage) -> Result<(), StoreError> {
    check_name("kind", &stage.kind)?;
    check_name("key", &stage.key)?;
    if stage.attributes.contains_key(ARRAYS_ATTRIBUTE) {
        return Err(StoreError::InvalidStage(format!(
            "attribute {ARRAYS_ATTRIBUTE:?} is reserved"
        )));
    }
    let mut seen = std::collections::HashSet::new();
    for a in &stage.arrays {
        check_name("array", &a.name)?;
        if !seen.insert(a.name.as_str()) {
            return Err(StoreError::InvalidStage(format!(
                "array name {:?} used twice",
                a.name
            )));
        }
        let n = a.shape.iter().try_fold(1u64, |acc, &d| acc.checked_mul(d));
        if n != Some(a.data.len() as u64) {
            return Err(StoreError::InvalidStage(format!(
                "array {:?}: shape {:?} does not match its {} elements",
                a.name,
                a.shape,
                a.data.len()
            )));
        }
    }
    Ok(())
}

/// Writes the entry's group and arrays into the empty directory `dir`.
fn write_entry(stage: &Stage, dir: &Path) -> Result<SavedSize, StoreError> {
    let store = Arc::new(FilesystemStore::new(dir).map_err(zarr_err(dir))?);
    let mut attributes = stage.attributes.clone();
    attributes.insert(
        ARRAYS_ATTRIBUTE.into(),
        Value::Array(
            stage
                .arrays
                .iter()
                .map(|a| Value::String(a.name.clone()))
                .collect(),
        ),
    );
    let mut builder = GroupBuilder::new();
    builder.attributes(attributes);
    builder
        .build(store.clone(), "/")
        .and_then(|g| Ok(g.store_metadata()?))
        .map_err(zarr_err(dir))?;

    let meta_opts = ArrayMetadataOptions::default().with_include_zarrs_metadata(false);
    let codec_opts = CodecOptions::default().with_store_empty_chunks(true);
    let mut raw = 0;
    for a in &stage.arrays {
        let here = dir.join(&a.name);
        let chunks = chunk_shape(&a.shape, a.data.element_size());
        let (dtype, fill) = match a.data {
            ArrayData::F32(_) => (data_type::float32(), zarrs::array::FillValue::from(0f32)),
            ArrayData::U64(_) => (data_type::uint64(), zarrs::array::FillValue::from(0u64)),
        };
        let array = ArrayBuilder::new(a.shape.clone(), chunks, dtype, fill)
            .array_to_bytes_codec(Arc::new(BytesCodec::little()))
            .bytes_to_bytes_codecs(vec![Arc::new(ZstdCodec::new(ZSTD_LEVEL, true))])
            .build(store.clone(), &format!("/{}", a.name))
            .map_err(zarr_err(&here))?;
        array
            .store_metadata_opt(&meta_opts)
            .map_err(zarr_err(&here))?;
        let all = array.subset_all();
        let stored = match &a.data {
            ArrayData::F32(v) => array.store_array_subset_opt(&all, v.as_slice(), &codec_opts),
            ArrayData::U64(v) => array.store_array_subset_opt(&all, v.as_slice(), &codec_opts),
        };
        stored.map_err(zarr_err(&here))?;
        raw += a.data.raw_bytes();
    }
    // Everything under an array's directory but its zarr.json is chunks
    // (`c/...`, or the file `c` of a 0-d array).
    let mut stored = 0;
    for a in &stage.arrays {
        let chunks = dir.join(&a.name).join("c");
        stored += match fs::metadata(&chunks) {
            Ok(m) if m.is_dir() => walk_sizes_and_sync(&chunks).map_err(io_err(&chunks))?,
            Ok(m) => m.len(),
            Err(_) => 0,
        };
    }
    walk_sizes_and_sync(dir).map_err(io_err(dir))?;
    Ok(SavedSize {
        raw_bytes: raw,
        stored_bytes: stored,
    })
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
