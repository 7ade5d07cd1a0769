//! Parameters of the Scavenger Hunt, read from the grid file's `[task]`.

use super::env::OBJECT_NAMES;
use crate::error::ParamError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Rewards of the Scavenger Hunt (thesis §5.4.2); every other outcome is 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rewards {
    /// `drive_slow` arriving with the person within `d_max` (−2).
    pub drive_slow_near: f32,
    /// `drive_fast` arriving with the person within `d_max` (−1).
    pub drive_fast_near: f32,
    /// `drive_slow` arriving with the person beyond `d_max` (−10).
    pub drive_slow_far: f32,
    /// `drive_fast` arriving with the person beyond `d_max` (−20).
    pub drive_fast_far: f32,
    /// Correctly locating an object that is in the room: accept (80).
    pub located_accept: f32,
    /// … inform (60).
    pub located_inform: f32,
    /// … reject (40).
    pub located_reject: f32,
    /// No false positive for an object not in the room: accept (30).
    pub absent_accept: f32,
    /// … inform (20).
    pub absent_inform: f32,
    /// … reject (10).
    pub absent_reject: f32,
}

/// Where the referee places the objects: one weight per room for each
/// object (normalised; 0 = never there). All four lists have one entry
/// per room; their length is the number of rooms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// `red_ball`.
    pub red_ball: Vec<f64>,
    /// `chickpeas` ("can be found anywhere").
    pub chickpeas: Vec<f64>,
    /// `breadsticks` (far from the room centre).
    pub breadsticks: Vec<f64>,
    /// `speaker` (hidden, playing music).
    pub speaker: Vec<f64>,
}

impl Placement {
    /// The four weight lists in object order.
    pub fn lists(&self) -> [&[f64]; 4] {
        [
            &self.red_ball,
            &self.chickpeas,
            &self.breadsticks,
            &self.speaker,
        ]
    }
}

/// Everything that defines the Scavenger Hunt.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScavengerParams {
    /// Step limit of an episode; the episode is truncated there.
    pub max_steps: u32,
    /// `d_max`, the desired maximum human–robot distance (4 m).
    pub d_max: f64,
    /// Distance of a person who keeps up: right behind the robot (m).
    pub follow_gap: f64,
    /// Distance (m) from the robot of a person who, asked about the target,
    /// located it and walked to it (above `follow_gap`, at most `d_max`).
    pub point_gap: f64,
    /// Distance (m) from the robot of a person without `c_sight` who,
    /// asked about the breadsticks, walked round the room to look (above
    /// `d_max`).
    pub search_gap: f64,
    /// Metres a `c_fast` person falls further behind on a fast drive when
    /// walking slowly (noise (i)).
    pub slow_step_gap: f64,
    /// Metres a person without `c_fast` falls further behind on a fast drive.
    pub slow_person_gap: f64,
    /// (i) A `c_fast` person walks slowly on a fast drive (0.1).
    pub slow_walk_prob: f64,
    /// (ii) The robot does not see a present target on entering (0.5).
    pub enter_miss_prob: f64,
    /// (iii) A scan misses a present target (0.2).
    pub scan_miss_prob: f64,
    /// (iv) The robot observes the speaker unaided, on entering or by a
    /// scan (0.1).
    pub speaker_observe_prob: f64,
    /// (v) A scan reports an absent target (0.2).
    pub scan_false_positive_prob: f64,
    /// (vi) The person's answer is the opposite of what they perceive (0.1).
    pub answer_error_prob: f64,
    /// Probability of a decoy ball (blue or orange) in each room where the
    /// `red_ball` may be and is not.
    pub decoy_prob: f64,
    /// Object placement per room.
    pub placement: Placement,
    /// Reward terms.
    pub rewards: Rewards,
    /// The action table: every action's required capabilities `C(a)`.
    pub actions: BTreeMap<String, Vec<String>>,
}

