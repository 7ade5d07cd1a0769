//! `capfarm`: the command-line front of the farm. Thin glue: every command
//! lives in `commands/`, the work in the library crates.

mod commands;
#[cfg(feature = "dqn")]
mod dqn_stages;
mod farm;
mod grid;
mod stage_store;
mod stages;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// A zero-copy, multi-process experiment farm for capability-aware
/// reinforcement learning (C. Sun, Leeds 2024).
#[derive(Parser)]
#[command(name = "capfarm", version, about)]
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
    /// (internal) A worker process of a sweep.
    #[command(hide = true)]
    Worker(WorkerArgs),
    /// Measure the deployment loop.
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

use commands::print;

#[derive(clap::Args)]
struct WorkerArgs {
    #[arg(long)]
    service: String,
    #[arg(long)]
    index: usize,
    #[arg(long)]
    prefault: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Grid(a) => commands::grid::run(a),
        Command::Config(a) => commands::config::run(a),
        Command::Trial(a) => commands::trial::run(a),
        Command::Sweep(a) => commands::sweep::run(a),
        Command::Resume(a) => commands::sweep::resume(a),
        Command::Worker(a) => {
            farm::worker(&a.service, a.index, a.prefault).map_err(anyhow::Error::msg)
        }
        Command::Bench(a) => commands::bench::run(a),
        Command::Report(a) => a.run().map_err(anyhow::Error::msg),
        Command::Plot(a) => a.run().map_err(anyhow::Error::msg),
        Command::Compare(a) => a.run().map_err(anyhow::Error::msg),
        Command::Info(a) => capfarm_results::info::info(&a.file)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .and_then(|t| print(&t)),
        Command::Ls(a) => capfarm_results::info::ls(&a.dir)
            .map_err(anyhow::Error::msg)
            .and_then(|t| print(&t)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}
