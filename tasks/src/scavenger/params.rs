//! Parameters of the Scavenger Hunt, read from the grid file's `[task]`.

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
