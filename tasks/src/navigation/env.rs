//! The navigation environment: robot, simulated follower, doors.

use super::map::{Direction, NavigationMap};
use super::params::{NavigationParams, Rewards};
use crate::env::{Collaboration, DistanceStatus, Env, Step};
use crate::error::ParamError;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use statrs::distribution::{ContinuousCDF, Normal};
use std::sync::Arc;

/// Capability names, in bit order: `c_fast` is bit 0, `c_open` bit 1.
pub const CAPABILITY_NAMES: [&str; 2] = ["c_fast", "c_open"];
const C_FAST: u32 = 1;
const C_OPEN: u32 = 2;

/// Action names, in action-index order: {up, down, left, right} × {slow,
/// fast}, then `open_door`.
pub const ACTION_NAMES: [&str; 9] = [
    "up_slow",
    "down_slow",
    "left_slow",
    "right_slow",
    "up_fast",
    "down_fast",
    "left_fast",
    "right_fast",
    "open_door",
];
/// Index of `open_door`.
pub const OPEN_DOOR: usize = 8;

/// The navigation task as an [`Env`].
///
/// State index: `((node * 3 + status) << n_doors) | doors_open`, so
/// `|S| = nodes × 3 × 2^doors`.
#[derive(Debug, Clone)]
pub struct NavigationEnv {
    // The task definition is shared (`Arc`) so that cloning an environment
    // for a new trial costs no parsing and no copying.
    map: Arc<NavigationMap>,
    p: Arc<NavigationParams>,
    rewards: Rewards,
    collab: Collaboration,
    rng: Xoshiro256PlusPlus,
    /// `moves[node * 8 + a]`: drive `a` (0–7) from `node` with every door
    /// open, packed as `reached << 10 | doors_entered << 2 | units` (see
    /// [`pack_move`]): 4 bytes an entry, so a large map's table stays small
    /// in every worker. A drive that would enter a closed door is walked
    /// edge by edge instead.
    moves: Arc<[u32]>,
    /// `status_cdf[d] = (P(close), P(close or safe))` at true distance `d`.
    status_cdf: Arc<[(f64, f64)]>,
    // Episode state.
    node: usize,
    /// Units of path the human is behind the robot after the step.
    lag: u32,
    open: u32,
    status: DistanceStatus,
    steps: u32,
}

impl NavigationEnv {
    /// Builds the task; fails when the action table does not cover exactly
    /// the nine actions or names an unknown capability, the map has too
    /// many nodes, or [`NavigationParams::validate`] refuses a value.
    pub fn new(
        map: impl Into<Arc<NavigationMap>>,
        params: NavigationParams,
    ) -> Result<Self, ParamError> {
        params.validate()?;
        let map: Arc<NavigationMap> = map.into();
        let collab = Collaboration::new(
            "navigation",
            &params.actions,
            &ACTION_NAMES,
            &CAPABILITY_NAMES,
        )?;
        let status_cdf: Arc<[(f64, f64)]> = (0..=MAX_TABLED_DISTANCE)
            .map(|d| status_probabilities(d, &params))
            .collect();
        if map.nodes().len() > MAX_NODES {
            return Err(format!(
                "map `{}`: {} nodes; the navigation task handles at most {MAX_NODES}",
                params.map,
                map.nodes().len()
            )
            .into());
        }
        let all_open = (1u32 << map.n_doors()) - 1;
        let moves = (0..map.nodes().len() * 8)
            .map(|i| {
                let (node, a) = (i / 8, i % 8);
                let (reached, units) = drive(&map, node, all_open, a);
                pack_move(reached, doors_entered(&map, node, a, units), units)
            })
            .collect();
        Ok(NavigationEnv {
            moves,
            status_cdf,
            rewards: params.rewards.clone(),
            map,
            p: Arc::new(params),
            collab,
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
            node: 0,
            lag: 0,
            open: 0,
            status: DistanceStatus::Close,
            steps: 0,
        })
    }

    /// The map.
    pub fn map(&self) -> &NavigationMap {
        &self.map
    }

