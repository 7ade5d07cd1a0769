//! The Scavenger Hunt environment: rooms, objects, the referee's layout,
//! the robot's camera and the simulated collaborator.

use super::params::{Rewards, ScavengerParams};
use crate::env::{Collaboration, DistanceStatus, Env, Step};
use crate::error::ParamError;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::sync::Arc;

/// Capability names, in bit order (thesis §5.4.3).
pub const CAPABILITY_NAMES: [&str; 4] = ["c_fast", "c_color", "c_sight", "c_sound"];
/// Walks fast (bit 0).
pub const C_FAST: u32 = 1;
/// Tells red from orange (bit 1).
pub const C_COLOR: u32 = 2;
/// Recognises objects far away (bit 2).
pub const C_SIGHT: u32 = 4;
/// Locates hidden objects that emit a sound (bit 3).
pub const C_SOUND: u32 = 8;

/// Action names, in action-index order (thesis §5.4.2).
pub const ACTION_NAMES: [&str; 6] = [
    "drive_slow",
    "drive_fast",
    "ask",
    "inform",
    "accept",
    "reject",
];
/// Drive to the next room at low speed.
pub const DRIVE_SLOW: usize = 0;
/// Drive to the next room at high speed.
pub const DRIVE_FAST: usize = 1;
/// Ask the person whether the target is in this room.
pub const ASK: usize = 2;
/// Scan the room and tell the person the robot's answer.
pub const INFORM: usize = 3;
/// Take the person's answer.
pub const ACCEPT: usize = 4;
/// Reject the person's answer and scan the room.
pub const REJECT: usize = 5;

/// The objects, in the order they are decided in every room (those not
/// found yet).
pub const OBJECT_NAMES: [&str; 4] = ["red_ball", "chickpeas", "breadsticks", "speaker"];
const RED_BALL: usize = 0;
const BREADSTICKS: usize = 2;
const SPEAKER: usize = 3;
/// `target` value once every object not found yet is decided in the room.
const ROOM_DONE: usize = 4;
/// `found` once all four objects are found: the hunt is over.
const ALL_FOUND: u32 = 0b1111;

/// The person's latest answer about the current target in this room.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// Not asked yet.
    None = 0,
    /// "Yes, it is here."
    Yes = 1,
    /// "No."
    No = 2,
}

/// Where the person stands when answering `ask`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Walk {
    /// By the robot (`follow_gap`).
    Stay,
    /// By the object they located, to show it (`point_gap`).
    Show,
    /// On the far side of the room, after looking round it (`search_gap`).
    Search,
}

/// The Scavenger Hunt as an [`Env`].
///
/// State index (`docs/scavenger.md`), the thesis's state list (§5.4.2):
/// `(((room·16 + found)·5 + target)·3 + answer)·3 + distance`, so
/// `|S| = rooms × 16 × 5 × 3 × 3` (4,320 for six rooms). What the robot
/// saw on entering is not in it: it acts only through the robot's claims.
#[derive(Debug, Clone)]
pub struct ScavengerEnv {
    p: Arc<ScavengerParams>,
    rewards: Rewards,
    collab: Collaboration,
    /// Cumulative placement weights per object, normalised.
    cdf: Arc<[Vec<f64>; 4]>,
    /// Rooms where the `red_ball` may be (decoys go there).
    ball_rooms: u32,
    n_rooms: usize,
    rng: Xoshiro256PlusPlus,
    // The referee's layout of this episode.
    object_room: [usize; 4],
    decoys: u32,
    // Episode state.
    room: usize,
    target: usize,
    answer: Answer,
    distance: f64,
    seen: bool,
    found: u32,
    steps: u32,
}

impl ScavengerEnv {
    /// Builds the task; fails (naming the key) on an action table that does
    /// not list exactly the six actions, an unknown capability, or a value
    /// [`ScavengerParams::validate`] refuses.
    pub fn new(params: ScavengerParams) -> Result<Self, ParamError> {
        params.validate()?;
        let collab = Collaboration::new(
            "scavenger",
            &params.actions,
            &ACTION_NAMES,
            &CAPABILITY_NAMES,
        )?;
        let lists = params.placement.lists();
        let n_rooms = lists[0].len();
        let mut cdf: [Vec<f64>; 4] = Default::default();
        for (o, w) in lists.iter().enumerate() {
            let total: f64 = w.iter().sum();
            let mut c = 0.0;
            cdf[o] = w
                .iter()
                .map(|x| {
                    c += x / total;
                    c
                })
                .collect();
        }
        let ball_rooms = (0..n_rooms)
            .filter(|&r| params.placement.red_ball[r] > 0.0)
            .fold(0, |m, r| m | 1 << r);
        Ok(ScavengerEnv {
            rewards: params.rewards,
            p: Arc::new(params),
            collab,
            cdf: Arc::new(cdf),
            ball_rooms,
            n_rooms,
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
            object_room: [0; 4],
            decoys: 0,
            room: 0,
            target: 0,
            answer: Answer::None,
            distance: 0.0,
            seen: false,
            found: 0,
            steps: 0,
        })
    }

