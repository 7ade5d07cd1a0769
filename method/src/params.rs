//! The parameters of pre-training, sampling and deployment (thesis §5.2.2),
//! exactly as the grid files under `configs/` spell them.

use serde::{Deserialize, Serialize};

/// Capability estimation strategy (thesis §4.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Estimator {
    /// EST-Action, eq. (4.3).
    Action,
    /// EST-State-Policy, eq. (4.6).
    StatePolicy,
    /// EST-Policy, eq. (4.10).
    Policy,
}

/// Exploration strategy (thesis §4.5.6, Algorithm 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Exploration {
    /// Plain ε-greedy, "RL (normal)".
    Rl,
    /// Capability-guided: explore among enabled actions with probability κ.
    Rlc,
    /// RLC plus the pre-trained policy of the current estimate.
    RlcPolicy,
}

macro_rules! names {
    ($t:ty { $($v:ident => $s:literal),* $(,)? }) => {
        impl $t {
            /// Every value, in grid order.
            pub const ALL: &'static [$t] = &[$(<$t>::$v),*];
            /// The name used in grid files, results and output.
            pub fn name(self) -> &'static str {
                match self { $(<$t>::$v => $s),* }
            }
            /// Parses a name; the error lists the valid ones.
            pub fn parse(s: &str) -> Result<Self, String> {
                match s {
                    $($s => Ok(<$t>::$v),)*
                    _ => Err(format!("unknown {} `{s}` (valid: {})", stringify!($t).to_lowercase(),
                                     [$($s),*].join(", "))),
                }
            }
        }
    };
}
names!(Estimator { Action => "action", StatePolicy => "state_policy", Policy => "policy" });
names!(Exploration { Rl => "rl", Rlc => "rlc", RlcPolicy => "rlc_policy" });

/// The initial policy of deployment: a copy of one pre-trained Q-table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum InitPolicy {
    /// The policy pre-trained for capability combination `k` (a mask).
    Combination(u32),
    /// The policy pre-trained with capabilities redrawn every episode.
    Random,
}

impl InitPolicy {
    /// Index of the Q-table in [`crate::TablesView::q`]: `k`, or `2^n` for
    /// `random`.
    pub fn table_index(self, n_combinations: usize) -> usize {
        match self {
            InitPolicy::Combination(k) => k as usize,
            InitPolicy::Random => n_combinations,
        }
    }
}

/// How a binary estimate is drawn from the marginal beliefs (thesis §4.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BeliefPolicy {
    /// `c_i = 1` iff `P(c_i=1|τ) ≥ d_i`, eq. (4.11).
    Deterministic,
    /// `c_i = 1` iff `P(c_i=1|τ) ≥ rand()`, eq. (4.12).
    Stochastic,
}

/// Optional decay of κ with the episode number (`decay(n)`, Algorithm 3).
///
/// Read through `KappaDecayRepr` (private), whose `none` is a struct variant: serde
/// lets a unit variant of a tagged enum take any other key silently
/// (`{ kind = "none", rate = 0.9 }`), while every kind must refuse keys it
/// does not have. Written as derived (`{ kind = "none" }`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", from = "KappaDecayRepr")]
pub enum KappaDecay {
    /// κ stays constant.
    None,
    /// κ falls linearly to `end` at the last episode.
    Linear {
        /// κ at the last episode.
        end: f64,
    },
    /// κ·`rate`^n.
    Exponential {
        /// Factor per episode.
        rate: f64,
    },
}

/// How [`KappaDecay`] is read: the same kinds, each refusing unknown keys.
#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum KappaDecayRepr {
    None {},
    Linear { end: f64 },
    Exponential { rate: f64 },
}

impl From<KappaDecayRepr> for KappaDecay {
    fn from(r: KappaDecayRepr) -> Self {
        match r {
            KappaDecayRepr::None {} => KappaDecay::None,
            KappaDecayRepr::Linear { end } => KappaDecay::Linear { end },
            KappaDecayRepr::Exponential { rate } => KappaDecay::Exponential { rate },
        }
    }
}

