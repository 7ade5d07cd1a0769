//! The command-line options of `capfarm submit` and `capfarm resume
//! --slurm`, each checked as it is parsed (a value outside its range is one
//! line naming the range; docs/cluster.md), and the checks of them that
//! ask Slurm.

use super::GridSource;
use crate::exit::BadInput;
use anyhow::{anyhow, Result};
use capfarm_cluster::slurm;
use clap::Args;
use std::path::PathBuf;

/// Options of a Slurm submission (`submit` and `resume --slurm`).
#[derive(Args, Debug, Clone)]
pub struct SlurmOptions {
    /// `--partition` of the jobs.
    #[arg(long)]
    pub(super) partition: Option<String>,
    /// At most this many tasks of each array job at once (`--array=…%K`;
    /// without it, no limit).
    #[arg(long, value_name = "K", allow_negative_numbers = true, value_parser = array_parallelism)]
    pub(super) array_parallelism: Option<u32>,
    /// `--time` of each task (Slurm's format, e.g. `2:00:00`).
    #[arg(long)]
    pub(super) time: Option<String>,
    /// CPUs per array task: one worker process each.
    #[arg(long, value_name = "N", default_value_t = 1, allow_negative_numbers = true, value_parser = cpus_per_task)]
    pub(super) cpus_per_task: u16,
    /// Print the sbatch scripts instead of submitting them (writes nothing).
    #[arg(long)]
    pub(super) dry_run: bool,
    /// Stay, merging results into the file as they arrive, until every unit
    /// is in it.
    #[arg(long)]
    pub(super) wait: bool,
    /// Extra sbatch options, after `--` (e.g. `-- --account=proj --mem=4G`);
    /// not those capfarm sets itself (array, requeue, output, tasks).
    #[arg(last = true, value_parser = extra_sbatch_option)]
    pub(super) sbatch: Vec<String>,
}

/// Arguments of `capfarm submit`.
#[derive(Args, Debug)]
pub struct SubmitArgs {
    #[command(flatten)]
    pub(super) source: GridSource,
    /// Submit to Slurm (the one scheduler supported; machines without one
    /// use `capfarm sweep --queue redis://…`).
    #[arg(long, required = true)]
    pub(super) slurm: bool,
    /// Units per array task (each task is a small local farm).
    #[arg(long, value_name = "N", default_value_t = 16, allow_negative_numbers = true, value_parser = units_per_task)]
    pub(super) units_per_task: u32,
    /// The results file (default `runs/<grid>.h5`), on a filesystem every
    /// node shares.
    #[arg(long)]
    pub(super) out: Option<PathBuf>,
    /// The Zarr store of pre-trained tables (shared too).
    #[arg(long, default_value = "runs/policies.zarr")]
    pub(super) store: PathBuf,
    #[command(flatten)]
    pub(super) slurm_opts: SlurmOptions,
}

/// The `--slurm` part of `capfarm resume`.
#[derive(Args, Debug, Clone)]
pub struct SlurmResumeArgs {
    /// Resume on Slurm: submit the tasks of the units without results.
    #[arg(long)]
    pub slurm: bool,
    #[command(flatten)]
    pub(super) opts: SlurmOptions,
}

/// A whole number from `lo` to `hi` (the message states the range for any
/// other text: `0`, `-1`, `x`, `1e3`).
pub(super) fn whole(s: &str, lo: u32, hi: u32) -> Result<u32, String> {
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
pub(super) fn check_cpus(o: &SlurmOptions) -> Result<()> {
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
