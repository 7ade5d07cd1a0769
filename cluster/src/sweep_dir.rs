//! The sweep directory on the shared filesystem, `<out>.cluster/`
//! (docs/cluster.md): the unit manifest, the submitted jobs, markers of
//! running tasks, task logs and the per-unit result files ([`Spool`]).

use crate::error::{ClusterError, Result};
use crate::spool::{fsync_dir, Spool, UnitId};
use serde::{Deserialize, Serialize};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What every array task needs to know, written once by `capfarm submit`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version (1).
    pub format: u32,
    /// Grid name.
    pub grid: String,
    /// Hash of the resolved grid.
    pub grid_hash: String,
    /// The resolved grid (TOML).
    pub grid_toml: String,
    /// Where relative paths of the grid (the map) are read from.
    pub configs_dir: PathBuf,
    /// The Zarr store of the stages.
    pub store: PathBuf,
    /// The results file.
    pub out: PathBuf,
    /// Units per array task.
    pub units_per_task: usize,
    /// The results file's chunk layout (workers encode their series with it).
    pub chunks: capfarm_chunk_codec::ChunkLayout,
    /// Every unit of the grid, in the results file's order; task `i` runs
    /// `units[i × units_per_task ..][.. units_per_task]`.
    pub units: Vec<UnitId>,
}

impl Manifest {
    /// Number of array tasks.
    pub fn tasks(&self) -> usize {
        self.units.len().div_ceil(self.units_per_task.max(1))
    }

    /// The units of task `i` (empty past the end).
    pub fn task_units(&self, i: usize) -> &[UnitId] {
        let n = self.units_per_task.max(1);
        let a = (i.saturating_mul(n)).min(self.units.len());
        let b = (a + n).min(self.units.len());
        &self.units[a..b]
    }

    /// The task that runs unit position `pos` of [`Self::units`].
    pub fn task_of(&self, pos: usize) -> usize {
        pos / self.units_per_task.max(1)
    }
}

/// One `sbatch` submission.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobRecord {
    /// Slurm's job id.
    pub job_id: String,
    /// The `--array` value.
    pub array: String,
    /// Task index offset (array index + offset = task).
    pub offset: usize,
    /// Tasks in it.
    pub tasks: usize,
    /// Units they hold that were missing.
    pub units: usize,
    /// `submit` or `resume`.
    pub kind: String,
    /// Seconds since the epoch.
    pub submitted_unix: u64,
}

/// A task that started and has not finished (or died without saying so).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Running {
    /// Task index.
    pub task: usize,
    /// `<array job>_<array index>`.
    pub job: String,
    /// `SLURM_RESTART_COUNT`.
    pub restart: u32,
    /// The node (Slurm's name for it, and its host name).
    pub host: String,
    /// The task's process id on that node.
    pub pid: u32,
    /// Seconds since the epoch.
    pub started_unix: u64,
}

/// The sweep directory.
#[derive(Debug, Clone)]
pub struct SweepDir {
    root: PathBuf,
}

/// Seconds since the epoch.
pub fn now_unix() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// Writes `bytes` to `path` atomically (temporary file, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    atomically(path, "write", |tmp| {
        fs::File::create(tmp).and_then(|mut f| f.write_all(bytes).and_then(|()| f.sync_all()))
    })
}

/// Copies `from` to `to` atomically (temporary file, fsync, rename).
pub fn copy_atomic(from: &Path, to: &Path) -> Result<()> {
    atomically(to, "copy into", |tmp| {
        fs::copy(from, tmp).and_then(|_| fs::File::open(tmp).and_then(|f| f.sync_all()))
    })
}

