//! `capfarm bench farm`: the farm's benchmarks (README, Performance). Each part runs
//! real `capfarm sweep` child processes of this executable, with their
//! results files and Zarr stores in a temporary directory under
//! `runs/bench/` that is removed afterwards, and prints what it measured.
//! Nothing here asserts a speed: the goals are printed next to the figures.
//!
//! Parts (`--only full,speedup,memory,overhead`; all by default):
//!
//! * `full`: the whole grid (default `configs/navigation_q.toml`) with a
//!   fresh Zarr store, so pre-training and sampling are computed; wall time
//!   of the `capfarm sweep` process (goal ≤ 5 min).
//! * `speedup`: the same grid with `--set trials=10` and its stages cached,
//!   1 worker against 2; speed-up of the wall time and of the deployment
//!   time (wall time less the stage-loading time the sweep reports) (goal
//!   ≥ 1.8×).
//! * `memory`: a generated corridor map of 140,000 nodes and 2 doors
//!   (tables ≥ 512 MiB), 8 configurations × 2 trials of 2000 episodes, 20
//!   pre-training and 20 sampling episodes; the stages are computed by a
//!   first run (1 worker, its peak reported but not held to the goal), then
//!   runs with 2 and 4 workers sample the PSS (`/proc/<pid>/smaps_rollup`)
//!   of the coordinator and every worker 20 times a second; the peak of
//!   the sum against 1.2 × table bytes + 32 MiB per worker.
//! * `overhead`: 3240 units of 1 deployment episode (stages cached), 2
//!   workers, start-up included; the same units are also run in this
//!   process to measure their compute time; overhead per unit =
//!   (wall − stage time − compute / workers) / units (goal ≤ 1 ms).

use crate::grid::Grid;
use crate::out::{errln, outln};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};

mod child;
mod parts;

/// Options of `capfarm bench farm`.
#[derive(Args, Debug, Clone, Default)]
pub struct FarmArgs {
    /// Farm benchmark parts to run (comma-separated; default: all).
    #[arg(long, value_delimiter = ',', value_name = "PART")]
    only: Vec<Part>,
}

/// A part of `capfarm bench farm`.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// The whole grid, stages computed, default workers.
    Full,
    /// 1 against 2 workers, stages cached.
    Speedup,
    /// PSS of a sweep over a large synthetic map, 2 and 4 workers.
    Memory,
    /// Per-unit orchestration overhead of 3240 near-empty units.
    Overhead,
}

/// Runs `capfarm bench farm` on `grid` (with `sets` applied to every sweep).
pub fn run(grid: &Path, sets: &[String], json_out: bool, a: &FarmArgs) -> Result<()> {
    let parts: Vec<Part> = if a.only.is_empty() {
        Part::value_variants().to_vec()
    } else {
        a.only.clone()
    };
    let grid = grid
        .canonicalize()
        .with_context(|| format!("cannot read grid file `{}`", grid.display()))?;
    Grid::load(&grid, sets)?; // bad input fails here, before any sweep starts
    let tmp = TempDir::create()?;
    let b = Bench {
        exe: std::env::current_exe().context("cannot find the capfarm executable")?,
        grid,
        sets: sets.to_vec(),
        tmp: tmp.0.clone(),
        say: !json_out,
    };
    let mut figures: Vec<Figure> = Vec::new();
    // Other work on the machine skews every figure: say how busy it was.
    let load_before = load_average();
    let mut out = Map::new();
    // The stages of `grid` cached in this store once `full` (or a warm-up)
    // has run.
    let mut cached_store: Option<PathBuf> = None;
    for part in parts {
        let (v, f) = match part {
            Part::Full => b.full(&mut cached_store)?,
            Part::Speedup => b.speedup(&mut cached_store)?,
            Part::Memory => b.memory()?,
            Part::Overhead => b.overhead(&mut cached_store)?,
        };
        out.insert(format!("{part:?}").to_lowercase(), v);
        figures.extend(f);
    }
    drop(tmp);
    let load_after = load_average();
    out.insert(
        "load_average".into(),
        json!({ "before": load_before, "after": load_after }),
    );
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    figures.push(figure(
        "machine load (1-minute average) before / after",
        format!("{} / {}", fmt_load(load_before), fmt_load(load_after)),
        format!("{cores} cores; other work skews the figures"),
        None,
    ));
    if json_out {
        outln!("{}", Value::Object(out));
    } else {
        print_table(&figures)?;
    }
    Ok(())
}

/// A directory under `runs/bench/`, removed when dropped (errors too).
struct TempDir(PathBuf);

impl TempDir {
    fn create() -> Result<TempDir> {
        let dir = PathBuf::from(format!("runs/bench/farm-{}", std::process::id()));
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create `{}`", dir.display()))?;
        let dir = dir
            .canonicalize()
            .with_context(|| format!("cannot resolve `{}`", dir.display()))?;
        Ok(TempDir(dir))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
        // `runs/bench` itself goes too if nothing else is in it.
        if let Some(parent) = self.0.parent() {
            let _ = std::fs::remove_dir(parent);
        }
    }
}

/// One row of the final table.
struct Figure {
    what: String,
    value: String,
    goal: String,
    met: Option<bool>,
}

fn figure(
    what: impl Into<String>,
    value: impl Into<String>,
    goal: impl Into<String>,
    met: Option<bool>,
) -> Figure {
    Figure {
        what: what.into(),
        value: value.into(),
        goal: goal.into(),
        met,
    }
}

/// The 1-minute load average (`/proc/loadavg`).
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

fn fmt_load(l: Option<f64>) -> String {
    l.map_or_else(|| "?".into(), |l| format!("{l:.2}"))
}

fn print_table(figures: &[Figure]) -> Result<()> {
    let w = figures
        .iter()
        .map(|f| f.what.chars().count())
        .max()
        .unwrap_or(0);
    let v = figures
        .iter()
        .map(|f| f.value.chars().count())
        .max()
        .unwrap_or(0);
    outln!();
    for f in figures {
        let met = match f.met {
            Some(true) => "met",
            Some(false) => "NOT met",
            None => "",
        };
        let pad_w = w - f.what.chars().count();
        let pad_v = v - f.value.chars().count();
        outln!(
            "{}{}  {}{}  {}{}",
            f.what,
            " ".repeat(pad_w),
            " ".repeat(pad_v),
            f.value,
            f.goal,
            if met.is_empty() {
                String::new()
            } else {
                format!(" ({met})")
            }
        );
    }
    Ok(())
}

struct Bench {
    exe: PathBuf,
    grid: PathBuf,
    sets: Vec<String>,
    tmp: PathBuf,
    say: bool,
}

impl Bench {
    fn note(&self, msg: String) {
        if self.say {
            errln!("bench farm: {msg}");
        }
    }

    fn sets(&self, extra: &[&str]) -> Vec<String> {
        self.sets
            .iter()
            .cloned()
            .chain(extra.iter().map(|s| s.to_string()))
            .collect()
    }
}
