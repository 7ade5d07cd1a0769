//! Loading entries: whole stages, and float32 arrays checked, verified or
//! read chunk by chunk into a caller's buffer.

use std::fs;
use std::path::Path;

use serde_json::{json, Map, Value};
use zarrs::array::Array;
use zarrs::filesystem::FilesystemStore;

use crate::{
    check_name, chunk_shape, ArrayData, NamedArray, PolicyStore, Stage, StoreError,
    ARRAYS_ATTRIBUTE,
};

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

pub(crate) fn read_json(path: &Path) -> Result<Result<Value, String>, std::io::Error> {
    let bytes = fs::read(path)?;
    Ok(serde_json::from_slice(&bytes)
        .map_err(|e| format!("{} is not valid JSON ({e})", path.display())))
}

impl PolicyStore {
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
                what: "look for",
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
}
