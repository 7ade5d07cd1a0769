//! `capfarm sweep` and `capfarm resume`: run a grid's units across worker
//! processes into one HDF5 file, resumably.
//!
//! Threads: the pool runs on this (the IPC) thread; results travel over a
//! crossbeam channel to the writer thread (`sweep_writer.rs`), the file's
//! single writer, which journals each unit as it arrives and checkpoints
//! the HDF5 file every `--checkpoint-secs` and at the end (docs/results.md).

use super::interrupt::Interrupts;
use super::progress::{rate_text, Progress};
use super::sweep_checks::{self as checks, store_error};
use super::sweep_writer::write_results;
use super::GridSource;
use crate::exit::{BadInput, Interrupted};
use crate::farm::{self, PoolEvent};
use crate::farm_setup::{self, WorkerSide};
use crate::grid::{combination_name, value_text, Grid};
use crate::out::errln;
use crate::stage_store::ZarrCache;
use crate::stages;
use anyhow::{anyhow, bail, Context, Result};
use capfarm_results::store::AttrValue;
use capfarm_results::{ConfigMeta, ResultsFile, SweepHeader};
use capfarm_worker::{stats, CacheStats, PlanCacheChoice};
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
    pub(crate) workers: Option<usize>,
    /// The Zarr store of pre-trained tables.
    #[arg(long, default_value = "runs/policies.zarr")]
    pub(crate) store: PathBuf,
    /// No progress output.
    #[arg(long)]
    pub(crate) quiet: bool,
    /// Seconds between checkpoints of the HDF5 file.
    #[arg(long, default_value_t = 30)]
    pub(crate) checkpoint_secs: u64,
    /// Where motion plans come from (tasks that plan): `off`, `memory`
    /// (in-process, per worker) or `redis://[user:password@]host:port/db`
    /// (in-process in front of Redis, shared by every worker). Never
    /// changes results.
    #[arg(long, value_name = "off|memory|redis://...", default_value = "memory", value_parser = PlanCacheChoice::parse)]
    pub plan_cache: PlanCacheChoice,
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
    /// Say what the sweep would do (units, the values that differ, seeds,
    /// stage cache hits, estimated time) and write nothing.
    #[arg(long)]
    dry_run: bool,
    /// Pull mode: publish the units on this Redis and let `capfarm worker
    /// --queue URL` processes on any machines run them (docs/cluster.md).
    #[arg(long, value_name = "redis://host:port/db", value_parser = crate::commands::redis_url)]
    queue: Option<String>,
    #[command(flatten)]
    run: RunOptions,
}

/// Arguments of `capfarm resume`.
#[derive(Args, Debug)]
pub struct ResumeArgs {
    /// The results file of an interrupted sweep.
    file: PathBuf,
    /// Directory that relative paths of the stored grid (the map) are read
    /// from, for a file that does not store its map (older files).
    #[arg(long, default_value = "configs")]
    configs: PathBuf,
    #[command(flatten)]
    run: RunOptions,
    #[command(flatten)]
    slurm: super::submit::SlurmResumeArgs,
}

/// Runs `capfarm sweep`.
pub fn run(a: &SweepArgs) -> Result<()> {
    let grid = a.source.load()?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/{}.h5", grid.name)));
    if a.queue.is_some() && a.run.workers.is_some() {
        return Err(BadInput::wrap(anyhow!(
            "--workers has no effect with --queue: the workers are the `capfarm worker --queue URL [--workers N]` processes on each machine"
        )));
    }
    if a.dry_run {
        let workers = checks::workers(a.run.workers)?;
        return super::print(&super::dry_run::report(&grid, &out, &a.run.store, workers)?);
    }
    let prov = super::provenance::collect(&a.source.grid, &a.source.sets, &grid.resolved_toml)?;
    if let Some(url) = &a.queue {
        let configs = a.source.grid.parent().unwrap_or(Path::new("."));
        return super::queue_sweep::run(&grid, &out, a.fresh, &a.run, url, configs, &prov);
    }
    execute(&grid, &out, a.fresh, &a.run, Some(&prov))
}

