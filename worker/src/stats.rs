//! Plan-cache statistics of the worker processes, as they reach the
//! coordinator: every worker rewrites `worker-<pid>.json` (a serialised
//! [`CacheStats`], cumulative) in the sweep's statistics directory after
//! each unit and before sending the unit's result; once the pool is done,
//! the coordinator adds up every file ([`collect`]). A worker that died
//! leaves the figures of its last finished unit. The directory is private
//! to one sweep run ([`StatsDir`]) and removed with it.

use crate::StatsError;
use capfarm_planner::CacheStats;
use std::path::{Path, PathBuf};

/// The statistics file of worker process `pid` in `dir`.
pub fn worker_file(dir: &Path, pid: u32) -> PathBuf {
    dir.join(format!("worker-{pid}.json"))
}

/// Replaces `path` with `stats` (write a sibling, rename over), so a
/// reader sees the old or the new figures, never a torn file.
pub fn write(path: &Path, stats: &CacheStats) -> Result<(), StatsError> {
    let tmp = path.with_extension("json.tmp");
    let json = serde_json::to_vec(stats).expect("plan-cache statistics serialise");
    std::fs::write(&tmp, json)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(StatsError::io("cannot write plan-cache statistics", path))
}

/// The sum of every worker's statistics in `dir` (an absent directory
/// sums to zero).
pub fn collect(dir: &Path) -> Result<CacheStats, StatsError> {
    let mut total = CacheStats::default();
    let what = "cannot read plan-cache statistics in";
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(total),
        Err(e) => return Err(StatsError::io(what, dir)(e)),
    };
    for entry in entries {
        let path = entry.map_err(StatsError::io(what, dir))?.path();
        if path.extension().is_some_and(|x| x == "json") {
            let text = std::fs::read(&path).map_err(StatsError::io("cannot read", &path))?;
            let s: CacheStats = serde_json::from_slice(&text)
                .map_err(|source| StatsError::Decode { path, source })?;
            total.merge(&s);
        }
    }
    Ok(total)
}

/// A fresh statistics directory under the system's temporary directory,
/// removed (with its files) on drop.
#[derive(Debug)]
pub struct StatsDir {
    path: PathBuf,
}

impl StatsDir {
    /// Creates `capfarm-plan-stats-<pid>-<n>` in the temporary directory.
    pub fn create() -> Result<StatsDir, StatsError> {
        let base = std::env::temp_dir();
        remove_dead(&base);
        for n in 0..1000u32 {
            let path = base.join(format!("capfarm-plan-stats-{}-{n}", std::process::id()));
            match std::fs::create_dir(&path) {
                Ok(()) => return Ok(StatsDir { path }),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(StatsError::io("cannot create", &path)(e)),
            }
        }
        Err(StatsError::NoDirectory { base })
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Removes the statistics directories of coordinators that no longer run
/// (a SIGKILLed sweep cannot remove its own; docs/reliability.md).
fn remove_dead(base: &Path) {
    let Ok(rd) = std::fs::read_dir(base) else {
        return;
    };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix("capfarm-plan-stats-") else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

impl Drop for StatsDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_of_several_workers_add_up() {
        let dir = StatsDir::create().unwrap();
        let a = CacheStats {
            local_hits: 5,
            redis_hits: 2,
            misses: 3,
            rejected: 1,
        };
        let b = CacheStats {
            local_hits: 1,
            redis_hits: 0,
            misses: 7,
            rejected: 0,
        };
        write(&worker_file(dir.path(), 1), &CacheStats::default()).unwrap();
        write(&worker_file(dir.path(), 1), &a).unwrap();
        write(&worker_file(dir.path(), 2), &b).unwrap();
        let mut want = a;
        want.merge(&b);
        assert_eq!(collect(dir.path()).unwrap(), want);
        let kept = dir.path().to_path_buf();
        drop(dir);
        assert!(!kept.exists());
        assert_eq!(collect(&kept).unwrap(), CacheStats::default());
    }
}
