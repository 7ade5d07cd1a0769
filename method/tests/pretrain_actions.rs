//! Pre-training's action set (thesis §4.2, docs/method.md) on a toy task.

use capfarm_method::pretrain::pretrain_one;
use capfarm_method::{PretrainActions, PretrainParams};
use capfarm_tasks::env::Step;
use capfarm_tasks::Env;

/// One state; action 0 pays 1, action 1 (which needs capability 0) pays 2
/// whatever the human can do. Every episode is one step.
struct Toy {
    caps: u32,
    taken: [u64; 2],
}

impl Env for Toy {
    fn n_states(&self) -> usize {
        1
    }
    fn n_actions(&self) -> usize {
        2
    }
    fn capability_names(&self) -> &[&'static str] {
        &["c"]
    }
    fn action_names(&self) -> &[&'static str] {
        &["free", "needs_c"]
    }
    fn required_capabilities(&self, a: usize) -> u32 {
        a as u32
    }
    fn set_capabilities(&mut self, mask: u32) {
        self.caps = mask;
    }
    fn capabilities(&self) -> u32 {
        self.caps
    }
    fn reset(&mut self, _: Option<u64>) -> usize {
        0
    }
    fn step(&mut self, a: usize) -> Step {
        self.taken[a] += 1;
        Step {
            obs: 0,
            reward: 1.0 + a as f32,
            terminated: true,
            truncated: false,
        }
    }
}

fn params(actions: PretrainActions) -> PretrainParams {
    PretrainParams {
        episodes: 2000,
        alpha: 0.1,
        gamma: 0.9,
        epsilon_start: 1.0,
        epsilon_end: 0.1,
        actions,
        disabled_gap: 7.0,
    }
}

#[test]
fn enabled_pretraining_never_takes_a_disabled_action() {
    let mut env = Toy {
        caps: 0,
        taken: [0; 2],
    };
    let (q, _) = pretrain_one(&mut env, &params(PretrainActions::Enabled), 0, 3);
    assert_eq!(env.taken[1], 0, "combination 0 does not enable action 1");
    assert!(q[0] > 0.9, "action 0 learned: {q:?}");
    assert_eq!(q[1], q[0] - 7.0, "disabled action set gap below");
    // With the capability both are enabled and the better one wins.
    let mut env = Toy {
        caps: 0,
        taken: [0; 2],
    };
    let (q, _) = pretrain_one(&mut env, &params(PretrainActions::Enabled), 1, 3);
    assert!(env.taken[1] > 0 && q[1] > q[0], "{q:?}");
}

#[test]
fn all_actions_pretraining_explores_everything() {
    let mut env = Toy {
        caps: 0,
        taken: [0; 2],
    };
    let (q, _) = pretrain_one(&mut env, &params(PretrainActions::All), 0, 3);
    assert!(env.taken[1] > 0 && q[1] > q[0], "{q:?}");
}

#[test]
fn random_policy_keeps_every_action_learned() {
    // Index 2 = `random`: action 1 is enabled in the episodes whose human
    // has the capability, and nothing is overwritten afterwards.
    let mut env = Toy {
        caps: 0,
        taken: [0; 2],
    };
    let (q, _) = pretrain_one(&mut env, &params(PretrainActions::Enabled), 2, 3);
    assert!(env.taken[1] > 0 && q[1] > q[0], "{q:?}");
}
