//! The sections of a DQN grid (`algorithm = "dqn"`, thesis §5.2.2 and
//! §5.3.6 "DQN Implementation"):
//!
//! * `[dqn]`: the network and learner (`capfarm_dqn::DqnParams`), used by
//!   pre-training and deployment alike (the thesis gives both stages the
//!   same ε schedule and no separate deployment learning rate or γ);
//! * `[pretrain]`: `steps`, env steps per pre-trained network (`2^n`
//!   combinations and `random`);
//! * `[deploy]`: `steps`, the step budget of a trial, and the estimation
//!   and exploration parameters of Algorithms 2 and 3 (as for Q-learning).
//!
//! No `[sampling]`: DQN grids use EST-Policy only, which needs only
//! `π*(a|s,k)`. The deployment parameters are carried in the method's
//! `DeployParams` with `episodes` = the step budget: the most episodes a
//! trial can have (each takes at least one step), which is the results
//! file's room; a trial's own count is its `episodes` entry
//! (docs/results.md).

// Without the `dqn` feature only the refusal is used.
#![cfg_attr(not(feature = "dqn"), allow(dead_code, unused_imports))]

use super::blame::in_file;
use super::{Algo, Configuration};
use anyhow::Result;
use capfarm_method::{DeployParams, Estimator, RandomCapabilities};
#[cfg(feature = "dqn")]
use capfarm_tasks::ranges::check_int;
use capfarm_tasks::ParamError;
use serde::{Deserialize, Serialize};
use std::path::Path;
use toml::Table;

/// The most deployment steps a trial may have: the results file has a
/// row of this many episodes per trial.
pub const MAX_DEPLOY_STEPS: u64 = 50_000_000;
/// The most pre-training steps per network.
pub const MAX_PRETRAIN_STEPS: u64 = 1_000_000_000;

/// `[pretrain]` of a DQN grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DqnPretrain {
    /// Env steps per pre-trained network.
    pub steps: u64,
    /// The collaborators of `π*(random)`: `"uniform"` over the combinations
    /// (the default) or `"prior"` (drawn from `[pretrain.prior]`, else
    /// `[prior]`), as for
    /// Q-learning (docs/method.md, docs/dqn.md).
    #[serde(default, skip_serializing_if = "RandomCapabilities::is_uniform")]
    pub random_capabilities: RandomCapabilities,
    /// With `"prior"`: the normalised prior weights by combination mask,
    /// filled in by the grid loader (not read from the file; in the key).
    #[serde(skip_deserializing, skip_serializing_if = "Vec::is_empty")]
    pub random_weights: Vec<f64>,
}

#[cfg(feature = "dqn")]
/// The keys of a tabular `[deploy]` that a DQN grid takes from elsewhere:
/// the budget is `steps`, and α, γ and ε are the learner's (`[dqn]`).
const NOT_DQN_DEPLOY_KEYS: [&str; 6] = [
    "episodes",
    "alpha",
    "gamma",
    "epsilon_start",
    "epsilon_end",
    "kappa_decay",
];

