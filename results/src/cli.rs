//! Command-line arguments of `capfarm report`, `capfarm plot` and
//! `capfarm compare` (clap `Args`, to be mounted as subcommands by the
//! `capfarm` binary). Every error is one line.

use crate::plot::{self, ImageFormat};
use crate::report::{self, compare, format::Format, Options};
use crate::ReportError;
use clap::Args;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `capfarm report FILE`: per configuration or group, metric and interval:
/// n, mean and 95 % CI (Student t), plus IQM and probability of
/// improvement (rliable).
#[derive(Args, Clone, Debug)]
pub struct ReportArgs {
    /// The results file (`runs/<grid>.h5`).
    pub file: PathBuf,
    /// Output format (`html`: one self-contained page with the figures;
    /// `--out` names a directory, or a `.html` file).
    #[arg(long, value_enum, default_value = "md")]
    pub format: ReportFormat,
    /// Group by these factors (comma-separated: task, algorithm,
    /// init_policy, true_capabilities, estimator, exploration, and the
    /// grid's extra axes such as deploy.kappa), averaging over the others;
    /// default: one row per configuration.
    #[arg(long)]
    pub by: Option<String>,
    /// Bootstrap resamples of the IQM and probability-of-improvement
    /// intervals (0: leave those statistics out; at most 1,000,000).
    #[arg(long, default_value_t = 2000, value_parser = bootstrap_count)]
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Only these metrics (comma-separated, e.g. `accuracy,return`).
    #[arg(long)]
    pub metric: Option<String>,
    /// Only these intervals (comma-separated integers from 0, or `final`).
    #[arg(long)]
    pub interval: Option<String>,
    /// Markdown: add the per-interval tables, interquartile means and
    /// probabilities of improvement to the summary.
    #[arg(long)]
    pub details: bool,
    /// Write to this file instead of standard output (`--format html`: a
    /// directory, created if missing, that gets `<file stem>.html`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The formats of `capfarm report`: the text formats of
/// [`report::format`], and the HTML page ([`crate::html`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ReportFormat {
    /// Markdown tables (the default).
    Md,
    /// Tidy comma-separated values: one observation a line, a column per
    /// factor.
    Csv,
    /// A JSON list of objects.
    Json,
    /// One self-contained HTML page: summary, figures, provenance.
    Html,
}

impl ReportArgs {
    /// Run the command.
    pub fn run(&self) -> Result<(), ReportError> {
        let sweep = report::load(&self.file)?;
        let by = self
            .by
            .as_deref()
            .map(|b| report::parse_by(b, &sweep.header.factors()))
            .transpose()?;
        let metrics = self
            .metric
            .as_deref()
            .map(|m| parse_metrics(m, &sweep))
            .transpose()?;
        let intervals = self
            .interval
            .as_deref()
            .map(|i| parse_intervals(i, sweep.intervals))
            .transpose()?;
        let r = report::build(
            &sweep,
            &Options {
                by,
                bootstrap: self.bootstrap,
                seed: self.seed,
                metrics,
                intervals,
                details: self.details,
            },
        );
        if let Some(note) = report::format::kept_apart_note(&r) {
            eprintln!("note: {note}");
        }
        let text = match self.format {
            ReportFormat::Md => report::format::render(&r, Format::Md),
            ReportFormat::Csv => report::format::render(&r, Format::Csv),
            ReportFormat::Json => report::format::render(&r, Format::Json),
            ReportFormat::Html => {
                // Where it goes is checked before the figures are drawn.
                let path = self
                    .out
                    .as_deref()
                    .map(|out| html_path(out, &self.file))
                    .transpose()?;
                let page = crate::html::page(&r, &sweep)?;
                emit(&page, path.as_deref())?;
                if let Some(p) = path {
                    println!("{}", p.display());
                }
                return Ok(());
            }
        };
        emit(&text, self.out.as_deref())
    }
}

/// Where `--format html --out OUT` writes: `OUT` itself when it ends in
/// `.html` or `.htm`, else `OUT/<stem of FILE>.html` (`OUT` created).
fn html_path(out: &Path, file: &Path) -> Result<PathBuf, ReportError> {
    if out
        .extension()
        .is_some_and(|x| x.eq_ignore_ascii_case("html") || x.eq_ignore_ascii_case("htm"))
    {
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(ReportError::io("create", dir))?;
        }
        return Ok(out.to_path_buf());
    }
    std::fs::create_dir_all(out).map_err(ReportError::io("create", out))?;
    let stem = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "report".into());
    Ok(out.join(format!("{stem}.html")))
}

