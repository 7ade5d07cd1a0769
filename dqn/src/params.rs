//! The DQN's hyperparameters (thesis §5.2.2, §5.3.6; Stable-Baselines3's
//! names and documented defaults where the thesis is silent, docs/dqn.md)
//! and the network's shape.

use capfarm_method::params::{BeliefPolicy, Estimator, Exploration, InitPolicy};
use capfarm_tasks::ranges::{check, check_int, Range};
use capfarm_tasks::{Env, ParamError};
use serde::{Deserialize, Serialize};

/// The largest hidden layer.
const MAX_LAYER: usize = 65_536;
/// The longest `train_freq` and `target_update_interval`, in steps (as
/// many as a network's longest pre-training).
const MAX_INTERVAL: u64 = 1_000_000_000;
/// Valid gradient-norm clips: positive and finite.
const MAX_GRAD_NORM: Range = Range::open_closed(0.0, 1e6);

/// Arithmetic of the network's matrix products.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// fp32 throughout (the default; what SB3 does).
    #[default]
    F32,
    /// The matrix products in bfloat16 (oneDNN's AMX kernels), weights,
    /// gradients, Adam and the loss in fp32 (as torch's CPU autocast does).
    /// Its numeric difference is stated in docs/dqn.md.
    Bf16,
}

/// Network and learner hyperparameters: one section of a grid file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DqnParams {
    /// Hidden layer sizes: `[64, 64, 64]` navigation (§5.2.2), `[1024,
    /// 1024]` manipulation (§5.3.6).
    pub hidden: Vec<usize>,
    /// Adam's learning rate: 1e-3 (thesis; SB3's default is 1e-4).
    pub learning_rate: f64,
    /// Discount γ: 0.99 navigation, 0.7 manipulation (thesis).
    pub gamma: f64,
    /// Minibatch size: 2048 (thesis; SB3's default is 32).
    pub batch_size: usize,
    /// Replay capacity in transitions: SB3 default 1,000,000.
    pub buffer_size: usize,
    /// Env steps of uniformly random actions before learning: SB3 ≥ 2.0
    /// default 100.
    pub learning_starts: u64,
    /// Env steps between gradient phases: SB3 default 4.
    pub train_freq: u64,
    /// Gradient steps per phase: SB3 default 1.
    pub gradient_steps: usize,
    /// Env steps between target-network syncs: SB3 default 10,000.
    pub target_update_interval: u64,
    /// SB3's `tau`: target ← (1 − polyak)·target + polyak·online; SB3
    /// default 1.0 (a hard copy).
    pub polyak: f64,
    /// Gradient-norm clipping: SB3 default 10.
    pub max_grad_norm: f64,
    /// ε at the start: 0.8 (thesis; SB3's default is 1.0).
    pub exploration_initial_eps: f64,
    /// ε from `exploration_fraction` of the run on: 0 (thesis; SB3's default
    /// is 0.05).
    pub exploration_final_eps: f64,
    /// Fraction of the run over which ε falls linearly: 0.85 navigation, 0.8
    /// manipulation (thesis; SB3's default is 0.1).
    pub exploration_fraction: f64,
    /// fp32 (default) or bf16 matrix products.
    #[serde(default)]
    pub precision: Precision,
}

impl DqnParams {
    /// The thesis's navigation learner (§5.2.2), SB3 defaults elsewhere.
    pub fn navigation() -> Self {
        DqnParams {
            hidden: vec![64, 64, 64],
            learning_rate: 1e-3,
            gamma: 0.99,
            batch_size: 2048,
            buffer_size: 1_000_000,
            learning_starts: 100,
            train_freq: 4,
            gradient_steps: 1,
            target_update_interval: 10_000,
            polyak: 1.0,
            max_grad_norm: 10.0,
            exploration_initial_eps: 0.8,
            exploration_final_eps: 0.0,
            exploration_fraction: 0.85,
            precision: Precision::F32,
        }
    }

