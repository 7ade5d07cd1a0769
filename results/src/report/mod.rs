//! `capfarm report`: a results file → per configuration or group, per
//! metric and interval, n, mean and 95 % t interval; plus the rliable
//! statistics (IQM, probability of improvement). See `docs/reports.md`.

pub mod bins;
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
    /// Only these metrics (`None`: all).
    pub metrics: Option<Vec<String>>,
    /// Only these intervals (`None`: all, and the final one).
    pub intervals: Option<Vec<Interval>>,
    /// Markdown: the per-interval tables and rliable statistics too.
    pub details: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            by: None,
            bootstrap: 2000,
            seed: 0,
            metrics: None,
            intervals: None,
            details: false,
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
    /// Markdown: the per-interval tables and rliable statistics too.
    pub details: bool,
    /// The grouping (`None`: per configuration): the `--by` factors, then
    /// [`kept_apart`](Self::kept_apart).
    pub by: Option<Vec<String>>,
    /// The file's extra axes that `--by` did not name, added to the
    /// grouping so that no row averages over a swept parameter (see
    /// [`grouping`]); empty without `--by`.
    pub kept_apart: Vec<String>,
    /// The file's factors (the fixed ones, then its extra axes).
    pub factors: Vec<String>,
    /// The units.
    pub units: Vec<Unit>,
    /// Configurations with trials not done: `(key, done, trials)`.
    pub incomplete: Vec<(String, usize, usize)>,
    /// The mean table.
    pub rows: Vec<Row>,
    /// IQM and probability-of-improvement rows (empty with `bootstrap` 0).
    pub rliable: Vec<RliableRow>,
    /// Probability-of-improvement comparisons left out because every score
    /// of both sides was one value (see [`rliable::poi_rows`]).
    pub poi_ties: usize,
    /// Resamples and seed of the bootstrap.
    pub bootstrap: (usize, u64),
}

/// The factors a report groups by for `--by by`: `by`, then every extra
/// axis of the file (docs/grids.md) that `by` does not name, and those
/// axes. A report, like a figure ([`crate::plot::slices`]), never averages
/// over a swept parameter: the thesis's tables give per-configuration
/// means, and a grouped row that pooled the values of a swept κ would
/// change with the sweep without saying so (docs/reports.md, "Units").
pub fn grouping(sweep: &Sweep, by: &[String]) -> (Vec<String>, Vec<String>) {
    let kept: Vec<String> = sweep
        .header
        .factors()
        .into_iter()
        .filter(|f| !FACTORS.contains(&f.as_str()) && !by.contains(f))
        .collect();
    let mut all = by.to_vec();
    all.extend(kept.iter().cloned());
    (all, kept)
}

/// Build a report of `sweep`.
pub fn build(sweep: &Sweep, opts: &Options) -> Report {
    let (by, kept_apart) = match opts.by.as_deref() {
        Some(b) => {
            let (all, kept) = grouping(sweep, b);
            (Some(all), kept)
        }
        None => (None, Vec::new()),
    };
    let units = table::units(sweep, by.as_deref());
    let keep_metric = |m: &str| {
        opts.metrics
            .as_ref()
            .is_none_or(|v| v.iter().any(|x| x == m))
    };
    let keep_interval = |i: Interval| {
        opts.intervals.as_ref().is_none_or(|v| {
            v.iter()
                .any(|x| x.index(sweep.intervals) == i.index(sweep.intervals))
        })
    };
    let rows: Vec<Row> = table::mean_rows(sweep, &units)
        .into_iter()
        .filter(|r| keep_metric(&r.metric) && keep_interval(r.interval))
        .collect();
    let mut rl = Vec::new();
    let mut poi_ties = 0;
    if opts.bootstrap > 0 && keep_interval(Interval::Final) {
        rl = rliable::iqm_rows(sweep, &units, opts.bootstrap, opts.seed);
        let (poi, ties) = rliable::poi_rows(sweep, by.as_deref(), opts.bootstrap, opts.seed);
        rl.extend(poi);
        rl.retain(|r| keep_metric(&r.metric));
        poi_ties = ties;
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
        details: opts.details,
        by,
        kept_apart,
        factors: sweep.header.factors(),
        incomplete: sweep
            .configs
            .iter()
            .filter(|c| !c.is_complete())
            .map(|c| (c.key(), c.n_done(), c.trials()))
            .collect(),
        units,
        rows,
        rliable: rl,
        poi_ties,
        bootstrap: (opts.bootstrap, opts.seed),
    }
}
