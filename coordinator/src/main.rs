//! `capfarm`: the command-line front of the farm. Thin glue: every command
//! lives in `commands/`, the work in the library crates.

mod commands;
#[cfg(feature = "dqn")]
mod dqn_stages;
mod exit;
mod farm;
mod farm_setup;
mod grid;
mod out;
mod stage_store;
mod stages;

use clap::{CommandFactory, Parser, Subcommand};
use std::process::ExitCode;

/// A zero-copy, multi-process experiment farm for capability-aware
/// reinforcement learning (C. Sun, Leeds 2024).
#[derive(Parser)]
#[command(name = "capfarm", version, about, after_help = exit::HELP)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the configurations of a grid file.
    Grid(commands::grid::GridArgs),
    /// Print the resolved grid file (includes, --set, --sweep applied).
    Config(commands::config::ConfigArgs),
    /// Run one unit (configuration × trial) in this process.
    Trial(commands::trial::TrialArgs),
    /// Run every unit of a grid across worker processes into one HDF5 file.
    Sweep(commands::sweep::SweepArgs),
    /// Resume an interrupted sweep from its results file.
    Resume(commands::sweep::ResumeArgs),
    /// Submit a grid to a Slurm cluster as job arrays (docs/cluster.md).
    Submit(commands::submit::SubmitArgs),
    /// Merge a submitted sweep's finished units into its results file.
    Collect(commands::collect::CollectArgs),
    /// Done, finished, running and missing units of a submitted sweep.
    Status(commands::collect::StatusArgs),
    /// (internal) A worker process of a sweep.
    #[command(hide = true)]
    Worker(WorkerArgs),
    /// Benchmarks: the deployment loop, the farm, the plan cache, fault injection, the cluster paths.
    Bench(commands::bench::BenchArgs),
    /// Means and 95 % confidence intervals of a results file.
    Report(capfarm_results::cli::ReportArgs),
    /// Thesis-style figures of a results file.
    Plot(capfarm_results::cli::PlotArgs),
    /// Differences of means between two results files.
    Compare(capfarm_results::cli::CompareArgs),
    /// What a results file holds: grid, units done, version, parameters.
    Info(InfoArgs),
    /// Every results file of a directory: grid, completion, size.
    Ls(LsArgs),
    /// Shell completions on standard output (`capfarm completions bash >
    /// /etc/bash_completion.d/capfarm`).
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// The man page (roff) on standard output (`capfarm man | man -l -`);
    /// with a command, that command's page (`capfarm man sweep`).
    Man {
        /// The command whose page to print (default: capfarm's own).
        command: Option<String>,
    },
}

#[derive(clap::Args)]
struct InfoArgs {
    /// The results file.
    file: std::path::PathBuf,
}

#[derive(clap::Args)]
struct LsArgs {
    /// The directory (default `runs`).
    #[arg(default_value = "runs")]
    dir: std::path::PathBuf,
}

/// `capfarm worker`: a local farm's slot (the arguments of
/// [`capfarm_worker::WorkerSlot`], which the pool writes), a Slurm array
/// task or a queue worker. The slot's arguments are declared again here,
/// optional, because clap cannot yet flatten an optional struct whose
/// arguments are required (clap-rs/clap#5092).
#[derive(clap::Args)]
struct WorkerArgs {
    /// The local farm's services (set by the coordinator).
    #[arg(long, required_unless_present_any = ["slurm_task", "queue"])]
    service: Option<String>,
    /// This worker's slot.
    #[arg(long, required_unless_present_any = ["slurm_task", "queue"])]
    index: Option<usize>,
    /// Touch every page of the shared tables before the first unit.
    #[arg(long)]
    prefault: bool,
    /// Run one Slurm array task of the sweep directory (docs/cluster.md).
    #[arg(long, value_name = "SWEEP_DIR", conflicts_with = "queue")]
    slurm_task: Option<std::path::PathBuf>,
    /// Array index + this = the task.
    #[arg(long, default_value_t = 0, requires = "slurm_task")]
    task_offset: usize,
    /// Pull units from a Redis Streams queue (docs/cluster.md).
    #[arg(long, value_name = "redis://host:port/db", value_parser = crate::commands::redis_url)]
    queue: Option<String>,
    /// With --queue: worker processes on this machine (default: one per core).
    #[arg(long, requires = "queue")]
    workers: Option<usize>,
    /// With --queue: how long to wait for a sweep to serve, and how long
    /// the database may hold none while serving (Redis lost it and no
    /// coordinator publishes it again) before the worker ends.
    #[arg(long, value_name = "S", default_value_t = 600, requires = "queue", allow_negative_numbers = true, value_parser = crate::commands::queue_worker::wait_secs)]
    wait_secs: u32,
}

/// A results file that cannot be read is bad input (exit 2), found before
/// the command starts.
fn results_file(path: &std::path::Path) -> anyhow::Result<()> {
    capfarm_results::read_header(path)
        .map(|_| ())
        .map_err(|e| exit::BadInput::wrap(anyhow::anyhow!("{e}")))
}

