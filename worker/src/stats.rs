//! Plan-cache statistics of the worker processes, as they reach the
//! coordinator: every worker rewrites `worker-<pid>.json` (a serialised
//! [`CacheStats`], cumulative) in the sweep's statistics directory after
//! each unit and before sending the unit's result; once the pool is done,
//! the coordinator adds up every file ([`collect`]). A worker that died
//! leaves the figures of its last finished unit. The directory is private
//! to one sweep run ([`StatsDir`]) and removed with it.

use capfarm_planner::CacheStats;
use std::path::{Path, PathBuf};

/// The statistics file of worker process `pid` in `dir`.
pub fn worker_file(dir: &Path, pid: u32) -> PathBuf {
    dir.join(format!("worker-{pid}.json"))
}

/// Replaces `path` with `stats` (write a sibling, rename over), so a
/// reader sees the old or the new figures, never a torn file.
pub fn write(path: &Path, stats: &CacheStats) -> Result<(), String> {
    let tmp = path.with_extension("json.tmp");
    let json = serde_json::to_vec(stats).map_err(|e| format!("plan-cache statistics: {e}"))?;
    std::fs::write(&tmp, json)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| {
            format!(
                "cannot write plan-cache statistics `{}`: {e}",
                path.display()
            )
        })
}

/// The sum of every worker's statistics in `dir` (an absent directory
/// sums to zero).
pub fn collect(dir: &Path) -> Result<CacheStats, String> {
    let mut total = CacheStats::default();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(total),
        Err(e) => {
            return Err(format!(
                "cannot read plan-cache statistics in `{}`: {e}",
                dir.display()
            ))
        }
    };
    for entry in entries {
        let path = entry
            .map_err(|e| format!("`{}`: {e}", dir.display()))?
            .path();
        if path.extension().is_some_and(|x| x == "json") {
            let text = std::fs::read(&path)
                .map_err(|e| format!("cannot read `{}`: {e}", path.display()))?;
            let s: CacheStats = serde_json::from_slice(&text)
                .map_err(|e| format!("`{}` does not decode: {e}", path.display()))?;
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
    pub fn create() -> Result<StatsDir, String> {
        let base = std::env::temp_dir();
        remove_dead(&base);
        for n in 0..1000u32 {
            let path = base.join(format!("capfarm-plan-stats-{}-{n}", std::process::id()));
            match std::fs::create_dir(&path) {
                Ok(()) => return Ok(StatsDir { path }),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(format!("cannot create `{}`: {e}", path.display())),
            }
        }
        Err(format!(
            "cannot create a plan-statistics directory in `{}`",
            base.display()
        ))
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
