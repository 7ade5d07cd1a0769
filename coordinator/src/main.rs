//! `capfarm`: the command-line front of the farm. Thin glue: every command
//! lives in `commands/`, the work in the library crates.

mod commands;
mod grid;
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
    /// Run one unit (configuration × trial) in this process.
    Trial(commands::trial::TrialArgs),
    /// Measure the deployment loop.
    Bench(commands::bench::BenchArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Grid(a) => commands::grid::run(a),
        Command::Trial(a) => commands::trial::run(a),
        Command::Bench(a) => commands::bench::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}
