//! `capfarm sweep` and `capfarm resume`: run a grid's units across worker
//! processes into one HDF5 file, resumably.
//!
//! Threads: the pool runs on this (the IPC) thread; results travel over a
//! crossbeam channel to the writer thread, the file's single writer, which
//! journals each unit as it arrives and checkpoints the HDF5 file every
//! `--checkpoint-secs` and at the end (docs/results.md).

use super::progress::Progress;
use super::GridSource;
use crate::farm::{self, PoolEvent, UnitMsg};
use crate::grid::{combination_name, Grid};
use crate::stage_store::ZarrCache;
use crate::stages;
use anyhow::{anyhow, bail, Context, Result};
use capfarm_results::{ConfigMeta, ResultsStore, SweepHeader, UnitRecord};
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Options shared by `sweep` and `resume`.
#[derive(Args, Debug, Clone)]
pub struct RunOptions {
    /// Worker processes (default: one per available core).
    #[arg(long)]
    workers: Option<usize>,
    /// The Zarr store of pre-trained tables.
    #[arg(long, default_value = "runs/policies.zarr")]
    store: PathBuf,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
    /// Seconds between checkpoints of the HDF5 file.
    #[arg(long, default_value_t = 30)]
    checkpoint_secs: u64,
}

/// Arguments of `capfarm sweep`.
#[derive(Args, Debug)]
pub struct SweepArgs {
    #[command(flatten)]
    source: GridSource,
    /// The results file (default `runs/<grid>.h5`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace a results file of a different grid instead of refusing.
    #[arg(long)]
    fresh: bool,
    #[command(flatten)]
    run: RunOptions,
}

/// Arguments of `capfarm resume`.
#[derive(Args, Debug)]
pub struct ResumeArgs {
    /// The results file of an interrupted sweep.
    file: PathBuf,
    /// Directory that relative paths of the stored grid (the map) are read
    /// from.
    #[arg(long, default_value = "configs")]
    configs: PathBuf,
    #[command(flatten)]
    run: RunOptions,
}

/// Runs `capfarm sweep`.
pub fn run(a: &SweepArgs) -> Result<()> {
    let grid = a.source.load()?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from(format!("runs/{}.h5", grid.name)));
    execute(&grid, &out, a.fresh, &a.run)
}

/// Runs `capfarm resume`.
pub fn resume(a: &ResumeArgs) -> Result<()> {
    let header = capfarm_results::read_header(&a.file).map_err(|e| anyhow!("{e}"))?;
    let grid = Grid::from_resolved(&a.file, &header.grid_toml, &a.configs)?;
    if grid.hash != header.grid_hash {
        bail!(
            "{}: the stored grid no longer matches its hash (the map under `{}` changed?); run the sweep again from its grid file",
            a.file.display(),
            a.configs.display()
        );
    }
    execute(&grid, &a.file, false, &a.run)
}

fn header(grid: &Grid) -> SweepHeader {
    let n = grid.capabilities.len();
    SweepHeader {
        capfarm_version: env!("CARGO_PKG_VERSION").into(),
        grid: grid.name.clone(),
        grid_hash: grid.hash.clone(),
        grid_toml: grid.resolved_toml.clone(),
        capabilities: grid.capabilities.clone(),
        configs: grid
            .configs
            .iter()
            .map(|c| ConfigMeta {
                id: c.id,
                task: grid.task.name().into(),
                algorithm: grid.algorithm.clone(),
                init_policy: c.init_name.clone(),
                true_capabilities: combination_name(c.true_capabilities, n).bytes().map(|b| b - b'0').collect(),
                estimator: c.estimator.name().into(),
                exploration: c.exploration.name().into(),
            })
            .collect(),
        trials: grid.trials,
        episodes: grid.deploy.episodes,
        intervals: grid.deploy.intervals,
    }
}

fn workers(opt: Option<usize>) -> Result<usize> {
    match opt {
        Some(0) => bail!("--workers 0: a sweep needs at least 1 worker process"),
        Some(n) => Ok(n),
        None => Ok(std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)),
    }
}

fn ensure_parent(out: &Path) -> Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("--out {}: cannot create directory `{}`", out.display(), dir.display()))?;
    }
    Ok(())
}