/// Makes `path` whole or not at all: `fill` writes and fsyncs a temporary
/// file beside it (`op` names that in the error), which is renamed over it.
fn atomically(
    path: &Path,
    op: &'static str,
    fill: impl FnOnce(&Path) -> std::io::Result<()>,
) -> Result<()> {
    // Unique on a filesystem that several nodes share.
    let tmp = path.with_extension(format!("tmp.{}.{}", std::process::id(), crate::hostname()));
    if let Err(e) = fill(&tmp) {
        let _ = fs::remove_file(&tmp);
        return Err(ClusterError::io(op, &tmp)(e));
    }
    fs::rename(&tmp, path).map_err(ClusterError::io("rename into", path))?;
    if let Some(d) = path.parent() {
        fsync_dir(d)?;
    }
    Ok(())
}

impl SweepDir {
    /// The sweep directory of results file `out`: `<out>.cluster`.
    pub fn of(out: &Path) -> SweepDir {
        let mut s = out.as_os_str().to_owned();
        s.push(".cluster");
        SweepDir {
            root: PathBuf::from(s),
        }
    }

    /// A sweep directory at `root`.
    pub fn at(root: &Path) -> SweepDir {
        SweepDir {
            root: root.to_path_buf(),
        }
    }

    /// Its path.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Whether a manifest exists.
    pub fn exists(&self) -> bool {
        self.root.join("manifest.json").exists()
    }

    /// Creates the directories.
    pub fn create(&self) -> Result<()> {
        for d in ["running", "logs", "failed"] {
            let p = self.root.join(d);
            fs::create_dir_all(&p).map_err(ClusterError::io("create the directory", &p))?;
        }
        Spool::open(&self.root).map(|_| ())
    }

    /// The result files.
    pub fn spool(&self) -> Result<Spool> {
        Spool::open(&self.root)
    }

    /// Task logs (`logs/%A_%a.out`).
    pub fn logs(&self) -> PathBuf {
        self.root.join("logs")
    }

    /// `origin.h5`: the results file as the sweep's first `capfarm submit`
    /// found or made it, before any unit of `merged/` was merged into it.
    /// With `merged/` and `done/` it gives the whole file back
    /// (`capfarm collect --rebuild`, docs/cluster.md).
    pub fn origin(&self) -> PathBuf {
        self.root.join("origin.h5")
    }

    /// Keeps [`Self::origin`], a copy of the results file `out`, unless the
    /// directory holds one.
    pub fn keep_origin(&self, out: &Path) -> Result<()> {
        let origin = self.origin();
        if origin.exists() {
            return Ok(());
        }
        copy_atomic(out, &origin)
    }

    /// Writes the manifest.
    pub fn save_manifest(&self, m: &Manifest) -> Result<()> {
        let bytes = serde_json::to_vec(m).map_err(|e| ClusterError::Corrupt {
            path: self.root.join("manifest.json"),
            what: e.to_string(),
        })?;
        write_atomic(&self.root.join("manifest.json"), &bytes)
    }

    /// Reads the manifest.
    pub fn manifest(&self) -> Result<Manifest> {
        let p = self.root.join("manifest.json");
        let bytes = fs::read(&p).map_err(ClusterError::io("read the sweep manifest", &p))?;
        serde_json::from_slice(&bytes).map_err(|e| ClusterError::Corrupt {
            path: p,
            what: format!("not a capfarm sweep manifest: {e}"),
        })
    }

