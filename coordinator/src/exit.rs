//! The exit codes of `capfarm`, one owner: `main` maps every error here,
//! and `capfarm --help` lists them ([`HELP`]).

use std::process::ExitCode;

/// The table `capfarm --help` prints.
pub const HELP: &str = "\
Exit status:
  0    success (also when standard output is closed early, e.g. `| head`)
  1    a run failed (I/O, a worker, a unit; see the message)
  2    bad input: the command line, a grid file or a parameter (nothing was run)
  130  interrupted (Ctrl-C or SIGTERM); finished units are kept, `capfarm resume` goes on";

/// Bad input: the command line, a grid file or a parameter is wrong. Shown
/// as its inner error; exits with 2.
#[derive(Debug, thiserror::Error)]
#[error("{0:#}")]
pub struct BadInput(pub anyhow::Error);

impl BadInput {
    /// Marks `e` as bad input.
    pub fn wrap(e: impl Into<anyhow::Error>) -> anyhow::Error {
        anyhow::Error::new(BadInput(e.into()))
    }
}

/// The run was stopped by a signal; exits with 130.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Interrupted(pub String);

/// The exit code of a command's outcome, printing the one-line error.
pub fn finish(result: anyhow::Result<()>) -> ExitCode {
    let Err(e) = result else {
        return ExitCode::SUCCESS;
    };
    if closed_pipe(&e) {
        return ExitCode::SUCCESS;
    }
    let line = format!("{e:#}").replace('\n', " ");
    // Standard error may be gone too: nothing more to say then.
    let _ = std::io::Write::write_all(
        &mut std::io::stderr(),
        format!("error: {line}\n").as_bytes(),
    );
    if e.downcast_ref::<Interrupted>().is_some() {
        ExitCode::from(130)
    } else if e.downcast_ref::<BadInput>().is_some() {
        ExitCode::from(2)
    } else {
        ExitCode::FAILURE
    }
}

/// Whether `e` comes from writing to a closed pipe.
fn closed_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