impl KappaDecay {
    /// κ at episode `n` of `episodes`.
    pub fn kappa(self, kappa: f64, n: usize, episodes: usize) -> f64 {
        match self {
            KappaDecay::None => kappa,
            KappaDecay::Linear { end } => {
                let f = n as f64 / (episodes.max(2) - 1) as f64;
                kappa + (end - kappa) * f
            }
            KappaDecay::Exponential { rate } => kappa * rate.powi(n as i32),
        }
    }
}

/// Tabular pre-training (thesis §4.5.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PretrainParams {
    /// Episodes per policy (800,000 for navigation).
    pub episodes: u64,
    /// Learning rate α.
    pub alpha: f32,
    /// Discount γ.
    pub gamma: f32,
    /// ε at the first episode (linear decay).
    pub epsilon_start: f64,
    /// ε at the last episode.
    pub epsilon_end: f64,
    /// Which actions a pre-training agent may take (docs/method.md).
    #[serde(default)]
    pub actions: PretrainActions,
    /// With `actions = "enabled"`: after pre-training, every action that
    /// combination `k` does not enable gets `Q_k(s,a) = min_enabled Q_k(s,·)
    /// − disabled_gap`, so `π*(a|s,k)` is ~0 (thesis §4.2: the policy selects
    /// only enabled actions) while `log π*` stays finite (`−gap/τ` at most).
    #[serde(default = "default_disabled_gap")]
    pub disabled_gap: f32,
    /// How the simulated human of `π*(random)` draws its capabilities at
    /// the start of each episode (thesis §4.5.2): `uniform` over the 2^n
    /// combinations, or from a prior (`prior`: `[pretrain.prior]`, else the
    /// grid's `[prior]`; the thesis
    /// states the prior in every pre-training paragraph, §5.2.2, §5.3.6,
    /// §5.4.8; docs/scavenger.md).
    #[serde(default, skip_serializing_if = "RandomCapabilities::is_uniform")]
    pub random_capabilities: RandomCapabilities,
    /// With `random_capabilities = "prior"`: the normalised prior weights
    /// by combination mask, filled in by the grid loader from
    /// `[pretrain.prior]` or `[prior]` (not read from the grid file; part of
    /// the stage key).
    #[serde(skip_deserializing, skip_serializing_if = "Vec::is_empty")]
    pub random_weights: Vec<f64>,
    /// The fraction of the final episodes over which the Q iterates are
    /// averaged (Polyak–Ruppert) to give the pre-trained table; 0 (the
    /// default): the last iterate. With a constant α the last iterate
    /// carries the noise of its last few updates, which EST-Policy reads as
    /// evidence (docs/method.md, docs/scavenger.md).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub iterate_average: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// The capabilities of the simulated human of `π*(random)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RandomCapabilities {
    /// Every combination equally likely (the first model).
    #[default]
    Uniform,
    /// Drawn from the grid's prior `Pr(k)`.
    Prior,
}

impl RandomCapabilities {
    /// Whether it is [`RandomCapabilities::Uniform`] (the default, left out
    /// when serialised, so stage keys of the first model stay as they were).
    pub fn is_uniform(&self) -> bool {
        *self == RandomCapabilities::Uniform
    }
}

fn default_disabled_gap() -> f32 {
    10.0
}

/// The action set of pre-training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PretrainActions {
    /// Every action (the human's capabilities shape only the rewards).
    #[default]
    All,
    /// Only the actions the simulated human's capabilities enable (§4.2).
    Enabled,
}

/// Sampling of `P(a|k)` and `P(s|k)` (thesis §4.5.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplingParams {
    /// Episodes `w` per combination.
    pub episodes: u64,
    /// Softmax temperature of the behaviour policy.
    pub tau: f64,
    /// Laplace smoothing α (eq. 2.21).
    pub laplace: f64,
}

