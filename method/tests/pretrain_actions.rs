//! Pre-training's action set (thesis §4.2, docs/method.md) on a toy task.

use capfarm_method::pretrain::{draw_combination, pretrain_one};
use capfarm_method::{PretrainActions, PretrainParams, RandomCapabilities};

mod common;
use common::OneStep;

/// One state; action 0 pays 1, action 1 (which needs capability 0) pays 2
/// whatever the human can do. Every episode is one step.
fn toy() -> OneStep {
    OneStep::new(&["c"], &["free", "needs_c"], &[0, 1], &[1.0, 2.0])
}

/// The toy task with two capabilities, counting the episodes of each
/// human capability combination.
fn two_caps() -> OneStep {
    OneStep::new(&["a", "b"], &["act"], &[0], &[0.0])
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
        random_capabilities: RandomCapabilities::Uniform,
        random_weights: Vec::new(),
        iterate_average: 0.0,
    }
}

#[test]
fn enabled_pretraining_never_takes_a_disabled_action() {
    let mut env = toy();
    let (q, _) = pretrain_one(&mut env, &params(PretrainActions::Enabled), 0, 3);
    assert_eq!(env.taken[1], 0, "combination 0 does not enable action 1");
    assert!(q[0] > 0.9, "action 0 learned: {q:?}");
    assert_eq!(q[1], q[0] - 7.0, "disabled action set gap below");
    // With the capability both are enabled and the better one wins.
    let mut env = toy();
    let (q, _) = pretrain_one(&mut env, &params(PretrainActions::Enabled), 1, 3);
    assert!(env.taken[1] > 0 && q[1] > q[0], "{q:?}");
}

#[test]
fn a_state_without_an_available_enabled_action_keeps_what_it_learned() {
    // Only `needs_c` is available, and combination 0 does not enable it:
    // pre-training takes it anyway (the available actions), and no floor
    // is set from the row's enabled values, which are all unavailable
    // (−∞): the table stays finite where the action is available.
    let mut env = toy();
    env.legal = 0b10;
    let (q, _) = pretrain_one(&mut env, &params(PretrainActions::Enabled), 0, 3);
    assert_eq!(env.taken[0], 0, "action 0 is not available");
    assert_eq!(q[0], f32::NEG_INFINITY);
    assert!(q[1] > 1.9 && q[1] <= 2.0, "action 1 learned: {q:?}");
}

#[test]
fn all_actions_pretraining_explores_everything() {
    let mut env = toy();
    let (q, _) = pretrain_one(&mut env, &params(PretrainActions::All), 0, 3);
    assert!(env.taken[1] > 0 && q[1] > q[0], "{q:?}");
}

#[test]
fn random_policy_keeps_every_action_learned() {
    // Index 2 = `random`: action 1 is enabled in the episodes whose human
    // has the capability, and nothing is overwritten afterwards.
    let mut env = toy();
    let (q, _) = pretrain_one(&mut env, &params(PretrainActions::Enabled), 2, 3);
    assert!(env.taken[1] > 0 && q[1] > q[0], "{q:?}");
}

#[test]
fn draw_combination_follows_the_cumulative_weights() {
    // Pinned: weights 0.8, 0.1, 0.05, 0.05 (as a prior, unnormalised ×2).
    let w = [1.6, 0.2, 0.1, 0.1];
    assert_eq!(draw_combination(&w, 0.0), 0);
    assert_eq!(draw_combination(&w, 0.799), 0);
    assert_eq!(draw_combination(&w, 0.801), 1);
    assert_eq!(draw_combination(&w, 0.899), 1);
    assert_eq!(draw_combination(&w, 0.93), 2);
    assert_eq!(draw_combination(&w, 0.99), 3);
    // A zero weight is never drawn.
    assert_eq!(draw_combination(&[0.0, 1.0], 0.0), 1);
}

/// `episodes[k] / n` is within 5 standard deviations of `p`.
fn assert_freq(hits: u64, n: u64, p: f64, what: &str) {
    let f = hits as f64 / n as f64;
    let sd = (p * (1.0 - p) / n as f64).sqrt();
    assert!(
        (f - p).abs() <= 5.0 * sd,
        "{what}: {f} over {n}, expected {p}"
    );
}

#[test]
fn random_collaborators_follow_the_prior_or_are_uniform() {
    // Index 4 = `random` for two capabilities. With the grid's prior
    // (thesis §5.2.2: {1,1} 0.8, the others 0.06), its collaborators
    // are drawn from it; without, uniformly (the first model).
    let n = 40_000;
    let mut p = params(PretrainActions::All);
    p.episodes = n;
    let mut env = two_caps();
    pretrain_one(&mut env, &p, 4, 11);
    for k in 0..4 {
        assert_freq(
            env.episodes[k],
            n,
            0.25,
            &format!("uniform, combination {k}"),
        );
    }
    p.random_capabilities = RandomCapabilities::Prior;
    let total = 0.8 + 3.0 * 0.06;
    p.random_weights = vec![0.06 / total, 0.06 / total, 0.06 / total, 0.8 / total];
    let mut env = two_caps();
    pretrain_one(&mut env, &p, 4, 11);
    for k in 0..4 {
        assert_freq(
            env.episodes[k],
            n,
            p.random_weights[k],
            &format!("prior, combination {k}"),
        );
    }
    // A fixed combination ignores the prior.
    let mut env = two_caps();
    pretrain_one(&mut env, &p, 1, 11);
    assert_eq!(env.episodes, [0, n, 0, 0]);
}
