//! Running one `capfarm sweep` child of this executable and reading what
//! it reports: its stage and summary lines, and the PSS of its processes.

use super::Bench;
use anyhow::{anyhow, bail, Context, Result};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// What one `capfarm sweep` child reported and how long it ran.
#[derive(Debug, Default)]
pub(super) struct SweepRun {
    /// Wall time of the child process, seconds.
    pub(super) wall: f64,
    /// The stage line's seconds (computing or loading pre-training and
    /// sampling).
    pub(super) stage_secs: f64,
    /// Whether both stages came from the cache.
    pub(super) stages_cached: bool,
    /// Units written.
    pub(super) units: usize,
    /// The sweep's own aggregate rate, M env steps/s.
    pub(super) msteps: f64,
    /// PSS samples, when asked for.
    pub(super) pss: Option<PssPeak>,
}

/// The peak of the summed PSS of a sweep's processes, and what it held.
#[derive(Debug, Default, Clone)]
pub(super) struct PssPeak {
    pub(super) samples: usize,
    /// Most workers seen at once.
    pub(super) most_workers: usize,
    /// Peak of coordinator + workers over the whole run, KiB.
    pub(super) total_kib: u64,
    /// The coordinator's and each worker's PSS at that peak, KiB.
    pub(super) coordinator_kib: u64,
    pub(super) workers_kib: Vec<u64>,
    /// At that peak: shared memory (`Pss_Shmem`, the table segment) of all
    /// processes, and private memory (`Pss_Anon`) of the coordinator and
    /// of all workers, KiB.
    pub(super) shmem_kib: u64,
    pub(super) coordinator_anon_kib: u64,
    pub(super) workers_anon_kib: u64,
}

/// A sweep to run.
pub(super) struct Sweep<'a> {
    pub(super) grid: &'a Path,
    pub(super) sets: Vec<String>,
    pub(super) out: PathBuf,
    pub(super) store: PathBuf,
    pub(super) workers: usize,
    pub(super) sample_pss: bool,
}

impl Bench {
    pub(super) fn sweep(&self, s: &Sweep<'_>) -> Result<SweepRun> {
        let mut cmd = Command::new(&self.exe);
        cmd.arg("sweep").arg(s.grid);
        for kv in &s.sets {
            cmd.arg("--set").arg(kv);
        }
        cmd.arg("--out")
            .arg(&s.out)
            .arg("--store")
            .arg(&s.store)
            .arg("--workers")
            .arg(s.workers.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let line = format!(
            "capfarm sweep {}{} --workers {}",
            s.grid.display(),
            s.sets
                .iter()
                .map(|kv| format!(" --set {kv}"))
                .collect::<String>(),
            s.workers
        );
        self.note(format!("running {line}"));
        let started = Instant::now();
        let mut child = cmd
            .spawn()
            .with_context(|| format!("cannot start `{line}`"))?;
        let mut stderr = child
            .stderr
            .take()
            .ok_or_else(|| anyhow!("no stderr pipe for `{line}`"))?;
        let reader = std::thread::spawn(move || {
            let mut text = String::new();
            let _ = stderr.read_to_string(&mut text);
            text
        });
        let mut peak = s.sample_pss.then(PssPeak::default);
        let status = loop {
            if let Some(status) = child
                .try_wait()
                .with_context(|| format!("waiting for `{line}`"))?
            {
                break status;
            }
            match peak.as_mut() {
                Some(p) => {
                    sample(child.id(), p);
                    std::thread::sleep(Duration::from_millis(50));
                }
                None => std::thread::sleep(Duration::from_millis(5)),
            }
        };
        let wall = started.elapsed().as_secs_f64();
        let text = reader
            .join()
            .map_err(|_| anyhow!("the stderr reader of `{line}` panicked"))?;
        if !status.success() {
            let last = text
                .lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("(no output)");
            bail!("`{line}` failed ({status}): {last}");
        }
        let mut r =
            parse_sweep_output(&text).with_context(|| format!("reading the output of `{line}`"))?;
        r.wall = wall;
        r.pss = peak;
        self.note(format!(
            "{} units in {wall:.2} s (stages {} {:.2} s)",
            r.units,
            if r.stages_cached {
                "loaded in"
            } else {
                "computed in"
            },
            r.stage_secs
        ));
        Ok(r)
    }
}

/// Reads the stage line and the summary line of a sweep's stderr.
fn parse_sweep_output(text: &str) -> Result<SweepRun> {
    let stage = text
        .lines()
        .find(|l| l.starts_with("stages: "))
        .ok_or_else(|| anyhow!("no `stages:` line"))?;
    let stage_secs = between(stage, "(", " s)")
        .ok_or_else(|| anyhow!("cannot read the stage time in `{stage}`"))?;
    let summary = text
        .lines()
        .find(|l| l.contains(" units written in "))
        .ok_or_else(|| anyhow!("no `units written` line"))?;
    let units = summary
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| anyhow!("cannot read the unit count in `{summary}`"))?;
    // `progress::rate_text`: "21.3 M env steps/s", or "3210 env steps/s".
    let msteps = between(summary, " s (", " M env")
        .or_else(|| between(summary, " s (", " env steps/s").map(|r| r / 1e6))
        .ok_or_else(|| anyhow!("cannot read the rate in `{summary}`"))?;
    Ok(SweepRun {
        stage_secs,
        stages_cached: !stage.contains("computed"),
        units,
        msteps,
        ..SweepRun::default()
    })
}

