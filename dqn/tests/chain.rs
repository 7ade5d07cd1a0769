//! The DQN on a tiny deterministic chain MDP (a real `Env`, real libtorch):
//! it learns the optimal return; the learner's order of store / sync /
//! train is SB3's; a deployment trial is bit-identical given its seed.

use capfarm_dqn::learn::{Learner, Transition};
use capfarm_dqn::net::init_weights;
use capfarm_dqn::params::{DqnDeployParams, DqnParams, DqnTrialSpec, NetShape};
use capfarm_dqn::{pretrain, pretrain_with, q_table, run_trial};
use capfarm_method::params::{BeliefPolicy, Estimator, Exploration, InitPolicy};
use capfarm_method::pretrain::{build_tables, sample_all};
use capfarm_method::qlearning::argmax;
use capfarm_method::tables::TableDims;
use capfarm_method::SamplingParams;
use capfarm_tasks::env::Collaboration;
use capfarm_tasks::{Env, Step};

const N: usize = 6;
const LIMIT: u32 = 20;

/// States 0..6 in a row, start 0, goal 5 (+1, terminal), every other step
/// −0.1; actions: left, right, and `jump` (two to the right), which needs
/// capability `c_jump` (without it, jump stays put). Optimal return from 0:
/// with `c_jump` 2 jumps + 1 right (3 steps: 1 − 0.2 = 0.8), else 5 rights
/// (1 − 0.4 = 0.6). A state's features: the one-hot of its index.
#[derive(Clone)]
struct Chain {
    s: usize,
    t: u32,
    collab: Collaboration,
}

impl Env for Chain {
    fn n_states(&self) -> usize {
        N
    }
    fn collaboration(&self) -> &Collaboration {
        &self.collab
    }
    fn collaboration_mut(&mut self) -> &mut Collaboration {
        &mut self.collab
    }
    fn reset(&mut self, _seed: Option<u64>) -> usize {
        self.s = 0;
        self.t = 0;
        0
    }
    fn step(&mut self, a: usize) -> Step {
        self.s = match a {
            0 => self.s.saturating_sub(1),
            1 => self.s + 1,
            _ if self.collab.capabilities & 1 != 0 => (self.s + 2).min(N - 1),
            _ => self.s,
        };
        self.t += 1;
        let terminated = self.s == N - 1;
        Step {
            obs: self.s,
            reward: if terminated { 1.0 } else { -0.1 },
            terminated,
            truncated: !terminated && self.t >= LIMIT,
        }
    }
}

fn chain(caps: u32) -> Chain {
    Chain {
        s: 0,
        t: 0,
        collab: Collaboration {
            capability_names: &["c_jump"],
            action_names: &["left", "right", "jump"],
            required: vec![0, 0, 1],
            capabilities: caps,
        },
    }
}

fn learner_params() -> DqnParams {
    DqnParams {
        hidden: vec![32, 32],
        gamma: 0.9,
        batch_size: 64,
        learning_starts: 100,
        train_freq: 1,
        target_update_interval: 100,
        exploration_initial_eps: 1.0,
        exploration_final_eps: 0.05,
        exploration_fraction: 0.5,
        ..DqnParams::navigation()
    }
}

/// The return of the greedy policy of `q` (`[S][A]`) from the start.
fn greedy_return(q: &[f32], caps: u32) -> f32 {
    let mut env = chain(caps);
    let mut s = env.reset(None);
    let mut ret = 0.0;
    loop {
        let st = env.step(argmax(&q[s * 3..s * 3 + 3]));
        ret += st.reward;
        s = st.obs;
        if st.terminated || st.truncated {
            return ret;
        }
    }
}

