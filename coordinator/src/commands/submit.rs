//! `capfarm submit GRID --slurm` and `capfarm resume OUT.h5 --slurm`: a
//! sweep as Slurm job arrays (docs/cluster.md). Submit creates the results
//! file, runs (or finds) the stages in the Zarr store, writes the unit
//! manifest into `<out>.cluster/` and submits one `sbatch --array=…%K
//! --requeue` job per MaxArraySize indices, whose tasks run `capfarm worker
//! --slurm-task`. Resume finds the units without results (never asking
//! Slurm) and submits only their tasks (`--array=3,17,42`).

use super::cluster_farm;
use super::collect::{self, counts, merge};
use super::interrupt::{kept_or_removed, Interrupts};
use super::sweep_checks::{self as checks, store_error};
use super::GridSource;
use crate::exit::{BadInput, Interrupted};
use crate::out::outln;
use anyhow::{anyhow, bail, Context, Result};
use capfarm_cluster::params::ClusterParams;
use capfarm_cluster::slurm::{self, ScriptOptions};
use capfarm_cluster::{JobRecord, Manifest, SweepDir};
use clap::Args;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Options of a Slurm submission (`submit` and `resume --slurm`).
#[derive(Args, Debug, Clone)]
pub struct SlurmOptions {
    /// `--partition` of the jobs.
    #[arg(long)]
    partition: Option<String>,
    /// At most this many tasks of each array job at once (`--array=…%K`;
    /// without it, no limit).
    #[arg(long, value_name = "K", allow_negative_numbers = true, value_parser = array_parallelism)]
    array_parallelism: Option<u32>,
    /// `--time` of each task (Slurm's format, e.g. `2:00:00`).
    #[arg(long)]
    time: Option<String>,
    /// CPUs per array task: one worker process each.
    #[arg(long, value_name = "N", default_value_t = 1, allow_negative_numbers = true, value_parser = cpus_per_task)]
    cpus_per_task: u16,
    /// Print the sbatch scripts instead of submitting them (writes nothing).
    #[arg(long)]
    dry_run: bool,
    /// Stay, merging results into the file as they arrive, until every unit
    /// is in it.
    #[arg(long)]
    wait: bool,
    /// Extra sbatch options, after `--` (e.g. `-- --account=proj --mem=4G`);
    /// not those capfarm sets itself (array, requeue, output, tasks).
    #[arg(last = true, value_parser = extra_sbatch_option)]
    sbatch: Vec<String>,
}

/// Arguments of `capfarm submit`.
#[derive(Args, Debug)]
pub struct SubmitArgs {
    #[command(flatten)]
    source: GridSource,
    /// Submit to Slurm (the one scheduler supported; machines without one
    /// use `capfarm sweep --queue redis://…`).
    #[arg(long, required = true)]
    slurm: bool,
    /// Units per array task (each task is a small local farm).
    #[arg(long, value_name = "N", default_value_t = 16, allow_negative_numbers = true, value_parser = units_per_task)]
    units_per_task: u32,
    /// The results file (default `runs/<grid>.h5`), on a filesystem every
    /// node shares.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The Zarr store of pre-trained tables (shared too).
    #[arg(long, default_value = "runs/policies.zarr")]
    store: PathBuf,
    #[command(flatten)]
    slurm_opts: SlurmOptions,
}

/// The `--slurm` part of `capfarm resume`.
#[derive(Args, Debug, Clone)]
pub struct SlurmResumeArgs {
    /// Resume on Slurm: submit the tasks of the units without results.
    #[arg(long)]
    pub slurm: bool,
    #[command(flatten)]
    opts: SlurmOptions,
}

/// A whole number from `lo` to `hi` (the message states the range for any
/// other text: `0`, `-1`, `x`, `1e3`).
fn whole(s: &str, lo: u32, hi: u32) -> Result<u32, String> {
    match s.parse::<u32>() {
        Ok(n) if (lo..=hi).contains(&n) => Ok(n),
        _ => Err(format!("expected a whole number from {lo} to {hi}")),
    }
}

/// `--array-parallelism`: Slurm's largest MaxArraySize is 4,000,001, so a
/// larger `%K` would limit nothing.
fn array_parallelism(s: &str) -> Result<u32, String> {
    whole(s, 1, 4_000_000)
}

fn cpus_per_task(s: &str) -> Result<u16, String> {
    whole(s, 1, 4096).map(|n| n as u16)
}

fn units_per_task(s: &str) -> Result<u32, String> {
    whole(s, 1, 1_000_000)
}

/// An sbatch option after `--`, unless it would override one capfarm's
/// script sets (on sbatch's command line it would win): `--array=0` ran
/// one task of the sweep's and left the other units unrun.
fn extra_sbatch_option(o: &str) -> Result<String, String> {
    const OURS: [(&str, &str); 7] = [
        ("--array", "-a"),
        ("--cpus-per-task", "-c"),
        ("--requeue", ""),
        ("--no-requeue", ""),
        ("--output", "-o"),
        ("--open-mode", ""),
        ("--ntasks", "-n"),
    ];
    let name = o.split('=').next().unwrap_or(o);
    let clash = OURS.iter().find(|(long, short)| {
        name == *long || (!short.is_empty() && o.starts_with(short) && !o.starts_with("--"))
    });
    match clash {
        Some((long, _)) => Err(format!(
            "`{o}`: capfarm's job script sets {long} itself (one array task per unit block, requeued, one log per task); use capfarm's options (--units-per-task, --array-parallelism, --cpus-per-task) instead"
        )),
        None => Ok(o.to_string()),
    }
}

