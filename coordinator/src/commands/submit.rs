//! `capfarm submit GRID --slurm` and `capfarm resume OUT.h5 --slurm`: a
//! sweep as Slurm job arrays (docs/cluster.md). Submit creates the results
//! file, runs (or finds) the stages in the Zarr store, writes the unit
//! manifest into `<out>.cluster/` and submits one `sbatch --array=…%K
//! --requeue` job per MaxArraySize indices, whose tasks run `capfarm worker
//! --slurm-task`. Resume finds the units without results (never asking
//! Slurm what ran) and submits only their tasks (`--array=3,17,42`), less
//! those Slurm's queue still holds.

use super::cluster_farm;
use super::collect::{self, counts, merge};
use super::interrupt::{kept_or_removed, Interrupts};
use super::submit_options::{check_cpus, SlurmOptions};
pub use super::submit_options::{SlurmResumeArgs, SubmitArgs};
use super::sweep_checks::{self as checks, store_error};
use crate::exit::{BadInput, Interrupted};
use crate::out::outln;
use anyhow::{anyhow, bail, Context, Result};
use capfarm_cluster::params::ClusterParams;
use capfarm_cluster::slurm::{self, ScriptOptions};
use capfarm_cluster::{JobRecord, Manifest, SweepDir};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn absolute(p: &Path) -> Result<PathBuf> {
    std::path::absolute(p).map_err(|e| anyhow!("{}: {e}", p.display()))
}

fn params_of(configs: &Path) -> Result<ClusterParams> {
    ClusterParams::load(&configs.join("cluster.toml")).map_err(|e| anyhow!("{e}"))
}