    /// Number of rooms.
    pub fn n_rooms(&self) -> usize {
        self.n_rooms
    }
    /// The robot's room.
    pub fn room(&self) -> usize {
        self.room
    }
    /// The object being decided (0–3), or 4 once the room is done.
    pub fn target(&self) -> usize {
        self.target
    }
    /// The person's latest answer about the target.
    pub fn answer(&self) -> Answer {
        self.answer
    }
    /// Whether the robot saw the target on entering (no scan needed); not
    /// part of the state.
    pub fn seen(&self) -> bool {
        self.seen
    }
    /// Objects found so far (bit per object).
    pub fn found(&self) -> u32 {
        self.found
    }
    /// The human–robot distance (m).
    pub fn distance(&self) -> f64 {
        self.distance
    }
    /// The distance, discretised as in the state.
    pub fn status(&self) -> DistanceStatus {
        if self.distance <= self.p.follow_gap {
            DistanceStatus::Close
        } else if self.distance <= self.p.d_max {
            DistanceStatus::Safe
        } else {
            DistanceStatus::Far
        }
    }
    /// The room of each object in this episode's layout.
    pub fn object_rooms(&self) -> [usize; 4] {
        self.object_room
    }
    /// Rooms holding a decoy ball (bit per room).
    pub fn decoys(&self) -> u32 {
        self.decoys
    }

    /// Replaces the episode's layout (for tests and examples).
    pub fn set_layout(&mut self, object_room: [usize; 4], decoys: u32) {
        assert!(object_room.iter().all(|&r| r < self.n_rooms));
        self.object_room = object_room;
        self.decoys = decoys;
    }

    /// Puts the episode in a given situation (for tests and examples):
    /// the person right behind the robot, nothing found; `seen` is what
    /// the robot saw on entering (hidden from the state).
    pub fn place(&mut self, room: usize, target: usize, answer: Answer, seen: bool) -> usize {
        assert!(room < self.n_rooms && target <= ROOM_DONE);
        self.room = room;
        self.target = target;
        self.answer = answer;
        self.seen = seen;
        self.distance = self.p.follow_gap;
        self.found = 0;
        self.obs()
    }

    /// The `target` part of a state index (the inverse of [`obs`](Self::obs)).
    #[inline]
    fn target_of(state: usize) -> usize {
        state / 9 % 5
    }

    #[inline]
    fn obs(&self) -> usize {
        let i = ((self.room * 16 + self.found as usize) * 5 + self.target) * 3;
        (i + self.answer as usize) * 3 + self.status() as usize
    }

    #[inline]
    fn present(&self) -> bool {
        self.target < ROOM_DONE && self.object_room[self.target] == self.room
    }

    /// Makes the first object from `t` on that is not found yet the target
    /// in this room (found objects are no longer searched for), or marks
    /// the room done; the robot sees a present target on entering with
    /// probability 1 − (ii) (the speaker: (iv)).
    fn begin_target(&mut self, t: usize) {
        let mut t = t;
        while t < ROOM_DONE && self.found & (1 << t) != 0 {
            t += 1;
        }
        self.target = t;
        self.answer = Answer::None;
        self.seen = if self.present() {
            let p = if t == SPEAKER {
                self.p.speaker_observe_prob
            } else {
                1.0 - self.p.enter_miss_prob
            };
            self.rng.random_bool(p)
        } else {
            false
        };
    }

    /// The robot's own look at the room: what it saw on entering, else a
    /// scan, which misses with (iii) (the speaker: seen with (iv)) and
    /// reports an absent object with (v).
    fn robot_says_present(&mut self) -> bool {
        if self.seen {
            return true;
        }
        let p = if !self.present() {
            self.p.scan_false_positive_prob
        } else if self.target == SPEAKER {
            self.p.speaker_observe_prob
        } else {
            1.0 - self.p.scan_miss_prob
        };
        self.rng.random_bool(p)
    }

    /// The person's answer to `ask`: what their capabilities let them
    /// perceive, reversed with (vi), and where they stand when answering
    /// (docs/scavenger.md, "The person"). A person who *located* the
    /// target walks to it to show it (`point_gap`, §5.4.1 "the person
    /// identifying objects"); without `c_sight` the far box is not seen
    /// from the room's centre, so the person walks round the room to look
    /// (`search_gap`, beyond `d_max`) and finds it if it is there; without
    /// `c_sound` the music is heard but not located: "yes", and no walk.
    fn person_answers(&mut self) -> (bool, Walk) {
        let present = self.present();
        let caps = self.collab.capabilities;
        let shown = |seen: bool| if seen { Walk::Show } else { Walk::Stay };
        let (perceived, walk) = match self.target {
            RED_BALL if caps & C_COLOR == 0 => {
                let ball = present || self.decoys & (1 << self.room) != 0;
                (ball, shown(ball))
            }
            BREADSTICKS if caps & C_SIGHT == 0 => (present, Walk::Search),
            SPEAKER if caps & C_SOUND == 0 => (true, Walk::Stay),
            _ => (present, shown(present)),
        };
        (
            perceived ^ self.rng.random_bool(self.p.answer_error_prob),
            walk,
        )
    }