/// `[deploy]` of a DQN grid as the method's `DeployParams` (one set of
/// estimation and exploration keys, range-checked like Q-learning's):
/// `episodes` = the step budget, α, γ and ε from the learner, κ constant
/// (as in the thesis's experiments). Returns the budget beside it.
#[cfg(feature = "dqn")]
fn deploy_params(
    table: &Table,
    learner: &capfarm_dqn::DqnParams,
    path: &Path,
) -> Result<(u64, DeployParams)> {
    use super::section;
    use toml::Value;
    let f = path.display();
    let mut deploy = match table.get("deploy") {
        Some(Value::Table(t)) => t.clone(),
        _ => anyhow::bail!("{f}: missing `deploy` (a table with `steps` and the estimation keys)"),
    };
    if let Some(k) = NOT_DQN_DEPLOY_KEYS
        .iter()
        .find(|k| deploy.contains_key(**k))
    {
        anyhow::bail!(
            "{f}: in `deploy`: `{k}` is not a key of DQN grids (the budget is `deploy.steps`; α, γ and ε are `[dqn]`'s; κ is constant)"
        );
    }
    let steps = match deploy.remove("steps") {
        Some(Value::Integer(n)) if n >= 0 => n as u64,
        Some(v) => {
            anyhow::bail!("{f}: deploy.steps = {v}: must be an integer in 1..={MAX_DEPLOY_STEPS}")
        }
        None => anyhow::bail!("{f}: in `deploy`: missing field `steps`"),
    };
    check_int("deploy.steps", steps, 1, MAX_DEPLOY_STEPS).map_err(in_file(path))?;
    for (k, v) in [
        ("episodes", Value::Integer(steps as i64)),
        ("alpha", Value::Float(learner.learning_rate)),
        ("gamma", Value::Float(learner.gamma)),
        (
            "epsilon_start",
            Value::Float(learner.exploration_initial_eps),
        ),
        ("epsilon_end", Value::Float(learner.exploration_final_eps)),
        (
            "kappa_decay",
            Table::from_iter([("kind".to_string(), Value::String("none".into()))]).into(),
        ),
    ] {
        deploy.insert(k.into(), v);
    }
    let params: DeployParams = section(
        &Table::from_iter([("deploy".into(), deploy.into())]),
        "deploy",
        path,
    )?;
    // Each interval needs at least one step.
    if !(1..=steps).contains(&(params.intervals as u64)) {
        let e = format!(
            "deploy.intervals = {}: must be an integer in 1..={steps} (deploy.steps)",
            params.intervals
        );
        return Err(in_file(path)(ParamError::from(e)));
    }
    Ok((steps, params))
}

/// DQN grids estimate with EST-Policy only (thesis §5.2.2: "We tested all
/// combinations of {EST-Policy} × {RL(normal), RLC, RLC-Policy}").
pub fn check_estimators(configs: &[Configuration]) -> Result<(), String> {
    match configs.iter().find(|c| c.estimator != Estimator::Policy) {
        Some(c) => Err(format!(
            "estimators: `{}` is not available with DQN (valid: policy; EST-Action and EST-State-Policy need sampled tables, which DQN grids do not compute)",
            c.estimator.name()
        )),
        None => Ok(()),
    }
}

#[cfg(not(feature = "dqn"))]
pub fn load(_: &Table, path: &Path) -> Result<(Algo, DeployParams)> {
    anyhow::bail!("{}: {}", path.display(), capfarm_worker::NO_DQN)
}

/// A DQN grid's stage parameters (feature `dqn`).
#[cfg(feature = "dqn")]
#[derive(Debug, Clone, PartialEq)]
pub struct DqnGrid {
    /// `[dqn]`: network and learner of both stages.
    pub learner: capfarm_dqn::DqnParams,
    /// `[pretrain]`.
    pub pretrain: DqnPretrain,
    /// `[deploy].steps`.
    pub deploy_steps: u64,
}

#[cfg(feature = "dqn")]
pub fn load(table: &Table, path: &Path) -> Result<(Algo, DeployParams)> {
    use super::section;
    let f = path.display();
    if table.contains_key("sampling") {
        anyhow::bail!(
            "{f}: `sampling` is not a section of DQN grids (EST-Policy needs no sampled tables); remove it"
        );
    }
    let learner: capfarm_dqn::DqnParams = section(table, "dqn", path)?;
    learner.validate("dqn").map_err(in_file(path))?;
    let pretrain: DqnPretrain = section(table, "pretrain", path)?;
    check_int("pretrain.steps", pretrain.steps, 1, MAX_PRETRAIN_STEPS).map_err(in_file(path))?;
    let (deploy_steps, params) = deploy_params(table, &learner, path)?;
    for (budget, steps) in [
        ("pretrain.steps", pretrain.steps),
        ("deploy.steps", deploy_steps),
    ] {
        learner
            .check_budget("dqn", budget, steps)
            .map_err(in_file(path))?;
    }
    let grid = DqnGrid {
        learner,
        pretrain,
        deploy_steps,
    };
    Ok((Algo::Dqn(grid), params))
}
