//! The stages before deployment: pre-training (thesis §4.5.2) and sampling
//! (§4.5.3), each computed once per task definition and cached, and the
//! assembly of the deployment tables (log-policies at the deployment τ).

use crate::grid::{Algo, Grid};
use anyhow::Result;
use capfarm_method::pretrain::{fill_tables, pretrain_all, sample_all, SampleCounts};
use capfarm_method::seed::fnv1a;
use capfarm_method::tables::TableDims;
use capfarm_method::PolicyTables;
use capfarm_tasks::manipulation::PlanCache;
use capfarm_tasks::task_def::WithEnv;
use capfarm_tasks::Env;
use capfarm_worker::DEFAULT_LOCAL_CAPACITY;
use std::sync::Arc;
use std::time::Instant;

/// Bump when pre-training's code changes what it computes (and record the
/// new output in `tests::STAGES_FINGERPRINT`, which fails until then).
/// 5: enabled-action pre-training keeps a state without an available
/// enabled action as learned (it was +∞ there).
pub const PRETRAIN_CODE_VERSION: u32 = 5;
/// Bump when sampling's code changes what it computes (likewise).
/// 2: the rounding fallback is never an unavailable action.
pub const SAMPLING_CODE_VERSION: u32 = 2;

/// The code versions of `grid`'s stages and of the code that runs its
/// units ([`capfarm_worker::UNIT_CODE_VERSION`]), as stored with its
/// results (`code_versions`, docs/results.md): a file is continued only by
/// the same (see [`versions_conflict`]).
pub fn code_versions(grid: &Grid) -> String {
    let unit = capfarm_worker::UNIT_CODE_VERSION;
    match &grid.algo {
        Algo::Q { .. } => format!(
            "pretrain v{PRETRAIN_CODE_VERSION}, sampling v{SAMPLING_CODE_VERSION}, unit v{unit}"
        ),
        #[cfg(feature = "dqn")]
        Algo::Dqn(_) => format!(
            "dqn-pretrain v{}, unit v{unit}",
            crate::dqn_stages::DQN_PRETRAIN_CODE_VERSION
        ),
    }
}

/// The first part `had` and `want` (as [`code_versions`] writes them) both
/// name with different versions, as `(had's, want's)`. A part `had` does
/// not name is no conflict: a file written before that part was recorded
/// is continued (its units cannot be checked).
pub fn versions_conflict(had: &str, want: &str) -> Option<(String, String)> {
    let parts = |s: &str| -> Vec<(String, String)> {
        s.split(',')
            .filter_map(|p| {
                let (name, v) = p.trim().rsplit_once(' ')?;
                Some((name.to_string(), v.to_string()))
            })
            .collect()
    };
    let want = parts(want);
    parts(had).into_iter().find_map(|(name, v)| {
        let (_, w) = want.iter().find(|(n, _)| *n == name)?;
        (*w != v).then(|| (format!("{name} {v}"), format!("{name} {w}")))
    })
}

/// Cache keys of a grid's stages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StageKeys {
    /// Hash of task, map, pre-training parameters, seed, code version.
    pub pretrain: String,
    /// Hash of the pre-training key, sampling parameters, code version.
    pub sampling: String,
}

impl StageKeys {
    /// The keys of a tabular grid's stages (`None` for other algorithms).
    pub fn of(grid: &Grid) -> Option<StageKeys> {
        #[allow(irrefutable_let_patterns)]
        let Algo::Q {
            pretrain: pre,
            sampling: samp,
        } = &grid.algo
        else {
            return None;
        };
        let task = serde_json::to_string(&grid.task).expect("task serialises");
        let pre = serde_json::to_string(pre).expect("params serialise");
        let pretrain = format!(
            "{:016x}",
            fnv1a(&format!(
                "pretrain v{PRETRAIN_CODE_VERSION}\0{task}\0{pre}\0{}",
                grid.seed
            ))
        );
        let samp = serde_json::to_string(samp).expect("params serialise");
        let sampling = format!(
            "{:016x}",
            fnv1a(&format!(
                "sampling v{SAMPLING_CODE_VERSION}\0{pretrain}\0{samp}"
            ))
        );
        Some(StageKeys { pretrain, sampling })
    }
}

