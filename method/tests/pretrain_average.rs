//! Pre-training's tables as the average of the Q iterates
//! (`pretrain.iterate_average`, docs/method.md) and with actions a state
//! does not offer (`Env::legal_actions`), on toy tasks.

use capfarm_method::pretrain::pretrain_one;
use capfarm_method::qlearning::log_policy_table;
use capfarm_method::{PretrainActions, PretrainParams, RandomCapabilities};
use capfarm_tasks::env::{Collaboration, Step};
use capfarm_tasks::Env;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

mod common;
use common::OneStep;

fn params(iterate_average: f64) -> PretrainParams {
    PretrainParams {
        episodes: 20_000,
        alpha: 0.1,
        gamma: 0.9,
        epsilon_start: 1.0,
        epsilon_end: 0.1,
        actions: PretrainActions::All,
        disabled_gap: 10.0,
        random_capabilities: RandomCapabilities::Uniform,
        random_weights: Vec::new(),
        iterate_average,
    }
}

/// One state, one action, one step: the reward is 80 or 0 with
/// probability ½ each (the accept of an uncertain answer).
struct Coin {
    collab: Collaboration,
    rng: Xoshiro256PlusPlus,
}

impl Coin {
    fn new() -> Self {
        Coin {
            collab: Collaboration {
                capability_names: &["c"],
                action_names: &["accept"],
                required: vec![0],
                capabilities: 0,
            },
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
        }
    }
}

impl Env for Coin {
    fn n_states(&self) -> usize {
        1
    }
    fn collaboration(&self) -> &Collaboration {
        &self.collab
    }
    fn collaboration_mut(&mut self) -> &mut Collaboration {
        &mut self.collab
    }
    fn reset(&mut self, seed: Option<u64>) -> usize {
        capfarm_tasks::env::reseed(&mut self.rng, seed);
        0
    }
    fn step(&mut self, _: usize) -> Step {
        Step {
            obs: 0,
            reward: if self.rng.random_bool(0.5) { 80.0 } else { 0.0 },
            terminated: true,
            truncated: false,
        }
    }
}

#[test]
fn averaging_the_iterates_removes_the_noise_of_a_constant_step_size() {
    // Q = 40 in expectation. With α = 0.1 the last iterate keeps a
    // standard deviation of √(α/(2−α))·40 ≈ 9.2 around it; the average
    // over the last half (10,000 updates) is within a unit.
    let (mut last_err, mut avg_err) = (0f32, 0f32);
    for seed in 0..8 {
        let (q, _) = pretrain_one(&mut Coin::new(), &params(0.0), 0, seed);
        last_err = last_err.max((q[0] - 40.0).abs());
        let (q, _) = pretrain_one(&mut Coin::new(), &params(0.5), 0, seed);
        avg_err = avg_err.max((q[0] - 40.0).abs());
    }
    assert!(avg_err < 1.0, "averaged: {avg_err}");
    assert!(last_err > 5.0, "last iterate: {last_err}");
}

#[test]
fn an_unavailable_action_is_never_taken_and_has_probability_zero() {
    // Action 1 pays more but the state does not offer it.
    let mut env = OneStep::new(
        &["c"],
        &["free", "better", "other"],
        &[0, 0, 0],
        &[1.0, 5.0, 0.5],
    );
    env.legal = 0b101;
    let (q, _) = pretrain_one(&mut env, &params(0.5), 0, 4);
    assert_eq!(env.taken[1], 0, "taken: {:?}", env.taken);
    assert!(env.taken[0] > 0 && env.taken[2] > 0);
    assert_eq!(q[1], f32::NEG_INFINITY);
    assert!(q[0] > q[2], "{q:?}");
    let lp = log_policy_table(&q, 1, 3, 1, 0.3);
    assert_eq!(lp[1], f32::NEG_INFINITY);
    let total: f32 = lp.iter().map(|v| v.exp()).sum();
    assert!((total - 1.0).abs() < 1e-6, "{lp:?}");
}
