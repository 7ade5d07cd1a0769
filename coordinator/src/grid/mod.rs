//! Grid files: loading, validation, and expansion into configurations.
//!
//! Configurations are numbered in the order init policy × true capabilities
//! × estimator × exploration (the last varies fastest), as listed in the
//! grid file's `[grid]` table.

mod dqn;
mod load;

#[cfg(feature = "dqn")]
pub use dqn::DqnGrid;
pub use load::{apply_overrides, nearest};

use anyhow::{bail, Context, Result};
use capfarm_method::seed::fnv1a;
use capfarm_method::{
    DeployParams, Estimator, Exploration, InitPolicy, PretrainParams, RandomCapabilities,
    SamplingParams, TrialSpec,
};
use capfarm_tasks::manipulation::ManipulationParams;
use capfarm_tasks::navigation::{NavigationMap, NavigationParams};
use capfarm_tasks::scavenger::ScavengerParams;
use capfarm_tasks::TaskDef;
use serde::de::DeserializeOwned;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use toml::Table;

/// The valid task names.
pub const TASKS: &[&str] = &["navigation", "manipulation", "scavenger"];
/// Most trials per configuration (the thesis runs 30).
pub const MAX_TRIALS: u64 = 1_000_000;
/// The valid algorithm names.
pub const ALGORITHMS: &[&str] = &["q", "dqn"];

/// The algorithm of a grid with what its stages need before deployment.
#[derive(Debug, Clone)]
pub enum Algo {
    /// Tabular Q-learning: pre-training (§4.5.2) and sampling (§4.5.3).
    Q {
        /// Pre-training parameters.
        pretrain: PretrainParams,
        /// Sampling parameters.
        sampling: SamplingParams,
    },
    /// DQN (§5.2.2, §5.3.6): pre-trained networks, no sampling.
    #[cfg(feature = "dqn")]
    Dqn(DqnGrid),
}

impl Algo {
    /// The stages' parameters of a tabular grid; `None` for DQN.
    pub fn tabular(&self) -> Option<(&PretrainParams, &SamplingParams)> {
        match self {
            Algo::Q { pretrain, sampling } => Some((pretrain, sampling)),
            #[cfg(feature = "dqn")]
            Algo::Dqn(_) => None,
        }
    }
}

/// One deployment configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Configuration {
    /// Position in the grid, from 0.
    pub id: usize,
    /// Initial policy as written in the grid (`"11"`, `"random"`).
    pub init_name: String,
    /// Initial policy.
    pub init_policy: InitPolicy,
    /// True capabilities (mask).
    pub true_capabilities: u32,
    /// Estimator.
    pub estimator: Estimator,
    /// Exploration.
    pub exploration: Exploration,
}

/// A loaded, validated grid.
#[derive(Debug, Clone)]
pub struct Grid {
    /// `name` (e.g. `navigation_q`).
    pub name: String,
    /// `algorithm` (`q`).
    pub algorithm: String,
    /// Sweep seed.
    pub seed: u64,
    /// Trials per configuration.
    pub trials: usize,
    /// The task, self-contained.
    pub task: TaskDef,
    /// Capability names, in bit order.
    pub capabilities: Vec<String>,
    /// The algorithm's stage parameters.
    pub algo: Algo,
    /// Deployment parameters (for DQN: the estimation and exploration
    /// parameters, `episodes` = the step budget, the results file's room;
    /// see [`dqn`]).
    pub deploy: DeployParams,
    /// `Pr(k)` by mask.
    pub prior: Vec<f64>,
    /// Every configuration.
    pub configs: Vec<Configuration>,
    /// The fully resolved grid (includes and overrides applied), as TOML.
    pub resolved_toml: String,
    /// Hash of the resolved grid and the map.
    pub hash: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Axes {
    init_policies: Vec<String>,
    true_capabilities: Vec<String>,
    estimators: Vec<String>,
    explorations: Vec<String>,
}

const TOP_KEYS: &[&str] = &[
    "name",
    "algorithm",
    "seed",
    "trials",
    "expect_configs",
    "task",
    "dqn",
    "pretrain",
    "sampling",
    "deploy",
    "prior",
    "grid",
];

fn section<T: DeserializeOwned>(t: &Table, key: &str, file: &Path) -> Result<T> {
    let v = t
        .get(key)
        .with_context(|| format!("{}: missing `{key}`", file.display()))?;
    v.clone().try_into().map_err(|e: toml::de::Error| {
        anyhow::anyhow!("{}: in `{key}`: {}", file.display(), e.message().trim())
    })
}

/// Parses a combination written as bits in capability order (`"10"`).
pub fn parse_combination(s: &str, caps: &[String]) -> Result<u32, String> {
    if s.len() != caps.len() || !s.bytes().all(|b| b == b'0' || b == b'1') {
        return Err(format!(
            "`{s}` is not a capability combination: write {} bits in the order {} (e.g. \"{}\")",
            caps.len(),
            caps.join(", "),
            "1".repeat(caps.len())
        ));
    }
    Ok(s.bytes()
        .enumerate()
        .fold(0, |m, (i, b)| m | (((b - b'0') as u32) << i)))
}

/// Writes a mask as bits in capability order.
pub fn combination_name(mask: u32, n: usize) -> String {
    (0..n)
        .map(|i| if mask & (1 << i) != 0 { '1' } else { '0' })
        .collect()
}

impl Grid {
    /// Loads `path` with its includes and the `--set` overrides.
    pub fn load(path: &Path, sets: &[String]) -> Result<Grid> {
        let mut table = load::read_with_includes(path)?;
        apply_overrides(&mut table, sets)?;
        let base_dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        Self::from_table(path, &base_dir, table)
    }

