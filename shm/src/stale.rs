//! Removing what dead processes left behind, and nothing else.
//!
//! By default iceoryx2 cleans up after dead nodes by itself, whenever a
//! node is created or dropped and a service opened. That clean-up opens
//! each shared-memory segment of a dead node's ports, and iceoryx2 0.10
//! waits *without end* on a segment of size zero (iceoryx2-cal,
//! `dynamic_storage/posix_shared_memory.rs`, `open_impl`: the
//! `MappingSizeIsZero` arm loops without looking at its timeout; so too on
//! upstream `main` of August 2026). A process killed between creating a
//! segment's file and sizing it leaves exactly that, and capfarm's fault
//! model kills workers and coordinators at any moment (docs/reliability.md):
//! once, in CI, a SIGKILLed pool left such a file and every later worker
//! hung for good in creating its node, before capfarm's code ran.
//!
//! So capfarm's nodes run with those automatic clean-ups off ([`config`]),
//! and clean-up happens only in [`cleanup_dead_nodes`], which first removes
//! the segments of size zero that no process holds open
//! ([`remove_abandoned_segments`]) and then lets iceoryx2 remove the rest,
//! within [`CLEANUP_TIMEOUT`].

use crate::{init_logging, Result, ShmError};
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// Where iceoryx2's `ipc` services keep their shared memory (POSIX shared
/// memory, a tmpfs on Linux).
pub const SHM_DIR: &str = "/dev/shm";

/// How long [`cleanup_dead_nodes`] may take.
pub const CLEANUP_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// iceoryx2's configuration (its global one: a user's `iceoryx2.toml`
/// applies) without the automatic clean-ups of dead nodes, which could
/// wait without end (module docs). Every node of this crate uses it.
pub(crate) fn config() -> &'static Config {
    static CONFIG: OnceLock<Config> = OnceLock::new();
    CONFIG.get_or_init(|| {
        init_logging();
        let mut c = Config::global_config().clone();
        c.global.node.cleanup_dead_nodes_on_creation = false;
        c.global.node.cleanup_dead_nodes_on_destruction = false;
        c.global.service.cleanup_dead_nodes_on_open = false;
        c
    })
}

/// Removes the shared memory and other resources of every iceoryx2 node
/// whose process is dead (e.g. a SIGKILLed sweep or worker), after the
/// segments such a process abandoned half-created
/// ([`remove_abandoned_segments`]). Returns how many dead nodes were
/// cleaned up. Safe to call at any time.
///
/// Bounded by [`CLEANUP_TIMEOUT`], in case iceoryx2 waits on something
/// else it cannot open: the clean-up then returns 0 and leaves the rest to
/// the next one; its thread stays parked until the process exits.
pub fn cleanup_dead_nodes() -> Result<u64> {
    remove_abandoned_segments();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(cleanup_dead_nodes_unbounded());
    });
    rx.recv_timeout(CLEANUP_TIMEOUT).unwrap_or(Ok(0))
}

fn cleanup_dead_nodes_unbounded() -> Result<u64> {
    let mut cleaned = 0;
    Node::<ipc::Service>::list(config(), |state| {
        if let NodeState::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ShmError::new("listing iceoryx2 nodes", e))?;
    Ok(cleaned)
}

/// Removes every iceoryx2 segment in [`SHM_DIR`] whose size is zero and
/// that no process holds open, and returns their names. Such a segment was
/// abandoned while it was created: its creator holds it open from creating
/// the file until it has sized it, and nothing can map a file of size zero.
/// The size is read again after the look for holders, so a segment sized
/// meanwhile stays. Holders are looked for among the processes this one
/// may inspect (`/proc/<pid>/fd`), which include every process of this
/// user: the only ones that can write iceoryx2's owner-only files.
pub fn remove_abandoned_segments() -> Vec<String> {
    let prefix = config().global.prefix.to_string();
    let Ok(dir) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    let empty: Vec<(String, std::path::PathBuf)> = dir
        .filter_map(|e| e.ok())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .filter(|(name, path)| name.starts_with(&prefix) && is_empty_file(path))
        .collect();
    if empty.is_empty() {
        return Vec::new();
    }
    let held = open_files();
    empty
        .into_iter()
        .filter(|(_, path)| {
            !held.contains(path) && is_empty_file(path) && std::fs::remove_file(path).is_ok()
        })
        .map(|(name, _)| name)
        .collect()
}

fn is_empty_file(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| m.is_file() && m.len() == 0)
}

/// The files that some process (that this one may inspect) holds open.
fn open_files() -> std::collections::HashSet<std::path::PathBuf> {
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return Default::default();
    };
    procs
        .filter_map(|p| p.ok())
        .filter(|p| {
            p.file_name()
                .to_string_lossy()
                .bytes()
                .all(|b| b.is_ascii_digit())
        })
        .filter_map(|p| std::fs::read_dir(p.path().join("fd")).ok())
        .flat_map(|fds| fds.filter_map(|fd| std::fs::read_link(fd.ok()?.path()).ok()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs::OpenOptions;
    use std::os::unix::fs::OpenOptionsExt;

    fn segment(tag: &str) -> std::path::PathBuf {
        let prefix = config().global.prefix.to_string();
        Path::new(SHM_DIR).join(format!(
            "{prefix}capfarm_test_{tag}_{}.connection",
            std::process::id()
        ))
    }

    /// A file of size zero is removed once no process holds it; one held
    /// open (its creator is still at work), or one with content, stays.
    #[test]
    fn only_unheld_empty_segments_are_removed() {
        let held = segment("held");
        let sized = segment("sized");
        let abandoned = segment("abandoned");
        let open = |p: &Path| {
            OpenOptions::new()
                .write(true)
                .create_new(true)
                .mode(0o200)
                .open(p)
                .unwrap()
        };
        let creator = open(&held);
        open(&sized).set_len(4096).unwrap();
        drop(open(&abandoned));

        let removed = remove_abandoned_segments();
        let name = |p: &Path| p.file_name().unwrap().to_string_lossy().into_owned();
        assert!(removed.contains(&name(&abandoned)), "{removed:?}");
        assert!(!abandoned.exists());
        assert!(held.exists() && sized.exists(), "{removed:?}");
        drop(creator);
        let removed = remove_abandoned_segments();
        assert!(
            removed.contains(&name(&held)) && !held.exists(),
            "{removed:?}"
        );
        assert!(sized.exists());
        std::fs::remove_file(&sized).unwrap();
    }
}
