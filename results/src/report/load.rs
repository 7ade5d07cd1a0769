//! Reading a results file (layout: `docs/results.md`) into per-trial,
//! per-interval values: every per-episode dataset is reduced to the means
//! of the 20 learning intervals as it is read, block by block along the
//! dataset's chunks, in parallel across configurations (rayon).

use super::attrs;
use super::factor::ConfigAttrs;
use hdf5::{Dataset, File, Group};
use ndarray::IxDyn;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Number of learning intervals (SPEC §2): interval `i` holds episodes
/// `[i·E/20, (i+1)·E/20)`.
pub const INTERVALS: usize = 20;

/// The label metrics stored per interval, in report order.
pub const LABEL_METRICS: [&str; 4] = ["accuracy", "precision", "recall", "hamming"];

/// Bytes of one block read from a per-episode dataset (at least one
/// chunk's worth is read at a time).
pub const BLOCK_BYTES: usize = 8 << 20;

/// One metric of one configuration: per trial, the 20 interval means
/// (all NaN for a trial that is not done).
#[derive(Clone, Debug)]
pub struct Metric {
    /// `accuracy`, `precision`, `recall`, `hamming`, `return`, `steps` or
    /// `belief_<capability>`.
    pub name: String,
    /// `values[trial][interval]`.
    pub values: Vec<[f64; INTERVALS]>,
}

impl Metric {
    /// One interval's values over the trials (NaN where missing).
    pub fn column(&self, interval: usize) -> Vec<f64> {
        self.values.iter().map(|row| row[interval]).collect()
    }
}

/// One configuration, `/configs/<id>`.
#[derive(Clone, Debug)]
pub struct Config {
    /// The id (the group's name, zero-padded to 4 digits in the file).
    pub id: u32,
    /// The configuration's attributes.
    pub attrs: ConfigAttrs,
    /// `done[t]`: trial `t` is wholly written.
    pub done: Vec<bool>,
    /// Episodes per trial (all equal unless the file has `episodes`).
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
        format!("{:04}", self.id)
    }
}

/// A whole results file.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// Where it was read from.
    pub path: PathBuf,
    /// Root attribute `capfarm_version`.
    pub capfarm_version: String,
    /// Root attribute `grid`.
    pub grid: String,
    /// Root attribute `grid_hash` (empty where absent).
    pub grid_hash: String,
    /// Capability names, in order.
    pub capabilities: Vec<String>,
    /// The configurations, by id.
    pub configs: Vec<Config>,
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
}

/// Read a results file; one-line errors: not HDF5, not capfarm's, a
/// malformed configuration, an empty sweep (no configuration, or no trial
/// done anywhere).
pub fn load(path: &Path) -> Result<Sweep, String> {
    load_with(path, BLOCK_BYTES)
}

/// [`load`] reading per-episode datasets in blocks of about `block_bytes`
/// (rounded to whole chunks); the result does not depend on it.
pub fn load_with(path: &Path, block_bytes: usize) -> Result<Sweep, String> {
    let shown = path.display();
    if !path.is_file() {
        return Err(format!("{shown}: no such file"));
    }
    let file = File::with_options()
        .with_fapl(|p| p.chunk_cache(521, 64 << 20, 1.0))
        .open(path)
        .map_err(|_| format!("{shown}: not an HDF5 file"))?;
    let not_ours = |what: &str| format!("{shown}: not a capfarm results file ({what})");
    let capfarm_version = attrs::string(&file, "capfarm_version", "root")
        .map_err(|_| not_ours("no `capfarm_version` attribute"))?;
    let configs_group = file
        .group("configs")
        .map_err(|_| not_ours("no `/configs` group"))?;
    let grid = attrs::string(&file, "grid", "root").unwrap_or_default();
    let grid_hash = attrs::string(&file, "grid_hash", "root").unwrap_or_default();
    let capabilities =
        attrs::string_list(&file, "capabilities", "root").map_err(|e| format!("{shown}: {e}"))?;
    let mut names = configs_group
        .member_names()
        .map_err(|e| format!("{shown}: /configs: {e}"))?;
    names.sort();
    if names.is_empty() {
        return Err(format!(
            "{shown}: empty sweep (no configuration in /configs)"
        ));
    }
    let configs = names
        .par_iter()
        .map(|name| read_config(&configs_group, name, &capabilities, block_bytes))
        .collect::<Result<Vec<_>, String>>()
        .map_err(|e| format!("{shown}: {e}"))?;
    let sweep = Sweep {
        path: path.to_path_buf(),
        capfarm_version,
        grid,
        grid_hash,
        capabilities,
        configs,
    };
    if sweep.n_done() == 0 {
        return Err(format!("{shown}: empty sweep (no trial done yet)"));
    }
    Ok(sweep)
}

