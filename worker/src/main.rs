//! `capfarm-worker --service NAME --index I [--prefault]`: one worker
//! process of a sweep (the coordinator spawns these; `capfarm worker` is
//! the same thing as a subcommand).

use capfarm_worker::{worker_main, WorkerSlot};
use clap::Parser;
use std::io::Write;
use std::process::ExitCode;

/// One worker process of a local sweep (spawned by the coordinator).
#[derive(Parser)]
#[command(name = "capfarm-worker", version)]
struct Args {
    #[command(flatten)]
    slot: WorkerSlot,
}

fn main() -> ExitCode {
    let args = match Args::try_parse() {
        Ok(a) => a,
        // --help and --version print as clap prints them; a usage error
        // is one line and exit 2.
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            let _ = writeln!(
                std::io::stderr(),
                "capfarm-worker: {}",
                capfarm_worker::usage_error_line(&e)
            );
            return ExitCode::from(2);
        }
    };
    match worker_main(&args.slot) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "capfarm-worker: {e}");
            ExitCode::FAILURE
        }
    }
}