/// Runs `capfarm submit`.
pub fn run(a: &SubmitArgs) -> Result<()> {
    let grid = a.source.load()?;
    let configs = absolute(a.source.grid.parent().unwrap_or(Path::new(".")))?;
    let params = params_of(&configs)?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/{}.h5", grid.name)));
    let out = absolute(&checks::real_out(&out)?)?;
    let store = absolute(&a.store)?;
    let dir = SweepDir::of(&out);
    let units = cluster_farm::all_units(&grid);
    let per = a.units_per_task as usize;
    if a.slurm_opts.dry_run {
        // Nothing is written: the scripts of a first submission.
        let m = Manifest {
            format: 1,
            grid: grid.name.clone(),
            grid_hash: grid.hash.clone(),
            grid_toml: String::new(),
            configs_dir: configs,
            store,
            out: out.clone(),
            units_per_task: per,
            chunks: capfarm_results::ChunkLayout::new(
                grid.deploy.episodes,
                grid.capabilities.len(),
                6,
            ),
            units,
        };
        let tasks: Vec<usize> = (0..m.tasks()).collect();
        let all: BTreeSet<u64> = m.units.iter().map(|u| u.unit).collect();
        return submit_tasks(&dir, &m, &tasks, &all, &a.slurm_opts, "submit", 1001);
    }
    let earlier = earlier_submission(&dir, &out, &grid, per)?;
    // Slurm must answer before anything is written.
    let max_array = slurm::probe().map_err(|e| anyhow!("{e}"))?;
    check_cpus(&a.slurm_opts)?;
    super::ensure_parent(&out)?;
    checks::check_code_versions(&out, &grid, false).map_err(BadInput::wrap)?;
    let dir_existed = dir.root().exists();
    // A new file gets the source files, as a local sweep's does
    // (docs/results.md), and goes again if it cannot be finished.
    let prov = super::provenance::collect(&a.source.grid, &a.source.sets, &grid.resolved_toml)?;
    let checks::RunFile {
        mut new_file,
        store: rstore,
        existed,
    } = checks::open_run(&out, &grid, false, Some(&prov))?;
    let chunks = rstore.chunk_layout();
    rstore.finish().map_err(|e| {
        if existed {
            store_error(e, &out)
        } else {
            checks::new_file_error(e, &out)
        }
    })?;
    // Ctrl-C or SIGTERM while the stages are prepared (a pre-training of
    // minutes): exit 130 at once, and what this submit created goes again,
    // as for a local sweep (docs/reliability.md); from the first sbatch on
    // a signal only sets `stop` (it ends a --wait).
    let stop = Arc::new(AtomicBool::new(false));
    let interrupts = Interrupts::install(
        Arc::clone(&stop),
        if existed {
            Vec::new()
        } else {
            checks::with_journal_and_lock(&out)
        },
        format!(
            "interrupted while the stages were prepared; nothing was submitted, and {}",
            kept_or_removed(&out, existed)
        ),
    )?;
    if !dir_existed {
        let root = dir.root().to_path_buf();
        interrupts.on_abort(move || {
            let _ = std::fs::remove_dir_all(root);
        });
    }
    // From here on the signal handlers and `undo_unsubmitted` remove a new
    // file (disarmed only now: a signal between the two would leave it).
    new_file.disarm();
    let m = if let Some(m) = earlier {
        m
    } else {
        Manifest {
            format: 1,
            grid: grid.name.clone(),
            grid_hash: grid.hash.clone(),
            grid_toml: grid.resolved_toml.clone(),
            configs_dir: configs,
            store: store.clone(),
            out: out.clone(),
            units_per_task: per,
            chunks,
            units,
        }
    };
    let submitted = (|| {
        let started = Instant::now();
        cluster_farm::prepare_stages(&grid, &m.store)?;
        outln!(
            "capfarm submit {}: stages ready in {} ({:.1} s){}",
            grid.name,
            m.store.display(),
            started.elapsed().as_secs_f64(),
            if existed {
                "; the results file existed: only its missing units are submitted"
            } else {
                ""
            }
        );
        dir.create().map_err(|e| anyhow!("{e}"))?;
        // Before the manifest: a sweep directory with a manifest has its
        // copy of the file (what `collect --rebuild` starts from).
        dir.keep_origin(&out).map_err(|e| anyhow!("{e}"))?;
        dir.save_manifest(&m).map_err(|e| anyhow!("{e}"))?;
        interrupts.units_may_run();
        submit_missing(
            &out,
            &dir,
            &m,
            &a.slurm_opts,
            &params,
            "submit",
            max_array,
            Some(&stop),
        )
    })();
    submitted.map_err(|e| undo_unsubmitted(e, &out, existed, &dir, dir_existed))
}

/// The manifest of an earlier submission to `dir`, if there was one; it
/// must be of this grid and `per` units per task, and its results file must
/// still be there ([`collect::check_not_orphaned`]). Nothing is written
/// before this check.
fn earlier_submission(
    dir: &SweepDir,
    out: &Path,
    grid: &crate::grid::Grid,
    per: usize,
) -> Result<Option<Manifest>> {
    collect::check_not_orphaned(out, dir)?;
    if !dir.exists() {
        return Ok(None);
    }
    let m = dir.manifest().map_err(|e| BadInput::wrap(anyhow!("{e}")))?;
    if m.grid_hash != grid.hash || m.units_per_task != per {
        return Err(BadInput::wrap(anyhow!(
            "{}: a sweep of grid {} with {} units per task was submitted here before; resume it with `capfarm resume {} --slurm`, or choose another --out",
            dir.root().display(),
            m.grid,
            m.units_per_task,
            out.display()
        )));
    }
    Ok(Some(m))
}

/// A job Slurm took that the sweep directory could not record and
/// `scancel` could not cancel: its tasks may run, so nothing is undone.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct Unrecorded(String);