fn read_config(
    parent: &Group,
    name: &str,
    caps: &[String],
    block_bytes: usize,
) -> Result<Config, String> {
    let n_caps = caps.len();
    let where_ = format!("/configs/{name}");
    let id: u32 = name
        .parse()
        .map_err(|_| format!("{where_}: a configuration's name must be its id"))?;
    let g = parent.group(name).map_err(|e| format!("{where_}: {e}"))?;
    let attrs = ConfigAttrs::read(&g, &where_)?;
    if attrs.true_capabilities.len() != n_caps {
        return Err(format!(
            "{where_}: `true_capabilities` has {} entries for {n_caps} capabilities",
            attrs.true_capabilities.len()
        ));
    }
    let h5 = |e: hdf5::Error| format!("{where_}: {e}");
    let done: Vec<bool> = dataset(&g, "done", &where_)?
        .read_raw::<u8>()
        .map_err(h5)?
        .into_iter()
        .map(|d| d != 0)
        .collect();
    let trials = done.len();
    let mut metrics = Vec::new();
    if !done.iter().any(|d| *d) {
        let nan = vec![[f64::NAN; INTERVALS]; trials];
        for m in LABEL_METRICS.iter().copied().chain(["return", "steps"]) {
            metrics.push(Metric {
                name: m.into(),
                values: nan.clone(),
            });
        }
        for c in caps {
            metrics.push(Metric {
                name: format!("belief_{c}"),
                values: nan.clone(),
            });
        }
        return Ok(Config {
            id,
            attrs,
            done,
            episodes: vec![0; trials],
            metrics,
        });
    }
    for m in LABEL_METRICS {
        let ds = dataset(&g, m, &where_)?;
        let shape = ds.shape();
        if shape.len() != 2 || shape[0] != trials || shape[1] != INTERVALS {
            return Err(format!(
                "{where_}/{m}: shape {shape:?}, expected [{trials}, {INTERVALS}]"
            ));
        }
        let raw = ds.read_raw::<f32>().map_err(h5)?;
        let values = (0..trials)
            .map(|t| {
                let mut row = [f64::NAN; INTERVALS];
                if done[t] {
                    for (i, v) in row.iter_mut().enumerate() {
                        *v = raw[t * INTERVALS + i] as f64;
                    }
                }
                row
            })
            .collect();
        metrics.push(Metric {
            name: m.into(),
            values,
        });
    }
    let ret = dataset(&g, "return", &where_)?;
    let shape = ret.shape();
    if shape.len() != 2 || shape[0] != trials {
        return Err(format!(
            "{where_}/return: shape {shape:?}, expected [{trials}, episodes]"
        ));
    }
    let max_eps = shape[1];
    let episodes: Vec<usize> = if g.link_exists("episodes") {
        dataset(&g, "episodes", &where_)?
            .read_raw::<u32>()
            .map_err(h5)?
            .into_iter()
            .map(|e| (e as usize).min(max_eps))
            .collect()
    } else {
        vec![max_eps; trials]
    };
    if episodes.len() != trials {
        return Err(format!(
            "{where_}/episodes: {} entries for {trials} trials",
            episodes.len()
        ));
    }
    let plan = Plan {
        done: &done,
        episodes: &episodes,
        block_bytes,
    };
    let r = plan
        .reduce(&ret, 1)
        .map_err(|e| format!("{where_}/return: {e}"))?;
    metrics.push(Metric {
        name: "return".into(),
        values: r.into_iter().next().unwrap_or_default(),
    });
    let steps = dataset(&g, "steps", &where_)?;
    check_shape(&steps, &[trials, max_eps], &where_)?;
    let s = plan
        .reduce(&steps, 1)
        .map_err(|e| format!("{where_}/steps: {e}"))?;
    metrics.push(Metric {
        name: "steps".into(),
        values: s.into_iter().next().unwrap_or_default(),
    });
    let belief = dataset(&g, "belief", &where_)?;
    check_shape(&belief, &[trials, max_eps, n_caps], &where_)?;
    let b = plan
        .reduce(&belief, n_caps)
        .map_err(|e| format!("{where_}/belief: {e}"))?;
    for (c, values) in caps.iter().zip(b) {
        metrics.push(Metric {
            name: format!("belief_{c}"),
            values,
        });
    }
    Ok(Config {
        id,
        attrs,
        done,
        episodes,
        metrics,
    })
}