/// Online learning with capability estimation (thesis §5.2.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeployParams {
    /// Episodes per trial.
    pub episodes: usize,
    /// Learning rate α.
    pub alpha: f32,
    /// Discount γ.
    pub gamma: f32,
    /// ε at the first episode (linear decay over the trial).
    pub epsilon_start: f64,
    /// ε at the last episode.
    pub epsilon_end: f64,
    /// κ of Algorithm 3.
    pub kappa: f64,
    /// κ_pre of Algorithm 3.
    pub kappa_pre: f64,
    /// Optional decay of κ.
    pub kappa_decay: KappaDecay,
    /// Softmax temperature τ of `π*` (eq. 2.16).
    pub tau: f64,
    /// Batch length `l` of Algorithm 2.
    pub batch_len: usize,
    /// Thresholds `d_i`, one per capability (eq. 4.11).
    pub thresholds: Vec<f64>,
    /// Deterministic (4.11) or stochastic (4.12) estimates.
    pub belief: BeliefPolicy,
    /// Mask exploitation by the estimates (default off).
    pub mask_exploitation: bool,
    /// Learning-progress intervals of the metrics (20).
    pub intervals: usize,
}

/// Everything one deployment configuration needs (seed aside).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialSpec {
    /// Estimation strategy.
    pub estimator: Estimator,
    /// Exploration strategy.
    pub exploration: Exploration,
    /// Initial policy.
    pub init_policy: InitPolicy,
    /// The collaborator's true capabilities (a mask).
    pub true_capabilities: u32,
    /// Prior `Pr(k)` over the `2^n` combinations, indexed by mask.
    pub prior: Vec<f64>,
    /// Deployment parameters.
    pub deploy: DeployParams,
}

/// ε (or any linearly decayed quantity) at episode `n` of `episodes`.
#[inline]
pub fn linear(start: f64, end: f64, n: usize, episodes: usize) -> f64 {
    if episodes <= 1 {
        return start;
    }
    start + (end - start) * (n as f64 / (episodes - 1) as f64)
}

// Declared valid ranges (docs/reliability.md), checked when a grid is loaded.
// Each `validate` names the first value out of range, prefixed with its
// section, in one line.
use capfarm_tasks::ranges::{check, check_f32, check_int, Range, MAX_REWARD};
use capfarm_tasks::ParamError;

/// Valid softmax temperatures: positive, and not so small or large that
/// `q/τ` leaves the range where `log_softmax` is exact.
pub const TAU: Range = Range::closed(1e-6, 1e6);
/// Valid discounts: `γ = 1` is allowed (episodes are truncated).
pub const GAMMA: Range = Range::closed(0.0, 1.0);
/// Most episodes of one pre-training or sampling run per policy.
pub const MAX_STAGE_EPISODES: u64 = 10_000_000_000;
/// Most deployment episodes of one trial (its series are held in memory).
pub const MAX_DEPLOY_EPISODES: u64 = 100_000_000;

impl PretrainParams {
    /// Checks every value against its declared range.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_int("pretrain.episodes", self.episodes, 1, MAX_STAGE_EPISODES)?;
        check_f32("pretrain.alpha", self.alpha, Range::LEARNING_RATE)?;
        check_f32("pretrain.gamma", self.gamma, GAMMA)?;
        check(
            "pretrain.epsilon_start",
            self.epsilon_start,
            Range::PROBABILITY,
        )?;
        check("pretrain.epsilon_end", self.epsilon_end, Range::PROBABILITY)?;
        check(
            "pretrain.iterate_average",
            self.iterate_average,
            Range::PROBABILITY,
        )?;
        // A gap in Q-values: on the scale of a reward.
        check_f32(
            "pretrain.disabled_gap",
            self.disabled_gap,
            Range::open_closed(0.0, MAX_REWARD),
        )
    }
}

impl SamplingParams {
    /// Checks every value against its declared range. `needed`: whether
    /// an estimator of the grid reads the sampled distributions; if none
    /// does, `episodes = 0` (no sampling stage) is valid too.
    pub fn validate(&self, needed: bool) -> Result<(), ParamError> {
        if needed && self.episodes == 0 {
            return Err(format!(
                "sampling.episodes = 0 (no sampling stage), but the estimators `action` and `state_policy` need sampled distributions: use 1 to {MAX_STAGE_EPISODES}"
            ).into());
        }
        check_int("sampling.episodes", self.episodes, 0, MAX_STAGE_EPISODES)?;
        check("sampling.tau", self.tau, TAU)?;
        // α = 0 would give unseen actions probability 0 (log −∞).
        check(
            "sampling.laplace",
            self.laplace,
            Range::open_closed(0.0, 1e6),
        )
    }
}