/// The partition(s) the jobs go to, as sbatch decides: an option after
/// `--` (its command line) over `SBATCH_PARTITION` over `--partition` (a
/// line of the script); `None`: the cluster's default partition.
fn partition_of(o: &SlurmOptions) -> Option<String> {
    let mut last = None;
    let mut it = o.sbatch.iter();
    while let Some(a) = it.next() {
        if let Some(v) = a.strip_prefix("--partition=") {
            last = Some(v.to_string());
        } else if a == "--partition" || a == "-p" {
            last = it.next().cloned();
        } else if let Some(v) = a.strip_prefix("-p").filter(|_| !a.starts_with("--")) {
            last = Some(v.to_string());
        }
    }
    last.or_else(|| std::env::var("SBATCH_PARTITION").ok())
        .or_else(|| o.partition.clone())
}

/// `--cpus-per-task` above every node of the partition is refused (exit 2)
/// before anything is written. sbatch refuses it itself only up to the
/// partition's total: on the test cluster (2 nodes of 2 CPUs) 3 and 4 were
/// refused, 5 was taken and pended for ever (reason PartitionConfig). Where
/// sinfo cannot be asked or does not list the partition, sbatch decides.
fn check_cpus(o: &SlurmOptions) -> Result<()> {
    let want = o.cpus_per_task as usize;
    if want <= 1 {
        return Ok(());
    }
    let part = partition_of(o);
    match slurm::largest_node(part.as_deref()) {
        Some(n) if n.cpus < want => Err(BadInput::wrap(anyhow!(
            "--cpus-per-task {want}: the largest node of partition {} has {} CPUs ({}), so the tasks would never start; give at most {}",
            n.partition,
            n.cpus,
            n.node,
            n.cpus
        ))),
        _ => Ok(()),
    }
}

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
    // Slurm must answer before anything is written.
    let max_array = slurm::probe().map_err(|e| anyhow!("{e}"))?;
    check_cpus(&a.slurm_opts)?;
    super::ensure_parent(&out)?;
    checks::check_code_versions(&out, &grid, false).map_err(BadInput::wrap)?;
    let dir_existed = dir.root().exists();
    let mut rstore = checks::open_out(&out, &super::sweep::header(&grid), false)?;
    let existed = !rstore.created();
    if rstore.created() {
        // The source files, as a local sweep stores them (docs/results.md).
        let prov = super::provenance::collect(&a.source.grid, &a.source.sets, &grid.resolved_toml)?;
        checks::stamp_new_file(&mut rstore, &grid, Some(&prov))
            .map_err(|e| store_error(e, &out))?;
    }
    let chunks = rstore.chunk_layout();
    rstore.finish().map_err(|e| store_error(e, &out))?;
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
    let m = if dir.exists() {
        let m = dir.manifest().map_err(|e| anyhow!("{e}"))?;
        if m.grid_hash != grid.hash || m.units_per_task != per {
            return Err(BadInput::wrap(anyhow!(
                "{}: a sweep of grid {} with {} units per task was submitted here before; resume it with `capfarm resume {} --slurm`, or choose another --out",
                dir.root().display(),
                m.grid,
                m.units_per_task,
                out.display()
            )));
        }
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
    if !dir.jobs().is_ok_and(|j| j.is_empty()) {
        return e;
    }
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
        "{e:#}; nothing was submitted, and this submit's new {} removed",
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
    let tasks: Vec<usize> = m
        .units
        .iter()
        .enumerate()
        .filter(|(_, u)| missing.contains(&u.unit))
        .map(|(pos, _)| m.task_of(pos))
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    if tasks.is_empty() {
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
    submit_tasks(dir, m, &tasks, &missing, o, kind, max_array)?;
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
        dir.record_job(&JobRecord {
            job_id: job.clone(),
            array: array.clone(),
            offset,
            tasks: idx.len(),
            units,
            kind: kind.into(),
            submitted_unix: capfarm_cluster::sweep_dir::now_unix(),
        })
        .map_err(|e| anyhow!("{e}"))?;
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
                "{}: all {} units done ({:.1} s after submitting{})",
                out.display(),
                c.total,
                started.elapsed().as_secs_f64(),
                first
                    .map(|f| format!(", first result merged after {f:.1} s"))
                    .unwrap_or_default()
            );
            return Ok(());
        }
        let ids: Vec<String> = dir
            .jobs()
            .map_err(|e| anyhow!("{e}"))?
            .into_iter()
            .map(|j| j.job_id)
            .collect();
        match slurm::jobs_listed(&ids) {
            Some(0) => gone += 1,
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