/// Runs `capfarm resume`.
pub fn resume(a: &ResumeArgs) -> Result<()> {
    if a.slurm.slurm {
        return super::submit::resume(&a.file, &a.configs, &a.slurm);
    }
    // A file that is missing or is no results file: nothing was run (2).
    let file = ResultsFile::open(&a.file).map_err(|e| BadInput::wrap(anyhow!("{e}")))?;
    let header = file.header().clone();
    let prov = file.provenance().map_err(|e| anyhow!("{e}"))?;
    drop(file);
    // The map as stored in the file, where it is (docs/results.md).
    let stored = match &prov {
        Some(p) => super::provenance::StoredMap::write(p)?,
        None => None,
    };
    let base = stored.as_ref().map_or(a.configs.as_path(), |m| m.dir());
    let grid = Grid::from_resolved(&a.file, &header.grid_toml, base)?;
    drop(stored);
    if grid.hash != header.grid_hash {
        bail!(
            "{}: the stored grid no longer matches its hash (the map under `{}` changed?); run the sweep again from its grid file",
            a.file.display(),
            a.configs.display()
        );
    }
    execute(&grid, &a.file, false, &a.run, None)
}

/// The results file's header of `grid`.
pub(crate) fn header(grid: &Grid) -> SweepHeader {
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
                true_capabilities: combination_name(c.true_capabilities, n)
                    .bytes()
                    .map(|b| b - b'0')
                    .collect(),
                estimator: c.estimator.name().into(),
                exploration: c.exploration.name().into(),
                params: grid
                    .params(c)
                    .iter()
                    .map(|(k, v)| (k.clone(), value_text(v)))
                    .collect(),
            })
            .collect(),
        trials: grid.trials,
        episodes: grid.deploy.episodes,
        intervals: grid.deploy.intervals,
    }
}

fn ensure_parent(out: &Path) -> Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| {
            format!(
                "--out {}: cannot create directory `{}`",
                out.display(),
                dir.display()
            )
        })?;
    }
    Ok(())
}

/// The root attributes holding plan-cache statistics.
pub const PLAN_CACHE_ATTRS: [&str; 4] = [
    "plan_cache_local_hits",
    "plan_cache_redis_hits",
    "plan_cache_misses",
    "plan_cache_rejected",
];

fn stats_fields(s: &CacheStats) -> [u64; 4] {
    [s.local_hits, s.redis_hits, s.misses, s.rejected]
}

/// The plan-cache statistics earlier runs left in `out` (when resuming).
fn earlier_stats(out: &Path, fresh: bool) -> CacheStats {
    (!fresh && out.exists())
        .then(|| ResultsFile::open(out).ok())
        .flatten()
        .map_or_else(CacheStats::default, |f| stats_in(&f))
}

/// The plan-cache statistics a results file holds (zero where absent).
pub fn stats_in(f: &ResultsFile) -> CacheStats {
    let [local_hits, redis_hits, misses, rejected] =
        PLAN_CACHE_ATTRS.map(|n| match f.root_attribute(n) {
            Some(AttrValue::U64(v)) => v,
            _ => 0,
        });
    CacheStats {
        local_hits,
        redis_hits,
        misses,
        rejected,
    }
}

/// One line of plan-cache statistics.
pub fn describe_stats(choice: &PlanCacheChoice, s: &CacheStats) -> String {
    format!("plan cache ({}): {s}", choice.describe())
}

