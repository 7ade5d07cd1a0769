//! Saving entries: validation, writing under `.staging/`, the atomic rename
//! into place, and the atomic `zarr.json` writes and fsyncs behind it.

use std::fs;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{SystemTime, UNIX_EPOCH};

use serde_json::{json, Value};
use zarrs::array::codec::{BytesCodec, ZstdCodec};
use zarrs::array::{data_type, ArrayBuilder, ArrayMetadataOptions, CodecOptions};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::GroupBuilder;

use crate::{
    check_name, chunk_shape, io_err, zarr_err, ArrayData, PolicyStore, SavedSize, Stage,
    StoreError, ARRAYS_ATTRIBUTE, STAGING_DIR, TMP_JSON_PREFIX, ZSTD_LEVEL,
};

/// A group document without attributes (the kind groups).
fn plain_group_document() -> Value {
    json!({"zarr_format": 3, "node_type": "group", "attributes": {}})
}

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

/// Writes `value` to `path` atomically (temporary file beside it, fsync, rename).
pub(crate) fn write_json_atomic(path: &Path, value: &Value) -> Result<(), StoreError> {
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
            what: "write",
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

impl PolicyStore {
    /// Saves `stage` atomically (see the crate docs). If a complete entry of
    /// the same kind and key already exists (another saver was first), it is
    /// kept and this call succeeds; a damaged one is replaced. Returns the
    /// sizes of what this call encoded.
    pub fn save(&self, stage: &Stage) -> Result<SavedSize, StoreError> {
        validate(stage)?;
        let (kind, key) = (stage.kind.as_str(), stage.key.as_str());
        let kind_dir = self.root.join(kind);
        if !kind_dir.join("zarr.json").is_file() {
            fs::create_dir_all(&kind_dir).map_err(io_err("create the directory", &kind_dir))?;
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
        made.map_err(io_err("create the staging directory", &tmp))?;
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
                    sync_dir(kind_dir).map_err(io_err("sync the directory", kind_dir))?;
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
                                what: "move the stage into",
                                path: dest,
                                source: e,
                            });
                        }
                        Err(err) => return Err(err),
                    }
                }
                Err(e) => {
                    return Err(StoreError::Io {
                        what: "move the stage into",
                        path: dest,
                        source: e,
                    })
                }
            }
        }
        Err(StoreError::Io {
            what: "move the stage into",
            path: dest,
            source: std::io::Error::other("could not move the entry into place"),
        })
    }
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
            Ok(m) if m.is_dir() => {
                walk_sizes_and_sync(&chunks).map_err(io_err("sync the chunks of", &chunks))?
            }
            Ok(m) => m.len(),
            Err(_) => 0,
        };
    }
    walk_sizes_and_sync(dir).map_err(io_err("sync the stage", dir))?;
    Ok(SavedSize {
        raw_bytes: raw,
        stored_bytes: stored,
    })
}
