//! Parameters of the manipulation task, read from the grid file's `[task]`.

use crate::error::ParamError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Reward terms of the manipulation task (thesis §5.3.2 (i)–(vi)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rewards {
    /// (i) every `place_*` (−1).
    pub place: f32,
    /// (ii) an `ask_swap_*` the human answered (−0.1).
    pub ask_swap_answered: f32,
    /// (iii) every robot `swap_*` (−2).
    pub swap: f32,
    /// (iv) added when the robot's command leaves `L_e` unchanged (−10).
    pub no_change: f32,
    /// (v) added when the human is left with nothing to do (−5).
    pub human_idle: f32,
    /// (vi) added when the step ends in a goal layout (+50).
    pub goal: f32,
}

/// Everything that defines the manipulation task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManipulationParams {
    /// Step limit of an episode (10); the episode is truncated there.
    pub max_steps: u32,
    /// At most this many slots are empty at the start (4).
    pub max_empty_slots: u32,
    /// Probability that a human move is the greedy one (0.9); otherwise it
    /// is a mistake with `ΔL_e ≥ 0` (thesis §5.3.5).
    pub human_improve_prob: f64,
    /// Whether a robot swap takes the whole step (thesis §5.3.2 (iii): it
    /// "requires three steps and occupies an extra storage space on the
    /// table"): the human gets no turn in that step, which leaves it with
    /// nothing to do (§5.3.2 (v), −5). `false`: the human takes its turn
    /// after a robot swap as after a placement (the first model).
    #[serde(default)]
    pub robot_swap_takes_human_turn: bool,
    /// Whether the human swaps only when the robot asks (`ask_swap_*`,
    /// thesis §5.3.2 (iii)): its own turn is then a placement or nothing.
    /// `false`: a human with `c_swap` may also swap on its own turn.
    #[serde(default)]
    pub human_swaps_only_when_asked: bool,
    /// Reward terms.
    pub rewards: Rewards,
    /// The action table: every action's required capabilities `C(a)`.
    pub actions: BTreeMap<String, Vec<String>>,
}

impl ManipulationParams {
    /// Checks every value against its declared range (one line naming the
    /// first that is out, `task.` prefixed).
    pub fn validate(&self) -> Result<(), ParamError> {
        use crate::ranges::{check, check_f32, check_int, Range};
        check_int("task.max_steps", self.max_steps.into(), 1, 1_000_000)?;
        check_int(
            "task.max_empty_slots",
            self.max_empty_slots.into(),
            0,
            capfarm_planner::board::SLOTS as u64,
        )?;
        check(
            "task.human_improve_prob",
            self.human_improve_prob,
            Range::PROBABILITY,
        )?;
        let r = &self.rewards;
        for (name, v) in [
            ("place", r.place),
            ("ask_swap_answered", r.ask_swap_answered),
            ("swap", r.swap),
            ("no_change", r.no_change),
            ("human_idle", r.human_idle),
            ("goal", r.goal),
        ] {
            check_f32(&format!("task.rewards.{name}"), v, Range::REWARD)?;
        }
        Ok(())
    }
}