    /// Rebuilds a grid from its resolved TOML (as stored in a results file
    /// named `origin`); relative paths (the map) are taken from `base_dir`.
    pub fn from_resolved(origin: &Path, toml_text: &str, base_dir: &Path) -> Result<Grid> {
        let table: Table = toml_text.parse().map_err(|e: toml::de::Error| {
            anyhow::anyhow!(
                "{}: the stored grid is not valid TOML: {}",
                origin.display(),
                e.message()
            )
        })?;
        Self::from_table(origin, base_dir, table)
    }

    fn from_table(path: &Path, base_dir: &Path, table: Table) -> Result<Grid> {
        let f = path.display();
        for k in table.keys() {
            if !TOP_KEYS.contains(&k.as_str()) {
                bail!(
                    "{f}: unknown key `{k}`; nearest valid keys: {}",
                    nearest(
                        k,
                        &TOP_KEYS.iter().map(|s| s.to_string()).collect::<Vec<_>>()
                    )
                    .join(", ")
                );
            }
        }
        let name: String = section(&table, "name", path)?;
        let algorithm: String = section(&table, "algorithm", path)?;
        if !ALGORITHMS.contains(&algorithm.as_str()) {
            bail!(
                "{f}: unknown algorithm `{algorithm}` (valid: {})",
                ALGORITHMS.join(", ")
            );
        }
        let seed: u64 = section(&table, "seed", path)?;
        let trials: usize = section(&table, "trials", path)?;
        capfarm_tasks::ranges::check_int("trials", trials as u64, 1, MAX_TRIALS)
            .map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
        let mut task_table: Table = section(&table, "task", path)?;
        let task_name = match task_table.remove("name") {
            Some(toml::Value::String(s)) => s,
            _ => bail!(
                "{f}: `task.name` must name the task (valid: {})",
                TASKS.join(", ")
            ),
        };
        let task_error =
            |e: toml::de::Error| anyhow::anyhow!("{f}: in `task`: {}", e.message().trim());
        // The map file's text (navigation) is part of the grid's identity.
        let mut map_text = String::new();
        let task = match task_name.as_str() {
            "navigation" => {
                let params: NavigationParams = toml::Value::Table(task_table)
                    .try_into()
                    .map_err(task_error)?;
                params.validate().map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
                let map_path = base_dir.join(&params.map);
                map_text = std::fs::read_to_string(&map_path).with_context(|| {
                    format!("{f}: task.map: cannot read `{}`", map_path.display())
                })?;
                let map = NavigationMap::parse(&map_text)
                    .map_err(|e| anyhow::anyhow!("{f}: task.map `{}`: {e}", params.map))?;
                TaskDef::Navigation {
                    params,
                    map: Arc::new(map),
                }
            }
            "manipulation" => {
                let params: ManipulationParams = toml::Value::Table(task_table)
                    .try_into()
                    .map_err(task_error)?;
                params.validate().map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
                TaskDef::Manipulation { params }
            }
            "scavenger" => {
                let params: ScavengerParams = toml::Value::Table(task_table)
                    .try_into()
                    .map_err(task_error)?;
                TaskDef::Scavenger { params }
            }
            other => bail!("{f}: unknown task `{other}` (valid: {})", TASKS.join(", ")),
        };
        let shape = task.shape().map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
        let capabilities: Vec<String> = shape.capabilities.iter().map(|s| s.to_string()).collect();
        let n = capabilities.len();

        let (algo, deploy) = if algorithm == "dqn" {
            dqn::load(&table, path)?
        } else {
            if table.contains_key("dqn") {
                bail!("{f}: `dqn` is a section of DQN grids; this grid has algorithm = \"{algorithm}\"");
            }
            let pretrain: PretrainParams = section(&table, "pretrain", path)?;
            if !(pretrain.disabled_gap > 0.0 && pretrain.disabled_gap.is_finite()) {
                bail!(
                    "{f}: pretrain.disabled_gap = {}: must be positive and finite",
                    pretrain.disabled_gap
                );
            }
            let sampling: SamplingParams = section(&table, "sampling", path)?;
            let deploy: DeployParams = section(&table, "deploy", path)?;
            (Algo::Q { pretrain, sampling }, deploy)
        };
        validate_deploy(&deploy, n).map_err(|e| anyhow::anyhow!("{f}: deploy.{e}"))?;
        // Declared ranges (docs/reliability.md). A DQN grid's own
        // parameters are checked by its loader (grid/dqn.rs).
        if let Some((pretrain, _)) = algo.tabular() {
            pretrain
                .validate()
                .map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
        }
        deploy
            .validate(n)
            .map_err(|e| anyhow::anyhow!("{f}: {e}"))?;

        let prior_map: BTreeMap<String, f64> = section(&table, "prior", path)?;
        let mut prior = vec![f64::NAN; 1 << n];
        for (k, p) in &prior_map {
            let mask = parse_combination(k, &capabilities)
                .map_err(|e| anyhow::anyhow!("{f}: prior: {e}"))?;
            if !(*p > 0.0 && p.is_finite()) {
                bail!("{f}: prior.\"{k}\" = {p}: a prior weight must be positive and finite");
            }
            prior[mask as usize] = *p;
        }
        if let Some(m) = prior.iter().position(|p| p.is_nan()) {
            bail!(
                "{f}: prior: combination \"{}\" is missing (list all {} combinations)",
                combination_name(m as u32, n),
                1 << n
            );
        }
        // The thesis's prior (0.8 and 3 × 0.06) sums to 0.98: the values
        // are weights, normalised here (the posterior is the same).
        let total: f64 = prior.iter().sum();
        if !total.is_finite() {
            bail!("{f}: prior: the weights sum to {total}; use weights whose sum is finite (e.g. probabilities)");
        }
        prior.iter_mut().for_each(|p| *p /= total);
        // `π*(random)` may draw its collaborators from this prior.
        let mut algo = algo;
        match &mut algo {
            Algo::Q { pretrain, .. }
                if pretrain.random_capabilities == RandomCapabilities::Prior =>
            {
                pretrain.random_weights = prior.clone();
            }
            _ => {}
        }

        let axes: Axes = section(&table, "grid", path)?;
        let configs =
            expand(&axes, &capabilities).map_err(|e| anyhow::anyhow!("{f}: grid: {e}"))?;
        if algorithm == "dqn" {
            dqn::check_estimators(&configs).map_err(|e| anyhow::anyhow!("{f}: grid.{e}"))?;
        }
        if let Some((_, sampling)) = algo.tabular() {
            // `sampling.episodes = 0` is "no sampling stage" (thesis §5.4.8:
            // EST-Policy needs only π*); it is valid only where no
            // estimator reads the sampled distributions.
            let needs = configs.iter().any(|c| c.estimator != Estimator::Policy);
            sampling
                .validate(needs)
                .map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
        }
        if let Some(expect) = table.get("expect_configs") {
            let expect = expect
                .as_integer()
                .with_context(|| format!("{f}: expect_configs must be an integer"))?;
            if expect as usize != configs.len() {
                bail!(
                    "{f}: expect_configs = {expect}, but the grid expands to {} configurations",
                    configs.len()
                );
            }
        }
        let resolved_toml = toml::to_string(&table).context("serialising the resolved grid")?;
        let hash = format!("{:016x}", fnv1a(&format!("{resolved_toml}\u{0}{map_text}")));
        Ok(Grid {
            name,
            algorithm,
            seed,
            trials,
            task,
            capabilities,
            algo,
            deploy,
            prior,
            configs,
            resolved_toml,
            hash,
        })
    }

