//! Reading a results file into per-trial, per-interval values, through the
//! store's reader ([`ResultsFile`], the one owner of the layout of
//! `docs/results.md`): every dimension (trials, episodes, intervals,
//! capabilities) comes from the file. Each per-episode dataset is reduced to
//! the means of the file's learning intervals (by episode, or by steps for
//! DQN: [`super::bins`]) as it is read, block by block along its chunks, in
//! parallel across configurations (rayon).

use crate::store::{AttrValue, ConfigMeta, Provenance, ResultsFile, StoreError, SweepHeader};
use crate::ReportError;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// The label metrics stored per interval, in report order.
pub const LABEL_METRICS: [&str; 4] = ["accuracy", "precision", "recall", "hamming"];

/// Bytes of one block read from a per-episode dataset (at least one
/// chunk's worth is read at a time).
pub const BLOCK_BYTES: usize = 8 << 20;

/// One metric of one configuration: per trial, the interval means (all NaN
/// for a trial that is not done).
#[derive(Clone, Debug)]
pub struct Metric {
    /// `accuracy`, `precision`, `recall`, `hamming`, `return`, `steps` or
    /// `belief_<capability>`.
    pub name: String,
    /// `values[trial][interval]`.
    pub values: Vec<Vec<f64>>,
}

impl Metric {
    /// One interval's values over the trials (NaN where missing).
    pub fn column(&self, interval: usize) -> Vec<f64> {
        self.values.iter().map(|row| row[interval]).collect()
    }
}

/// One configuration, `/configs/<id>`, read.
#[derive(Clone, Debug)]
pub struct Config {
    /// The configuration as stored (id and factors).
    pub meta: ConfigMeta,
    /// `done[t]`: trial `t` is wholly written.
    pub done: Vec<bool>,
    /// Episodes of each trial (0 where not done).
    pub episodes: Vec<usize>,
    /// The metrics, in report order.
    pub metrics: Vec<Metric>,
}

impl Config {
    /// Trials the configuration has (done or not).
    pub fn trials(&self) -> usize {
        self.done.len()
    }
    /// Trials done.
    pub fn n_done(&self) -> usize {
        self.done.iter().filter(|d| **d).count()
    }
    /// Every trial is done.
    pub fn is_complete(&self) -> bool {
        self.n_done() == self.trials()
    }
    /// A metric by name.
    pub fn metric(&self, name: &str) -> Option<&Metric> {
        self.metrics.iter().find(|m| m.name == name)
    }
    /// The id as in the file, `0007`.
    pub fn key(&self) -> String {
        format!("{:04}", self.meta.id)
    }
}

/// A whole results file.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// Where it was read from.
    pub path: PathBuf,
    /// The file's header (grid, version, hash, dimensions, configurations).
    pub header: SweepHeader,
    /// Capability names, in order (= `header.capabilities`).
    pub capabilities: Vec<String>,
    /// Learning intervals per trial (= `header.intervals`).
    pub intervals: usize,
    /// The configurations, by id.
    pub configs: Vec<Config>,
    /// The sweep's source files (`None` for a file written before capfarm
    /// stored them).
    pub provenance: Option<Provenance>,
    /// The extra root attributes the sweep set (the plan-cache figures,
    /// `crate::info::PLAN_CACHE_ATTRS`) that the file has, as text.
    pub attributes: Vec<(String, String)>,
}

impl Sweep {
    /// Metric names in report order: label metrics, return, steps, beliefs.
    pub fn metric_names(&self) -> Vec<String> {
        let mut v: Vec<String> = LABEL_METRICS.iter().map(|s| s.to_string()).collect();
        v.push("return".into());
        v.push("steps".into());
        v.extend(self.capabilities.iter().map(|c| format!("belief_{c}")));
        v
    }
    /// Trials done, over all configurations.
    pub fn n_done(&self) -> usize {
        self.configs.iter().map(Config::n_done).sum()
    }
    /// Root attribute `grid`.
    pub fn grid(&self) -> &str {
        &self.header.grid
    }
}

/// Read a results file; one-line errors: not HDF5, not capfarm's, a
/// damaged layout, an empty sweep (no configuration, or no trial done).
pub fn load(path: &Path) -> Result<Sweep, ReportError> {
    load_with(path, BLOCK_BYTES)
}

/// [`load`] reading per-episode datasets in blocks of about `block_bytes`
/// (rounded to whole chunks); the result does not depend on it.
pub fn load_with(path: &Path, block_bytes: usize) -> Result<Sweep, ReportError> {
    let path_buf = || path.to_path_buf();
    if !path.is_file() {
        return Err(ReportError::NoSuchFile { path: path_buf() });
    }
    let file = ResultsFile::open(path).map_err(|e| match e {
        StoreError::NotHdf5 { .. } => ReportError::NotHdf5 { path: path_buf() },
        StoreError::NotCapfarm { what, .. } => ReportError::NotCapfarm {
            path: path_buf(),
            what,
        },
        e => e.into(),
    })?;
    let header = file.header().clone();
    if header.configs.is_empty() {
        return Err(ReportError::Empty {
            path: path_buf(),
            why: "no configuration in /configs",
        });
    }
    let configs = header
        .configs
        .par_iter()
        .map(|c| read_config(&file, c, block_bytes))
        .collect::<Result<Vec<_>, StoreError>>()?;
    let provenance = file.provenance()?;
    let attributes = crate::info::PLAN_CACHE_ATTRS
        .iter()
        .filter_map(|n| {
            let v = match file.root_attribute(n)? {
                AttrValue::U64(v) => v.to_string(),
                AttrValue::Str(s) => s,
            };
            Some((n.to_string(), v))
        })
        .collect();
    let sweep = Sweep {
        path: path.to_path_buf(),
        provenance,
        attributes,
        capabilities: header.capabilities.clone(),
        intervals: header.intervals,
        header,
        configs,
    };
    if sweep.n_done() == 0 {
        return Err(ReportError::Empty {
            path: path_buf(),
            why: "no trial done yet",
        });
    }
    Ok(sweep)
}

