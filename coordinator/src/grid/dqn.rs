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

use super::{Algo, Configuration};
use anyhow::Result;
use capfarm_method::{BeliefPolicy, DeployParams, Estimator, KappaDecay};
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
}

/// `[deploy]` of a DQN grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DqnDeploy {
    /// Env steps per trial (the last episode is cut by the budget).
    pub steps: u64,
    /// κ of Algorithm 3.
    pub kappa: f64,
    /// κ_pre of Algorithm 3.
    pub kappa_pre: f64,
    /// Softmax temperature τ of `π*` (eq. 2.16).
    pub tau: f64,
    /// Batch length `l` of Algorithm 2.
    pub batch_len: usize,
    /// Thresholds `d_i` (eq. 4.11).
    pub thresholds: Vec<f64>,
    /// Deterministic (4.11) or stochastic (4.12) estimates.
    pub belief: BeliefPolicy,
    /// Mask exploitation by the estimates.
    pub mask_exploitation: bool,
    /// Learning-progress intervals of the metrics.
    pub intervals: usize,
}

fn check_steps(what: &str, steps: u64, max: u64) -> Result<(), String> {
    if !(1..=max).contains(&steps) {
        return Err(format!("{what} = {steps}: must be in 1..={max}"));
    }
    Ok(())
}

fn deploy_params(d: &DqnDeploy, lr: f64, gamma: f64, eps: (f64, f64)) -> DeployParams {
    DeployParams {
        episodes: d.steps as usize,
        alpha: lr as f32,
        gamma: gamma as f32,
        epsilon_start: eps.0,
        epsilon_end: eps.1,
        kappa: d.kappa,
        kappa_pre: d.kappa_pre,
        // capfarm_dqn keeps κ constant (as the thesis's experiments).
        kappa_decay: KappaDecay::None,
        tau: d.tau,
        batch_len: d.batch_len,
        thresholds: d.thresholds.clone(),
        belief: d.belief,
        mask_exploitation: d.mask_exploitation,
        intervals: d.intervals,
    }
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
    learner
        .validate("dqn")
        .map_err(|e| anyhow::anyhow!("{f}: {e}"))?;
    let pretrain: DqnPretrain = section(table, "pretrain", path)?;
    check_steps("steps", pretrain.steps, MAX_PRETRAIN_STEPS)
        .map_err(|e| anyhow::anyhow!("{f}: pretrain.{e}"))?;
    let deploy: DqnDeploy = section(table, "deploy", path)?;
    check_steps("steps", deploy.steps, MAX_DEPLOY_STEPS)
        .map_err(|e| anyhow::anyhow!("{f}: deploy.{e}"))?;
    if deploy.intervals as u64 > deploy.steps {
        anyhow::bail!(
            "{f}: deploy.intervals = {}: must be in 1..={} (deploy.steps)",
            deploy.intervals,
            deploy.steps
        );
    }
    let params = deploy_params(
        &deploy,
        learner.learning_rate,
        learner.gamma,
        (
            learner.exploration_initial_eps,
            learner.exploration_final_eps,
        ),
    );
    let grid = DqnGrid {
        learner,
        pretrain,
        deploy_steps: deploy.steps,
    };
    Ok((Algo::Dqn(grid), params))
}
