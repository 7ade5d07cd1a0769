//! One module per subcommand.

pub mod bench;
pub mod bench_cluster;
#[cfg(feature = "dqn")]
pub mod bench_dqn;
pub mod bench_farm;
pub mod bench_plan_cache;
pub mod bench_soak;
pub mod cluster_farm;
pub mod collect;
pub mod config;
pub mod dry_run;
pub mod grid;
pub mod interrupt;
pub mod progress;
pub mod provenance;
pub mod queue_sweep;
pub mod queue_worker;
pub mod slurm_task;
pub mod submit;
mod submit_options;
pub mod sweep;
pub mod sweep_checks;
mod sweep_writer;
pub mod trial;

use clap::Args;
use std::path::PathBuf;

/// A grid file and its overrides, shared by every command that reads one.
#[derive(Args, Debug, Clone)]
pub struct GridSource {
    /// The grid file (e.g. configs/navigation_q.toml).
    pub grid: PathBuf,
    /// Override a value of the grid: `--set path.to.key=value` (repeatable;
    /// of two `--set`s of one key the later one holds, so a script can
    /// override its own defaults).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Sweep a value of the grid: `--sweep path.to.key=V1,V2,…`, an extra
    /// axis beside the grid's (repeatable; docs/grids.md).
    #[arg(long = "sweep", value_name = "KEY=V1,V2,...")]
    pub sweeps: Vec<String>,
}

impl GridSource {
    /// Loads the grid.
    pub fn load(&self) -> anyhow::Result<crate::grid::Grid> {
        crate::grid::Grid::load_with(&self.grid, &self.sets, &self.sweeps)
    }
}

/// Creates the directory that `path` will be written into.
pub fn ensure_parent(path: &std::path::Path) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| {
            anyhow::anyhow!(
                "cannot create directory `{}` for `{}`: {e}",
                dir.display(),
                path.display()
            )
        })?;
    }
    Ok(())
}

/// Prints `text` to standard output; a closed pipe ends the command
/// quietly with status 0 ([`crate::out`]).
pub fn print(text: &str) -> anyhow::Result<()> {
    Ok(crate::out::text(text)?)
}

/// A `--queue` URL that parses (checked before anything runs: exit 2).
pub fn redis_url(url: &str) -> Result<String, String> {
    capfarm_plan_redis::check_url(url).map(|()| url.to_string())
}