fn between(s: &str, open: &str, close: &str) -> Option<f64> {
    let start = s.find(open)? + open.len();
    let end = start + s[start..].find(close)?;
    s[start..end].trim().parse().ok()
}

/// One PSS sample of `pid` and its children (the workers).
fn sample(pid: u32, peak: &mut PssPeak) {
    let Some(coordinator) = rollup(pid) else {
        return;
    };
    let kids: Vec<Rollup> = children(pid).into_iter().filter_map(rollup).collect();
    let total = coordinator.pss + kids.iter().map(|k| k.pss).sum::<u64>();
    peak.samples += 1;
    peak.most_workers = peak.most_workers.max(kids.len());
    if total > peak.total_kib {
        peak.total_kib = total;
        peak.coordinator_kib = coordinator.pss;
        peak.workers_kib = kids.iter().map(|k| k.pss).collect();
        peak.shmem_kib = coordinator.shmem + kids.iter().map(|k| k.shmem).sum::<u64>();
        peak.coordinator_anon_kib = coordinator.anon;
        peak.workers_anon_kib = kids.iter().map(|k| k.anon).sum();
    }
}

/// Lines of `/proc/<pid>/smaps_rollup`, KiB.
struct Rollup {
    pss: u64,
    anon: u64,
    shmem: u64,
}

fn rollup(pid: u32) -> Option<Rollup> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/smaps_rollup")).ok()?;
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|n| n.parse::<u64>().ok())
    };
    Some(Rollup {
        pss: field("Pss:")?,
        anon: field("Pss_Anon:").unwrap_or(0),
        shmem: field("Pss_Shmem:").unwrap_or(0),
    })
}

/// The child processes of `pid`, from every thread's `children` file.
fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.flatten() {
            if let Ok(text) = std::fs::read_to_string(t.path().join("children")) {
                out.extend(
                    text.split_whitespace()
                        .filter_map(|p| p.parse::<u32>().ok()),
                );
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_sweeps_output() {
        let text = "capfarm sweep x: 108 configurations × 30 trials = 3240 units, 3240 to run, 2 workers → o.h5\n\
                    stages: pre-training computed, sampling computed (12.5 s); pretrain stored 1 of 2 bytes raw (50 % saved)\n\
                    3240 units written in 33.9 s (21.3 M env steps/s); 0 failed, 0 worker deaths (0 units re-run)\n";
        let r = parse_sweep_output(text).unwrap();
        assert_eq!((r.units, r.stages_cached), (3240, false));
        assert_eq!((r.stage_secs, r.msteps), (12.5, 21.3));
        let cached = parse_sweep_output(&text.replace("computed", "cached")).unwrap();
        assert!(cached.stages_cached);
        let slow = parse_sweep_output(&text.replace("21.3 M env", "4200 env")).unwrap();
        assert_eq!(slow.msteps, 0.0042);
    }
}