/// A cut by the step limit is stored as not terminal (its target
/// bootstraps from the real next state, SB3's `handle_timeout_termination`);
/// reaching the goal is stored as terminal.
#[test]
fn a_time_limit_cut_is_stored_as_not_terminal() {
    let mut env = chain(0);
    let s0 = env.reset(None);
    let (mut s, mut stored) = (s0, Vec::new());
    loop {
        let st = env.step(0); // left, at the wall: never the goal
        stored.push((Transition::of(s, 0, &st), st.truncated));
        s = st.obs;
        if st.terminated || st.truncated {
            break;
        }
    }
    assert_eq!(stored.len(), LIMIT as usize);
    let (last, truncated) = stored.last().unwrap();
    assert!(*truncated, "the walk ends by the step limit");
    assert!(
        !last.terminated,
        "a truncated step is not terminal: {last:?}"
    );
    assert_eq!((last.obs, last.action, last.next_obs), (0, 0, 0));
    let mut s = env.reset(None);
    let last = loop {
        let st = env.step(1);
        let t = Transition::of(s, 1, &st);
        s = st.obs;
        if st.terminated || st.truncated {
            break t;
        }
    };
    assert!(last.terminated && last.reward == 1.0, "{last:?}");
    assert_eq!(last.next_obs as usize, N - 1);
}

#[test]
fn dqn_finds_the_optimal_return_on_a_chain() {
    let p = learner_params();
    for (caps, optimal) in [(0u32, 0.6f32), (1, 0.8)] {
        let mut env = chain(caps);
        let net = pretrain(&mut env, &p, 4000, caps as usize, 11);
        assert_eq!(net.env_steps, 4000);
        let shape = NetShape::of(&env, &p.hidden);
        let q = q_table(&shape, &net.weights, &env);
        assert_eq!(q.len(), N * 3);
        let ret = greedy_return(&q, caps);
        assert!(
            (ret - optimal).abs() < 1e-5,
            "caps {caps}: greedy return {ret}, optimal {optimal}, Q {q:?}"
        );
    }
}

#[test]
fn random_draws_its_collaborators_from_the_given_weights() {
    let p = learner_params();
    // `random` is index 2 of the one-capability chain. Without weights it
    // is `pretrain`'s uniform draw, bit for bit.
    let uniform = pretrain(&mut chain(0), &p, 300, 2, 5);
    assert_eq!(pretrain_with(&mut chain(0), &p, 300, 2, 5, &[]), uniform);
    // With all the weight on one combination, `random` learns that
    // collaborator's optimal behaviour.
    for (caps, weights, optimal) in [(0u32, [1.0, 0.0], 0.6f32), (1, [0.0, 1.0], 0.8)] {
        let mut env = chain(caps);
        let net = pretrain_with(&mut env, &p, 4000, 2, 11, &weights);
        let shape = NetShape::of(&env, &p.hidden);
        let ret = greedy_return(&q_table(&shape, &net.weights, &env), caps);
        assert!(
            (ret - optimal).abs() < 1e-5,
            "weights {weights:?}: greedy return {ret} with collaborator {caps}, optimal {optimal}"
        );
    }
}

#[test]
fn pretraining_is_deterministic_in_its_seed() {
    let p = DqnParams {
        learning_starts: 10,
        ..learner_params()
    };
    let a = pretrain(&mut chain(0), &p, 300, 0, 5);
    let b = pretrain(&mut chain(0), &p, 300, 0, 5);
    let c = pretrain(&mut chain(0), &p, 300, 0, 6);
    assert_eq!(a, b);
    assert_ne!(a.weights, c.weights);
}