/// A results command's one-line error: an option that does not fit the
/// file (`--by`, `--metric`, `--interval`, two files that cannot be
/// compared) is bad input (exit 2), the rest a failed run (exit 1).
fn run_results(r: Result<(), capfarm_results::ReportError>) -> anyhow::Result<()> {
    r.map_err(|e| match e {
        capfarm_results::ReportError::Invalid(_) => exit::BadInput::wrap(anyhow::anyhow!("{e}")),
        e => anyhow::anyhow!("{e}"),
    })
}

/// The man page: clap's, with the exit codes as a section of their own;
/// or the page of one command (`capfarm-sweep(1)`, as the main page's
/// command list names it).
fn man_page(command: Option<&str>) -> anyhow::Result<String> {
    let cli = Cli::command();
    let cmd = match command {
        None => cli,
        Some(name) => {
            let visible = || cli.get_subcommands().filter(|c| !c.is_hide_set());
            let Some(sub) = visible().find(|c| c.get_name() == name) else {
                let names: Vec<&str> = visible().map(|c| c.get_name()).collect();
                return Err(exit::BadInput::wrap(anyhow::anyhow!(
                    "capfarm man {name}: no such command; one of {}",
                    names.join(", ")
                )));
            };
            sub.clone().name(format!("capfarm-{name}"))
        }
    };
    let mut page = Vec::new();
    clap_mangen::Man::new(cmd).render(&mut page)?;
    let mut page = String::from_utf8(page)?;
    page.push_str(".SH \"EXIT STATUS\"\n");
    for line in exit::HELP.lines().skip(1) {
        let (code, what) = line.trim().split_once(' ').unwrap_or((line, ""));
        page.push_str(&format!(".TP\n{code}\n{}\n", what.trim()));
    }
    // roff is ASCII: other characters (×, –, π) as groff's \[uXXXX].
    Ok(page
        .chars()
        .map(|c| match c.is_ascii() {
            true => c.to_string(),
            false => format!("\\[u{:04X}]", c as u32),
        })
        .collect())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version print as clap prints them, and so does the
        // help of a command given without one (exit 2).
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            let _ = e.print();
            return ExitCode::from(2);
        }
        // A usage error is bad input: one line (exit 2).
        Err(e) => {
            let line = capfarm_worker::usage_error_line(&e);
            return exit::finish(Err(exit::BadInput::wrap(anyhow::anyhow!(
                "{line} (`--help` lists the options)"
            ))));
        }
    };
    let result = match &cli.command {
        Command::Grid(a) => commands::grid::run(a),
        Command::Config(a) => commands::config::run(a),
        Command::Trial(a) => commands::trial::run(a),
        Command::Sweep(a) => commands::sweep::run(a),
        Command::Resume(a) => commands::sweep::resume(a),
        Command::Submit(a) => commands::submit::run(a),
        Command::Collect(a) => commands::collect::run(a),
        Command::Status(a) => commands::collect::status(a),
        Command::Worker(a) => match (&a.slurm_task, &a.queue, &a.service, a.index) {
            (Some(dir), _, _, _) => commands::slurm_task::run(dir, a.task_offset),
            (_, Some(url), _, _) => commands::queue_worker::run(url, a.workers, a.wait_secs),
            (_, _, Some(service), Some(index)) => {
                capfarm_worker::worker_main(&capfarm_worker::WorkerSlot {
                    service: service.clone(),
                    index,
                    prefault: a.prefault,
                })
                .map_err(|e| anyhow::anyhow!("{e}"))
            }
            _ => Err(anyhow::anyhow!(
                "capfarm worker: give --service and --index, --slurm-task or --queue"
            )),
        },
        Command::Bench(a) => commands::bench::run(a),
        Command::Report(a) => results_file(&a.file).and_then(|()| run_results(a.run())),
        Command::Plot(a) => results_file(&a.file).and_then(|()| run_results(a.run())),
        Command::Compare(a) => results_file(&a.a)
            .and_then(|()| results_file(&a.b))
            .and_then(|()| run_results(a.run())),
        Command::Info(a) => results_file(&a.file).and_then(|()| {
            capfarm_results::info::info(&a.file)
                .map_err(|e| anyhow::anyhow!("{e}"))
                .and_then(|t| Ok(out::text(&t)?))
        }),
        Command::Ls(a) => capfarm_results::info::ls(&a.dir)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .and_then(|t| Ok(out::text(&t)?)),
        Command::Completions { shell } => {
            let mut script = Vec::new();
            clap_complete::generate(*shell, &mut Cli::command(), "capfarm", &mut script);
            out::text(&String::from_utf8_lossy(&script)).map_err(Into::into)
        }
        Command::Man { command } => {
            man_page(command.as_deref()).and_then(|page| Ok(out::text(&page)?))
        }
    };
    exit::finish(result)
}