fn dataset(g: &Group, name: &str, where_: &str) -> Result<Dataset, String> {
    g.dataset(name)
        .map_err(|_| format!("{where_}: no dataset `{name}`"))
}

fn check_shape(ds: &Dataset, want: &[usize], where_: &str) -> Result<(), String> {
    let shape = ds.shape();
    if shape != want {
        return Err(format!(
            "{where_}/{}: shape {shape:?}, expected {want:?}",
            ds.name().rsplit('/').next().unwrap_or("")
        ));
    }
    Ok(())
}

/// Which trials to reduce and how many episodes each has.
struct Plan<'a> {
    done: &'a [bool],
    episodes: &'a [usize],
    block_bytes: usize,
}

impl Plan<'_> {
    /// Interval means of a `[trials, episodes]` (`cols` = 1) or
    /// `[trials, episodes, cols]` dataset: `out[col][trial][interval]`.
    fn reduce(&self, ds: &Dataset, cols: usize) -> hdf5::Result<Vec<Vec<[f64; INTERVALS]>>> {
        let shape = ds.shape();
        let (trials, eps) = (shape[0], shape[1]);
        let chunk = ds.chunk();
        let (bt, ce) = match &chunk {
            Some(c) => (c[0].max(1), c[1].max(1)),
            None => (trials.max(1), 1),
        };
        let per_ep = bt * cols * 4;
        let be = (self.block_bytes / per_ep.max(1)).max(1).div_ceil(ce) * ce;
        let mut sums = vec![[0.0f64; INTERVALS]; trials * cols];
        let mut counts = vec![[0u32; INTERVALS]; trials * cols];
        let bounds: Vec<[usize; INTERVALS + 1]> = self
            .episodes
            .iter()
            .map(|&e| std::array::from_fn(|i| i * e / INTERVALS))
            .collect();
        for t0 in (0..trials).step_by(bt) {
            let t1 = (t0 + bt).min(trials);
            if !self.done[t0..t1].iter().any(|d| *d) {
                continue;
            }
            let need = (t0..t1)
                .filter(|&t| self.done[t])
                .map(|t| self.episodes[t])
                .max()
                .unwrap_or(0);
            for e0 in (0..need.min(eps)).step_by(be) {
                let e1 = (e0 + be).min(eps);
                let block = if cols == 1 && shape.len() == 2 {
                    ds.read_slice::<f32, _, IxDyn>((t0..t1, e0..e1))?
                } else {
                    ds.read_slice::<f32, _, IxDyn>((t0..t1, e0..e1, ..))?
                };
                let block = block.as_standard_layout();
                let data = block.as_slice().unwrap_or(&[]);
                let width = e1 - e0;
                for t in t0..t1 {
                    if !self.done[t] {
                        continue;
                    }
                    let row = &data[(t - t0) * width * cols..(t - t0 + 1) * width * cols];
                    let b = &bounds[t];
                    let end = self.episodes[t].min(e1);
                    let mut i = 0;
                    for e in e0..end {
                        while i + 1 < INTERVALS && b[i + 1] <= e {
                            i += 1;
                        }
                        for c in 0..cols {
                            let v = row[(e - e0) * cols + c];
                            if v.is_finite() {
                                sums[t * cols + c][i] += v as f64;
                                counts[t * cols + c][i] += 1;
                            }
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
                        std::array::from_fn(|i| {
                            if n[i] > 0 {
                                s[i] / n[i] as f64
                            } else {
                                f64::NAN
                            }
                        })
                    })
                    .collect()
            })
            .collect())
    }
}