    /// The referee judges the robot's claim about the target; the next
    /// object becomes the target.
    fn decide(&mut self, says_present: bool, located: f32, absent: f32) -> f32 {
        let present = self.present();
        let reward = match (says_present, present) {
            (true, true) => {
                self.found |= 1 << self.target;
                located
            }
            (false, false) => absent,
            _ => 0.0,
        };
        self.begin_target(self.target + 1);
        reward
    }
}

impl Env for ScavengerEnv {
    fn n_states(&self) -> usize {
        self.n_rooms * 16 * 5 * 3 * 3
    }

    /// A room with nothing left to decide offers only the drives (there is
    /// no target to ask about, inform on, accept or reject); every other
    /// state all six actions (docs/scavenger.md, "What the actions do").
    fn legal_actions(&self, state: usize) -> u32 {
        if Self::target_of(state) == ROOM_DONE {
            1 << DRIVE_SLOW | 1 << DRIVE_FAST
        } else {
            crate::env::all_actions(ACTION_NAMES.len())
        }
    }

    fn reset(&mut self, seed: Option<u64>) -> usize {
        crate::env::reseed(&mut self.rng, seed);
        // The referee's layout: one of each object, room drawn from its
        // placement weights; decoys where the ball may be but is not.
        for o in 0..4 {
            let u: f64 = self.rng.random();
            let cdf = &self.cdf[o];
            self.object_room[o] = cdf.iter().position(|&c| u < c).unwrap_or(cdf.len() - 1);
        }
        self.decoys = 0;
        for r in 0..self.n_rooms {
            if self.ball_rooms & (1 << r) != 0
                && r != self.object_room[RED_BALL]
                && self.rng.random_bool(self.p.decoy_prob)
            {
                self.decoys |= 1 << r;
            }
        }
        self.room = 0;
        self.found = 0;
        self.steps = 0;
        self.distance = self.p.follow_gap;
        self.begin_target(0);
        self.obs()
    }

    fn step(&mut self, action: usize) -> Step {
        let r = self.rewards;
        let mut reward = 0.0;
        let mut terminated = false;
        match action {
            DRIVE_SLOW | DRIVE_FAST => {
                // Anyone keeps pace with a slow drive (a gap stays what it
                // is: the person closes it only while the robot stands).
                // On a fast drive a `c_fast` person catches up except when
                // walking slowly (i); a person without `c_fast` falls
                // further behind.
                let p = &self.p;
                if action == DRIVE_FAST {
                    if self.collab.capabilities & C_FAST == 0 {
                        self.distance += p.slow_person_gap;
                    } else if self.rng.random_bool(p.slow_walk_prob) {
                        self.distance += p.slow_step_gap;
                    } else {
                        self.distance = p.follow_gap;
                    }
                }
                let near = self.distance <= p.d_max;
                reward = match (action == DRIVE_FAST, near) {
                    (false, true) => r.drive_slow_near,
                    (true, true) => r.drive_fast_near,
                    (false, false) => r.drive_slow_far,
                    (true, false) => r.drive_fast_far,
                };
                if self.room + 1 == self.n_rooms {
                    // Leaving the last room ends the hunt.
                    terminated = true;
                    self.target = ROOM_DONE;
                    self.answer = Answer::None;
                    self.seen = false;
                } else {
                    self.room += 1;
                    self.begin_target(0);
                }
            }
            _ => {
                // The person walks up to the robot while it talks or scans
                // (after answering `ask`: below).
                self.distance = self.p.follow_gap;
                // Once the person has answered, "the robot has two actions:
                // accept and reject" (§5.4.2): asking again and inform
                // (the claim *without* asking) are no-ops until then.
                let asked = self.answer != Answer::None;
                if self.target < ROOM_DONE {
                    match action {
                        ASK if !asked => {
                            let (says, walk) = self.person_answers();
                            self.answer = if says { Answer::Yes } else { Answer::No };
                            // They come back on the next action.
                            self.distance = match walk {
                                Walk::Stay => self.p.follow_gap,
                                Walk::Show => self.p.point_gap,
                                Walk::Search => self.p.search_gap,
                            };
                        }
                        INFORM if !asked => {
                            let says = self.robot_says_present();
                            reward = self.decide(says, r.located_inform, r.absent_inform);
                        }
                        ACCEPT if asked => {
                            let says = self.answer == Answer::Yes;
                            reward = self.decide(says, r.located_accept, r.absent_accept);
                        }
                        REJECT if asked => {
                            let says = self.robot_says_present();
                            reward = self.decide(says, r.located_reject, r.absent_reject);
                        }
                        // accept / reject with nothing to accept or reject;
                        // ask / inform after an answer.
                        _ => {}
                    }
                    // Finding the last object ends the hunt.
                    terminated = self.found == ALL_FOUND;
                }
            }
        }
        self.steps += 1;
        Step::limited(self.obs(), reward, terminated, self.steps, self.p.max_steps)
    }

    fn collaboration(&self) -> &Collaboration {
        &self.collab
    }
    fn collaboration_mut(&mut self) -> &mut Collaboration {
        &mut self.collab
    }
}
