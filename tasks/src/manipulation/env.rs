//! The manipulation environment: board, robot, simulated human.

use super::params::{ManipulationParams, Rewards};
use crate::env::{Collaboration, Env, Step};
use crate::error::ParamError;
use capfarm_planner::board::{
    decode_index, index, l_e, on_table, Cell, Layout, BLUE, COLOURS, EMPTY, ORANGE, RED, SLOTS,
};
use capfarm_planner::{Command, Intent, Move, Perception, PlanCache, Query};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::sync::Arc;

/// Capability names, in bit order: `c_green` is bit 0, `c_swap` bit 1.
pub const CAPABILITY_NAMES: [&str; 2] = ["c_green", "c_swap"];
/// Bit of `c_green` (tells red from orange).
pub const C_GREEN: u32 = 1;
/// Bit of `c_swap` (swaps two objects in one move).
pub const C_SWAP: u32 = 2;

/// Action names, in action-index order (thesis §5.3.2).
pub const ACTION_NAMES: [&str; 9] = [
    "place_red",
    "place_orange",
    "place_blue",
    "swap_red",
    "swap_orange",
    "swap_blue",
    "ask_swap_red",
    "ask_swap_orange",
    "ask_swap_blue",
];

/// What an action index means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionKind {
    /// The robot places an object of this colour from the table.
    Place(Cell),
    /// The robot swaps an object of this colour with one of another colour.
    Swap(Cell),
    /// The robot asks the human to swap an object of this colour.
    AskSwap(Cell),
}

impl ActionKind {
    /// The kind of action index `a` (`0..9`).
    pub fn of(a: usize) -> ActionKind {
        let c = COLOURS[a % 3];
        match a / 3 {
            0 => ActionKind::Place(c),
            1 => ActionKind::Swap(c),
            _ => ActionKind::AskSwap(c),
        }
    }
}

/// The manipulation task as an [`Env`].
///
/// State index: the layout as a base-4 number, `Σ cell_i · 4^i` with
/// empty 0, red 1, orange 2, blue 3, so `|S| = 4^6 = 4096`.
#[derive(Debug, Clone)]
pub struct ManipulationEnv {
    p: ManipulationParams,
    rewards: Rewards,
    collab: Collaboration,
    rng: Xoshiro256PlusPlus,
    cache: Arc<PlanCache>,
    layout: Layout,
    steps: u32,
}

impl ManipulationEnv {
    /// Builds the task; fails (one line) when the action table does not
    /// cover exactly the nine actions, names an unknown capability, or a
    /// number is out of range.
    pub fn new(params: ManipulationParams, cache: Arc<PlanCache>) -> Result<Self, ParamError> {
        params.validate()?;
        let collab = Collaboration::new(
            "manipulation",
            &params.actions,
            &ACTION_NAMES,
            &CAPABILITY_NAMES,
        )?;
        Ok(ManipulationEnv {
            rewards: params.rewards.clone(),
            p: params,
            collab,
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
            cache,
            layout: [EMPTY; SLOTS],
            steps: 0,
        })
    }

    /// The board now.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The plan cache this environment asks.
    pub fn cache(&self) -> &Arc<PlanCache> {
        &self.cache
    }

    /// Puts the episode in a given layout (for tests and examples); returns
    /// its state index.
    pub fn place(&mut self, layout: Layout) -> usize {
        self.layout = layout;
        self.steps = 0;
        index(&self.layout)
    }

    /// How the human sees colours.
    fn human_view(&self) -> Perception {
        if self.collab.capabilities & C_GREEN != 0 {
            Perception::Full
        } else {
            Perception::RedOrangeAlike
        }
    }

    /// The robot executes `cmd` with one of the planner's equally good
    /// plans (it sees every colour). Returns whether it moved.
    fn robot_move(&mut self, cmd: Command) -> bool {
        let c = self.cache.candidates(&Query::new(
            &self.layout,
            Perception::Full,
            cmd,
            Intent::Improve,
        ));
        if !c.is_empty() {
            let plan = c[self.rng.random_range(0..c.len())];
            self.layout = plan.mv.apply(&self.layout);
        }
        !c.is_empty()
    }

