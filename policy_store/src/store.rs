//! The [`PolicyStore`] handle: opening (creating, or checking the root of)
//! a store, removing leftovers of killed savers, and listing entries.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use serde_json::{json, Value};
use zarrs::filesystem::FilesystemStore;

use crate::read::read_json;
use crate::write::write_json_atomic;
use crate::{
    check_name, io_err, zarr_err, StoreError, STAGING_DIR, STALE_STAGING, STORE_MARKER,
    STORE_VERSION, TMP_JSON_PREFIX, TMP_JSON_STALE,
};

/// The store: a directory holding a Zarr v3 hierarchy.
#[derive(Debug)]
pub struct PolicyStore {
    pub(crate) root: PathBuf,
    pub(crate) zarr: Arc<FilesystemStore>,
}

/// The root group document.
fn root_document() -> Value {
    json!({"zarr_format": 3, "node_type": "group", "attributes": {STORE_MARKER: STORE_VERSION}})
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
                fs::create_dir_all(&root).map_err(io_err("create the directory", &root))?;
                write_json_atomic(&root.join("zarr.json"), &root_document())?;
            }
            Err(e) => {
                return Err(StoreError::Io {
                    what: "open",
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
                        let mut entries = fs::read_dir(&root)
                            .map_err(io_err("read the directory", &root))?
                            .filter(|e| {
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
                            what: "read",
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
            if older_than(&e, STALE_STAGING) {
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
                let dead = older_than(&e, TMP_JSON_STALE)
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
    for e in fs::read_dir(dir).map_err(io_err("read the directory", dir))? {
        let e = e.map_err(io_err("read the directory", dir))?;
        if !e
            .file_type()
            .map_err(io_err("read the directory", dir))?
            .is_dir()
        {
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

/// Whether the directory entry was last modified more than `age` ago (an
/// entry whose time cannot be read is not).
fn older_than(e: &fs::DirEntry, age: Duration) -> bool {
    e.metadata()
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok())
        .is_some_and(|elapsed| elapsed > age)
}