fn read_config(
    f: &ResultsFile,
    meta: &ConfigMeta,
    block_bytes: usize,
) -> Result<Config, StoreError> {
    let h = f.header();
    let (trials, k) = (h.trials, h.intervals);
    let id = meta.id;
    let done: Vec<bool> = f.done(id)?.into_iter().map(|d| d != 0).collect();
    let episodes: Vec<usize> = f
        .episodes(id)?
        .into_iter()
        .zip(&done)
        .map(|(e, d)| if *d { e } else { 0 })
        .collect();
    let mut metrics = Vec::new();
    for m in LABEL_METRICS {
        let raw = f.dataset_f32(id, m)?.values;
        let values = (0..trials)
            .map(|t| {
                if done[t] {
                    raw[t * k..(t + 1) * k].iter().map(|&v| v as f64).collect()
                } else {
                    vec![f64::NAN; k]
                }
            })
            .collect();
        metrics.push(Metric {
            name: m.into(),
            values,
        });
    }
    let bounds = super::bins::trial_bounds(f, meta, &done, &episodes, k, block_bytes)?;
    let plan = Plan {
        file: f,
        config: id,
        bounds: &bounds,
        intervals: k,
        block_bytes,
    };
    for name in ["return", "steps"] {
        let r = plan.reduce(name, 1)?;
        metrics.push(Metric {
            name: name.into(),
            values: r.into_iter().next().unwrap_or_default(),
        });
    }
    let b = plan.reduce("belief", h.capabilities.len())?;
    for (c, values) in h.capabilities.iter().zip(b) {
        metrics.push(Metric {
            name: format!("belief_{c}"),
            values,
        });
    }
    Ok(Config {
        meta: meta.clone(),
        done,
        episodes,
        metrics,
    })
}

/// Which trials of one configuration to reduce, and which of their episodes
/// make up each of the intervals ([`super::bins`]).
struct Plan<'a> {
    file: &'a ResultsFile,
    config: usize,
    /// Per trial, the `intervals + 1` episode boundaries (`None`: not done).
    bounds: &'a [Option<Vec<usize>>],
    intervals: usize,
    block_bytes: usize,
}

impl Plan<'_> {
    /// Interval means of episode series `name` with `cols` values per
    /// episode (1, or the capabilities for `belief`):
    /// `out[col][trial][interval]`. Interval `i` of trial `t` holds its
    /// episodes `bounds[t][i]..bounds[t][i + 1]` (by episode for
    /// Q-learning, by steps for DQN: [`super::bins`]); an interval with no
    /// episode, and NaN values (padding), give no value.
    fn reduce(&self, name: &str, cols: usize) -> Result<Vec<Vec<Vec<f64>>>, StoreError> {
        let k = self.intervals;
        let trials = self.bounds.len();
        let layout = self.file.chunk_layout();
        let ce = if name == "belief" {
            layout.belief_chunk
        } else {
            layout.series_chunk
        }
        .max(1);
        let per_ep = cols * 4;
        let be = (self.block_bytes / per_ep.max(1)).max(1).div_ceil(ce) * ce;
        let mut sums = vec![vec![0.0f64; k]; trials * cols];
        let mut counts = vec![vec![0u32; k]; trials * cols];
        for (t, bounds) in self.bounds.iter().enumerate() {
            let Some(bounds) = bounds else {
                continue;
            };
            let n = bounds[k];
            let mut i = 0;
            for e0 in (0..n).step_by(be) {
                let e1 = (e0 + be).min(n);
                let data = self
                    .file
                    .series_block(self.config, name, t..t + 1, e0..e1)?;
                for e in e0..e1 {
                    while i + 1 < k && bounds[i + 1] <= e {
                        i += 1;
                    }
                    for c in 0..cols {
                        let v = data[(e - e0) * cols + c];
                        if v.is_finite() {
                            sums[t * cols + c][i] += v as f64;
                            counts[t * cols + c][i] += 1;
                        }
                    }
                }
            }
        }
        Ok((0..cols)
            .map(|c| {
                (0..trials)
                    .map(|t| {
                        let (s, n) = (&sums[t * cols + c], &counts[t * cols + c]);
                        (0..k)
                            .map(|i| {
                                if n[i] > 0 {
                                    s[i] / n[i] as f64
                                } else {
                                    f64::NAN
                                }
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect())
    }
}