/// A submit that failed before Slurm took any of its jobs (sbatch refused
/// the first, a stage failed) removes the results file and the sweep
/// directory if it created them: no unit can be in them. What existed
/// before is kept, and so is everything once a job was submitted.
fn undo_unsubmitted(
    e: anyhow::Error,
    out: &Path,
    file_existed: bool,
    dir: &SweepDir,
    dir_existed: bool,
) -> anyhow::Error {
    if !dir.jobs().is_ok_and(|j| j.is_empty()) || e.downcast_ref::<Unrecorded>().is_some() {
        return e;
    }
    // A full disk says how to go on, as for a local sweep's new file (the
    // free space as it was when the write failed).
    let worded = checks::new_file_error(format!("{e:#}"), out);
    let mut removed = Vec::new();
    if !file_existed && out.exists() {
        for p in checks::with_journal_and_lock(out) {
            let _ = std::fs::remove_file(p);
        }
        removed.push(out.display().to_string());
    }
    if !dir_existed && std::fs::remove_dir_all(dir.root()).is_ok() {
        removed.push(dir.root().display().to_string());
    }
    if removed.is_empty() {
        return e;
    }
    let line = anyhow!(
        "{worded:#}; nothing was submitted, and this submit's new {} removed",
        removed.join(" and ")
    );
    if e.downcast_ref::<BadInput>().is_some() {
        BadInput::wrap(line)
    } else {
        line
    }
}

/// Runs `capfarm resume OUT.h5 --slurm`.
pub fn resume(out: &Path, configs: &Path, a: &SlurmResumeArgs) -> Result<()> {
    let out = absolute(&checks::real_out(out)?)?;
    let (dir, m) = collect::sweep_dir(&out)?;
    let grid = cluster_farm::grid_of(
        &dir.root().join("manifest.json"),
        &m.grid_toml,
        &m.configs_dir,
        &m.grid_hash,
    )?;
    checks::check_code_versions(&out, &grid, false).map_err(BadInput::wrap)?;
    let params = params_of(if configs.join("cluster.toml").exists() {
        configs
    } else {
        &m.configs_dir
    })?;
    let max_array = if a.opts.dry_run {
        1001
    } else {
        let max = slurm::probe().map_err(|e| anyhow!("{e}"))?;
        check_cpus(&a.opts)?;
        max
    };
    if !a.opts.dry_run {
        // Whatever finished is merged first: only the rest is submitted.
        let spool = dir.spool().map_err(|e| anyhow!("{e}"))?;
        spool.clean_tmp().map_err(|e| anyhow!("{e}"))?;
        merge(&out, &m, &spool)?;
    }
    submit_missing(&out, &dir, &m, &a.opts, &params, "resume", max_array, None)
}