/// Runs the sweep of `grid` into `out`; `prov`: the source files to store
/// in a new (or `--fresh`) file.
fn execute(
    grid: &Grid,
    out: &Path,
    fresh: bool,
    o: &RunOptions,
    prov: Option<&capfarm_results::Provenance>,
) -> Result<()> {
    let started = Instant::now();
    // Refusals before anything runs are bad input (exit 2).
    let n_workers = checks::workers(o.workers)?;
    let out = &checks::real_out(out).map_err(BadInput::wrap)?;
    checks::check_fresh(out, &grid.hash, fresh).map_err(BadInput::wrap)?;
    checks::check_code_versions(out, grid, fresh).map_err(BadInput::wrap)?;
    check_memory(grid, n_workers).map_err(BadInput::wrap)?;
    // A store that cannot be written is found before any output exists.
    ensure_parent(&o.store)?;
    let mut cache = ZarrCache::open(&o.store)?;
    ensure_parent(out)?;
    let plans = grid.task.uses_plan_cache();
    capfarm_worker::init_warnings();
    // Before anything is written: an unreachable Redis is one clear line.
    let (_, plan_cache) = farm_setup::plan_cache(grid, &o.plan_cache)?;
    let earlier = if plans {
        earlier_stats(out, fresh)
    } else {
        CacheStats::default()
    };
    let checks::RunFile {
        mut new_file,
        store,
        existed,
    } = checks::open_run(out, grid, fresh, prov)?;
    let pending = store.pending();
    let total = grid.configs.len() * grid.trials;
    let say = |msg: String| {
        if !o.quiet {
            errln!("{msg}");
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
        new_file.disarm();
        store.finish().map_err(|e| store_error(e, out))?;
        say("nothing to do: every unit is done".into());
        return Ok(());
    }

    // Ctrl-C or SIGTERM from here on: exit 130 at once while the sweep
    // prepares (a new file goes again), a resumable stop once units run.
    let stop = Arc::new(AtomicBool::new(false));
    let interrupts = Interrupts::install(
        Arc::clone(&stop),
        new_file.files(),
        if existed {
            format!(
                "interrupted before any unit ran; {} finished units are kept, `capfarm resume {}` goes on",
                total - pending.len(),
                out.display()
            )
        } else {
            format!(
                "interrupted before any unit ran; {} is removed again",
                out.display()
            )
        },
    )?;
    let stats_dir = stats::StatsDir::create().map_err(|e| anyhow!("{e}"))?;
    // The password never enters shared memory (docs/reliability.md).
    let (workers_cache, password) = o.plan_cache.without_password();
    let specs: Vec<_> = grid.configs.iter().map(|c| grid.spec(c)).collect();
    // One pool per shared block: the variants of the extra axes that need
    // the same tables share it (docs/grids.md); the thesis grids have one.
    let units = pending.iter().map(|&(c, t)| grid.unit(c, t));
    let blocks = stages::by_block(grid, units, |u| u.config as usize);

    let (tx, rx) = crossbeam_channel::bounded::<PoolEvent>(256);
    let mut progress = Some(Progress::new(pending.len(), total - pending.len(), o.quiet));
    let checkpoint_every = Duration::from_secs(o.checkpoint_secs.max(1));
    let (attrs_tx, attrs_rx) = crossbeam_channel::bounded::<Vec<(&'static str, AttrValue)>>(1);
    let chunk_layout = store.chunk_layout();
    // The writer owns the store and the receivers: when it fails (a full
    // disk), the channel closes and the pool stops instead of blocking.
    let mut store = Some((store, rx, attrs_rx));
    let mut writer = None;
    let mut summary = capfarm_worker::pool::RunSummary::default();
    let run = || -> Result<()> {
        for (group, units) in blocks {
            if summary.stopped || stop.load(std::sync::atomic::Ordering::SeqCst) {
                summary.stopped = true;
                summary.not_run += units.len();
                continue;
            }
            let part = grid.at_variant(group[0]);
            let side = WorkerSide {
                plan_cache: workers_cache.clone(),
                stats_dir: plans.then(|| stats_dir.path().to_path_buf()),
                chunks: chunk_layout,
            };
            let (staged, worker_header) =
                farm_setup::stage(&part, specs.clone(), &mut cache, &plan_cache, side)?;
            let filling = Instant::now();
            let mut pool_opts = farm::options(n_workers).map_err(|e| anyhow!(e))?;
            if let Some(pw) = &password {
                pool_opts
                    .env
                    .push((capfarm_worker::PASSWORD_ENV.to_string(), pw.clone()));
            }
            let pool = farm_setup::start_staged(pool_opts, &worker_header, &staged, &mut cache);
            let stage_secs = staged.compute_secs + filling.elapsed().as_secs_f64();
            let (pretrain_cached, sampling_cached) =
                (staged.pretrain_cached, staged.sampling_cached);
            drop(staged);
            capfarm_worker::release_freed_memory();
            let mut pool = pool.map_err(|e| anyhow!(e))?;
            // From the first pool on, Ctrl-C stops the sweep resumably.
            interrupts.units_may_run();
            let is_dqn = worker_header.plan.dqn.is_some();
            say(describe_stages(
                grid,
                &group,
                is_dqn,
                [pretrain_cached, sampling_cached],
                stage_secs,
                &mut cache,
            ));
            if let Some((store, rx, attrs_rx)) = store.take() {
                // Units may now be written: the file stays.
                new_file.disarm();
                let out_path = out.to_path_buf();
                let progress = progress.take().expect("one writer");
                writer = Some(std::thread::spawn(move || {
                    write_results(store, rx, attrs_rx, progress, checkpoint_every)
                        .map_err(|e| store_error(format!("{e:#}"), &out_path))
                }));
            }
            let s = pool.run(units, &tx, &stop).map_err(|e| anyhow!(e))?;
            drop(pool);
            summary.add(&s);
        }
        Ok(())
    };
    let ran = run();
    // The pools are dropped, their workers reaped: the statistics are final.
    let mut cache_stats = earlier;
    if plans && ran.is_ok() {
        cache_stats.merge(&plan_cache.stats());
        cache_stats.merge(&stats::collect(stats_dir.path()).map_err(|e| anyhow!("{e}"))?);
        let mut attrs: Vec<(&'static str, AttrValue)> =
            vec![("plan_cache", AttrValue::Str(o.plan_cache.describe()))];
        attrs.extend(
            PLAN_CACHE_ATTRS
                .iter()
                .zip(stats_fields(&cache_stats))
                .map(|(&n, v)| (n, AttrValue::U64(v))),
        );
        let _ = attrs_tx.send(attrs);
    }
    drop(attrs_tx);
    drop(tx);
    let Some(writer) = writer else {
        // No pool started: no unit was written (the new file goes again),
        // removed while this sweep still holds its lock.
        drop(new_file);
        drop(store);
        ran?;
        bail!("interrupted before any unit ran");
    };
    let written = writer
        .join()
        .map_err(|_| anyhow!("the results writer thread panicked"))??;
    ran?;

    let secs = started.elapsed().as_secs_f64();
    say(format!(
        "{} units written in {secs:.1} s ({}); {} failed, {} worker deaths ({} units re-run){}",
        written.units,
        rate_text(written.env_steps as f64 / secs),
        summary.failed,
        summary.deaths,
        summary.requeued,
        if summary.stopped {
            format!(
                "; stopped, {} units left for `capfarm resume {}`",
                summary.not_run,
                out.display()
            )
        } else {
            String::new()
        }
    ));
    if plans {
        say(describe_stats(&o.plan_cache, &cache_stats));
    }
    for f in &written.failures {
        errln!("failed: {f}");
    }
    if summary.failed > 0 {
        bail!(
            "{} units failed (listed above); the others are in {}",
            summary.failed,
            out.display()
        );
    }
    if summary.stopped {
        return Err(Interrupted(format!(
            "interrupted; finished units are kept in {0}; go on with `capfarm resume {0}`",
            out.display()
        ))
        .into());
    }
    Ok(())
}

/// The line saying how a block's stages came about: pre-training and
/// sampling cached or computed, in how long, and what the store saved on
/// the tables it has just written (taken from `cache`).
fn describe_stages(
    grid: &Grid,
    group: &[usize],
    is_dqn: bool,
    [pretrain_cached, sampling_cached]: [bool; 2],
    secs: f64,
    cache: &mut ZarrCache,
) -> String {
    let how = |cached| if cached { "cached" } else { "computed" };
    format!(
        "stages{}: {} {}, sampling {} ({secs:.1} s){}",
        if grid.axes.is_empty() {
            String::new()
        } else {
            format!(" for {}", grid.describe_variants(group))
        },
        if is_dqn {
            "DQN pre-training"
        } else {
            "pre-training"
        },
        how(pretrain_cached),
        if is_dqn {
            "none (EST-Policy only)"
        } else {
            how(sampling_cached)
        },
        cache
            .saved
            .drain(..)
            .map(|(k, s): (String, _)| format!(
                "; {k} stored {} of {} bytes raw ({:.0} % saved)",
                s.stored_bytes,
                s.raw_bytes,
                s.percent_saved()
            ))
            .collect::<String>()
    )
}

/// Refuses, before anything is allocated, a grid whose bookkeeping and
/// per-worker series would not fit in the available memory
/// (docs/reliability.md: `trials = 1000000000` used to abort on allocation).
fn check_memory(grid: &Grid, workers: usize) -> Result<()> {
    let units = (grid.configs.len() as u64).saturating_mul(grid.trials as u64);
    // A pending entry, a unit message and the done flags: ~64 bytes.
    const PER_UNIT: u64 = 64;
    // One unit's series in a worker (returns, steps, beliefs as f32/u32),
    // held twice while encoded.
    let episodes = grid.deploy.episodes as u64;
    let per_worker = episodes.saturating_mul(4 * (2 + grid.capabilities.len() as u64)) * 2;
    checks::check_memory(
        &format!("grid `{}`", grid.name),
        0,
        units,
        PER_UNIT,
        workers as u64,
        per_worker,
    )
}
