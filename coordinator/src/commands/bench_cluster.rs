//! `capfarm bench cluster`: the cost of the cluster paths next to the local
//! farm (docs/cluster.md). The same grid runs as a local `capfarm sweep`,
//! as `capfarm submit --slurm --wait` (on the cluster `SLURM_CONF` names)
//! and as `capfarm sweep --queue` with local `capfarm worker --queue`
//! processes; each is timed from its start to its last unit, and to its
//! first result. The three files must be bit-identical.

use crate::out::outln;
use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Options of `capfarm bench cluster`.
#[derive(Args, Debug, Clone)]
pub struct ClusterBenchArgs {
    /// Also run the grid on Slurm (the cluster of `SLURM_CONF`).
    #[arg(long)]
    pub bench_slurm: bool,
    /// Also run the grid in pull mode on this Redis.
    #[arg(long, value_name = "redis://host:port/db", value_parser = crate::commands::redis_url)]
    pub bench_queue: Option<String>,
    /// Units per array task (Slurm) (cluster bench).
    #[arg(long, default_value_t = 16)]
    pub bench_units_per_task: u32,
    /// CPUs per array task, and worker processes of the local sweep and of
    /// each queue worker (cluster bench).
    #[arg(long, default_value_t = 1)]
    pub bench_cpus: u32,
    /// Queue worker machines (processes of `capfarm worker --queue`) (cluster bench).
    #[arg(long, default_value_t = 2)]
    pub bench_queue_workers: u32,
}

struct Timed {
    name: &'static str,
    wall: f64,
    first: f64,
}

fn exe() -> Result<PathBuf> {
    std::env::current_exe().context("finding the capfarm executable")
}

/// `capfarm <command> <grid…> --out OUT --store STORE`; the caller adds
/// the rest.
fn capfarm(command: &str, grid: &[String], out: &Path, store: &Path) -> Result<Command> {
    let mut c = Command::new(exe()?);
    c.arg(command)
        .args(grid)
        .arg("--out")
        .arg(out)
        .arg("--store")
        .arg(store);
    Ok(c)
}

fn grid_args(grid: &Path, sets: &[String]) -> Vec<String> {
    let mut v = vec![grid.display().to_string()];
    for s in sets {
        v.push("--set".into());
        v.push(s.clone());
    }
    v
}

/// Size of the results journal (the first result makes it grow).
fn journal_len(out: &Path) -> Option<u64> {
    std::fs::metadata(format!("{}.journal", out.display()))
        .ok()
        .map(|m| m.len())
}

