//! One variant's grid file, read and checked: the top-level keys, the
//! task and its parameters, the algorithm's stages, the deployment, the
//! prior and the thesis axes of `[grid]`, expanded into configurations
//! (the order: [`super`]'s docs). What the extra axes vary is already
//! substituted ([`super::axes`]).

use super::blame::{in_file, read_at};
use super::{
    combination_name, dqn, nearest, parse_combination, section, Algo, Configuration, Grid, Variant,
    ALGORITHMS, MAX_TRIALS, TASKS,
};
use anyhow::{bail, Context, Result};
use capfarm_method::{
    DeployParams, Estimator, Exploration, InitPolicy, PretrainParams, RandomCapabilities,
    SamplingParams,
};
use capfarm_tasks::manipulation::ManipulationParams;
use capfarm_tasks::navigation::{NavigationMap, NavigationParams};
use capfarm_tasks::scavenger::ScavengerParams;
use capfarm_tasks::TaskDef;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use toml::Table;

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

/// One variant's grid, loaded (what [`Grid::from_table`] assembles).
/// One variant's grid, loaded (what [`Grid::from_resolved`] assembles).
pub(super) struct One {
    pub(super) name: String,
    pub(super) algorithm: String,
    pub(super) trials: usize,
    pub(super) capabilities: Vec<String>,
    pub(super) variant: Variant,
    pub(super) configs: Vec<Configuration>,
    pub(super) map_text: String,
}

impl Grid {
    /// One variant's grid file (no extra axes left, no `expect_configs`).
    pub(super) fn load_one(path: &Path, base_dir: &Path, mut table: Table) -> Result<One> {
        let f = path.display();
        let pretrain_prior = take_pretrain_prior(&mut table, path)?;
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
                "{f}: algorithm = {}: unknown algorithm (valid: {})",
                toml::Value::String(algorithm.clone()),
                ALGORITHMS.join(", ")
            );
        }
        let seed: u64 = section(&table, "seed", path)?;
        let trials: usize = section(&table, "trials", path)?;
        capfarm_tasks::ranges::check_int("trials", trials as u64, 1, MAX_TRIALS)
            .map_err(in_file(path))?;
        let mut task_table: Table = section(&table, "task", path)?;
        let task_name = match task_table.remove("name") {
            Some(toml::Value::String(s)) => s,
            other => bail!(
                "{f}: task.name{}: must name the task (valid: {})",
                other.map_or(String::new(), |v| format!(" = {v}")),
                TASKS.join(", ")
            ),
        };
        // The map file's text (navigation) is part of the grid's identity.
        let mut map_text = String::new();
        let task = match task_name.as_str() {
            "navigation" => {
                let params: NavigationParams =
                    read_at(&toml::Value::Table(task_table), "task").map_err(in_file(path))?;
                params.validate().map_err(in_file(path))?;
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
                    read_at(&toml::Value::Table(task_table), "task").map_err(in_file(path))?;
                params.validate().map_err(in_file(path))?;
                TaskDef::Manipulation { params }
            }
            "scavenger" => {
                let params: ScavengerParams =
                    read_at(&toml::Value::Table(task_table), "task").map_err(in_file(path))?;
                params.validate().map_err(in_file(path))?;
                TaskDef::Scavenger { params }
            }
            other => bail!(
                "{f}: task.name = {}: unknown task (valid: {})",
                toml::Value::String(other.into()),
                TASKS.join(", ")
            ),
        };
        let shape = task.shape().map_err(in_file(path))?;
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
            let sampling: SamplingParams = section(&table, "sampling", path)?;
            let deploy: DeployParams = section(&table, "deploy", path)?;
            (Algo::Q { pretrain, sampling }, deploy)
        };
        // Declared ranges (docs/reliability.md). A DQN grid's own
        // parameters are checked by its loader (grid/dqn.rs).
        if let Some((pretrain, _)) = algo.tabular() {
            pretrain.validate().map_err(in_file(path))?;
        }
        deploy.validate(n).map_err(in_file(path))?;

        let prior_map: BTreeMap<String, f64> = section(&table, "prior", path)?;
        let prior = prior_weights(&prior_map, &capabilities, "prior")
            .map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
        // `π*(random)` may draw its collaborators from a prior: the
        // pre-training's own `[pretrain.prior]`, else the grid's `[prior]`.
        let mut algo = algo;
        let (collaborators, weights) = match &mut algo {
            Algo::Q { pretrain, .. } => {
                (pretrain.random_capabilities, &mut pretrain.random_weights)
            }
            #[cfg(feature = "dqn")]
            Algo::Dqn(d) => (
                d.pretrain.random_capabilities,
                &mut d.pretrain.random_weights,
            ),
        };
        match (collaborators, pretrain_prior) {
            (RandomCapabilities::Prior, Some(own)) => {
                *weights = prior_weights(&own, &capabilities, "pretrain.prior")
                    .map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
            }
            (RandomCapabilities::Prior, None) => *weights = prior.clone(),
            (RandomCapabilities::Uniform, Some(_)) => bail!(
                "{f}: pretrain.prior is read only with pretrain.random_capabilities = \"prior\" (this grid has \"uniform\"); set it to \"prior\" or remove pretrain.prior"
            ),
            (RandomCapabilities::Uniform, None) => {}
        }

        let axes: Axes = section(&table, "grid", path)?;
        let configs = expand(&axes, &capabilities).map_err(|e| anyhow::anyhow!("{f}: grid.{e}"))?;
        if algorithm == "dqn" {
            dqn::check_estimators(&configs).map_err(|e| anyhow::anyhow!("{f}: grid.{e}"))?;
        }
        if let Some((_, sampling)) = algo.tabular() {
            // `sampling.episodes = 0` is "no sampling stage" (thesis §5.4.8:
            // EST-Policy needs only π*); it is valid only where no
            // estimator reads the sampled distributions.
            let needs = configs.iter().any(|c| c.estimator != Estimator::Policy);
            sampling.validate(needs).map_err(in_file(path))?;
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
        .map(|s| Estimator::parse(s).map_err(|e| format!("estimators: {e}")))
        .collect::<Result<Vec<_>, _>>()?;
    let expls = axes
        .explorations
        .iter()
        .map(|s| Exploration::parse(s).map_err(|e| format!("explorations: {e}")))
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
        let empty = [
            ("init_policies", inits.is_empty()),
            ("true_capabilities", truths.is_empty()),
            ("estimators", ests.is_empty()),
            ("explorations", expls.is_empty()),
        ]
        .into_iter()
        .find_map(|(name, empty)| empty.then_some(name))
        .expect("a product of non-empty axes is not empty");
        return Err(format!(
            "{empty}: the axis is empty, so the grid expands to no configuration; list one value or more"
        ));
    }
    Ok(out)
}