    /// The robot's node.
    pub fn node(&self) -> usize {
        self.node
    }

    /// Doors open now (bit mask).
    pub fn open_doors(&self) -> u32 {
        self.open
    }

    /// The current distance status.
    pub fn status(&self) -> DistanceStatus {
        self.status
    }

    /// Puts the episode in a given situation (for tests and examples).
    pub fn place(&mut self, node: usize, lag: u32, open: u32) -> usize {
        self.node = node;
        self.lag = lag;
        self.open = open;
        self.status = self.perceive(lag);
        self.obs()
    }

    #[inline]
    fn obs(&self) -> usize {
        ((self.node * 3 + self.status as usize) << self.map.n_doors()) | self.open as usize
    }

    /// The distance status of a person `distance` units away, perceived
    /// with Gaussian noise N(0, σ). Only the status is observed, so the
    /// noise is sampled through its effect: P(status | distance) is computed
    /// once from the normal CDF, and a uniform draw picks the status. No
    /// draw is made only where the probabilities are exactly 0 and 1 in
    /// f64 (with σ = 0.05 and the thresholds 0.5 / 1.5: distance 0, and
    /// every distance from 4 on, where P(not far) underflows to 0); at
    /// distances 1 to 3 a tail of 1e-23 or less is left and the draw is
    /// made, though it practically never changes the status. Skipping it
    /// would shift the random stream and so change every result.
    #[inline]
    fn perceive(&mut self, distance: u32) -> DistanceStatus {
        let (p_close, p_not_far) = match self.status_cdf.get(distance as usize) {
            Some(&p) => p,
            None => status_probabilities(distance, &self.p),
        };
        if p_close >= 1.0 {
            return DistanceStatus::Close;
        }
        if p_not_far <= 0.0 {
            return DistanceStatus::Far;
        }
        if p_close <= 0.0 && p_not_far >= 1.0 {
            return DistanceStatus::Safe;
        }
        let u: f64 = self.rng.random();
        if u < p_close {
            DistanceStatus::Close
        } else if u < p_not_far {
            DistanceStatus::Safe
        } else {
            DistanceStatus::Far
        }
    }
}

const MAX_TABLED_DISTANCE: u32 = 16;
/// Most nodes a map may have: a move entry keeps the node in 22 bits
/// (such a map's tables would take 16 GB).
const MAX_NODES: usize = 1 << 22;

/// A move entry: the node reached (22 bits), the doors entered on the way
/// (8 bits, [`super::map::MAX_DOORS`]) and the units moved (2 bits).
fn pack_move(reached: u32, doors: u32, units: u32) -> u32 {
    debug_assert!((reached as usize) < MAX_NODES && doors < 256 && units < 4);
    reached << 10 | doors << 2 | units
}

/// The doors entered by the first `units` edges of drive `a` from `node`.
fn doors_entered(map: &NavigationMap, mut node: usize, a: usize, units: u32) -> u32 {
    let dir = Direction::ACTION_ORDER[a % 4];
    let mut doors = 0;
    for _ in 0..units {
        node = map.neighbour(node, dir).expect("the drive took this edge");
        doors |= map.door_bit(node);
    }
    doors
}

/// Drive `a` (0–7) from `node` with the doors in `open`: 1 (slow) or 2
/// (fast) edges in its direction, stopping early at a missing edge or a
/// closed door. Returns the node reached and the units moved.
fn drive(map: &NavigationMap, mut node: usize, open: u32, a: usize) -> (u32, u32) {
    let dir = Direction::ACTION_ORDER[a % 4];
    let units = if a >= 4 { 2 } else { 1 };
    let mut moved = 0;
    for _ in 0..units {
        match map.neighbour(node, dir) {
            Some(n) if map.passable(n, open) => {
                node = n;
                moved += 1;
            }
            _ => break,
        }
    }
    (node as u32, moved)
}

