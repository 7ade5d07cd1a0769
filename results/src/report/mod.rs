//! `capfarm report`: a results file → per configuration or group, per
//! metric and interval, n, mean and 95 % t interval; plus the rliable
//! statistics (IQM, probability of improvement). See `docs/reports.md`.

pub mod compare;
pub mod factor;
pub mod format;
pub mod load;
pub mod rliable;
pub mod synth;
pub mod table;

pub use factor::{parse_by, FACTORS};
pub use load::{load, Config, Metric, Sweep};
pub use rliable::RliableRow;
pub use table::{Interval, Row, Unit};

/// How a report is made.
#[derive(Clone, Debug)]
pub struct Options {
    /// Group by these factors (`None`: one unit per configuration).
    pub by: Option<Vec<String>>,
    /// Bootstrap resamples (0: no rliable statistics).
    pub bootstrap: usize,
    /// Bootstrap seed.
    pub seed: u64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            by: None,
            bootstrap: 2000,
            seed: 0,
        }
    }
}

/// A finished report, ready to be formatted.
#[derive(Clone, Debug)]
pub struct Report {
    /// The sweep's identity: path, grid, version, hash.
    pub source: String,
    /// Root attribute `grid`.
    pub grid: String,
    /// Learning intervals of the file.
    pub intervals: usize,
    /// The grouping (`None`: per configuration).
    pub by: Option<Vec<String>>,
    /// The units.
    pub units: Vec<Unit>,
    /// Configurations with trials not done: `(key, done, trials)`.
    pub incomplete: Vec<(String, usize, usize)>,
    /// The mean table.
    pub rows: Vec<Row>,
    /// IQM and probability-of-improvement rows (empty with `bootstrap` 0).
    pub rliable: Vec<RliableRow>,
    /// Resamples and seed of the bootstrap.
    pub bootstrap: (usize, u64),
}

/// Build a report of `sweep`.
pub fn build(sweep: &Sweep, opts: &Options) -> Report {
    let units = table::units(sweep, opts.by.as_deref());
    let rows = table::mean_rows(sweep, &units);
    let mut rl = Vec::new();
    if opts.bootstrap > 0 {
        rl = rliable::iqm_rows(sweep, &units, opts.bootstrap, opts.seed);
        rl.extend(rliable::poi_rows(
            sweep,
            opts.by.as_deref(),
            opts.bootstrap,
            opts.seed,
        ));
    }
    Report {
        source: format!(
            "{} (grid `{}`, capfarm {}, grid hash {})",
            sweep.path.display(),
            sweep.header.grid,
            sweep.header.capfarm_version,
            sweep.header.grid_hash
        ),
        grid: sweep.header.grid.clone(),
        intervals: sweep.intervals,
        by: opts.by.clone(),
        incomplete: sweep
            .configs
            .iter()
            .filter(|c| !c.is_complete())
            .map(|c| (c.key(), c.n_done(), c.trials()))
            .collect(),
        units,
        rows,
        rliable: rl,
        bootstrap: (opts.bootstrap, opts.seed),
    }
}
