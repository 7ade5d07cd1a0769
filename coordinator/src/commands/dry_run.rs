//! `capfarm sweep GRID --dry-run`: what a sweep would do, writing nothing —
//! the expanded units, the values that differ between configurations,
//! the seeds, the stage cache's hits and misses against the store, the
//! results file's state, and an estimated time (docs/grids.md).
//!
//! The estimate is measured, not modelled: a few configurations' units are
//! run here for a short budget of episodes on uniform tables, and each
//! missing stage for a short budget of episodes; each is scaled linearly
//! to the grid's episodes and divided by the workers. Untrained policies
//! tend to run episodes to their step limit, so the deployment figure
//! leans high.

use crate::grid::{combination_name, value_text, Configuration, Grid};
use crate::stages::{self, StageKeys};
use anyhow::{anyhow, Result};
use capfarm_method::pretrain::{fill_tables, pretrain_all, sample_all, SampleCounts};
use capfarm_method::tables::TableDims;
use capfarm_method::TablesView;
use capfarm_tasks::manipulation::PlanCache;
use capfarm_tasks::task_def::WithEnv;
use capfarm_tasks::Env;
use capfarm_worker::DEFAULT_LOCAL_CAPACITY;
use std::collections::BTreeSet;
use std::fmt::Write;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// Episodes per measured unit of the estimate.
const CALIBRATION_EPISODES: u64 = 200;
/// Episodes per measured stage of the estimate (per policy: cheap).
const CALIBRATION_STAGE_EPISODES: u64 = 5000;
/// Configurations whose units are measured.
const CALIBRATION_CONFIGS: usize = 4;