/// `(P(d + ε < close_below), P(d + ε <= far_above))` for ε ~ N(0, σ).
fn status_probabilities(distance: u32, p: &NavigationParams) -> (f64, f64) {
    let d = distance as f64;
    if p.distance_noise_sigma == 0.0 {
        return (
            (d < p.close_below) as u8 as f64,
            (d <= p.far_above) as u8 as f64,
        );
    }
    let n = Normal::new(d, p.distance_noise_sigma).expect("σ checked positive");
    (n.cdf(p.close_below), n.cdf(p.far_above))
}

impl Env for NavigationEnv {
    fn n_states(&self) -> usize {
        (self.map.nodes().len() * 3) << self.map.n_doors()
    }

    /// One one-hot per state value (thesis §4.5.2, Fig. 4.8: values
    /// without an order): the node, the distance status, and each door's
    /// closed / open — what Stable-Baselines3 makes of a `MultiDiscrete`
    /// observation, as manipulation's one-hot per slot (§5.3.2).
    fn n_features(&self) -> usize {
        self.map.nodes().len() + 3 + 2 * self.map.n_doors()
    }
    /// Features `node`, `nodes + status` and `nodes + 3 + 2·d + open_d`:
    /// `2 + doors` active features per state.
    fn features(&self, state: usize, out: &mut Vec<u32>) {
        out.clear();
        let n_doors = self.map.n_doors();
        let nodes = self.map.nodes().len();
        let (rest, open) = (state >> n_doors, state & ((1 << n_doors) - 1));
        out.push((rest / 3) as u32);
        out.push((nodes + rest % 3) as u32);
        out.extend((0..n_doors).map(|d| (nodes + 3 + 2 * d + ((open >> d) & 1)) as u32));
    }

    fn reset(&mut self, seed: Option<u64>) -> usize {
        crate::env::reseed(&mut self.rng, seed);
        self.open = 0;
        for d in 0..self.map.n_doors() {
            if self.rng.random_bool(self.p.door_open_prob) {
                self.open |= 1 << d;
            }
        }
        self.node = self.map.start();
        self.lag = 0;
        self.steps = 0;
        self.status = self.perceive(0);
        self.obs()
    }

    fn step(&mut self, action: usize) -> Step {
        let mut moved = 0u32;
        if action == OPEN_DOOR {
            // Only the collaborator can open doors, and only those adjacent
            // to the robot; without a closed adjacent door this is a no-op.
            if self.collab.capabilities & C_OPEN != 0 {
                self.open |= self.map.adjacent_doors(self.node);
            }
        } else {
            let m = self.moves[self.node * 8 + action];
            if (m >> 2) & 0xff & !self.open == 0 {
                self.node = (m >> 10) as usize;
                moved = m & 3;
            } else {
                // The drive would enter a closed door.
                let (node, units) = drive(&self.map, self.node, self.open, action);
                self.node = node as usize;
                moved = units;
            }
        }
        // The human model (docs/tasks.md). A person with `c_fast` walks
        // beside the robot and catches up fully within the step, except that
        // with probability `human_slow_step_prob` they cover only one unit.
        // A person without `c_fast` follows one step behind at one unit per
        // step: the robot perceives the distance after its own move, before
        // the person's step.
        let distance = if self.collab.capabilities & C_FAST != 0 {
            if self.rng.random_bool(self.p.human_slow_step_prob) {
                self.lag = (self.lag + moved).saturating_sub(1);
            } else {
                self.lag = 0;
            }
            self.lag
        } else {
            let d = self.lag + moved;
            self.lag = d.saturating_sub(1);
            d
        };
        self.status = self.perceive(distance);
        self.steps += 1;

        let mut reward = self.rewards.step;
        let terminated = self.node == self.map.goal();
        if terminated {
            reward += self.rewards.goal;
        }
        if self.status == DistanceStatus::Far {
            reward += self.rewards.far;
        }
        Step::limited(self.obs(), reward, terminated, self.steps, self.p.max_steps)
    }

    fn collaboration(&self) -> &Collaboration {
        &self.collab
    }
    fn collaboration_mut(&mut self) -> &mut Collaboration {
        &mut self.collab
    }
}
