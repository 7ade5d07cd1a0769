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
    so.write_fmt(args)?;
    so.write_all(b"\n")?;
    so.flush()
}

/// Writes `text` as it is to standard output.
pub fn text(text: &str) -> std::io::Result<()> {
    let mut so = std::io::stdout().lock();
    so.write_all(text.as_bytes())?;
    so.flush()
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