/// The report of `capfarm sweep --dry-run`, one line per item.
pub fn report(grid: &Grid, out: &Path, store: &Path, workers: usize) -> Result<String> {
    let mut o = String::new();
    let total = grid.configs.len() * grid.trials;
    let _ = writeln!(
        o,
        "capfarm sweep {} --dry-run (nothing is written): grid hash {}",
        grid.name, grid.hash
    );
    let _ = writeln!(
        o,
        "units: {} configurations × {} trials = {total}",
        grid.configs.len(),
        grid.trials
    );
    for a in &grid.axes {
        let _ = writeln!(
            o,
            "extra axis {}: {}",
            a.key,
            a.values
                .iter()
                .map(value_text)
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let pending = pending_units(grid, out, &mut o)?;
    let _ = writeln!(o, "to run: {pending} units on {workers} workers");
    configurations(grid, &mut o);
    let _ = writeln!(
        o,
        "seeds: sweep seed {}; a unit's seed is a hash of the sweep seed, the configuration's thesis axes and the trial (the seed column: trial 0)",
        grid.seed
    );
    let mut stage_secs = 0.0;
    let groups = stages::block_groups(grid);
    let known = StoreEntries::open(store)?;
    for group in &groups {
        let part = grid.at_variant(group[0]);
        let label = if grid.axes.is_empty() {
            String::new()
        } else {
            format!(" for {}", grid.describe_variants(group))
        };
        stage_secs += stage_line(&part, &known, store, &label, &mut o)?;
    }
    let per_unit = deploy_secs_per_unit(grid)?;
    match per_unit {
        Some(s) => {
            let deploy = s * pending as f64 / workers.max(1) as f64;
            let _ = writeln!(
                o,
                "estimated time: {} (stages {}, deployment {}: {:.3} s per unit measured on {CALIBRATION_EPISODES}-episode runs with uniform tables, × {pending} units / {workers} workers)",
                human(stage_secs + deploy),
                human(stage_secs),
                human(deploy),
                s
            );
        }
        None => {
            let _ = writeln!(
                o,
                "estimated time: stages {}; deployment not estimated for DQN grids (run `capfarm bench dqn`, docs/dqn.md)",
                human(stage_secs)
            );
        }
    }
    Ok(o)
}

/// Units still to run, and the results file's state, without writing it.
fn pending_units(grid: &Grid, out: &Path, o: &mut String) -> Result<usize> {
    let total = grid.configs.len() * grid.trials;
    if !out.exists() {
        let _ = writeln!(o, "results file {}: new", out.display());
        return Ok(total);
    }
    let f = capfarm_results::ResultsFile::open(out).map_err(|e| anyhow!("{e}"))?;
    if f.header().grid_hash != grid.hash {
        let _ = writeln!(
            o,
            "results file {}: holds another grid (`{}`, hash {}): the sweep refuses it unless given --fresh, which replaces it",
            out.display(),
            f.header().grid,
            f.header().grid_hash
        );
        return Ok(total);
    }
    let done: usize = (0..grid.configs.len())
        .map(|c| {
            f.done(c)
                .map_or(0, |d| d.iter().filter(|&&x| x == 1).count())
        })
        .sum();
    let mut journal = out.as_os_str().to_owned();
    journal.push(".journal");
    let journal = std::fs::metadata(&journal).map_or(0, |m| m.len());
    let _ = writeln!(
        o,
        "results file {}: this grid, {done} of {total} units done{}",
        out.display(),
        if journal > 0 {
            format!(" (and a journal of {journal} bytes of units from an interrupted run, merged when the sweep starts)")
        } else {
            String::new()
        }
    );
    Ok(total - done)
}

/// The configurations, with the factors whose values differ among them.
fn configurations(grid: &Grid, o: &mut String) {
    let n = grid.capabilities.len();
    let row = |c: &Configuration| -> Vec<(String, String)> {
        let mut r = vec![
            ("init".to_string(), c.init_name.clone()),
            ("caps".to_string(), combination_name(c.true_capabilities, n)),
            ("estimator".to_string(), c.estimator.name().to_string()),
            ("exploration".to_string(), c.exploration.name().to_string()),
        ];
        for (k, v) in grid.params(c) {
            r.push((k.clone(), value_text(v)));
        }
        r
    };
    let rows: Vec<Vec<(String, String)>> = grid.configs.iter().map(row).collect();
    let differ: Vec<usize> = (0..rows[0].len())
        .filter(|&i| rows.iter().map(|r| &r[i].1).collect::<BTreeSet<_>>().len() > 1)
        .collect();
    let same: Vec<String> = (0..rows[0].len())
        .filter(|i| !differ.contains(i))
        .map(|i| format!("{}={}", rows[0][i].0, rows[0][i].1))
        .collect();
    if !same.is_empty() {
        let _ = writeln!(o, "the same in every configuration: {}", same.join(", "));
    }
    let width = |i: usize| {
        rows.iter()
            .map(|r| r[i].1.len())
            .chain([rows[0][i].0.len()])
            .max()
            .unwrap_or(0)
    };
    let mut head = format!("{:>4}", "id");
    for &i in &differ {
        let _ = write!(head, "  {:<w$}", rows[0][i].0, w = width(i));
    }
    let _ = writeln!(o, "{head}  seed");
    for (c, r) in grid.configs.iter().zip(&rows) {
        let mut line = format!("{:>4}", c.id);
        for &i in &differ {
            let _ = write!(line, "  {:<w$}", r[i].1, w = width(i));
        }
        let _ = writeln!(o, "{line}  {:016x}", grid.unit_seed(c, 0));
    }
}

/// The stage store as the sweep will find it: none when it does not exist
/// (never created here).
struct StoreEntries(Option<capfarm_policy_store::PolicyStore>);

/// What the sweep will find of one stage entry.
enum Entry {
    Cached,
    Missing,
    /// It exists but cannot be read whole: the sweep computes it again
    /// (with a warning) and saves it over the damaged one.
    Damaged(String),
}

impl StoreEntries {
    fn open(store: &Path) -> Result<Self> {
        if !store.join("zarr.json").is_file() {
            return Ok(Self(None));
        }
        let s = capfarm_policy_store::PolicyStore::open(store).map_err(|e| anyhow!("{e}"))?;
        Ok(Self(Some(s)))
    }

    /// Read whole, as the sweep reads it (the thesis grids' stages are at
    /// most a few MB): an entry that exists but is damaged is not cached.
    fn entry(&self, kind: &str, key: &str) -> Result<Entry> {
        let Some(store) = &self.0 else {
            return Ok(Entry::Missing);
        };
        match store.load(kind, key) {
            Ok(Some(_)) => Ok(Entry::Cached),
            Ok(None) => Ok(Entry::Missing),
            Err(capfarm_policy_store::StoreError::DamagedEntry { reason, .. }) => {
                Ok(Entry::Damaged(reason))
            }
            Err(e) => Err(anyhow!("{e}")),
        }
    }
}

/// One line on the stages of a variant: cached or to compute, with the
/// measured estimate of what is to compute (seconds, returned).
fn stage_line(
    part: &Grid,
    known: &StoreEntries,
    store: &Path,
    label: &str,
    o: &mut String,
) -> Result<f64> {
    let Some(keys) = StageKeys::of(part) else {
        let _ = writeln!(
            o,
            "stages{label}: DQN pre-training (looked up when the sweep starts, in {})",
            store.display()
        );
        return Ok(0.0);
    };
    let Some((pretrain, sampling)) = part.algo.tabular() else {
        unreachable!("a tabular grid has stage keys")
    };
    let pre = known.entry("pretrain", &keys.pretrain)?;
    let samp = if sampling.episodes == 0 {
        Entry::Cached
    } else {
        known.entry("sampling", &keys.sampling)?
    };
    let pre_hit = matches!(pre, Entry::Cached);
    let samp_hit = matches!(samp, Entry::Cached);
    let cal = part
        .task
        .with_env(
            &Arc::new(PlanCache::in_process(DEFAULT_LOCAL_CAPACITY)),
            Calibrate {
                pretrain,
                pretrain_miss: !pre_hit,
                sampling: (!samp_hit).then_some(sampling),
                seed: part.seed,
            },
        )
        .map_err(|e| anyhow!(e))?;
    let state = |entry: &Entry, key: &str, secs: f64| match entry {
        Entry::Cached => format!("cached ({key})"),
        Entry::Missing => format!("to compute ({key}, about {})", human(secs)),
        Entry::Damaged(reason) => format!(
            "damaged in the store ({reason}), to compute again ({key}, about {})",
            human(secs)
        ),
    };
    let _ = writeln!(
        o,
        "stages{label} in {}: pre-training {}, sampling {}",
        store.display(),
        state(&pre, &keys.pretrain, cal.0),
        if sampling.episodes == 0 {
            "none (sampling.episodes = 0)".to_string()
        } else {
            state(&samp, &keys.sampling, cal.1)
        }
    );
    Ok(cal.0 + cal.1)
}

/// Measures the stages to compute on a few episodes, scaled to theirs.
struct Calibrate<'a> {
    pretrain: &'a capfarm_method::PretrainParams,
    /// Pre-training is to compute (else it runs only to give sampling
    /// tables, and is not counted).
    pretrain_miss: bool,
    sampling: Option<&'a capfarm_method::SamplingParams>,
    seed: u64,
}

impl WithEnv for Calibrate<'_> {
    type Output = (f64, f64);

    fn run<E: Env + Send, F: Fn() -> E + Sync>(self, make_env: F) -> (f64, f64) {
        let mut pre = 0.0;
        let mut q = None;
        if self.pretrain_miss || self.sampling.is_some() {
            let p = self.pretrain;
            let mut small = p.clone();
            small.episodes = p.episodes.min(CALIBRATION_STAGE_EPISODES);
            let t = Instant::now();
            let (tables, _) = pretrain_all(&make_env, &small, self.seed);
            if self.pretrain_miss {
                pre = t.elapsed().as_secs_f64() * p.episodes as f64 / small.episodes.max(1) as f64;
            }
            q = Some(tables);
        }
        let mut samp = 0.0;
        if let (Some(s), Some(q)) = (self.sampling, q) {
            let mut small = s.clone();
            small.episodes = s.episodes.min(CALIBRATION_STAGE_EPISODES);
            let t = Instant::now();
            sample_all(&make_env, &q, &small, self.seed);
            samp = t.elapsed().as_secs_f64() * s.episodes as f64 / small.episodes.max(1) as f64;
        }
        (pre, samp)
    }
}