#[test]
fn target_syncs_before_the_gradient_step_of_the_same_env_step() {
    // learning_starts 0, train every step, sync every 5 steps: after step 5
    // the target holds the online weights after 4 updates.
    let p = DqnParams {
        learning_starts: 0,
        target_update_interval: 5,
        ..learner_params()
    };
    let env = chain(0);
    let shape = NetShape::of(&env, &p.hidden);
    let mut l = Learner::new(&shape, &p, &init_weights(&shape, 1), 1, 2);
    let start = l.weights();
    let t = |s: u32| Transition {
        obs: s,
        action: 1,
        reward: -0.1,
        next_obs: s + 1,
        terminated: false,
    };
    let mut after_four = Vec::new();
    for i in 0..5 {
        assert!(l.observe(&env, t(i)));
        if i == 3 {
            after_four = l.weights();
            assert_eq!(l.target_weights(), start, "no sync before step 5");
        }
    }
    assert_eq!(l.updates(), 5);
    assert_ne!(after_four, start);
    assert_eq!(l.target_weights(), after_four);
    assert_ne!(l.weights(), after_four);
}

fn spec(steps: u64) -> DqnTrialSpec {
    DqnTrialSpec {
        estimator: Estimator::Policy,
        exploration: Exploration::RlcPolicy,
        init_policy: InitPolicy::Random,
        true_capabilities: 0,
        prior: vec![0.5, 0.5],
        deploy: DqnDeployParams {
            steps,
            learner: DqnParams {
                exploration_initial_eps: 0.8,
                exploration_final_eps: 0.0,
                exploration_fraction: 0.85,
                ..learner_params()
            },
            batch_len: 4,
            kappa: 0.5,
            kappa_pre: 0.5,
            thresholds: vec![0.5],
            belief: BeliefPolicy::Deterministic,
            mask_exploitation: false,
            intervals: 4,
        },
    }
}

/// The 2^1 + 1 networks pre-trained briefly, and the tables built from
/// their Q-tables exactly as for tabular Q.
fn deployed() -> (Vec<Vec<f32>>, capfarm_method::PolicyTables) {
    let p = learner_params();
    let env = chain(0);
    let shape = NetShape::of(&env, &p.hidden);
    let nets: Vec<Vec<f32>> = (0..3)
        .map(|i| pretrain(&mut chain(0), &p, 1500, i, 3).weights)
        .collect();
    let q: Vec<f32> = nets.iter().flat_map(|w| q_table(&shape, w, &env)).collect();
    let sampling = SamplingParams {
        episodes: 20,
        tau: 0.1,
        laplace: 1.0,
    };
    let counts = sample_all(|| chain(0), &q, &sampling, 3);
    let dims = TableDims {
        n_states: N,
        n_actions: 3,
        n_caps: 1,
    };
    let tables = build_tables(dims, &q, &counts, 1.0, 0.1);
    (nets, tables)
}

#[test]
fn a_trial_is_bit_identical_given_its_seed() {
    let (nets, tables) = deployed();
    let s = spec(1200);
    let run = |seed| run_trial(&mut chain(0), &nets[2], &tables.view(), &s, seed);
    let (a, b, c) = (run(9), run(9), run(10));
    let bits = |o: &capfarm_method::TrialOutput| {
        let f = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        (
            f(&o.returns),
            o.steps.clone(),
            f(&o.beliefs),
            f(&o.accuracy),
            f(&o.hamming),
            o.env_steps,
            o.estimator_updates,
            o.estimated_steps,
        )
    };
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
    assert_eq!(a.env_steps, 1200);
    assert_eq!(a.steps.iter().map(|&n| n as u64).sum::<u64>(), 1200);
    assert_eq!(a.accuracy.len(), 4);
    assert_eq!(a.beliefs.len(), a.returns.len());
    assert!(a.estimator_updates > 0);
}

/// Algorithm 2, line 4: an exploratory step is not evidence. With ε = 1
/// throughout every step explores and the belief stays at the prior; with
/// ε = 0 every step is estimated.
#[test]
fn exploratory_steps_are_kept_out_of_the_estimate() {
    let (nets, tables) = deployed();
    let with_epsilon = |eps: f64| {
        let mut s = spec(400);
        s.exploration = Exploration::Rl;
        s.deploy.learner.exploration_initial_eps = eps;
        s.deploy.learner.exploration_final_eps = eps;
        run_trial(&mut chain(0), &nets[2], &tables.view(), &s, 5)
    };
    let explored = with_epsilon(1.0);
    assert_eq!(explored.env_steps, 400);
    assert_eq!(explored.estimated_steps, 0);
    assert_eq!(explored.estimator_updates, 0);
    assert!(
        explored.beliefs.iter().all(|&b| b == 0.5),
        "moved from the prior"
    );
    let greedy = with_epsilon(0.0);
    assert_eq!(greedy.estimated_steps, greedy.env_steps);
    assert!(greedy.estimator_updates > 0);
}