/// What the shared table block of `grid` (at one variant,
/// [`Grid::at_variant`]) depends on: the task, the sweep seed, the stages'
/// parameters and the deployment τ (the log-policies are taken at it).
/// Variants with equal keys share one block, and so one pool of workers.
pub fn block_key(grid: &Grid) -> String {
    let task = serde_json::to_string(&grid.task).expect("task serialises");
    let algo = match &grid.algo {
        Algo::Q { pretrain, sampling } => serde_json::json!([pretrain, sampling]),
        #[cfg(feature = "dqn")]
        Algo::Dqn(d) => serde_json::json!([d.learner, d.pretrain, d.deploy_steps]),
    };
    format!(
        "{:016x}",
        fnv1a(&format!(
            "block\0{task}\0{algo}\0{}\0{}",
            grid.seed, grid.deploy.tau
        ))
    )
}

/// The variants of `grid` grouped by [`block_key`], each group and the
/// groups in order of first appearance (one group for the thesis grids).
pub fn block_groups(grid: &Grid) -> Vec<Vec<usize>> {
    let mut keys: Vec<String> = Vec::new();
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for v in 0..grid.variants.len() {
        let k = block_key(&grid.at_variant(v));
        match keys.iter().position(|x| *x == k) {
            Some(i) => groups[i].push(v),
            None => {
                keys.push(k);
                groups.push(vec![v]);
            }
        }
    }
    groups
}

/// `units` split by table block: each group of [`block_groups`] with its
/// units (in their order; `config` gives a unit's configuration id),
/// groups without units left out. A sweep, and a cluster node, runs one
/// pool per block, one after the other (docs/grids.md).
pub fn by_block<T>(
    grid: &Grid,
    units: impl IntoIterator<Item = T>,
    config: impl Fn(&T) -> usize,
) -> Vec<(Vec<usize>, Vec<T>)> {
    let mut out: Vec<(Vec<usize>, Vec<T>)> = block_groups(grid)
        .into_iter()
        .map(|g| (g, Vec::new()))
        .collect();
    for u in units {
        let v = grid.configs[config(&u)].variant;
        let g = out
            .iter_mut()
            .find(|(g, _)| g.contains(&v))
            .expect("every variant has a group");
        g.1.push(u);
    }
    out.retain(|(_, us)| !us.is_empty());
    out
}

/// The stages run (or found cached), before the deployment tables are
/// assembled: [`Staged::fill`] writes them into any block, e.g. straight
/// into shared memory, so that a sweep never holds a second copy.
pub struct Staged {
    /// Dimensions of the table block.
    pub dims: TableDims,
    /// DQN: the plan's network part and the pre-trained weights; the
    /// shared block then holds the weights after the tables.
    #[cfg(feature = "dqn")]
    dqn: Option<crate::dqn_stages::DqnStaged>,
    /// The pre-trained Q-tables, when computed or needed for sampling;
    /// `None`: in the cache, loaded by [`Staged::fill`].
    q: Option<Vec<f32>>,
    counts: SampleCounts,
    keys: StageKeys,
    laplace: f64,
    tau: f64,
    /// Whether pre-training came from the cache.
    pub pretrain_cached: bool,
    /// Whether sampling came from the cache.
    pub sampling_cached: bool,
    /// Seconds spent computing or loading the stages.
    pub compute_secs: f64,
}

impl Staged {
    /// The stages of a DQN grid, done (`pretrain_cached`: the weights came
    /// from the store).
    #[cfg(feature = "dqn")]
    pub fn dqn(
        dims: TableDims,
        d: crate::dqn_stages::DqnStaged,
        pretrain_cached: bool,
        compute_secs: f64,
    ) -> Staged {
        Staged {
            dims,
            dqn: Some(d),
            q: None,
            counts: SampleCounts {
                actions: Vec::new(),
                states: Vec::new(),
            },
            keys: StageKeys {
                pretrain: String::new(),
                sampling: String::new(),
            },
            laplace: 0.0,
            tau: 0.0,
            pretrain_cached,
            sampling_cached: true,
            compute_secs,
        }
    }

    /// The network part of the sweep plan (`None` unless DQN).
    pub fn dqn_plan(&self) -> Option<capfarm_worker::DqnPlan> {
        #[cfg(feature = "dqn")]
        if let Some(d) = &self.dqn {
            return Some(d.plan.clone());
        }
        None
    }