    /// The configuration's key for seeding (by content, not position).
    pub fn config_key(&self, c: &Configuration) -> String {
        format!(
            "init={} caps={} est={} expl={}",
            c.init_name,
            combination_name(c.true_capabilities, self.capabilities.len()),
            c.estimator.name(),
            c.exploration.name()
        )
    }

    /// The seed of unit (configuration, trial).
    pub fn unit_seed(&self, c: &Configuration, trial: usize) -> u64 {
        capfarm_method::seed::unit_seed(self.seed, &self.config_key(c), trial as u64)
    }

    /// The trial spec of configuration `c`.
    pub fn spec(&self, c: &Configuration) -> TrialSpec {
        TrialSpec {
            estimator: c.estimator,
            exploration: c.exploration,
            init_policy: c.init_policy,
            true_capabilities: c.true_capabilities,
            prior: self.prior.clone(),
            deploy: self.deploy.clone(),
        }
    }

    /// Checks a configuration id, naming the valid range.
    pub fn config(&self, id: usize) -> Result<&Configuration> {
        self.configs.get(id).with_context(|| {
            format!(
                "--config {id} is out of range: grid `{}` has configurations 0..={}",
                self.name,
                self.configs.len() - 1
            )
        })
    }
}

fn validate_deploy(d: &DeployParams, n: usize) -> Result<(), String> {
    if d.thresholds.len() != n {
        return Err(format!(
            "thresholds: {} given, the task has {n} capabilities",
            d.thresholds.len()
        ));
    }
    if d.batch_len == 0 {
        return Err("batch_len must be at least 1".into());
    }
    if d.episodes == 0 {
        return Err("episodes must be at least 1".into());
    }
    if d.intervals == 0 {
        return Err("intervals must be at least 1".into());
    }
    if d.tau.is_nan() || d.tau <= 0.0 {
        return Err(format!(
            "tau = {}: the softmax temperature must be positive",
            d.tau
        ));
    }
    for (name, v) in [
        ("epsilon_start", d.epsilon_start),
        ("epsilon_end", d.epsilon_end),
        ("kappa", d.kappa),
        ("kappa_pre", d.kappa_pre),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(format!("{name} = {v}: must be in [0, 1]"));
        }
    }
    Ok(())
}