/// Takes `[pretrain.prior]` out of the grid table (the pre-training
/// parameters have no such field: the loader turns it into
/// `random_weights`).
fn take_pretrain_prior(table: &mut Table, path: &Path) -> Result<Option<BTreeMap<String, f64>>> {
    let Some(toml::Value::Table(pretrain)) = table.get_mut("pretrain") else {
        return Ok(None);
    };
    match pretrain.remove("prior") {
        None => Ok(None),
        Some(v) => read_at(&v, "pretrain.prior")
            .map(Some)
            .map_err(in_file(path)),
    }
}

/// A prior table (`[prior]` or `[pretrain.prior]`, named `key` in errors):
/// one positive, finite weight per combination, all `2^n` listed,
/// normalised to sum to 1 and indexed by combination mask.
fn prior_weights(
    map: &BTreeMap<String, f64>,
    capabilities: &[String],
    key: &str,
) -> Result<Vec<f64>, String> {
    let n = capabilities.len();
    let mut prior = vec![f64::NAN; 1 << n];
    for (k, p) in map {
        let mask = parse_combination(k, capabilities).map_err(|e| format!("{key}: {e}"))?;
        if !(*p > 0.0 && p.is_finite()) {
            return Err(format!(
                "{key}.\"{k}\" = {p}: a prior weight must be positive and finite"
            ));
        }
        prior[mask as usize] = *p;
    }
    if let Some(m) = prior.iter().position(|p| p.is_nan()) {
        return Err(format!(
            "{key}: combination \"{}\" is missing (list all {} combinations)",
            combination_name(m as u32, n),
            1 << n
        ));
    }
    // The thesis's prior (0.8 and 3 × 0.06) sums to 0.98: the values are
    // weights, normalised here (the posterior is the same).
    let total: f64 = prior.iter().sum();
    if !total.is_finite() {
        return Err(format!(
            "{key}: the weights sum to {total}; use weights whose sum is finite (e.g. probabilities)"
        ));
    }
    prior.iter_mut().for_each(|p| *p /= total);
    Ok(prior)
}