    /// Values of the whole shared block (tables, and DQN weights).
    pub fn block_len(&self) -> usize {
        #[cfg(feature = "dqn")]
        if let Some(d) = &self.dqn {
            return self.dims.block_len() + d.weights.len();
        }
        self.dims.block_len()
    }

    /// Writes the deployment tables into `block` (`dims.block_len()`
    /// values): the Q-tables (from memory, or from `cache` chunk by chunk),
    /// then the log-policies and log distributions computed from them.
    pub fn fill(&self, cache: &mut dyn StageCache, block: &mut [f32]) -> Result<()> {
        #[cfg(feature = "dqn")]
        if let Some(d) = &self.dqn {
            return d.fill(self.dims, block);
        }
        let n_q = (self.dims.n_combinations() + 1) * self.dims.q_len();
        if block.len() != self.block_len() {
            anyhow::bail!(
                "the table block holds {} values, the tables need {}",
                block.len(),
                self.block_len()
            );
        }
        match &self.q {
            Some(q) => block[..n_q].copy_from_slice(q),
            None => {
                if !cache.load_q_into(&self.keys.pretrain, self.dims, &mut block[..n_q])? {
                    anyhow::bail!(
                        "the pre-trained tables {} left the policy store while the sweep started",
                        self.keys.pretrain
                    );
                }
            }
        }
        fill_tables(self.dims, &self.counts, self.laplace, self.tau, block)
            .map_err(anyhow::Error::msg)
    }
}

/// Runs (or loads) the stages of `grid` and assembles its tables in this
/// process's memory; a task that plans uses a fresh in-process plan cache.
pub fn prepare(grid: &Grid, cache: &mut dyn StageCache) -> Result<PolicyTables> {
    prepare_with(
        grid,
        cache,
        &Arc::new(PlanCache::in_process(DEFAULT_LOCAL_CAPACITY)),
    )
}

/// [`prepare`] with the plan cache `plans` (of tasks that plan; the
/// stages' numbers do not depend on it).
pub fn prepare_with(
    grid: &Grid,
    cache: &mut dyn StageCache,
    plans: &Arc<PlanCache>,
) -> Result<PolicyTables> {
    let p = prepare_block(grid, cache, plans)?;
    let mut block = p.block;
    block.truncate(p.dims.block_len());
    Ok(PolicyTables {
        dims: p.dims,
        block,
    })
}

/// A whole shared block assembled in this process's memory, as a sweep
/// publishes it: the tables and (DQN) the pre-trained weights.
pub struct Prepared {
    /// Dimensions of the tables.
    pub dims: TableDims,
    /// The block (tables, then DQN weights).
    pub block: Vec<f32>,
    /// The plan's DQN part.
    pub dqn: Option<capfarm_worker::DqnPlan>,
}

/// [`prepare_with`], keeping the DQN weights and plan (what `capfarm
/// trial` runs a unit against).
pub fn prepare_block(
    grid: &Grid,
    cache: &mut dyn StageCache,
    plans: &Arc<PlanCache>,
) -> Result<Prepared> {
    let staged = stage(grid, cache, plans)?;
    let mut block = vec![0f32; staged.block_len()];
    staged.fill(cache, &mut block)?;
    Ok(Prepared {
        dims: staged.dims,
        block,
        dqn: staged.dqn_plan(),
    })
}

/// Runs the stages of `grid` that are not cached (saving what they
/// compute); the tables are assembled later by [`Staged::fill`]. When both
/// stages are cached the Q-tables are not read here at all.
pub fn stage(grid: &Grid, cache: &mut dyn StageCache, plans: &Arc<PlanCache>) -> Result<Staged> {
    #[cfg(feature = "dqn")]
    if let Algo::Dqn(d) = &grid.algo {
        return crate::dqn_stages::stage(grid, d, cache, plans);
    }
    grid.task
        .with_env(plans, Stages { grid, cache })
        .map_err(anyhow::Error::msg)?
}

/// The stages as work generic over the task's environment type.
struct Stages<'a> {
    grid: &'a Grid,
    cache: &'a mut dyn StageCache,
}