/// Submits the tasks of the missing units (and waits, with --wait).
/// `stop`: the flag the signal handlers already set, if they are
/// installed.
#[allow(clippy::too_many_arguments)]
fn submit_missing(
    out: &Path,
    dir: &SweepDir,
    m: &Manifest,
    o: &SlurmOptions,
    params: &ClusterParams,
    kind: &str,
    max_array: usize,
    stop: Option<&Arc<AtomicBool>>,
) -> Result<()> {
    let spool = dir.spool().map_err(|e| anyhow!("{e}"))?;
    let c = counts(out, m, &spool)?;
    let missing: BTreeSet<u64> = c.missing.iter().copied().collect();
    let mut tasks: BTreeSet<usize> = m
        .units
        .iter()
        .enumerate()
        .filter(|(_, u)| missing.contains(&u.unit))
        .map(|(pos, _)| m.task_of(pos))
        .collect();
    // Tasks Slurm still has (pending, held, requeued or running) will run:
    // submitting them again would run their units twice.
    let jobs = dir.jobs().map_err(|e| anyhow!("{e}"))?;
    let mut still = 0;
    if !o.dry_run && !jobs.is_empty() {
        let listed = match slurm::tasks_listed(&jobs, dir.root()) {
            Some(listed) => listed,
            None => {
                outln!(
                    "{}: squeue did not answer; tasks Slurm may still hold are submitted again (their units' copies are checked equal)",
                    out.display()
                );
                BTreeSet::new()
            }
        };
        let before = tasks.len();
        tasks.retain(|t| !listed.contains(t));
        still = before - tasks.len();
        if still > 0 {
            outln!(
                "{}: {still} tasks of this sweep are still queued or running in Slurm and are not submitted again (`capfarm status {}` lists its jobs; `scancel` a job to have its tasks submitted anew)",
                out.display(),
                out.display()
            );
        }
    }
    if tasks.is_empty() && (still == 0 || !o.wait) {
        outln!(
            "{}: nothing to submit: {} of {} units have results{}",
            out.display(),
            c.done + c.finished,
            c.total,
            if c.finished > 0 {
                " (`capfarm collect` merges the rest)"
            } else {
                ""
            }
        );
        return Ok(());
    }
    let tasks: Vec<usize> = tasks.into_iter().collect();
    // The missing units of the tasks submitted now.
    let to_run: BTreeSet<u64> = tasks
        .iter()
        .flat_map(|&t| m.task_units(t))
        .map(|u| u.unit)
        .filter(|u| missing.contains(u))
        .collect();
    // With --wait, Ctrl-C or SIGTERM is handled from before the first
    // sbatch on: it ends the wait once the jobs are submitted (exit 130),
    // never the process between two sbatch calls or before the wait.
    let stop = match stop {
        _ if !o.wait || o.dry_run => None,
        Some(stop) => Some(Arc::clone(stop)),
        None => {
            let stop = Arc::new(AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                signal_hook::flag::register(sig, Arc::clone(&stop))
                    .context("installing the signal handlers")?;
            }
            Some(stop)
        }
    };
    if !tasks.is_empty() {
        submit_tasks(dir, m, &tasks, &to_run, o, kind, max_array)?;
    }
    // With --wait, also on tasks only Slurm's queue still holds.
    if let Some(stop) = stop {
        wait(out, dir, m, params, kind, &stop)?;
    }
    Ok(())
}

/// Submits `tasks` (those holding the `missing` units) as one array job
/// per MaxArraySize indices; each job's line counts the units it runs.
fn submit_tasks(
    dir: &SweepDir,
    m: &Manifest,
    tasks: &[usize],
    missing: &BTreeSet<u64>,
    o: &SlurmOptions,
    kind: &str,
    max_array: usize,
) -> Result<()> {
    let exe = std::env::current_exe()
        .map_err(|e| anyhow!("cannot find the capfarm executable for the array tasks: {e}"))?;
    let so = ScriptOptions {
        job_name: format!("capfarm-{}", m.grid),
        partition: o.partition.clone(),
        time: o.time.clone(),
        cpus_per_task: o.cpus_per_task as usize,
        array_parallelism: o.array_parallelism.map_or(0, |k| k as usize),
    };
    let jobs = slurm::split_jobs(tasks, max_array);
    let n_jobs = jobs.len();
    for (j, (offset, idx)) in jobs.into_iter().enumerate() {
        let array = slurm::array_spec(&idx);
        let script = slurm::script(&exe, dir.root(), offset, &array, &so);
        // The missing units this job's tasks run (a resumed task skips the
        // others).
        let units = idx
            .iter()
            .flat_map(|&i| m.task_units(offset + i))
            .filter(|u| missing.contains(&u.unit))
            .count();
        let of_all = if n_jobs > 1 {
            format!(
                "; array job {} of {n_jobs}, {} units in all",
                j + 1,
                missing.len()
            )
        } else {
            String::new()
        };
        if o.dry_run {
            let extra: Vec<String> = o.sbatch.iter().map(|s| slurm::shell_quote(s)).collect();
            outln!(
                "# {units} units to run in {} tasks (≤ {} units each{of_all})\n# sbatch --parsable {} <<'EOF'\n{script}EOF",
                idx.len(),
                m.units_per_task,
                extra.join(" ")
            );
            continue;
        }
        let path = dir
            .root()
            .join(format!("job-{kind}-{offset}-{}.sh", std::process::id()));
        capfarm_cluster::sweep_dir::write_atomic(&path, script.as_bytes())
            .map_err(|e| anyhow!("{e}"))?;
        let job = slurm::sbatch(&path, &o.sbatch).map_err(|e| {
            // The script of a job Slurm did not take is not kept.
            let _ = std::fs::remove_file(&path);
            anyhow!("{e}")
        })?;
        let recorded = dir.record_job(&JobRecord {
            job_id: job.clone(),
            array: array.clone(),
            offset,
            tasks: idx.len(),
            units,
            kind: kind.into(),
            submitted_unix: capfarm_cluster::sweep_dir::now_unix(),
        });
        if let Err(e) = recorded {
            // A job the sweep directory does not list runs behind its back
            // (no resume, status or wait knows it): it is cancelled.
            let _ = std::fs::remove_file(&path);
            return Err(match slurm::scancel(&job) {
                Ok(()) => anyhow!("{e}; job {job} was cancelled"),
                Err(c) => Unrecorded(format!(
                    "{e}; Slurm runs job {job}, which this sweep does not list, and cancelling it failed ({c}): `scancel {job}`"
                ))
                .into(),
            });
        }
        outln!(
            "capfarm {kind} {}: {units} units to run in {} tasks (≤ {} units each{of_all}), submitted job {job} (--array={array}) → {}",
            m.grid,
            idx.len(),
            m.units_per_task,
            m.out.display()
        );
    }
    Ok(())
}

