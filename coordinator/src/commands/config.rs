//! `capfarm config GRID [--set …] [--sweep …]`: the resolved grid file,
//! after includes, overrides and extra axes, as TOML (as Hydra's
//! `--cfg job`). Read back as a grid file (from the same directory, for
//! the relative map path), it is the same grid with the same hash.

use super::GridSource;
use anyhow::Result;
use clap::Args;

/// Arguments of `capfarm config`.
#[derive(Args, Debug)]
pub struct ConfigArgs {
    #[command(flatten)]
    source: GridSource,
}

/// The resolved grid file, with a comment line naming its hash.
pub fn render(a: &ConfigArgs) -> Result<String> {
    // Loaded (and so checked) first: a bad value is one line, not a file.
    let g = a.source.load()?;
    Ok(format!(
        "# capfarm config {}: grid `{}`, {} configurations × {} trials, grid hash {}\n# (includes, --set and --sweep applied; task.map is read relative to this file)\n{}",
        a.source.grid.display(),
        g.name,
        g.configs.len(),
        g.trials,
        g.hash,
        g.resolved_toml
    ))
}

/// Runs `capfarm config`.
pub fn run(a: &ConfigArgs) -> Result<()> {
    super::print(&render(a)?)
}