    /// Appends a submission to `jobs.jsonl`.
    pub fn record_job(&self, j: &JobRecord) -> Result<()> {
        let p = self.root.join("jobs.jsonl");
        let mut line = serde_json::to_string(j).expect("a job record encodes");
        line.push('\n');
        fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&p)
            .and_then(|mut f| f.write_all(line.as_bytes()).and_then(|()| f.sync_all()))
            .map_err(ClusterError::io("append to", &p))
    }

    /// Every submission, oldest first.
    pub fn jobs(&self) -> Result<Vec<JobRecord>> {
        let p = self.root.join("jobs.jsonl");
        let text = match fs::read_to_string(&p) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(ClusterError::io("read", &p)(e)),
        };
        text.lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                serde_json::from_str(l).map_err(|e| ClusterError::Corrupt {
                    path: p.clone(),
                    what: e.to_string(),
                })
            })
            .collect()
    }

    fn running_path(&self, task: usize) -> PathBuf {
        self.root.join("running").join(format!("task-{task}.json"))
    }

    /// Marks task `r.task` as running.
    pub fn mark_running(&self, r: &Running) -> Result<()> {
        let bytes = serde_json::to_vec(r).expect("a marker encodes");
        write_atomic(&self.running_path(r.task), &bytes)
    }

    /// Removes the marker of run `r`, if it is still that run's: a run of
    /// a requeued task that ends after its requeued run started (a node
    /// that hung, then came back) leaves the new run's marker alone.
    pub fn clear_running(&self, r: &Running) {
        let p = self.running_path(r.task);
        let ours = fs::read(&p)
            .ok()
            .and_then(|b| serde_json::from_slice::<Running>(&b).ok())
            .is_some_and(|on_disk| on_disk == *r);
        if ours {
            let _ = fs::remove_file(p);
        }
    }

    /// The markers of running tasks.
    pub fn running(&self) -> Result<Vec<Running>> {
        let dir = self.root.join("running");
        let mut v = Vec::new();
        let Ok(rd) = fs::read_dir(&dir) else {
            return Ok(v);
        };
        for e in rd.flatten() {
            if e.path().extension().is_some_and(|x| x == "json") {
                if let Ok(r) = fs::read(e.path()).map(|b| serde_json::from_slice::<Running>(&b)) {
                    v.extend(r.ok());
                }
            }
        }
        v.sort_by_key(|r| r.task);
        Ok(v)
    }

    /// Records that `unit` failed (a message that would repeat anywhere).
    pub fn record_failure(&self, unit: u64, message: &str) -> Result<()> {
        write_atomic(
            &self.root.join("failed").join(format!("u{unit:010}.txt")),
            message.as_bytes(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(n: usize, per: usize) -> Manifest {
        Manifest {
            format: 1,
            grid: "g".into(),
            grid_hash: "h".into(),
            grid_toml: String::new(),
            configs_dir: "configs".into(),
            store: "s".into(),
            out: "o.h5".into(),
            units_per_task: per,
            chunks: capfarm_chunk_codec::ChunkLayout::new(10, 2, 6),
            units: (0..n as u64)
                .map(|u| UnitId {
                    unit: u,
                    config: u as u32,
                    trial: 0,
                    seed: u,
                })
                .collect(),
        }
    }

    #[test]
    fn a_run_clears_only_its_own_running_marker() {
        let root = std::env::temp_dir().join(format!("capfarm-running-{}", std::process::id()));
        let _ = fs::remove_dir_all(&root);
        fs::create_dir_all(root.join("running")).unwrap();
        let d = SweepDir::at(&root);
        let run = |restart, pid| Running {
            task: 3,
            job: "7_3".into(),
            restart,
            host: "node1 (h)".into(),
            pid,
            started_unix: 100 + restart as u64,
        };
        let (old, requeued) = (run(0, 11), run(1, 12));
        d.mark_running(&old).unwrap();
        d.mark_running(&requeued).unwrap();
        // The old run ends after the requeued one started: its marker stays.
        d.clear_running(&old);
        assert_eq!(d.running().unwrap(), vec![requeued.clone()]);
        d.clear_running(&requeued);
        assert!(d.running().unwrap().is_empty());
        fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn tasks_cover_every_unit_once() {
        let m = m(10, 3);
        assert_eq!(m.tasks(), 4);
        let all: Vec<u64> = (0..m.tasks())
            .flat_map(|i| m.task_units(i).iter().map(|u| u.unit))
            .collect();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert_eq!(m.task_units(3).len(), 1);
        assert!(m.task_units(4).is_empty());
        assert_eq!(m.task_of(9), 3);
    }
}
