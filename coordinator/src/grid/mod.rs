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
mod variant;

pub use axes::{text as value_text, Axis};

use blame::{as_typed, blame_options, count_range, in_file, name_origin, read_at, Added};
#[cfg(feature = "dqn")]
pub use dqn::DqnGrid;
pub use load::{apply_overrides, nearest};

use anyhow::{bail, Context, Result};
use capfarm_method::seed::fnv1a;
use capfarm_method::{
    DeployParams, Estimator, Exploration, InitPolicy, PretrainParams, SamplingParams, TrialSpec,
};
use capfarm_tasks::TaskDef;
use serde::de::DeserializeOwned;
use std::path::Path;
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

pub(super) fn section<T: DeserializeOwned>(t: &Table, key: &str, file: &Path) -> Result<T> {
    let v = t
        .get(key)
        .with_context(|| format!("{}: missing `{key}`", file.display()))?;
    read_at(v, key).map_err(in_file(file))
}

/// The key of a `--set` / `--sweep` argument (`deploy.kappa` of
/// `deploy.kappa=0.5`).
fn option_key(arg: &str) -> &str {
    arg.split_once('=').map_or(arg, |(k, _)| k).trim()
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
            let given: Added = sets
                .iter()
                .map(|s| ("--set", option_key(s).to_string()))
                .chain(
                    sweeps
                        .iter()
                        .map(|s| ("--sweep", option_key(s).to_string())),
                )
                .collect();
            Self::from_table(path, &base_dir, table)
                .map_err(|e| blame_options(e, path, &given, &added))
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
            let key = option_key(set);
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
        let given: Vec<&str> = sets.iter().map(|set| option_key(set)).collect();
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
            let mut one = Self::load_one(path, base_dir, t.clone())
                .map_err(|e| count_range(e, &t, |t| Self::load_one(path, base_dir, t).err()))?;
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

    /// Unit (configuration id `config`, trial): its id and seed.
    pub fn unit(&self, config: usize, trial: usize) -> capfarm_cluster::UnitId {
        capfarm_cluster::UnitId {
            unit: capfarm_cluster::UnitId::number(config, trial, self.trials),
            config: config as u32,
            trial: trial as u32,
            seed: self.unit_seed(&self.configs[config], trial),
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn path(grid: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs")
            .join(grid)
    }

    /// `[pretrain.prior]` is checked like `[prior]`, names its own key, and
    /// is read only where π*(random) draws its collaborators from a prior.
    #[test]
    fn the_pre_training_prior_is_checked_and_needs_prior_collaborators() {
        let low = path("navigation_q_lowprior.toml");
        let err = |sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            match Grid::load(&low, &sets) {
                Ok(_) => panic!("{sets:?} was accepted"),
                Err(e) => format!("{e:#}"),
            }
        };
        let e = err(&["pretrain.random_capabilities=uniform"]);
        assert!(
            e.contains("pretrain.prior is read only with pretrain.random_capabilities = \"prior\""),
            "{e}"
        );
        let e = err(&["pretrain.prior.01=0.0"]);
        assert!(
            e.contains("pretrain.prior.\"01\" = 0: a prior weight must be positive"),
            "{e}"
        );
        let e = err(&["pretrain.prior.12=0.5"]);
        assert!(
            e.contains("pretrain.prior: `12` is not a capability combination"),
            "{e}"
        );
        // The deployment keeps its own prior, the pre-training its own.
        let g = Grid::load(&low, &[]).unwrap();
        let (pretrain, _) = g.variants[0].algo.tabular().expect("a tabular grid");
        let w = &pretrain.random_weights;
        assert!((w[0b11] - 0.8 / 0.98).abs() < 1e-12, "{w:?}");
        assert!((g.variants[0].prior[0b00] - 0.7 / 1.0).abs() < 1e-12);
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
