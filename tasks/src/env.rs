//! The task contract shared by every task (Gymnasium style).

/// The outcome of one [`Env::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The next observation (a state index for tabular tasks).
    pub obs: usize,
    /// The immediate reward `r_{t+1}`.
    pub reward: f32,
    /// The episode reached a terminal state (e.g. the goal).
    pub terminated: bool,
    /// The episode was cut by the step limit.
    pub truncated: bool,
}

/// Gymnasium's `reset(seed)`: `Some(seed)` reseeds a task's generator,
/// `None` continues its stream.
pub fn reseed(rng: &mut rand_xoshiro::Xoshiro256PlusPlus, seed: Option<u64>) {
    if let Some(s) = seed {
        *rng = rand::SeedableRng::seed_from_u64(s);
    }
}

/// The human–robot distance as a task's state sees it, in three bands
/// (navigation, thesis §5.2.1: close, safe, far; the Scavenger Hunt,
/// §5.4.2: right behind the robot, lagging within `d_max`, beyond it).
/// Each task says where its bands begin.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DistanceStatus {
    /// Close to the robot.
    Close = 0,
    /// Further, but not far (navigation: "safe"; Scavenger Hunt: lagging
    /// within `d_max`).
    Safe = 1,
    /// Far from the robot.
    Far = 2,
}

/// Who can do what in a task: its capability and action names, `C(a)` of
/// every action (thesis §4.3) and the simulated human's true capabilities.
/// Every task holds one ([`Collaboration::new`] reads the task's
/// `[task.actions]` table); [`Env`]'s accessors read it.
#[derive(Debug, Clone, PartialEq)]
pub struct Collaboration {
    /// Capability names, in order (bit `i` of a mask).
    pub capability_names: &'static [&'static str],
    /// Action names, in action-index order.
    pub action_names: &'static [&'static str],
    /// `C(a)` of each action as a capability mask.
    pub required: Vec<u32>,
    /// The simulated human's true capabilities (a mask).
    pub capabilities: u32,
}

impl Step {
    /// A step of an episode with a step limit (Gymnasium's `TimeLimit`):
    /// truncated when the `steps`-th step reaches `max_steps` without
    /// terminating.
    pub fn limited(obs: usize, reward: f32, terminated: bool, steps: u32, max_steps: u32) -> Step {
        Step {
            obs,
            reward,
            terminated,
            truncated: !terminated && steps >= max_steps,
        }
    }
}

/// Every one of `n_actions` actions, as a bit mask (at most 32 actions).
#[inline]
pub fn all_actions(n_actions: usize) -> u32 {
    debug_assert!(n_actions <= 32, "at most 32 actions");
    (u64::MAX >> (64 - n_actions)) as u32
}

/// A collaborative task with a simulated human of known (to the simulator)
/// capabilities.
///
/// The environment owns its random number generator: `reset(Some(seed))`
/// reseeds it, `reset(None)` continues the stream (as in Gymnasium), so a
/// trial seeds once and every later episode follows deterministically.
pub trait Env {
    /// Number of discrete states `|S|`.
    fn n_states(&self) -> usize;
    /// The task's names, `C(a)` and the human's capabilities.
    fn collaboration(&self) -> &Collaboration;
    /// The same, to set the human's capabilities.
    fn collaboration_mut(&mut self) -> &mut Collaboration;
    /// Starts an episode; `Some(seed)` reseeds the environment's generator.
    fn reset(&mut self, seed: Option<u64>) -> usize;
    /// Applies action `a` and advances the simulation by one step.
    fn step(&mut self, action: usize) -> Step;

    /// Number of actions `|A|`.
    fn n_actions(&self) -> usize {
        self.collaboration().action_names.len()
    }
    /// The task's capability names, in order (bit `i` of a mask).
    fn capability_names(&self) -> &[&'static str] {
        self.collaboration().capability_names
    }
    /// Action names, in action-index order.
    fn action_names(&self) -> &[&'static str] {
        self.collaboration().action_names
    }
    /// `C(a)` as a capability bit mask: the capabilities action `a` requires.
    fn required_capabilities(&self, action: usize) -> u32 {
        self.collaboration().required[action]
    }
    /// The actions available in `state`, as a bit mask over actions (bit
    /// `a` set: `a` may be taken). By default every action, in every state.
    /// A task whose action set depends on the state (the Scavenger Hunt: a
    /// done room offers only the two drives, docs/scavenger.md) narrows it;
    /// the method then never takes, explores or scores an unavailable
    /// action (its pre-trained value is −∞, docs/method.md).
    fn legal_actions(&self, state: usize) -> u32 {
        let _ = state;
        all_actions(self.n_actions())
    }
    /// Sets the simulated human's true capabilities (a mask).
    fn set_capabilities(&mut self, mask: u32) {
        self.collaboration_mut().capabilities = mask;
    }
    /// The simulated human's current capabilities.
    fn capabilities(&self) -> u32 {
        self.collaboration().capabilities
    }

    /// Number of capabilities `n`.
    fn n_capabilities(&self) -> usize {
        self.capability_names().len()
    }
    /// Number of capability combinations `2^n`.
    fn n_combinations(&self) -> usize {
        1 << self.n_capabilities()
    }

    /// Length of the observation's feature vector (a network's input): by
    /// default the one-hot of the state index, `|S|`.
    fn n_features(&self) -> usize {
        self.n_states()
    }
    /// The active (value 1) features of `state`, in increasing order, into
    /// `out` (cleared first); every other feature is 0. By default the
    /// one-hot of the state index. Every state of a task has the same
    /// number of active features.
    fn features(&self, state: usize, out: &mut Vec<u32>) {
        out.clear();
        out.push(state as u32);
    }
}
