//! DQN pre-training (thesis §4.5.2 with §5.2.2 / §5.3.6's DQN parameters)
//! and the Q-tables of enumerable tasks.
//!
//! As the tabular pre-training (`capfarm_method::pretrain`): one network
//! per capability combination `k` (the simulated human has exactly `k`)
//! plus `random` (its collaborator redrawn at the start of every episode:
//! uniformly over the combinations, or from the grid's prior with
//! `pretrain.random_capabilities = "prior"`), ε-greedy over *all* actions, so the human's capabilities shape
//! the rewards, never the action set. The run is `steps` environment steps
//! (the thesis's 2,000,000); the step budget cuts the last episode.

use crate::learn::{epsilon, Learner, Transition};
use crate::net::{active_features, forward, init_weights, to_tensors};
use crate::params::{DqnParams, NetShape, Precision};
use capfarm_method::pretrain::draw_combination;
use capfarm_method::qlearning::argmax;
use capfarm_method::seed::table_stream;
use capfarm_tasks::Env;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use tch::Tensor;

/// A pre-trained network.
#[derive(Debug, Clone, PartialEq)]
pub struct Pretrained {
    /// Flat weights ([`crate::net`]'s layout).
    pub weights: Vec<f32>,
    /// Environment steps taken.
    pub env_steps: u64,
}

/// Every DQN computation runs on one thread: parallelism comes from worker
/// processes (measured faster, docs/dqn.md), and a fixed thread count keeps
/// the bits of a unit the same wherever it runs.
pub fn single_threaded() {
    tch::set_num_threads(1);
}

/// The number of active features of every state of `env`.
pub fn per_state<E: Env>(env: &E) -> usize {
    let mut f = Vec::new();
    env.features(0, &mut f);
    f.len()
}

/// Pre-trains policy `index` (`k < 2^n`: combination `k`; `2^n`: random,
/// its collaborators uniform) for `steps` environment steps. Deterministic
/// in `seed`: the weights start from table stream family 5, the agent
/// draws from family 2, the environment from family 1 (as the tabular
/// pre-training), minibatches from family 6
/// (`capfarm_method::seed::table_stream`).
pub fn pretrain<E: Env>(
    env: &mut E,
    p: &DqnParams,
    steps: u64,
    index: usize,
    seed: u64,
) -> Pretrained {
    pretrain_with(env, p, steps, index, seed, &[])
}

/// [`pretrain`], with `random`'s collaborators drawn from `random_weights`
/// (by combination mask, as the tabular pre-training's prior weights;
/// empty: uniform, the same draws as [`pretrain`]).
pub fn pretrain_with<E: Env>(
    env: &mut E,
    p: &DqnParams,
    steps: u64,
    index: usize,
    seed: u64,
    random_weights: &[f64],
) -> Pretrained {
    single_threaded();
    let (n_actions, n_comb) = (env.n_actions(), env.n_combinations());
    let shape = NetShape::of(env, &p.hidden);
    let mut learner = Learner::new(
        &shape,
        p,
        &init_weights(&shape, table_stream(seed, 5, index)),
        per_state(env),
        table_stream(seed, 6, index),
    );
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(table_stream(seed, 2, index));
    let (mut features, mut active, mut q) = (Vec::new(), Vec::new(), vec![0f32; n_actions]);
    let mut taken = 0u64;
    let mut episode = 0u64;
    while taken < steps {
        let caps = if index < n_comb {
            index as u32
        } else if random_weights.is_empty() {
            rng.random_range(0..n_comb as u32)
        } else {
            draw_combination(random_weights, rng.random())
        };
        env.set_capabilities(caps);
        let mut s = env.reset((episode == 0).then(|| table_stream(seed, 1, index)));
        loop {
            // SB3: uniformly random before `learning_starts`, then ε-greedy.
            let explore = rng.random_bool(epsilon(p, taken, steps));
            let a = if taken < p.learning_starts || explore {
                rng.random_range(0..n_actions)
            } else {
                active_features(|s, f| env.features(s, f), [s], &mut features, &mut active);
                learner.q_row(&active, &mut q);
                argmax(&q)
            };
            let st = env.step(a);
            learner.observe(env, Transition::of(s, a, &st));
            taken += 1;
            s = st.obs;
            if st.terminated || st.truncated || taken == steps {
                break;
            }
        }
        episode += 1;
    }
    Pretrained {
        weights: learner.weights(),
        env_steps: taken,
    }
}

/// `Q(s, ·)` of every state in one batched forward pass (fp32), `[S][A]`:
/// what the farm writes into a table block's `q` part, from which
/// `log π* = log softmax(Q/τ)` follows exactly as for Q-tables.
pub fn q_table<E: Env>(shape: &NetShape, weights: &[f32], env: &E) -> Vec<f32> {
    single_threaded();
    assert_eq!(
        shape.inputs,
        env.n_features(),
        "network made for other features"
    );
    assert_eq!(
        shape.outputs,
        env.n_actions(),
        "network made for other actions"
    );
    let (mut scratch, mut active) = (Vec::new(), Vec::new());
    let per = active_features(
        |s, f| env.features(s, f),
        0..env.n_states(),
        &mut scratch,
        &mut active,
    );
    let params = to_tensors(shape, weights, per as usize);
    let q = tch::no_grad(|| forward(&params, &Tensor::from_slice(&active), per, Precision::F32));
    Vec::<f32>::try_from(q.contiguous().view([-1])).expect("f32 Q-values")
}
