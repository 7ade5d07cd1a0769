//! Parameters of the navigation task, read from the grid file's `[task]`.

use crate::error::ParamError;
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

impl NavigationParams {
    /// Checks every value against its declared range, and `close_below`
    /// against `far_above` (one line naming the first that is out, `task.`
    /// prefixed).
    pub fn validate(&self) -> Result<(), ParamError> {
        use crate::ranges::{check, check_f32, check_int, Range};
        check_int("task.max_steps", self.max_steps.into(), 1, 1_000_000)?;
        check(
            "task.door_open_prob",
            self.door_open_prob,
            Range::PROBABILITY,
        )?;
        check(
            "task.human_slow_step_prob",
            self.human_slow_step_prob,
            Range::PROBABILITY,
        )?;
        let distance = Range::closed(0.0, 1e6);
        check(
            "task.distance_noise_sigma",
            self.distance_noise_sigma,
            distance,
        )?;
        check("task.close_below", self.close_below, distance)?;
        check("task.far_above", self.far_above, distance)?;
        if self.close_below >= self.far_above {
            return Err(format!(
                "task.close_below = {}: must be below far_above = {}",
                self.close_below, self.far_above
            )
            .into());
        }
        let r = &self.rewards;
        for (name, v) in [("step", r.step), ("goal", r.goal), ("far", r.far)] {
            check_f32(&format!("task.rewards.{name}"), v, Range::REWARD)?;
        }
        Ok(())
    }
}
