//! Standard output that ends quietly on a closed pipe (`capfarm … | head`).
//!
//! Every command writes its output through [`outln!`]: a failed write
//! becomes an [`std::io::Error`] in the command's error, and `main` turns a
//! broken pipe into a silent exit 0 ([`crate::exit`]), as ripgrep and cargo
//! do. `println!` would panic instead.

use std::io::Write;

/// Writes one line to standard output.
pub fn line(args: std::fmt::Arguments<'_>) -> std::io::Result<()> {
    let mut so = std::io::stdout().lock();
    so.write_fmt(args)
        .and_then(|()| so.write_all(b"\n"))
        .and_then(|()| so.flush())
        .map_err(named)
}

/// Writes `text` as it is to standard output.
pub fn text(text: &str) -> std::io::Result<()> {
    let mut so = std::io::stdout().lock();
    so.write_all(text.as_bytes())
        .and_then(|()| so.flush())
        .map_err(named)
}

/// A failed write says where it failed (a full disk behind `> file`), and
/// keeps its kind (a broken pipe stays one: a quiet exit 0).
fn named(e: std::io::Error) -> std::io::Error {
    std::io::Error::new(e.kind(), format!("cannot write to standard output: {e}"))
}

/// `println!` for commands: returns from the enclosing function (which
/// returns an `anyhow::Result`) when standard output is gone.
macro_rules! outln {
    () => {
        $crate::out::line(format_args!(""))?
    };
    ($($arg:tt)*) => {
        $crate::out::line(format_args!($($arg)*))?
    };
}
pub(crate) use outln;

/// Writes one line to standard error and ignores a failure: progress and
/// warnings must never stop a run whose standard error was closed
/// (`capfarm sweep … 2>&- `, a terminal that went away). `errln!` would
/// panic instead.
pub fn err_line(args: std::fmt::Arguments<'_>) {
    let mut se = std::io::stderr().lock();
    let _ = se.write_fmt(args).and_then(|()| se.write_all(b"\n"));
}

/// `errln!` for commands, quiet on a closed standard error.
macro_rules! errln {
    ($($arg:tt)*) => {
        $crate::out::err_line(format_args!($($arg)*))
    };
}
pub(crate) use errln;