fn execute(grid: &Grid, out: &Path, fresh: bool, o: &RunOptions) -> Result<()> {
    let started = Instant::now();
    let n_workers = workers(o.workers)?;
    ensure_parent(out)?;
    let store = ResultsStore::open(out, &header(grid), fresh).map_err(|e| anyhow!("{e}"))?;
    let pending = store.pending();
    let total = grid.configs.len() * grid.trials;
    let say = |msg: String| {
        if !o.quiet {
            eprintln!("{msg}");
        }
    };
    say(format!(
        "capfarm sweep {}: {} configurations × {} trials = {total} units, {} to run, {n_workers} workers → {}",
        grid.name,
        grid.configs.len(),
        grid.trials,
        pending.len(),
        out.display()
    ));
    if pending.is_empty() {
        store.finish().map_err(|e| anyhow!("{e}"))?;
        say("nothing to do: every unit is done".into());
        return Ok(());
    }

    ensure_parent(&o.store)?;
    let mut cache = ZarrCache::open(&o.store)?;
    let prepared = stages::prepare(grid, &mut cache)?;
    say(format!(
        "stages: pre-training {}, sampling {} ({:.1} s){}",
        if prepared.pretrain_cached { "cached" } else { "computed" },
        if prepared.sampling_cached { "cached" } else { "computed" },
        prepared.compute_secs,
        cache
            .saved
            .iter()
            .map(|(k, s)| format!("; {k} stored {} of {} bytes raw ({:.0} % saved)", s.stored_bytes, s.raw_bytes, s.percent_saved()))
            .collect::<String>()
    ));

    let plan = capfarm_worker::SweepPlan {
        task: grid.task.clone(),
        dims: prepared.tables.dims,
        specs: grid.configs.iter().map(|c| grid.spec(c)).collect(),
    };
    let units: Vec<UnitMsg> = pending
        .iter()
        .map(|&(c, t)| UnitMsg {
            unit: (c * grid.trials + t) as u64,
            config: c as u32,
            trial: t as u32,
            seed: grid.unit_seed(&grid.configs[c], t),
        })
        .collect();

    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).context("installing the signal handlers")?;
    }
    let (tx, rx) = crossbeam_channel::bounded::<PoolEvent>(256);
    let progress = Progress::new(units.len(), total - pending.len(), o.quiet);
    let checkpoint_every = Duration::from_secs(o.checkpoint_secs.max(1));
    let writer = std::thread::spawn(move || write_results(store, rx, progress, checkpoint_every));

    let mut pool = farm::start(&plan, &prepared.tables.block, n_workers).map_err(|e| anyhow!(e))?;
    let run = pool.run(units, &tx, &stop);
    drop(pool);
    drop(tx);
    let written = writer.join().map_err(|_| anyhow!("the results writer thread panicked"))??;
    let summary = run.map_err(|e| anyhow!(e))?;

    let secs = started.elapsed().as_secs_f64();
    say(format!(
        "{} units written in {secs:.1} s ({:.1} M env steps/s); {} failed, {} worker deaths ({} units re-run){}",
        written.units,
        written.env_steps as f64 / secs / 1e6,
        summary.failed,
        summary.deaths,
        summary.requeued,
        if summary.stopped { format!("; stopped, {} units left for `capfarm resume {}`", summary.not_run, out.display()) } else { String::new() }
    ));
    for f in &written.failures {
        eprintln!("failed: {f}");
    }
    if summary.failed > 0 {
        bail!("{} units failed (listed above); the others are in {}", summary.failed, out.display());
    }
    if summary.stopped {
        bail!("interrupted; finished units are kept in {}", out.display());
    }
    Ok(())
}

struct Written {
    units: usize,
    env_steps: u64,
    failures: Vec<String>,
}

/// The writer thread: the results file's single writer.
fn write_results(
    mut store: ResultsStore,
    rx: crossbeam_channel::Receiver<PoolEvent>,
    mut progress: Progress,
    checkpoint_every: Duration,
) -> Result<Written> {
    let mut w = Written { units: 0, env_steps: 0, failures: Vec::new() };
    let mut last_checkpoint = Instant::now();
    // Units are journaled in batches: whatever is already waiting in the
    // channel (up to `BATCH` events) goes in with one fdatasync, so the
    // writer keeps up with many small units.
    const BATCH: usize = 512;
    let mut batch = Vec::new();
    loop {
        let mut next = match rx.recv_timeout(Duration::from_millis(500)) {
            Ok(ev) => Some(ev),
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => None,
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
        };
        let mut taken = 0;
        while let Some(ev) = next {
            taken += 1;
            match ev {
                PoolEvent::Done(u, out) => batch.push((u, out)),
                PoolEvent::Failed(u, msg) => {
                    w.failures.push(format!("config {} trial {}: {msg}", u.config, u.trial));
                    progress.unit_failed();
                }
                PoolEvent::WorkerDied { index, pid, status, units } => {
                    progress.note(format!("worker {index} (pid {pid}) died ({status}); its units {units:?} go to another worker"));
                }
            }
            next = if taken < BATCH { rx.try_recv().ok() } else { None };
        }
        if !batch.is_empty() {
            let records: Vec<UnitRecord<'_>> = batch
                .iter()
                .map(|(u, out)| UnitRecord {
                    config: u.config as usize,
                    trial: u.trial as usize,
                    returns: &out.returns,
                    steps: &out.steps,
                    beliefs: &out.beliefs,
                    accuracy: &out.accuracy,
                    precision: &out.precision,
                    recall: &out.recall,
                    hamming: &out.hamming,
                })
                .collect();
            store.write_units(&records).map_err(|e| anyhow!("{e}"))?;
            drop(records);
            for (_, out) in batch.drain(..) {
                w.units += 1;
                w.env_steps += out.env_steps;
                progress.unit_done(out.env_steps);
            }
        }
        progress.tick();
        if last_checkpoint.elapsed() >= checkpoint_every {
            store.checkpoint().map_err(|e| anyhow!("{e}"))?;
            last_checkpoint = Instant::now();
        }
    }
    progress.finish();
    store.finish().map_err(|e| anyhow!("{e}"))?;
    Ok(w)
}
