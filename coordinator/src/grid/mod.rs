//! Grid files: loading, validation, and expansion into configurations.
//!
//! Configurations are numbered in the order init policy × true capabilities
//! × estimator × exploration (the last varies fastest), as listed in the
//! grid file's `[grid]` table. Extra axes (any scalar key, [`axes`],
//! docs/grids.md) vary slower than all four: each combination of their
//! values (a [`Variant`]) holds the thesis axes' configurations in that
//! order.

mod axes;
mod blame;
mod dqn;
mod load;

pub use axes::{text as value_text, Axis};

use blame::{as_typed, blame_added, name_origin, read_at, Added};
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
    /// Its combination of the extra axes' values: an index into
    /// [`Grid::variants`] (0 in a grid without extra axes).
    pub variant: usize,
}

/// The parameters of one combination of the extra axes' values: the grid
/// file with those values put in, loaded and checked as a grid of its own.
#[derive(Debug, Clone)]
pub struct Variant {
    /// The values, `(dotted key, value)` per extra axis (empty without).
    pub params: Vec<(String, toml::Value)>,
    /// Sweep seed.
    pub seed: u64,
    /// The task.
    pub task: TaskDef,
    /// The stages' parameters.
    pub algo: Algo,
    /// Deployment parameters.
    pub deploy: DeployParams,
    /// `Pr(k)` by mask.
    pub prior: Vec<f64>,
}

/// A loaded, validated grid.
///
/// `seed`, `task`, `algo` and `deploy` are those of variant 0, the
/// only one of a grid without extra axes; what runs a configuration reads
/// its own ([`Grid::spec`], [`Grid::unit_seed`], [`Grid::at_variant`]).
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
    /// Every configuration.
    pub configs: Vec<Configuration>,
    /// The extra axes, slowest first (empty for the thesis grids).
    pub axes: Vec<Axis>,
    /// One per combination of the extra axes' values, in id order.
    pub variants: Vec<Variant>,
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
    read_at(v.clone(), key).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))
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

/// One variant's grid, loaded (what [`Grid::from_table`] assembles).
struct One {
    name: String,
    algorithm: String,
    trials: usize,
    capabilities: Vec<String>,
    variant: Variant,
    configs: Vec<Configuration>,
    map_text: String,
}

impl Grid {
    /// Loads `path` with its includes and the `--set` overrides. Every
    /// error is [`BadInput`](crate::exit::BadInput) (exit status 2).
    pub fn load(path: &Path, sets: &[String]) -> Result<Grid> {
        Self::load_with(path, sets, &[])
    }

    /// Loads `path` with its includes, the `--set` overrides and the
    /// `--sweep` axes. Every error is [`BadInput`](crate::exit::BadInput)
    /// (exit status 2).
    pub fn load_with(path: &Path, sets: &[String], sweeps: &[String]) -> Result<Grid> {
        let load = || {
            let (table, added, origins) = Self::resolve_added(path, sets, sweeps)?;
            let base_dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
            Self::from_table(path, &base_dir, table)
                .map_err(|e| blame_added(e, &added))
                .map_err(|e| name_origin(e, path, &origins))
                .map_err(|e| as_typed(e, sets))
        };
        load().map_err(crate::exit::BadInput::wrap)
    }

    /// The grid file after includes, `--set` and `--sweep`, unchecked.
    #[cfg(test)]
    pub fn resolve(path: &Path, sets: &[String], sweeps: &[String]) -> Result<Table> {
        Ok(Self::resolve_added(path, sets, sweeps)?.0)
    }