fn expand(axes: &Axes, caps: &[String]) -> Result<Vec<Configuration>, String> {
    let mut inits = Vec::new();
    for s in &axes.init_policies {
        let p = if s == "random" {
            InitPolicy::Random
        } else {
            InitPolicy::Combination(
                parse_combination(s, caps)
                    .map_err(|e| format!("init_policies: {e} or \"random\""))?,
            )
        };
        inits.push((s.clone(), p));
    }
    let truths = axes
        .true_capabilities
        .iter()
        .map(|s| parse_combination(s, caps).map_err(|e| format!("true_capabilities: {e}")))
        .collect::<Result<Vec<_>, _>>()?;
    let ests = axes
        .estimators
        .iter()
        .map(|s| Estimator::parse(s))
        .collect::<Result<Vec<_>, _>>()?;
    let expls = axes
        .explorations
        .iter()
        .map(|s| Exploration::parse(s))
        .collect::<Result<Vec<_>, _>>()?;
    let mut out = Vec::new();
    for (init_name, init_policy) in &inits {
        for &t in &truths {
            for &e in &ests {
                for &x in &expls {
                    out.push(Configuration {
                        id: out.len(),
                        init_name: init_name.clone(),
                        init_policy: *init_policy,
                        true_capabilities: t,
                        estimator: e,
                        exploration: x,
                    });
                }
            }
        }
    }
    if out.is_empty() {
        return Err("the grid expands to no configuration (an axis is empty)".into());
    }
    Ok(out)
}