/// `--wait`: merges results as they arrive until every unit is in the
/// file; gives up (units left for `capfarm resume --slurm`) once Slurm has
/// listed none of the sweep's jobs for a while.
/// `stop` (set by Ctrl-C or SIGTERM) ends the wait between two merges
/// (exit 130); the jobs are Slurm's and go on.
fn wait(
    out: &Path,
    dir: &SweepDir,
    m: &Manifest,
    p: &ClusterParams,
    kind: &str,
    stop: &AtomicBool,
) -> Result<()> {
    let spool = dir.spool().map_err(|e| anyhow!("{e}"))?;
    let started = Instant::now();
    let mut gone = 0;
    let mut first: Option<f64> = None;
    outln!(
        "capfarm {kind} {}: waiting, merging finished units into {} every {} s (Ctrl-C ends the wait; the jobs go on in Slurm)",
        m.grid,
        out.display(),
        p.slurm.poll_secs
    );
    loop {
        let merged = merge(out, m, &spool)?;
        if stop.load(Ordering::SeqCst) {
            return Err(Interrupted(format!(
                "interrupted; the sweep's jobs go on in Slurm: `capfarm status {}` shows them, `capfarm collect {}` merges what they finish",
                out.display(),
                out.display()
            ))
            .into());
        }
        let c = counts(out, m, &spool)?;
        if first.is_none() && c.done > 0 && merged.written > 0 {
            first = Some(started.elapsed().as_secs_f64());
        }
        if c.missing.is_empty() && c.finished == 0 {
            outln!(
                "{}: all {} units done ({:.1} s after the wait began{})",
                out.display(),
                c.total,
                started.elapsed().as_secs_f64(),
                first
                    .map(|f| format!(", first result merged after {f:.1} s"))
                    .unwrap_or_default()
            );
            return Ok(());
        }
        let jobs = dir.jobs().map_err(|e| anyhow!("{e}"))?;
        match slurm::tasks_listed(&jobs, dir.root()) {
            Some(t) if t.is_empty() => gone += 1,
            _ => gone = 0,
        }
        if gone >= p.slurm.gone_polls {
            bail!(
                "{}: {} units are missing and Slurm lists none of the sweep's jobs (task logs: {}); `capfarm resume {} --slurm` submits them",
                out.display(),
                c.missing.len(),
                dir.logs().display(),
                out.display()
            );
        }
        let poll = Instant::now();
        while poll.elapsed().as_secs_f64() < p.slurm.poll_secs && !stop.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}