/// Seconds per unit of deployment, measured on a few configurations with
/// uniform tables; `None` for DQN.
fn deploy_secs_per_unit(grid: &Grid) -> Result<Option<f64>> {
    if grid.algo.tabular().is_none() {
        return Ok(None);
    }
    let n = grid.configs.len();
    let picks: BTreeSet<usize> = (0..CALIBRATION_CONFIGS.min(n))
        .map(|i| i * n / CALIBRATION_CONFIGS.min(n))
        .collect();
    let mut per_unit = 0.0;
    for &id in &picks {
        let c = &grid.configs[id];
        let part = grid.at_variant(c.variant);
        let shape = part.task.shape().map_err(|e| anyhow!(e))?;
        let dims = TableDims {
            n_states: shape.n_states,
            n_actions: shape.n_actions,
            n_caps: shape.capabilities.len(),
        };
        let mut block = vec![0f32; dims.block_len()];
        let k = dims.n_combinations();
        let counts = SampleCounts {
            actions: vec![0; k * dims.n_actions],
            states: vec![0; k * dims.n_states],
        };
        fill_tables(dims, &counts, 1.0, part.deploy.tau, &mut block).map_err(|e| anyhow!(e))?;
        let view = TablesView::new(dims, &block).map_err(|e| anyhow!(e))?;
        let mut specs: Vec<_> = grid.configs.iter().map(|c| grid.spec(c)).collect();
        let episodes = specs[id].deploy.episodes;
        let short = episodes.min(CALIBRATION_EPISODES as usize);
        specs[id].deploy.episodes = short;
        specs[id].deploy.intervals = specs[id].deploy.intervals.min(short);
        let plan = capfarm_worker::SweepPlan {
            task: part.task.clone(),
            dims,
            specs,
            dqn: None,
        };
        let t = Instant::now();
        capfarm_worker::run_unit(&plan, &view, id, grid.unit_seed(c, 0))
            .map_err(|e| anyhow!("{e}"))?;
        per_unit += t.elapsed().as_secs_f64() * episodes as f64 / short.max(1) as f64;
    }
    Ok(Some(per_unit / picks.len().max(1) as f64))
}

/// `42 s`, `3.5 min`, `2.1 h`.
fn human(secs: f64) -> String {
    if secs < 90.0 {
        format!("{secs:.0} s")
    } else if secs < 5400.0 {
        format!("{:.1} min", secs / 60.0)
    } else {
        format!("{:.1} h", secs / 3600.0)
    }
}
