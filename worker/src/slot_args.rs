//! The command line of one local worker process, defined once: parsed by
//! `capfarm-worker` and by `capfarm worker` (flattened into their clap
//! commands), written by the pool that spawns them ([`WorkerSlot::to_args`]).

/// `--service NAME --index I [--prefault]`: which sweep's services to
/// attach and which slot to serve.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct WorkerSlot {
    /// The sweep's service base name (set by the coordinator).
    #[arg(long)]
    pub service: String,
    /// This worker's slot.
    #[arg(long)]
    pub index: usize,
    /// Touch every page of the shared tables before the first unit
    /// ([`crate::worker_main`]).
    #[arg(long)]
    pub prefault: bool,
}

impl WorkerSlot {
    /// The arguments that parse back to `self`.
    pub fn to_args(&self) -> Vec<String> {
        let mut args = vec![
            "--service".to_string(),
            self.service.clone(),
            "--index".to_string(),
            self.index.to_string(),
        ];
        if self.prefault {
            args.push("--prefault".into());
        }
        args
    }
}

/// A command-line error of `capfarm` or `capfarm-worker` as one line:
/// clap's message up to its usage hint, its lines joined, without the
/// `error: ` prefix (the caller prints its own), and the password of a URL
/// that clap quotes as given (`invalid value '…'`) replaced by `***`.
pub fn usage_error_line(e: &clap::Error) -> String {
    let text = e.to_string();
    let what = text.split("\n\n").next().unwrap_or_default();
    let line: Vec<&str> = what.lines().map(str::trim).collect();
    let line = line.join(" ");
    let line = line.trim_start_matches("error: ");
    match line.split_once('\'') {
        Some((head, rest)) => match rest.split_once('\'') {
            Some((value, tail)) => {
                format!("{head}'{}'{tail}", capfarm_plan_redis::redact_url(value))
            }
            None => line.to_string(),
        },
        None => line.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        slot: WorkerSlot,
    }

    #[test]
    fn to_args_parses_back_to_the_same_slot() {
        for prefault in [false, true] {
            let slot = WorkerSlot {
                service: "capfarm/123-abc".into(),
                index: 7,
                prefault,
            };
            let argv = std::iter::once("capfarm-worker".to_string()).chain(slot.to_args());
            assert_eq!(Cli::try_parse_from(argv).unwrap().slot, slot);
        }
    }
}