impl DeployParams {
    /// Checks every value against its declared range; `n_caps` is the
    /// task's number of capabilities (one threshold each).
    pub fn validate(&self, n_caps: usize) -> Result<(), ParamError> {
        check_int(
            "deploy.episodes",
            self.episodes as u64,
            1,
            MAX_DEPLOY_EPISODES,
        )?;
        check_f32("deploy.alpha", self.alpha, Range::LEARNING_RATE)?;
        check_f32("deploy.gamma", self.gamma, GAMMA)?;
        for (name, v) in [
            ("deploy.epsilon_start", self.epsilon_start),
            ("deploy.epsilon_end", self.epsilon_end),
            ("deploy.kappa", self.kappa),
            ("deploy.kappa_pre", self.kappa_pre),
        ] {
            check(name, v, Range::PROBABILITY)?;
        }
        match self.kappa_decay {
            KappaDecay::None => {}
            KappaDecay::Linear { end } => check("deploy.kappa_decay.end", end, Range::PROBABILITY)?,
            KappaDecay::Exponential { rate } => {
                check("deploy.kappa_decay.rate", rate, Range::PROBABILITY)?
            }
        }
        check("deploy.tau", self.tau, TAU)?;
        check_int(
            "deploy.batch_len",
            self.batch_len as u64,
            1,
            MAX_DEPLOY_EPISODES,
        )?;
        if self.thresholds.len() != n_caps {
            return Err(format!(
                "deploy.thresholds: {} given, the task has {n_caps} capabilities",
                self.thresholds.len()
            )
            .into());
        }
        for (i, &d) in self.thresholds.iter().enumerate() {
            check(&format!("deploy.thresholds[{i}]"), d, Range::PROBABILITY)?;
        }
        // Each interval needs at least one episode.
        check_int(
            "deploy.intervals",
            self.intervals as u64,
            1,
            self.episodes as u64,
        )
        .map_err(|e| format!("{e} (deploy.episodes)").into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decay(s: &str) -> Result<KappaDecay, String> {
        toml::from_str::<toml::Table>(&format!("d = {s}"))
            .unwrap()
            .remove("d")
            .unwrap()
            .try_into()
            .map_err(|e: toml::de::Error| e.message().to_string())
    }

    /// Every kind refuses a key it does not have, `none` included; each is
    /// written as it was before (`{"kind":"none"}`), so stage keys and
    /// specs do not change.
    #[test]
    fn kappa_decay_refuses_unknown_keys_of_every_kind() {
        assert_eq!(decay(r#"{ kind = "none" }"#), Ok(KappaDecay::None));
        assert_eq!(
            decay(r#"{ kind = "exponential", rate = 0.9 }"#),
            Ok(KappaDecay::Exponential { rate: 0.9 })
        );
        for bad in [
            r#"{ kind = "none", rate = 0.9 }"#,
            r#"{ kind = "none", bogus = 0.5 }"#,
            r#"{ kind = "linear", end = 0.0, rate = 0.9 }"#,
        ] {
            let e = decay(bad).unwrap_err();
            assert!(e.contains("unknown field"), "{bad}: {e}");
        }
        assert!(decay(r#"{ kind = "cosine" }"#).is_err());
        for (d, text) in [
            (KappaDecay::None, r#"{ kind = "none" }"#),
            (
                KappaDecay::Linear { end: 0.5 },
                r#"{ kind = "linear", end = 0.5 }"#,
            ),
        ] {
            let want: toml::Value = decay_value(text);
            assert_eq!(toml::Value::try_from(d).unwrap(), want);
        }
    }

    fn decay_value(s: &str) -> toml::Value {
        toml::from_str::<toml::Table>(&format!("d = {s}"))
            .unwrap()
            .remove("d")
            .unwrap()
    }
}