    /// The thesis's manipulation learner (§5.3.6), SB3 defaults elsewhere.
    pub fn manipulation() -> Self {
        DqnParams {
            hidden: vec![1024, 1024],
            gamma: 0.7,
            exploration_fraction: 0.8,
            ..Self::navigation()
        }
    }

    /// Checks every value against its valid range; the first bad one is
    /// the error (one line: `<section>.<key> = value` and what would be
    /// valid), in the one error type of parameter checking.
    pub fn validate(&self, section: &str) -> Result<(), ParamError> {
        let key = |k: &str| format!("{section}.{k}");
        if self.hidden.is_empty() || !self.hidden.iter().all(|&h| (1..=MAX_LAYER).contains(&h)) {
            return Err(ParamError::Invalid(format!(
                "{} = {:?}: must be a non-empty list of layer sizes in 1..={MAX_LAYER}",
                key("hidden"),
                self.hidden
            )));
        }
        check(
            &key("learning_rate"),
            self.learning_rate,
            Range::LEARNING_RATE,
        )?;
        check(&key("gamma"), self.gamma, Range::PROBABILITY)?;
        check_int(&key("batch_size"), self.batch_size as u64, 1, 1 << 20)?;
        check_int(&key("buffer_size"), self.buffer_size as u64, 1, 1 << 30)?;
        check_int(
            &key("learning_starts"),
            self.learning_starts,
            0,
            MAX_INTERVAL,
        )?;
        check_int(&key("train_freq"), self.train_freq, 1, MAX_INTERVAL)?;
        check_int(&key("gradient_steps"), self.gradient_steps as u64, 1, 1000)?;
        check_int(
            &key("target_update_interval"),
            self.target_update_interval,
            1,
            MAX_INTERVAL,
        )?;
        check(&key("polyak"), self.polyak, Range::LEARNING_RATE)?;
        check(&key("max_grad_norm"), self.max_grad_norm, MAX_GRAD_NORM)?;
        for (k, v) in [
            ("exploration_initial_eps", self.exploration_initial_eps),
            ("exploration_final_eps", self.exploration_final_eps),
            ("exploration_fraction", self.exploration_fraction),
        ] {
            check(&key(k), v, Range::PROBABILITY)?;
        }
        Ok(())
    }

    /// Whether a stage of `steps` environment steps trains at all and
    /// syncs its target at least once ([`crate::learn::Learner::observe`]: a
    /// gradient step at every multiple of `train_freq` above
    /// `learning_starts`, a sync at every multiple of
    /// `target_update_interval`); the error names the key and the budget.
    /// Else the stage's network would stay at its random start, or learn
    /// against a random target throughout, with nothing said.
    pub fn check_budget(&self, section: &str, budget: &str, steps: u64) -> Result<(), ParamError> {
        let first_update = (self.learning_starts / self.train_freq + 1) * self.train_freq;
        if first_update > steps {
            return Err(ParamError::Invalid(format!(
                "{section}.learning_starts = {}, {section}.train_freq = {}: the first gradient step would be at step {first_update}, after the {steps} steps of {budget}; lower them",
                self.learning_starts, self.train_freq
            )));
        }
        if self.target_update_interval > steps {
            return Err(ParamError::Invalid(format!(
                "{section}.target_update_interval = {}: must be at most {budget} = {steps}, else the target network is never synced",
                self.target_update_interval
            )));
        }
        Ok(())
    }
}

/// The network's shape: `inputs` = the task's observation features
/// ([`Env::n_features`], one-hot), ReLU hidden layers, one Q per action.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetShape {
    /// Input features.
    pub inputs: usize,
    /// Hidden layer sizes.
    pub hidden: Vec<usize>,
    /// Actions.
    pub outputs: usize,
}

impl NetShape {
    /// The shape for `env`'s features and actions.
    pub fn of<E: Env>(env: &E, hidden: &[usize]) -> Self {
        NetShape {
            inputs: env.n_features(),
            hidden: hidden.to_vec(),
            outputs: env.n_actions(),
        }
    }