impl WithEnv for Stages<'_> {
    type Output = Result<Staged>;

    fn run<E: Env + Send, F: Fn() -> E + Sync>(self, make_env: F) -> Result<Staged> {
        let Stages { grid, cache } = self;
        let keys = StageKeys::of(grid).expect("a tabular grid");
        #[allow(irrefutable_let_patterns)]
        let Algo::Q { pretrain, sampling } = &grid.algo
        else {
            unreachable!("a tabular grid")
        };
        let env = make_env();
        let dims = TableDims::of_env(&env);
        let started = Instant::now();
        let pretrain_cached = cache.has_q(&keys.pretrain, dims)?;
        let cached_counts = cache.load_counts(&keys.sampling, dims)?;
        // The Q-tables are needed in memory only to compute something.
        let q = match (pretrain_cached, &cached_counts) {
            (true, Some(_)) => None,
            (true, None) => {
                let mut q = vec![0f32; (dims.n_combinations() + 1) * dims.q_len()];
                if !cache.load_q_into(&keys.pretrain, dims, &mut q)? {
                    anyhow::bail!(
                        "the pre-trained tables {} left the policy store",
                        keys.pretrain
                    );
                }
                Some(q)
            }
            (false, _) => {
                let (q, _) = pretrain_all(&make_env, pretrain, grid.seed);
                cache.save_q(&keys.pretrain, dims, &q, grid)?;
                Some(q)
            }
        };
        let sampling_cached = cached_counts.is_some();
        let counts = match cached_counts {
            Some(c) => c,
            None => {
                let q = q.as_deref().expect("loaded or computed above");
                let c = sample_all(&make_env, q, sampling, grid.seed);
                cache.save_counts(&keys.sampling, dims, &c, grid)?;
                c
            }
        };
        Ok(Staged {
            dims,
            #[cfg(feature = "dqn")]
            dqn: None,
            q,
            counts,
            keys,
            laplace: sampling.laplace,
            tau: grid.deploy.tau,
            pretrain_cached,
            sampling_cached,
            compute_secs: started.elapsed().as_secs_f64(),
        })
    }
}

/// Where stage outputs are kept between runs.
pub trait StageCache {
    /// Whether pre-trained Q-tables are cached under `key`.
    fn has_q(&mut self, key: &str, dims: TableDims) -> Result<bool>;
    /// Reads the pre-trained Q-tables `[K+1][S][A]` under `key` into `out`;
    /// `false` if they are not cached.
    fn load_q_into(&mut self, key: &str, dims: TableDims, out: &mut [f32]) -> Result<bool>;
    /// Keeps pre-trained Q-tables.
    fn save_q(&mut self, key: &str, dims: TableDims, q: &[f32], grid: &Grid) -> Result<()>;
    #[cfg_attr(not(feature = "dqn"), allow(dead_code))]
    /// Reads the pre-trained DQN weights `[K+1][n_params]` (kind
    /// `dqn_pretrain`) under `key` into `out`; `false` if not cached.
    fn load_weights_into(&mut self, key: &str, n_params: usize, out: &mut [f32]) -> Result<bool>;
    #[cfg_attr(not(feature = "dqn"), allow(dead_code))]
    /// Keeps pre-trained DQN weights, with attributes saying what they
    /// depend on.
    fn save_weights(
        &mut self,
        key: &str,
        n_params: usize,
        weights: &[f32],
        attributes: serde_json::Map<String, serde_json::Value>,
    ) -> Result<()>;
    /// Sampling counts under `key`, if cached.
    fn load_counts(&mut self, key: &str, dims: TableDims) -> Result<Option<SampleCounts>>;
    /// Keeps sampling counts.
    fn save_counts(
        &mut self,
        key: &str,
        dims: TableDims,
        c: &SampleCounts,
        grid: &Grid,
    ) -> Result<()>;
}

/// A thesis grid file with `sets` applied and a scratch stage store for it
/// under `dir`: what the fingerprint tests (stages and units) run on.
#[cfg(test)]
pub(crate) fn small_grid(
    grid: &str,
    sets: &[&str],
    dir: &std::path::Path,
) -> (Grid, crate::stage_store::ZarrCache) {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(grid);
    let g = Grid::load(&path, &sets).unwrap();
    let store = crate::stage_store::ZarrCache::open(&dir.join(grid)).unwrap();
    (g, store)
}

#[cfg(test)]
mod tests;
