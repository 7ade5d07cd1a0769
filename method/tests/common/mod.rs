//! The toy task of the method's tests.

use capfarm_tasks::env::{Collaboration, Step};
use capfarm_tasks::Env;

/// One state; every episode is one step, in which action `a` pays
/// `rewards[a]` whatever the human can do. Counts the actions taken and
/// the episodes of each human capability combination.
pub struct OneStep {
    collab: Collaboration,
    rewards: Vec<f32>,
    /// Times each action was taken.
    pub taken: Vec<u64>,
    /// Episodes per human capability combination.
    pub episodes: Vec<u64>,
    /// The actions the state offers (`Env::legal_actions`; all by default).
    pub legal: u32,
}

impl OneStep {
    /// The toy with these capabilities and actions, `C(a)` = `required[a]`.
    pub fn new(
        capabilities: &'static [&'static str],
        actions: &'static [&'static str],
        required: &[u32],
        rewards: &[f32],
    ) -> Self {
        OneStep {
            collab: Collaboration {
                capability_names: capabilities,
                action_names: actions,
                required: required.to_vec(),
                capabilities: 0,
            },
            rewards: rewards.to_vec(),
            taken: vec![0; actions.len()],
            episodes: vec![0; 1 << capabilities.len()],
            legal: u32::MAX >> (32 - actions.len()),
        }
    }
}

impl Env for OneStep {
    fn n_states(&self) -> usize {
        1
    }
    fn collaboration(&self) -> &Collaboration {
        &self.collab
    }
    fn collaboration_mut(&mut self) -> &mut Collaboration {
        &mut self.collab
    }
    fn legal_actions(&self, _: usize) -> u32 {
        self.legal
    }
    fn reset(&mut self, _: Option<u64>) -> usize {
        self.episodes[self.collab.capabilities as usize] += 1;
        0
    }
    fn step(&mut self, a: usize) -> Step {
        self.taken[a] += 1;
        Step {
            obs: 0,
            reward: self.rewards[a],
            terminated: true,
            truncated: false,
        }
    }
}