    /// `(in, out)` of every layer, input to output.
    pub fn layers(&self) -> Vec<(usize, usize)> {
        let mut sizes = vec![self.inputs];
        sizes.extend(&self.hidden);
        sizes.push(self.outputs);
        sizes.windows(2).map(|w| (w[0], w[1])).collect()
    }

    /// Number of `f32` in the flat weights: `Σ in·out + out` over layers.
    pub fn n_params(&self) -> usize {
        self.layers().iter().map(|&(i, o)| i * o + o).sum()
    }
}

/// Deployment parameters of a DQN trial (thesis §5.2.2, §5.3.6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DqnDeployParams {
    /// Env steps per trial: 350,000 navigation, 200,000 manipulation. The
    /// step budget ends the last episode (docs/dqn.md).
    pub steps: u64,
    /// The online learner (the pre-training's lr and γ; ε 0.8 → 0 over
    /// `exploration_fraction` of the trial's steps).
    pub learner: DqnParams,
    /// Batch length `l` of Algorithm 2 (4).
    pub batch_len: usize,
    /// κ of Algorithm 3 (0.5).
    pub kappa: f64,
    /// κ_pre of Algorithm 3 (0.5).
    pub kappa_pre: f64,
    /// Thresholds `d_i`, one per capability (0.5).
    pub thresholds: Vec<f64>,
    /// Deterministic (4.11) or stochastic (4.12) estimates.
    pub belief: BeliefPolicy,
    /// Mask exploitation by the estimates (default off).
    pub mask_exploitation: bool,
    /// Learning-progress intervals of the metrics (20), formed by steps
    /// (docs/dqn.md).
    pub intervals: usize,
}

/// Everything one DQN deployment configuration needs (seed aside).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DqnTrialSpec {
    /// Estimation strategy (the thesis's DQN grids: EST-Policy).
    pub estimator: Estimator,
    /// Exploration strategy.
    pub exploration: Exploration,
    /// Initial policy: whose pre-trained weights the online net starts from.
    pub init_policy: InitPolicy,
    /// The collaborator's true capabilities (a mask).
    pub true_capabilities: u32,
    /// Prior `Pr(k)` over the `2^n` combinations, indexed by mask.
    pub prior: Vec<f64>,
    /// Deployment parameters.
    pub deploy: DqnDeployParams,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_count_weights_and_biases() {
        let s = NetShape {
            inputs: 10,
            hidden: vec![4, 3],
            outputs: 2,
        };
        assert_eq!(s.layers(), vec![(10, 4), (4, 3), (3, 2)]);
        assert_eq!(s.n_params(), 10 * 4 + 4 + 4 * 3 + 3 + 3 * 2 + 2);
    }

    #[test]
    fn validation_names_the_bad_key_and_its_valid_range_on_one_line() {
        assert!(DqnParams::navigation().validate("pretrain.dqn").is_ok());
        assert!(DqnParams::manipulation().validate("dqn").is_ok());
        for (p, line) in [
            (
                DqnParams {
                    gamma: 1.5,
                    ..DqnParams::manipulation()
                },
                "pretrain.dqn.gamma = 1.5: must be in [0, 1]",
            ),
            (
                DqnParams {
                    batch_size: 0,
                    ..DqnParams::manipulation()
                },
                "pretrain.dqn.batch_size = 0: must be an integer in 1..=1048576",
            ),
            (
                DqnParams {
                    hidden: vec![],
                    ..DqnParams::manipulation()
                },
                "pretrain.dqn.hidden = []: must be a non-empty list of layer sizes in 1..=65536",
            ),
            (
                DqnParams {
                    max_grad_norm: f64::INFINITY,
                    ..DqnParams::manipulation()
                },
                "pretrain.dqn.max_grad_norm = inf: must be in (0, 1000000]",
            ),
            (
                DqnParams {
                    exploration_fraction: f64::NAN,
                    ..DqnParams::manipulation()
                },
                "pretrain.dqn.exploration_fraction = NaN: must be in [0, 1]",
            ),
        ] {
            assert_eq!(p.validate("pretrain.dqn").unwrap_err().to_string(), line);
        }
    }
}
