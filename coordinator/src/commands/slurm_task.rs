//! `capfarm worker --slurm-task DIR --task-offset K`: one Slurm array task
//! (docs/cluster.md). It runs task `K + SLURM_ARRAY_TASK_ID` of the sweep
//! in `DIR` as a small local farm (one worker process per allocated CPU,
//! tables from the Zarr store in this node's shared memory) and stores each
//! unit's result as its own file (atomic rename). Units that already have a
//! result (an earlier run of a requeued task, the results file) are
//! skipped; a killed run's partial files never count.

use super::cluster_farm;
use crate::farm::{self, PoolEvent};
use crate::out::errln;
use crate::stages;
use anyhow::{anyhow, bail, Context, Result};
use capfarm_cluster::slurm::TaskEnv;
use capfarm_cluster::{Running, SweepDir};
use std::collections::HashSet;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Runs one array task.
pub fn run(dir: &Path, offset: usize) -> Result<()> {
    let env = TaskEnv::from(|k| std::env::var(k).ok()).map_err(|e| anyhow!("{e}"))?;
    let task = offset + env.array_index;
    let sd = SweepDir::at(dir);
    let m = sd.manifest().map_err(|e| anyhow!("{e}"))?;
    if task >= m.tasks() {
        bail!(
            "--slurm-task {}: task {task} does not exist (the sweep has tasks 0..{})",
            dir.display(),
            m.tasks()
        );
    }
    let spool = sd.spool().map_err(|e| anyhow!("{e}"))?;
    spool.clean_tmp().map_err(|e| anyhow!("{e}"))?;
    let scan = spool.scan().map_err(|e| anyhow!("{e}"))?;
    let merged = spool.merged().map_err(|e| anyhow!("{e}"))?;
    let in_file = super::collect::done_in_file(&m.out).unwrap_or_default();
    let have: HashSet<u64> = scan
        .keys()
        .chain(merged.keys())
        .copied()
        .chain(in_file)
        .collect();
    let units = m.task_units(task);
    let todo: Vec<_> = units
        .iter()
        .filter(|u| !have.contains(&u.unit))
        .copied()
        .collect();
    let workers = env.cpus.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    errln!(
        "capfarm task {task} (job {}, restart {}) on node {} ({}): {} units, {} to run, {workers} workers",
        env.job,
        env.restart,
        env.node,
        capfarm_cluster::hostname(),
        units.len(),
        todo.len()
    );
    if todo.is_empty() {
        return Ok(());
    }
    let grid = cluster_farm::grid_of(
        &dir.join("manifest.json"),
        &m.grid_toml,
        &m.configs_dir,
        &m.grid_hash,
    )?;
    // A task run by another capfarm build than the one that started the
    // results file would mix units of two versions into it.
    super::sweep_checks::check_code_versions(&m.out, &grid, false)?;
    let running = Running {
        task,
        job: env.job.clone(),
        restart: env.restart,
        host: format!("{} ({})", env.node, capfarm_cluster::hostname()),
        pid: std::process::id(),
        started_unix: capfarm_cluster::sweep_dir::now_unix(),
    };
    sd.mark_running(&running).map_err(|e| anyhow!("{e}"))?;
    capfarm_worker::init_warnings();
    let stop = Arc::new(AtomicBool::new(false));
    // scancel and a requeue send SIGTERM: finished units are kept.
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing the signal handlers")?;
    }
    let (tx, rx) = crossbeam_channel::bounded::<PoolEvent>(256);
    let tag = format!("{}-r{}", env.job, env.restart);
    let writer_dir = sd.clone();
    let writer = std::thread::spawn(move || -> Result<usize> {
        let spool = writer_dir.spool().map_err(|e| anyhow!("{e}"))?;
        let mut failed = 0;
        for ev in rx {
            match &ev {
                PoolEvent::Done(u, r) => {
                    spool
                        .write(u, &cluster_farm::payload(r), &tag)
                        .map_err(|e| anyhow!("{e}"))?;
                }
                PoolEvent::Failed(u, msg) => {
                    failed += 1;
                    errln!("failed: config {} trial {}: {msg}", u.config, u.trial);
                    writer_dir
                        .record_failure(u.unit, msg)
                        .map_err(|e| anyhow!("{e}"))?;
                }
                PoolEvent::WorkerDied { .. } => {
                    errln!("{}", farm::describe_death(&ev).unwrap_or_default());
                }
            }
        }
        Ok(failed)
    });
    // One pool per table block, one after the other (the thesis grids
    // have one; docs/grids.md).
    let run_blocks = || -> Result<capfarm_worker::pool::RunSummary> {
        let mut total = capfarm_worker::pool::RunSummary::default();
        for (group, units) in stages::by_block(&grid, todo.iter().copied(), |u| u.config as usize) {
            if total.stopped || stop.load(std::sync::atomic::Ordering::SeqCst) {
                total.stopped = true;
                total.not_run += units.len();
                continue;
            }
            let mut pool =
                cluster_farm::start(&grid, &group, &m.store, m.chunks, workers.min(units.len()))?;
            let s = pool.run(units, &tx, &stop).map_err(|e| anyhow!(e))?;
            drop(pool);
            total.add(&s);
        }
        Ok(total)
    };
    let summary = run_blocks();
    drop(tx);
    let failed = writer
        .join()
        .map_err(|_| anyhow!("the result writer thread panicked"))??;
    // The task no longer runs, whatever the outcome.
    sd.clear_running(&running);
    let summary = summary?;
    if failed > 0 {
        bail!("task {task}: {failed} units failed (listed above)");
    }
    if summary.stopped {
        bail!(
            "task {task}: stopped; {} units left for a requeue or `capfarm resume --slurm`",
            summary.not_run
        );
    }
    errln!("capfarm task {task}: {} units done", summary.done);
    Ok(())
}