    /// The grid file after includes, `--set` and `--sweep`, unchecked, and
    /// the keys the options add to the file (`("--set", key)`, `("--sweep",
    /// key)`: keys the file leaves at their default), and the file (of
    /// `path` and its includes) that holds each single value the options
    /// leave as it is.
    fn resolve_added(
        path: &Path,
        sets: &[String],
        sweeps: &[String],
    ) -> Result<(Table, Added, load::Origins)> {
        let (mut table, mut origins) = load::read_with_origins(path)?;
        // `--set` cannot add a top-level key: say what the file lacks
        // before naming the option.
        for key in ["name", "algorithm", "seed", "trials", "task"] {
            if !sets.is_empty() && !table.contains_key(key) {
                bail!("{}: missing `{key}`", path.display());
            }
        }
        let mut added: Added = apply_overrides(&mut table, sets)?
            .into_iter()
            .map(|k| ("--set", k))
            .collect();
        // A swept key goes into `[grid]`, not to its dotted place: the
        // file's own tables still tell which keys it leaves at default.
        let swept = axes::apply_sweeps(&mut table, sweeps)?;
        // A swept key takes its axis's values: a `--set` of it would be
        // dropped.
        for set in sets {
            let key = set.split_once('=').map_or(set.as_str(), |(k, _)| k).trim();
            let file_axis = match table.get("grid") {
                Some(toml::Value::Table(g)) => g.contains_key(key),
                _ => false,
            };
            if swept.iter().any(|k| k == key) {
                bail!("--set {key} and --sweep {key} name the same key (the --set would be ignored); drop one");
            } else if file_axis && !axes::THESIS_AXES.contains(&key) {
                bail!("--set {key}: the grid file sweeps `{key}` in `[grid]` (the --set would be ignored); give its values with --sweep {key}=v1,v2,…");
            }
        }
        for key in swept {
            if axes::leaf(&table, &key).is_none() {
                added.push(("--sweep", key));
            }
        }
        // Where a value comes from: not from a file if an option gives it
        // (a `--set`, or an axis's values); tables are merged from several.
        let given: Vec<&str> = sets
            .iter()
            .map(|set| set.split_once('=').map_or(set.as_str(), |(k, _)| k).trim())
            .collect();
        let axes_keys: Vec<String> = match table.get("grid") {
            Some(toml::Value::Table(g)) => g.keys().cloned().collect(),
            _ => Vec::new(),
        };
        origins.retain(|k, _| {
            let under = |o: &str| k == o || k.starts_with(&format!("{o}."));
            !given.iter().any(|o| under(o))
                && !axes_keys.iter().any(|o| under(o))
                && axes::leaf(&table, k).is_some_and(|v| !v.is_table())
        });
        Ok((table, added, origins))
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

    /// Loads a resolved grid file: each combination of the extra axes'
    /// values is put into the file and loaded (and checked) as a grid of
    /// its own; their configurations follow one another.
    fn from_table(path: &Path, base_dir: &Path, table: Table) -> Result<Grid> {
        let f = path.display();
        let mut base = table.clone();
        let axes = match base.get_mut("grid") {
            Some(toml::Value::Table(g)) => {
                axes::take(g, &table).map_err(|e| anyhow::anyhow!("{f}: grid: {e}"))?
            }
            _ => Vec::new(),
        };
        // Checked on the whole grid below.
        let expect = base.remove("expect_configs");
        let mut ones = Vec::new();
        for combo in axes::combinations(&axes) {
            let mut t = base.clone();
            for (k, v) in &combo {
                axes::set(&mut t, k, v.clone());
            }
            let mut one = Self::load_one(path, base_dir, t)?;
            one.variant.params = combo;
            ones.push(one);
        }
        let first = &ones[0];
        if let Some(o) = ones.iter().find(|o| o.capabilities != first.capabilities) {
            bail!(
                "{f}: grid: with {} the task has capabilities {}, with {} {}; extra axes must keep the capabilities",
                describe(&first.variant.params),
                first.capabilities.join(", "),
                describe(&o.variant.params),
                o.capabilities.join(", ")
            );
        }
        let mut configs = Vec::new();
        let mut maps: Vec<&str> = Vec::new();
        for (v, o) in ones.iter().enumerate() {
            for c in &o.configs {
                configs.push(Configuration {
                    id: configs.len(),
                    variant: v,
                    ..c.clone()
                });
            }
            if !maps.contains(&o.map_text.as_str()) {
                maps.push(&o.map_text);
            }
        }
        if let Some(expect) = expect {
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
        // The resolved file and the map(s): a grid without extra axes has
        // the hash it always had.
        let resolved_toml = toml::to_string(&table).context("serialising the resolved grid")?;
        let hash = format!(
            "{:016x}",
            fnv1a(&format!("{resolved_toml}\u{0}{}", maps.join("\u{0}")))
        );
        let variants: Vec<Variant> = ones.iter().map(|o| o.variant.clone()).collect();
        let v0 = &variants[0];
        Ok(Grid {
            name: first.name.clone(),
            algorithm: first.algorithm.clone(),
            seed: v0.seed,
            trials: first.trials,
            task: v0.task.clone(),
            capabilities: first.capabilities.clone(),
            algo: v0.algo.clone(),
            deploy: v0.deploy.clone(),
            configs,
            axes,
            resolved_toml,
            hash,
            variants,
        })
    }

    /// The grid with variant `v`'s parameters as its own (what the stages
    /// of `v`'s configurations read); configurations and variants as they
    /// are.
    pub fn at_variant(&self, v: usize) -> Grid {
        let x = &self.variants[v];
        Grid {
            seed: x.seed,
            task: x.task.clone(),
            algo: x.algo.clone(),
            deploy: x.deploy.clone(),
            ..self.clone()
        }
    }

    /// The swept values the variants `group` have in common, and their
    /// configuration count: `pretrain.episodes=1000 (6 configurations)`.
    pub fn describe_variants(&self, group: &[usize]) -> String {
        let common: Vec<(String, toml::Value)> = self.variants[group[0]]
            .params
            .iter()
            .filter(|p| group.iter().all(|&v| self.variants[v].params.contains(p)))
            .cloned()
            .collect();
        let n = self
            .configs
            .iter()
            .filter(|c| group.contains(&c.variant))
            .count();
        format!(
            "{} ({n} configurations)",
            if common.is_empty() {
                "every value of the extra axes".to_string()
            } else {
                describe(&common)
            }
        )
    }

    /// The swept values of configuration `c` (empty without extra axes).
    pub fn params(&self, c: &Configuration) -> &[(String, toml::Value)] {
        &self.variants[c.variant].params
    }

    /// One variant's grid file (no extra axes left, no `expect_configs`).
    fn load_one(path: &Path, base_dir: &Path, table: Table) -> Result<One> {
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
        check_name(&name).map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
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
        let task_error = |e: String| anyhow::anyhow!("{f}: {e}");
        // The map file's text (navigation) is part of the grid's identity.
        let mut map_text = String::new();
        let task = match task_name.as_str() {
            "navigation" => {
                let params: NavigationParams =
                    read_at(toml::Value::Table(task_table), "task").map_err(task_error)?;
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
                let params: ManipulationParams =
                    read_at(toml::Value::Table(task_table), "task").map_err(task_error)?;
                params.validate().map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
                TaskDef::Manipulation { params }
            }
            "scavenger" => {
                let params: ScavengerParams =
                    read_at(toml::Value::Table(task_table), "task").map_err(task_error)?;
                TaskDef::Scavenger { params }
            }
            other => bail!("{f}: unknown task `{other}` (valid: {})", TASKS.join(", ")),
        };
        let shape = task.shape().map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
        let capabilities: Vec<String> = shape.capabilities.iter().map(|s| s.to_string()).collect();
        let n = capabilities.len();

        if algorithm == "dqn" && task_name == "scavenger" {
            // Its done rooms offer only the drives (`Env::legal_actions`),
            // which DQN's update does not read.
            bail!("{f}: the Scavenger Hunt has no DQN grid (thesis §5.4.8: Q-learning only); use algorithm = \"q\"");
        }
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
            #[cfg(feature = "dqn")]
            Algo::Dqn(d) if d.pretrain.random_capabilities == RandomCapabilities::Prior => {
                d.pretrain.random_weights = prior.clone();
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
        Ok(One {
            name,
            algorithm,
            trials,
            capabilities,
            variant: Variant {
                params: Vec::new(),
                seed,
                task,
                algo,
                deploy,
                prior,
            },
            configs,
            map_text,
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

    /// The seed of unit (configuration, trial): from the sweep seed and
    /// the thesis axes only, so configurations that differ only in an
    /// extra axis share their random numbers (docs/grids.md).
    pub fn unit_seed(&self, c: &Configuration, trial: usize) -> u64 {
        let seed = self.variants[c.variant].seed;
        capfarm_method::seed::unit_seed(seed, &self.config_key(c), trial as u64)
    }

    /// The trial spec of configuration `c` (with its variant's parameters).
    pub fn spec(&self, c: &Configuration) -> TrialSpec {
        let v = &self.variants[c.variant];
        TrialSpec {
            estimator: c.estimator,
            exploration: c.exploration,
            init_policy: c.init_policy,
            true_capabilities: c.true_capabilities,
            prior: v.prior.clone(),
            deploy: v.deploy.clone(),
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

/// `deploy.kappa=0.3, pretrain.episodes=1000` (or "the file's values").
pub fn describe(params: &[(String, toml::Value)]) -> String {
    if params.is_empty() {
        return "the file's values".into();
    }
    params
        .iter()
        .map(|(k, v)| format!("{k}={}", axes::text(v)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A grid's `name` names its default results file, `runs/<name>.h5`: it
/// must be one plain file name (no path, no hidden file).
fn check_name(name: &str) -> Result<(), String> {
    let valid = !name.is_empty()
        && !name.starts_with('.')
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'));
    if valid {
        Ok(())
    } else {
        Err(format!(
            "name = {}: a grid name (the default results file is runs/<name>.h5) must be non-empty, of ASCII letters, digits, `_`, `-` and `.`, and not start with `.`",
            toml::Value::String(name.to_string())
        ))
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
    // A value listed twice would run its configurations twice.
    for (name, values) in [
        ("init_policies", &axes.init_policies),
        ("true_capabilities", &axes.true_capabilities),
        ("estimators", &axes.estimators),
        ("explorations", &axes.explorations),
    ] {
        if let Some((_, v)) = values
            .iter()
            .enumerate()
            .find(|(i, v)| values[..*i].contains(v))
        {
            return Err(format!(
                "{name}: the value {} appears twice; list each value once",
                toml::Value::String(v.clone())
            ));
        }
    }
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
                        variant: 0,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn path(grid: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs")
            .join(grid)
    }

    /// A grid without extra axes is hashed as before they existed: the
    /// resolved file as read (untouched) and its map, so results files of
    /// earlier sweeps still resume.
    #[test]
    fn a_grid_without_extra_axes_keeps_its_hash() {
        for grid in [
            "navigation_q.toml",
            "manipulation_q.toml",
            "scavenger_q.toml",
        ] {
            let g = Grid::load(&path(grid), &["trials=2".into()]).unwrap();
            let table = Grid::resolve(&path(grid), &["trials=2".into()], &[]).unwrap();
            let resolved = toml::to_string(&table).unwrap();
            assert_eq!(g.resolved_toml, resolved, "{grid}");
            let map = match &g.task {
                TaskDef::Navigation { params, .. } => {
                    std::fs::read_to_string(path(&params.map)).unwrap()
                }
                _ => String::new(),
            };
            let want = format!("{:016x}", fnv1a(&format!("{resolved}\u{0}{map}")));
            assert_eq!(g.hash, want, "{grid}");
            assert_eq!(g.variants.len(), 1);
            assert!(g.axes.is_empty() && g.configs.iter().all(|c| c.variant == 0));
        }
    }

    #[test]
    fn extra_axes_vary_slowest_with_their_own_parameters() {
        let p = path("navigation_q.toml");
        let plain = Grid::load(&p, &[]).unwrap();
        // `expect_configs` (108) is multiplied by the new axis's values.
        let g = Grid::load_with(&p, &[], &["deploy.kappa=0.3,0.7".into()]).unwrap();
        assert_eq!(g.configs.len(), 2 * plain.configs.len());
        let n = plain.configs.len();
        for (i, c) in g.configs.iter().enumerate() {
            let base = &plain.configs[i % n];
            assert_eq!(c.id, i);
            assert_eq!(c.variant, i / n);
            assert_eq!(g.config_key(c), plain.config_key(base));
            // Common random numbers: the seed ignores the extra axis.
            assert_eq!(g.unit_seed(c, 3), plain.unit_seed(base, 3));
            let kappa = [0.3, 0.7][i / n];
            assert_eq!(g.spec(c).deploy.kappa, kappa);
            assert_eq!(
                g.params(c),
                [("deploy.kappa".into(), toml::Value::Float(kappa))]
            );
        }
        assert_ne!(g.hash, plain.hash);
        // The same axis written in the file is the same grid.
        let mut t = Grid::resolve(&p, &["expect_configs=216".into()], &[]).unwrap();
        t["grid"].as_table_mut().unwrap().insert(
            "deploy.kappa".into(),
            toml::Value::Array(vec![toml::Value::Float(0.3), toml::Value::Float(0.7)]),
        );
        let written = Grid::from_resolved(&p, &toml::to_string(&t).unwrap(), &path("")).unwrap();
        assert_eq!(written.hash, g.hash);
        assert_eq!(written.configs, g.configs);
    }
}
