//! What is in a results file (`capfarm info FILE`) and in a directory of
//! them (`capfarm ls DIR`), read through the store ([`ResultsFile`]).

use crate::store::{AttrValue, ResultsFile, StoreError};
use crate::ReportError;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The root attributes a sweep adds for tasks that plan (`docs/results.md`).
pub const PLAN_CACHE_ATTRS: [&str; 5] = [
    "plan_cache",
    "plan_cache_local_hits",
    "plan_cache_redis_hits",
    "plan_cache_misses",
    "plan_cache_rejected",
];

/// A results file's summary: grid, completion, size.
#[derive(Clone, Debug)]
pub struct Summary {
    /// The file.
    pub path: PathBuf,
    /// Grid name.
    pub grid: String,
    /// Units (configuration × trial) in the file.
    pub done: usize,
    /// Units of the grid.
    pub total: usize,
    /// Bytes of the file.
    pub bytes: u64,
    /// A journal of units not yet merged lies beside it (a running or
    /// killed sweep; `resume` merges it).
    pub journal: bool,
}

/// Reads the summary of the results file at `path`.
pub fn summary(path: &Path) -> Result<(ResultsFile, Summary), StoreError> {
    let f = ResultsFile::open(path)?;
    let h = f.header();
    let mut done = 0;
    for c in &h.configs {
        done += f.done(c.id)?.iter().filter(|d| **d != 0).count();
    }
    let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let mut j = path.as_os_str().to_owned();
    j.push(".journal");
    let s = Summary {
        path: path.into(),
        grid: h.grid.clone(),
        done,
        total: h.configs.len() * h.trials,
        bytes,
        // A checkpoint leaves the journal as its bare header: units lie
        // in it only when it is longer.
        journal: std::fs::metadata(&j).is_ok_and(|m| m.len() > crate::store::journal::HEADER_LEN),
    };
    Ok((f, s))
}

fn mib(b: u64) -> String {
    format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64)
}

/// `capfarm info FILE`: everything the file says about itself.
pub fn info(path: &Path) -> Result<String, StoreError> {
    let (f, s) = summary(path)?;
    let h = f.header();
    let mut o = String::new();
    let _ = writeln!(o, "file:          {}", path.display());
    let _ = writeln!(o, "size:          {} ({} bytes)", mib(s.bytes), s.bytes);
    let _ = writeln!(o, "grid:          {} (hash {})", h.grid, h.grid_hash);
    let _ = writeln!(o, "capfarm:       {}", h.capfarm_version);
    let pct = 100.0 * s.done as f64 / s.total.max(1) as f64;
    let _ = writeln!(
        o,
        "units done:    {} of {} ({pct:.1} %){}",
        s.done,
        s.total,
        if s.journal {
            "; a journal of unmerged units lies beside it (`capfarm resume` merges it)"
        } else {
            ""
        }
    );
    let _ = writeln!(
        o,
        "dimensions:    {} configurations × {} trials; {} episodes (at most) per trial; {} intervals; capabilities {}",
        h.configs.len(),
        h.trials,
        h.episodes,
        h.intervals,
        h.capabilities.join(", ")
    );
    let mut factors = Vec::new();
    for fct in h.factors() {
        let mut v: Vec<String> = h.configs.iter().map(|c| c.factor(&fct)).collect();
        v.sort();
        v.dedup();
        factors.push(format!("{fct} {{{}}}", v.join(", ")));
    }
    let _ = writeln!(o, "factors:       {}", factors.join("; "));
    match f.provenance()? {
        Some(p) => {
            let files: Vec<String> = p
                .files
                .iter()
                .map(|s| format!("{} {} ({} lines)", s.role, s.path, s.text.lines().count()))
                .collect();
            let _ = writeln!(o, "sources:       {}", files.join("; "));
            if !p.overrides.is_empty() {
                let sets: Vec<String> = p.overrides.iter().map(|s| format!("--set {s}")).collect();
                let _ = writeln!(o, "overrides:     {}", sets.join(" "));
            }
        }
        None => {
            let _ = writeln!(
                o,
                "sources:       (not stored: a file from before capfarm kept them)"
            );
        }
    }
    for name in PLAN_CACHE_ATTRS {
        match f.root_attribute(name) {
            Some(AttrValue::U64(v)) => {
                let _ = writeln!(o, "{name}: {v}");
            }
            Some(AttrValue::Str(v)) => {
                let _ = writeln!(o, "{name}: {v}");
            }
            None => {}
        }
    }
    let _ = writeln!(o, "parameters (the resolved grid, as stored):");
    for line in h.grid_toml.lines() {
        let _ = writeln!(o, "  {line}");
    }
    Ok(o)
}

/// `capfarm ls DIR`: one line per results file in `dir` (sorted by name):
/// grid, units done of total, size. Files that are not capfarm results
/// files are listed as such.
pub fn ls(dir: &Path) -> Result<String, ReportError> {
    let rd = std::fs::read_dir(dir).map_err(ReportError::io("list", dir))?;
    let mut paths: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "h5") && p.is_file())
        .collect();
    paths.sort();
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{:<40} {:<24} {:>16} {:>10}",
        "file", "grid", "units done", "size"
    );
    for p in &paths {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default();
        match summary(p) {
            Ok((_, s)) => {
                let units = format!("{}/{}", s.done, s.total);
                let _ = writeln!(
                    o,
                    "{name:<40} {:<24} {units:>16} {:>10}{}",
                    s.grid,
                    mib(s.bytes),
                    if s.journal { "  (journal: resume)" } else { "" }
                );
            }
            Err(e) => {
                let why = e.to_string();
                let short = if why.contains("not an HDF5") || why.contains("not a capfarm") {
                    "not a capfarm results file"
                } else {
                    "unreadable"
                };
                let _ = writeln!(o, "{name:<40} ({short})");
            }
        }
    }
    if paths.is_empty() {
        let _ = writeln!(o, "(no .h5 file in {})", dir.display());
    }
    Ok(o)
}