    /// The human executes `cmd` as it perceives the board: greedy with
    /// probability `human_improve_prob`, else a move with `ΔL_e ≥ 0` (the
    /// greedy set when no such move exists). Returns whether it moved.
    fn human_move(&mut self, cmd: Command) -> bool {
        let view = self.human_view();
        let intent = if self.rng.random_bool(self.p.human_improve_prob) {
            Intent::Improve
        } else {
            Intent::Worsen
        };
        let mut c = self
            .cache
            .candidates(&Query::new(&self.layout, view, cmd, intent));
        if c.is_empty() && intent == Intent::Worsen {
            c = self
                .cache
                .candidates(&Query::new(&self.layout, view, cmd, Intent::Improve));
        }
        if c.is_empty() {
            return false;
        }
        let plan = c[self.rng.random_range(0..c.len())];
        self.layout = match plan.mv {
            // A colour-blind human reaching for "red" takes a red or an
            // orange object from the table, each object equally likely.
            Move::Place { slot, colour: RED } if view == Perception::RedOrangeAlike => {
                let reds = on_table(&self.layout, Perception::Full, RED);
                let oranges = on_table(&self.layout, Perception::Full, ORANGE);
                let real = if self.rng.random_range(0..reds + oranges) < reds {
                    RED
                } else {
                    ORANGE
                };
                Move::Place { slot, colour: real }.apply(&self.layout)
            }
            mv => mv.apply(&self.layout),
        };
        true
    }
}

impl Env for ManipulationEnv {
    fn n_states(&self) -> usize {
        4usize.pow(SLOTS as u32)
    }
    /// One-hot slots (thesis §5.3.2): each of the 6 slots is a one-hot of
    /// its 4 values (empty, red, orange, blue), `6 × 4 = 24` features.
    fn n_features(&self) -> usize {
        SLOTS * 4
    }
    /// Feature `4·i + v` is 1 when slot `i` holds value `v`: 6 active
    /// features per state.
    fn features(&self, state: usize, out: &mut Vec<u32>) {
        out.clear();
        let layout = decode_index(state);
        out.extend((0..SLOTS).map(|i| (4 * i + layout[i] as usize) as u32));
    }

    /// A random start (thesis §5.3.1): `n` objects on the board, `n` drawn
    /// uniformly from `SLOTS − max_empty_slots ..= SLOTS`, the objects and
    /// their slots uniformly at random, the rest on the table; a start that
    /// is already a goal layout is drawn again.
    fn reset(&mut self, seed: Option<u64>) -> usize {
        crate::env::reseed(&mut self.rng, seed);
        let min_on_board = SLOTS - self.p.max_empty_slots as usize;
        loop {
            let n = self.rng.random_range(min_on_board..=SLOTS);
            let mut objects = [RED, RED, ORANGE, ORANGE, BLUE, BLUE];
            let mut slots = [0usize, 1, 2, 3, 4, 5];
            objects.shuffle(&mut self.rng);
            slots.shuffle(&mut self.rng);
            let mut l = [EMPTY; SLOTS];
            for i in 0..n {
                l[slots[i]] = objects[i];
            }
            if l_e(&l, Perception::Full) > 0 {
                self.layout = l;
                break;
            }
        }
        self.steps = 0;
        index(&self.layout)
    }

    /// One step: the robot's command, then (unless the board is sorted or
    /// the human already answered a request) the human's own turn.
    fn step(&mut self, action: usize) -> Step {
        let r = &self.rewards;
        let before = l_e(&self.layout, Perception::Full);
        let mut reward = 0.0;
        let mut human_done = false;
        let mut swap_took_turn = false;
        match ActionKind::of(action) {
            ActionKind::Place(c) => {
                reward += r.place;
                self.robot_move(Command::Place(c));
            }
            ActionKind::Swap(c) => {
                reward += r.swap;
                // Three manipulations that occupy the board and the table's
                // spare space: the human's turn passes idle (docs/manipulation.md).
                let moved = self.robot_move(Command::Swap(c));
                swap_took_turn = moved && self.p.robot_swap_takes_human_turn;
            }
            ActionKind::AskSwap(c) => {
                // Answered only by a human who can swap (and finds a swap of
                // what it takes to be colour `c`); that uses its turn.
                if self.collab.capabilities & C_SWAP != 0 && self.human_move(Command::Swap(c)) {
                    reward += self.rewards.ask_swap_answered;
                    human_done = true;
                }
            }
        }
        let r = &self.rewards;
        let after_robot = l_e(&self.layout, Perception::Full);
        if after_robot == before {
            reward += r.no_change;
        }
        let mut terminated = after_robot == 0;
        if !terminated && swap_took_turn {
            reward += self.rewards.human_idle;
        } else if !terminated && !human_done {
            let swaps =
                self.collab.capabilities & C_SWAP != 0 && !self.p.human_swaps_only_when_asked;
            if !self.human_move(Command::AnyMove { swaps }) {
                reward += self.rewards.human_idle;
            }
            terminated = l_e(&self.layout, Perception::Full) == 0;
        }
        if terminated {
            reward += self.rewards.goal;
        }
        self.steps += 1;
        Step::limited(
            index(&self.layout),
            reward,
            terminated,
            self.steps,
            self.p.max_steps,
        )
    }

    fn collaboration(&self) -> &Collaboration {
        &self.collab
    }
    fn collaboration_mut(&mut self) -> &mut Collaboration {
        &mut self.collab
    }
}