impl ScavengerParams {
    /// Checks every value against its declared range and the distances and
    /// placement against each other (one line naming the first that is
    /// out, `task.` prefixed): probabilities in [0, 1], rewards finite
    /// within ±10^6, gaps non-negative, `follow_gap ≤ d_max`, `follow_gap <
    /// point_gap ≤ d_max < search_gap`, and a placement of one non-negative
    /// weight per room (1 to 16 rooms) with a positive sum per object.
    pub fn validate(&self) -> Result<(), ParamError> {
        use crate::ranges::{check, check_f32, check_int, Range};
        for (name, v) in [
            ("slow_walk_prob", self.slow_walk_prob),
            ("enter_miss_prob", self.enter_miss_prob),
            ("scan_miss_prob", self.scan_miss_prob),
            ("speaker_observe_prob", self.speaker_observe_prob),
            ("scan_false_positive_prob", self.scan_false_positive_prob),
            ("answer_error_prob", self.answer_error_prob),
            ("decoy_prob", self.decoy_prob),
        ] {
            check(&format!("task.{name}"), v, Range::PROBABILITY)?;
        }
        let r = &self.rewards;
        for (name, v) in [
            ("drive_slow_near", r.drive_slow_near),
            ("drive_fast_near", r.drive_fast_near),
            ("drive_slow_far", r.drive_slow_far),
            ("drive_fast_far", r.drive_fast_far),
            ("located_accept", r.located_accept),
            ("located_inform", r.located_inform),
            ("located_reject", r.located_reject),
            ("absent_accept", r.absent_accept),
            ("absent_inform", r.absent_inform),
            ("absent_reject", r.absent_reject),
        ] {
            check_f32(&format!("task.rewards.{name}"), v, Range::REWARD)?;
        }
        for (name, v) in [
            ("follow_gap", self.follow_gap),
            ("point_gap", self.point_gap),
            ("search_gap", self.search_gap),
            ("slow_step_gap", self.slow_step_gap),
            ("slow_person_gap", self.slow_person_gap),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(
                    format!("task.{name} = {v}: must be a non-negative distance (m)").into(),
                );
            }
        }
        if !(self.d_max.is_finite() && self.d_max >= self.follow_gap) {
            return Err(format!(
                "task.d_max = {}: must be at least follow_gap = {}",
                self.d_max, self.follow_gap
            )
            .into());
        }
        if !(self.point_gap > self.follow_gap && self.point_gap <= self.d_max) {
            return Err(format!(
                "task.point_gap = {}: must be above follow_gap = {} and at most d_max = {} (the person stands apart, within d_max)",
                self.point_gap, self.follow_gap, self.d_max
            ).into());
        }
        if self.search_gap <= self.d_max {
            return Err(format!(
                "task.search_gap = {}: must be above d_max = {} (the person looked round the room, far from the robot)",
                self.search_gap, self.d_max
            ).into());
        }
        check_int("task.max_steps", self.max_steps.into(), 1, 1_000_000)?;
        let lists = self.placement.lists();
        let n_rooms = placement_rooms(&lists)?;
        if !(1..=MAX_ROOMS).contains(&n_rooms) {
            return Err(format!(
                "task.placement: {n_rooms} rooms; give one weight per room, 1 to {MAX_ROOMS} rooms"
            )
            .into());
        }
        for (o, w) in lists.iter().enumerate() {
            let key = format!("task.placement.{}", OBJECT_NAMES[o]);
            if w.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(format!("{key}: weights must be non-negative numbers").into());
            }
            if w.iter().sum::<f64>() <= 0.0 {
                return Err(format!(
                    "{key}: the weights sum to 0; the object must fit in some room"
                )
                .into());
            }
        }
        Ok(())
    }
}

/// The most rooms a Scavenger Hunt may have.
const MAX_ROOMS: usize = 16;

/// The number of rooms: the length of the four placement lists, which
/// must agree. Where they do not, the lists of a length the others do not
/// share are named (the rooms are as many as most lists have).
fn placement_rooms(lists: &[&[f64]; 4]) -> Result<usize, ParamError> {
    let lens = lists.map(|l| l.len());
    if lens.iter().all(|&n| n == lens[0]) {
        return Ok(lens[0]);
    }
    let count = |n: usize| lens.iter().filter(|&&m| m == n).count();
    let most = lens.iter().copied().max_by_key(|&n| count(n)).unwrap_or(0);
    if count(most) > lens.len() / 2 {
        let (o, n) = lens
            .iter()
            .enumerate()
            .find(|(_, &n)| n != most)
            .expect("the lengths differ");
        return Err(format!(
            "task.placement.{}: {n} weights, but the rooms are {most} (as the other lists have): each list must have {most}, one weight per room",
            OBJECT_NAMES[o]
        )
        .into());
    }
    Err(format!(
        "task.placement: the lists must have one weight per room, as many each, but {}",
        lens.iter()
            .enumerate()
            .map(|(o, n)| format!("{} has {n}", OBJECT_NAMES[o]))
            .collect::<Vec<_>>()
            .join(", ")
    )
    .into())
}
