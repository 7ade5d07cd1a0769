//! Parameters of the navigation task, read from the grid file's `[task]`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Rewards of the navigation task (thesis §4.5.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rewards {
    /// Every step (−1).
    pub step: f32,
    /// Reaching the goal (+50).
    pub goal: f32,
    /// Added on every step whose distance status is `far` (−50).
    pub far: f32,
}

/// Everything that defines the navigation task apart from the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NavigationParams {
    /// Path of the waypoint graph, relative to `configs/`.
    pub map: String,
    /// Step limit of an episode (500); the episode is truncated there.
    pub max_steps: u32,
    /// Probability that each door is open at the start of an episode (0.1).
    pub door_open_prob: f64,
    /// σ of the Gaussian noise on the perceived distance (0.05 units).
    pub distance_noise_sigma: f64,
    /// Probability that a capable human makes a slow step anyway (0.05).
    pub human_slow_step_prob: f64,
    /// Perceived distance below this is `close`.
    pub close_below: f64,
    /// Perceived distance above this is `far` (distance exceeds 1 unit).
    pub far_above: f64,
    /// Reward terms.
    pub rewards: Rewards,
    /// The action table: every action's required capabilities `C(a)`.
    pub actions: BTreeMap<String, Vec<String>>,
}
