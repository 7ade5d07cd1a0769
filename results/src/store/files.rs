//! The files next to the results file: their paths, fsync, the writer's
//! lock.

use std::fs::{self, OpenOptions};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use super::StoreError;

/// `<file><suffix>`, e.g. `runs/x.h5.journal`.
pub(super) fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

pub(super) fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

pub(super) fn fsync_dir(dir: &Path) -> Result<(), StoreError> {
    fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(StoreError::io("fsync the directory", dir))
}

pub(super) fn fsync_file(path: &Path) -> Result<(), StoreError> {
    fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(StoreError::io("fsync", path))
}

pub(super) fn new_store_id() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    h.write_u128(now);
    h.write_u32(std::process::id());
    h.finish()
}

/// Takes the writer's lock `<file>.lock` (flock, released by the kernel when
/// the process dies).
pub(super) fn take_lock(
    lock_path: &Path,
    path: &Path,
    creating: bool,
) -> Result<fs::File, StoreError> {
    let op = if creating {
        "create the results file"
    } else {
        "write next to the results file"
    };
    loop {
        let f = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(lock_path)
            .map_err(StoreError::io(op, path))?;
        // A held lock is retried for about 250 ms before we give up: a
        // process being spawned (by this process or a sibling thread) holds
        // copies of our descriptors, the lock's included, until its exec
        // closes them.
        let mut tries = 0;
        loop {
            // std's `try_lock` is flock(2) with LOCK_EX | LOCK_NB on Linux.
            match f.try_lock() {
                Ok(()) => break,
                Err(fs::TryLockError::WouldBlock) => {}
                Err(fs::TryLockError::Error(e)) => {
                    return Err(StoreError::io("lock", lock_path)(e))
                }
            }
            tries += 1;
            if tries > 25 {
                return Err(StoreError::Locked {
                    path: path.into(),
                    lock: lock_path.into(),
                });
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        // The lock file may have been removed (by a finishing writer) between
        // our open and flock: only a lock on the file the path names counts.
        let ours = f
            .metadata()
            .map_err(StoreError::io("lock", lock_path))?
            .ino();
        match fs::metadata(lock_path) {
            Ok(m) if m.ino() == ours => return Ok(f),
            _ => continue,
        }
    }
}