/// `capfarm plot FILE --out DIR`: the thesis's figure families as PNG and
/// SVG.
#[derive(Args, Clone, Debug)]
pub struct PlotArgs {
    /// The results file (`runs/<grid>.h5`).
    pub file: PathBuf,
    /// Directory for the figures (created if missing).
    #[arg(long, default_value = "figures")]
    pub out: PathBuf,
    /// Image formats (comma-separated: png, svg, pdf).
    #[arg(long, value_enum, value_delimiter = ',', default_values = ["png", "svg"])]
    pub format: Vec<ImageFormat>,
    /// Bounded metrics (accuracy, precision, recall, Hamming loss,
    /// beliefs) on the range of their data instead of [0, 1].
    #[arg(long)]
    pub zoom: bool,
}

impl PlotArgs {
    /// Run the command; prints the files written, one a line.
    pub fn run(&self) -> Result<(), ReportError> {
        let sweep = report::load(&self.file)?;
        let files = plot::plot_all(&sweep, &self.out, &self.format, self.zoom)?;
        let list: String = files.iter().map(|f| format!("{}\n", f.display())).collect();
        emit(&list, None)
    }
}

/// `capfarm compare A B`: per configuration in both files (matched by its
/// factors) and metric, `mean(B) − mean(A)` with its 95 % Welch CI.
#[derive(Args, Clone, Debug)]
pub struct CompareArgs {
    /// The baseline results file.
    pub a: PathBuf,
    /// The results file compared with it.
    pub b: PathBuf,
    /// Output format (Markdown shows the final interval).
    #[arg(long, value_enum, default_value = "md")]
    pub format: Format,
    /// Write to this file instead of standard output.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

impl CompareArgs {
    /// Run the command.
    pub fn run(&self) -> Result<(), ReportError> {
        let a = report::load(&self.a)?;
        let b = report::load(&self.b)?;
        let rows = compare::compare(&a, &b)?;
        if let Some(d) = compare::parameter_differences(&a, &b).filter(|d| !d.is_empty()) {
            // Quiet on a closed standard error, as every capfarm message.
            let _ = writeln!(
                std::io::stderr(),
                "capfarm compare: warning: the files' parameters differ in {} place(s): {}",
                d.len(),
                d.join("; ")
            );
        }
        emit(
            &compare::render(&rows, &a, &b, self.format),
            self.out.as_deref(),
        )
    }
}

/// `--metric a,b`: names of the file's metrics; an unknown one is a
/// one-line error listing them.
fn parse_metrics(list: &str, sweep: &report::Sweep) -> Result<Vec<String>, ReportError> {
    let known = sweep.metric_names();
    let out: Vec<String> = list
        .split(',')
        .map(str::trim)
        .filter(|m| !m.is_empty())
        .map(str::to_owned)
        .collect();
    for m in &out {
        if !known.contains(m) {
            return Err(ReportError::Invalid(format!(
                "unknown --metric `{m}`; this file's metrics: {}",
                known.join(", ")
            )));
        }
    }
    if out.is_empty() {
        return Err(ReportError::Invalid(format!(
            "--metric needs a name; this file's metrics: {}",
            known.join(", ")
        )));
    }
    Ok(out)
}

/// `--interval 0,9,final`: integers below the file's interval count, or
/// `final`.
fn parse_intervals(list: &str, k: usize) -> Result<Vec<report::Interval>, ReportError> {
    let mut out = Vec::new();
    for x in list.split(',').map(str::trim).filter(|x| !x.is_empty()) {
        if x == "final" {
            out.push(report::Interval::Final);
            continue;
        }
        match x.parse::<usize>() {
            Ok(i) if i < k => out.push(report::Interval::At(i)),
            _ => {
                return Err(ReportError::Invalid(format!(
                    "--interval `{x}`: this file has intervals 0 to {} (or `final`)",
                    k - 1
                )))
            }
        }
    }
    if out.is_empty() {
        return Err(ReportError::Invalid(format!(
            "--interval needs 0 to {} or `final`",
            k - 1
        )));
    }
    Ok(out)
}

/// Write `text` to `out` (or standard output), one-line errors. A closed
/// standard output (`capfarm report … | head`) is not an error.
fn emit(text: &str, out: Option<&Path>) -> Result<(), ReportError> {
    match out {
        Some(p) => std::fs::write(p, text).map_err(ReportError::io("write", p)),
        None => {
            let mut so = std::io::stdout().lock();
            match so.write_all(text.as_bytes()).and_then(|_| so.flush()) {
                Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(ReportError::Stdout(e)),
                _ => Ok(()),
            }
        }
    }
}

/// `--bootstrap`: 0..=1,000,000 resamples (a larger count only costs
/// time and memory; the interval does not get better).
fn bootstrap_count(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n <= 1_000_000 => Ok(n),
        _ => Err(format!(
            "`{s}`: expected a count of resamples in 0..=1000000"
        )),
    }
}
