//! `capfarm-worker --service NAME --index I [--prefault]`: one worker
//! process of a sweep (the coordinator spawns these; `capfarm worker` is
//! the same thing as a subcommand).

use capfarm_worker::{worker_main_with, WorkerOptions};
use std::process::ExitCode;

fn parse(args: &[String]) -> Result<(String, usize, WorkerOptions), String> {
    let usage = "usage: capfarm-worker --service NAME --index I [--prefault]";
    let (mut service, mut index, mut opts) = (None, None, WorkerOptions::default());
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--service" => service = it.next().cloned(),
            "--index" => {
                let v = it.next().ok_or(usage)?;
                index = Some(
                    v.parse::<usize>()
                        .map_err(|_| format!("--index: `{v}` is not a number; {usage}"))?,
                );
            }
            "--prefault" => opts.prefault = true,
            other => return Err(format!("unknown argument `{other}`; {usage}")),
        }
    }
    match (service, index) {
        (Some(s), Some(i)) => Ok((s, i, opts)),
        _ => Err(usage.into()),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = parse(&args).and_then(|(s, i, o)| worker_main_with(&s, i, &o));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("capfarm-worker: {e}");
            ExitCode::FAILURE
        }
    }
}