#[test]
fn forwarding_each_distinct_state_once_gives_the_full_batchs_loss_and_gradient() {
    use capfarm_dqn::learn::{huber, td_target};
    use capfarm_dqn::net::{forward, to_tensors};
    use capfarm_dqn::params::Precision;
    use capfarm_dqn::tch::Tensor;
    let p = learner_params();
    let env = chain(1);
    let shape = NetShape::of(&env, &p.hidden);
    let mut l = Learner::new(&shape, &p, &init_weights(&shape, 3), 1, 9);
    // 40 draws over 6 states: every state repeated, actions and ends mixed.
    let batch: Vec<Transition> = (0..40u32)
        .map(|i| Transition {
            obs: (i * 7) % 5,
            action: (i % 3) as u8,
            reward: i as f32 * 0.1 - 1.0,
            next_obs: (i * 3) % 6,
            terminated: i % 4 == 0,
        })
        .collect();
    let (loss, grads) = l.loss_and_grads(&env, &batch);

    // The reference: every draw through both networks, as SB3 does it.
    let online: Vec<Tensor> = to_tensors(&shape, &l.weights(), 1)
        .into_iter()
        .map(|t| t.set_requires_grad(true))
        .collect();
    let target = to_tensors(&shape, &l.target_weights(), 1);
    let col =
        |f: fn(&Transition) -> i64| Tensor::from_slice(&batch.iter().map(f).collect::<Vec<_>>());
    let next_q = capfarm_dqn::tch::no_grad(|| {
        forward(&target, &col(|t| t.next_obs as i64), 1, Precision::F32)
    });
    let r: Vec<f32> = batch.iter().map(|t| t.reward).collect();
    let nt: Vec<f32> = batch
        .iter()
        .map(|t| if t.terminated { 0.0 } else { 1.0 })
        .collect();
    let y = td_target(
        &Tensor::from_slice(&r),
        &Tensor::from_slice(&nt),
        &next_q,
        p.gamma,
    );
    let q = forward(&online, &col(|t| t.obs as i64), 1, Precision::F32)
        .gather(1, &col(|t| t.action as i64).unsqueeze(1), false)
        .squeeze_dim(1);
    let want_loss = huber(&q, &y);
    let want = Tensor::run_backward(&[&want_loss], &online, false, false);

    let want_loss = f64::try_from(want_loss).unwrap();
    assert!(
        (loss - want_loss).abs() < 1e-6 * want_loss.abs().max(1.0),
        "{loss} vs {want_loss}"
    );
    assert_eq!(grads.len(), want.len());
    let mut nonzero = 0;
    for (g, w) in grads.iter().zip(&want) {
        let (g, w) = (
            Vec::<f32>::try_from(g.reshape([-1])).unwrap(),
            Vec::<f32>::try_from(w.reshape([-1])).unwrap(),
        );
        assert_eq!(g.len(), w.len());
        // Float additions in another order: equal to ~1e-6 of the scale.
        let scale = w.iter().fold(0f32, |m, x| m.max(x.abs()));
        for (x, y) in g.iter().zip(&w) {
            assert!(
                (x - y).abs() <= 1e-5 * scale,
                "gradient {x} vs {y} (scale {scale})"
            );
            nonzero += (*y != 0.0) as usize;
        }
    }
    assert!(
        nonzero > 100,
        "the gradient must not be trivially zero ({nonzero})"
    );
}