fn local(grid: &[String], out: &Path, store: &Path, workers: u32) -> Result<Timed> {
    let t = Instant::now();
    let mut child = capfarm("sweep", grid, out, store)?
        .args(["--quiet", "--workers", &workers.to_string()])
        .stderr(Stdio::piped())
        .spawn()
        .context("starting capfarm sweep")?;
    // The journal starts as a header; the first unit appends to it.
    let mut start_len = None;
    let mut first = None;
    loop {
        if let Some(status) = child.try_wait()? {
            if !status.success() {
                let mut e = String::new();
                std::io::Read::read_to_string(child.stderr.as_mut().expect("piped"), &mut e)?;
                bail!("the local sweep failed: {}", e.trim());
            }
            break;
        }
        match (journal_len(out), start_len) {
            (Some(l), None) => start_len = Some(l),
            (Some(l), Some(s)) if l > s && first.is_none() => {
                first = Some(t.elapsed().as_secs_f64())
            }
            _ => {}
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let wall = t.elapsed().as_secs_f64();
    Ok(Timed {
        name: "local farm",
        wall,
        first: first.unwrap_or(wall),
    })
}

/// `first result … after X s` in a command's output.
fn first_after(text: &str, marker: &str) -> Option<f64> {
    text.split(marker)
        .nth(1)?
        .split(' ')
        .next()?
        .trim_end_matches(',')
        .parse()
        .ok()
}

fn slurm(grid: &[String], out: &Path, store: &Path, c: &ClusterBenchArgs) -> Result<Timed> {
    let t = Instant::now();
    let o = capfarm("submit", grid, out, store)?
        .args(["--slurm", "--wait"])
        .args(["--units-per-task", &c.bench_units_per_task.to_string()])
        .args(["--cpus-per-task", &c.bench_cpus.to_string()])
        .output()
        .context("starting capfarm submit")?;
    let wall = t.elapsed().as_secs_f64();
    let text = String::from_utf8_lossy(&o.stdout);
    if !o.status.success() {
        bail!(
            "capfarm submit failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    Ok(Timed {
        name: "Slurm array",
        wall,
        first: first_after(&text, "first result merged after ").unwrap_or(wall),
    })
}

fn queue(
    grid: &[String],
    out: &Path,
    store: &Path,
    url: &str,
    c: &ClusterBenchArgs,
) -> Result<Timed> {
    let t = Instant::now();
    let coord = capfarm("sweep", grid, out, store)?
        .args(["--queue", url])
        .stderr(Stdio::piped())
        .spawn()
        .context("starting capfarm sweep --queue")?;
    let mut workers = Vec::new();
    for _ in 0..c.bench_queue_workers {
        workers.push(
            Command::new(exe()?)
                .args([
                    "worker",
                    "--queue",
                    url,
                    "--workers",
                    &c.bench_cpus.to_string(),
                ])
                .stderr(Stdio::null())
                .spawn()
                .context("starting capfarm worker --queue")?,
        );
    }
    let o = coord.wait_with_output()?;
    let wall = t.elapsed().as_secs_f64();
    for mut w in workers {
        if w.wait_timeout_secs(10).is_none() {
            let _ = w.kill();
            let _ = w.wait();
        }
    }
    let text = String::from_utf8_lossy(&o.stderr);
    if !o.status.success() {
        bail!("capfarm sweep --queue failed: {}", text.trim());
    }
    Ok(Timed {
        name: "Redis queue",
        wall,
        first: first_after(&text, "(first result ").unwrap_or(wall),
    })
}

trait WaitTimeout {
    fn wait_timeout_secs(&mut self, secs: u64) -> Option<std::process::ExitStatus>;
}

impl WaitTimeout for std::process::Child {
    fn wait_timeout_secs(&mut self, secs: u64) -> Option<std::process::ExitStatus> {
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(secs) {
            if let Ok(Some(s)) = self.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

/// Runs the cluster benchmark.
pub fn run(
    grid: &Path,
    sets: &[String],
    store: &Path,
    json_out: bool,
    c: &ClusterBenchArgs,
) -> Result<()> {
    let g = crate::grid::Grid::load(grid, sets)?;
    let units = g.configs.len() * g.trials;
    let dir = std::env::temp_dir().join(format!("capfarm-bench-cluster-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let store = std::path::absolute(store)?;
    let args = grid_args(grid, sets);
    // Stages first, so every path only loads them.
    super::cluster_farm::prepare_stages(&g, &store)?;
    let mut runs = vec![local(&args, &dir.join("local.h5"), &store, c.bench_cpus)?];
    let mut files = vec![dir.join("local.h5")];
    if c.bench_slurm {
        runs.push(slurm(&args, &dir.join("slurm.h5"), &store, c)?);
        files.push(dir.join("slurm.h5"));
    }
    if let Some(url) = &c.bench_queue {
        runs.push(queue(&args, &dir.join("queue.h5"), &store, url, c)?);
        files.push(dir.join("queue.h5"));
    }
    let reference = super::bench::result_bits(&files[0])?;
    for f in &files[1..] {
        if super::bench::result_bits(f)? != reference {
            bail!("{} differs from the local sweep's file", f.display());
        }
    }
    let base = runs[0].wall;
    let rows: Vec<_> = runs
        .iter()
        .map(|r| {
            json!({
                "path": r.name,
                "units": units,
                "wall_s": r.wall,
                "units_per_s": units as f64 / r.wall,
                "first_result_s": r.first,
                "overhead_ms_per_unit": (r.wall - base) * 1000.0 / units as f64,
            })
        })
        .collect();
    if json_out {
        outln!(
            "{}",
            json!({ "grid": g.name, "units": units, "runs": rows, "identical": true })
        );
    } else {
        outln!(
            "grid {} ({units} units), {} CPU(s) per task / worker machine; files bit-identical",
            g.name,
            c.bench_cpus
        );
        outln!(
            "{:<12} {:>8} {:>9} {:>15} {:>22}",
            "path",
            "wall s",
            "units/s",
            "first result s",
            "overhead ms/unit vs local"
        );
        for r in &runs {
            outln!(
                "{:<12} {:>8.2} {:>9.1} {:>15.2} {:>22.1}",
                r.name,
                r.wall,
                units as f64 / r.wall,
                r.first,
                (r.wall - base) * 1000.0 / units as f64
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
