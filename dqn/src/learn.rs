//! The DQN learner (Mnih et al. 2015, thesis §2.3) exactly as
//! Stable-Baselines3's `DQN` runs it (the thesis's implementation, §4.5),
//! top to bottom: replay buffer, ε schedule, TD target, Huber loss, Adam,
//! gradient clipping, target-network sync, and the order SB3 does them in
//! within one environment step. Hyperparameters: [`DqnParams`].
//!
//! Choices, each SB3's (stable-baselines3 ≥ 2.0, `dqn.py`, `buffers.py`):
//! * **No bootstrap on `terminated`, bootstrap on `truncated`**: SB3's
//!   replay buffer has `handle_timeout_termination = True`, so a time-limit
//!   cut stores `done · (1 − timeout) = 0` and the target bootstraps from
//!   the real next state.
//! * **ε** falls linearly from `exploration_initial_eps` to
//!   `exploration_final_eps` over `exploration_fraction` of the run's steps,
//!   then stays (`get_linear_fn`); the first `learning_starts` steps of a
//!   pre-training are uniformly random (`_sample_action`).
//! * **Training** every `train_freq` steps once more than `learning_starts`
//!   steps were taken, `gradient_steps` minibatches each, sampled uniformly
//!   with replacement from what is stored.
//! * **Target sync** every `target_update_interval` steps (counted from the
//!   start, before learning starts too): `θ⁻ ← (1 − polyak)·θ⁻ + polyak·θ`.
//! * **Loss** `smooth_l1_loss` (Huber, β = 1, mean); **Adam** with torch's
//!   defaults (β = (0.9, 0.999), eps 1e-8, no weight decay), as SB3 builds
//!   it; **clipping** of the global gradient norm at `max_grad_norm`
//!   (`clip_grad_norm_`).

use crate::adam::{clip_grad_norm, Adam};
use crate::net::{forward, to_flat, to_tensors};
use crate::params::{DqnParams, NetShape};
use capfarm_tasks::{Env, Step};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use tch::{Kind, Reduction, Tensor};

/// One transition, with states as indices (the replay buffer keeps
/// indices, 16 bytes a transition with alignment, and asks the task for the one-hot
/// features of a minibatch when it is drawn).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// `s`.
    pub obs: u32,
    /// `a`.
    pub action: u8,
    /// `r`.
    pub reward: f32,
    /// `s'`.
    pub next_obs: u32,
    /// `s'` is terminal: no bootstrap.
    pub terminated: bool,
}

impl Transition {
    /// What is stored of `step`, taken with `action` in state `obs`.
    /// `terminated` is the step's own: a cut by the step limit
    /// (`truncated`) is stored as not terminal, so its target bootstraps
    /// from the real next state (SB3's `handle_timeout_termination`).
    pub fn of(obs: usize, action: usize, step: &Step) -> Self {
        Transition {
            obs: obs as u32,
            action: action as u8,
            reward: step.reward,
            next_obs: step.obs as u32,
            terminated: step.terminated,
        }
    }
}

/// SB3's `ReplayBuffer`: a ring of `capacity` transitions.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    data: Vec<Transition>,
    capacity: usize,
    pos: usize,
}

impl ReplayBuffer {
    /// An empty buffer (memory grows with what is stored, up to `capacity`).
    pub fn new(capacity: usize) -> Self {
        ReplayBuffer {
            data: Vec::new(),
            capacity,
            pos: 0,
        }
    }
    /// Stores `t`, overwriting the oldest once full.
    pub fn push(&mut self, t: Transition) {
        if self.data.len() < self.capacity {
            self.data.push(t);
        } else {
            self.data[self.pos] = t;
        }
        self.pos = (self.pos + 1) % self.capacity;
    }
    /// Stored transitions.
    pub fn len(&self) -> usize {
        self.data.len()
    }
    /// Nothing stored yet.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    /// `n` transitions uniformly with replacement.
    pub fn sample<'a>(
        &'a self,
        n: usize,
        rng: &'a mut impl Rng,
    ) -> impl Iterator<Item = &'a Transition> + 'a {
        (0..n).map(move |_| &self.data[rng.random_range(0..self.data.len())])
    }
}

/// ε after `step` of `total` steps (SB3's `get_linear_fn` of the progress).
pub fn epsilon(p: &DqnParams, step: u64, total: u64) -> f64 {
    let progress = step as f64 / total.max(1) as f64;
    if p.exploration_fraction <= 0.0 || progress > p.exploration_fraction {
        return p.exploration_final_eps;
    }
    let (start, end) = (p.exploration_initial_eps, p.exploration_final_eps);
    // Clamped: rounding must not step outside [end, start] (e.g. −1e-16 at
    // exactly `exploration_fraction`, a probability no sampler accepts).
    (start + progress * (end - start) / p.exploration_fraction)
        .clamp(start.min(end), start.max(end))
}

/// The TD target `y = r + γ·(1 − terminated)·max_a' Q⁻(s', a')`; `next_q`
/// is `Q⁻(s', ·)` of the target network, `not_terminated` is 1 or 0.
pub fn td_target(reward: &Tensor, not_terminated: &Tensor, next_q: &Tensor, gamma: f64) -> Tensor {
    let (next_max, _) = next_q.max_dim(1, false);
    reward + not_terminated * gamma * next_max
}

/// SB3's loss: `smooth_l1_loss` (Huber with β = 1), mean over the batch.
pub fn huber(q: &Tensor, target: &Tensor) -> Tensor {
    q.smooth_l1_loss(target, Reduction::Mean, 1.0)
}

/// Target-network sync (SB3's `polyak_update`): `θ⁻ ← (1 − polyak)·θ⁻ +
/// polyak·θ`; `polyak = 1` is an exact copy.
pub fn sync_target(target: &mut [Tensor], online: &[Tensor], polyak: f64) {
    tch::no_grad(|| {
        for (t, o) in target.iter_mut().zip(online) {
            if polyak == 1.0 {
                t.copy_(o);
            } else {
                let _ = t.g_mul_scalar_(1.0 - polyak);
                let _ = t.g_add_(&(o * polyak));
            }
        }
    });
}

/// The online network, its target, the optimiser and the replay buffer.
pub struct Learner {
    p: DqnParams,
    shape: NetShape,
    per_state: i64,
    /// Leaves that require gradients.
    online: Vec<Tensor>,
    target: Vec<Tensor>,
    opt: Adam,
    buffer: ReplayBuffer,
    rng: Xoshiro256PlusPlus,
    steps: u64,
    updates: u64,
    scratch: (Vec<u32>, Vec<i64>, Vec<i64>),
}

impl Learner {
    /// A learner whose online and target networks start from `weights`
    /// (flat layout, [`crate::net`]), with `per_state` active features per
    /// state; minibatches are drawn from a generator seeded with `seed`.
    pub fn new(
        shape: &NetShape,
        p: &DqnParams,
        weights: &[f32],
        per_state: usize,
        seed: u64,
    ) -> Self {
        let online: Vec<Tensor> = to_tensors(shape, weights, per_state)
            .into_iter()
            .map(|t| t.set_requires_grad(true))
            .collect();
        let target = to_tensors(shape, weights, per_state);
        // SB3: `optimizer_class = th.optim.Adam`, no kwargs → torch defaults.
        let opt = Adam::new(&online, p.learning_rate);
        Learner {
            p: p.clone(),
            shape: shape.clone(),
            per_state: per_state as i64,
            online,
            target,
            opt,
            buffer: ReplayBuffer::new(p.buffer_size),
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            steps: 0,
            updates: 0,
            scratch: Default::default(),
        }
    }

    /// `Q(s, ·)` of the online network for one state's active features.
    pub fn q_row(&self, active: &[i64], out: &mut [f32]) {
        let q = tch::no_grad(|| {
            forward(
                &self.online,
                &Tensor::from_slice(active),
                self.per_state,
                self.p.precision,
            )
        });
        q.copy_data(out, out.len());
    }

    /// One environment step has happened: store it, sync the target and
    /// train when due, in SB3's order (`collect_rollouts`, `_on_step`,
    /// `train`). Returns whether gradient steps were taken.
    pub fn observe<E: Env>(&mut self, env: &E, t: Transition) -> bool {
        self.buffer.push(t);
        self.steps += 1;
        if self.steps.is_multiple_of(self.p.target_update_interval) {
            sync_target(&mut self.target, &self.online, self.p.polyak);
        }
        if !self.steps.is_multiple_of(self.p.train_freq) || self.steps <= self.p.learning_starts {
            return false;
        }
        for _ in 0..self.p.gradient_steps {
            self.update(env);
        }
        true
    }

    /// One gradient step on a minibatch of `batch_size`; returns the loss.
    ///
    /// **Each distinct state is forwarded once.** A minibatch of 2,048
    /// draws repeats states (uniform draws over manipulation's 4,096
    /// states leave ≈ 1,610 distinct, over navigation's 300 states ≈ 300),
    /// so both networks run on the distinct `s` (and `s'`) only and each draw
    /// reads its row back: `Q(s_i, a_i)` = `Q_u[inv_i, a_i]`, `max Q⁻(s'_i)`
    /// = `max Q⁻_u[inv'_i]`. The loss and its gradient are the batch's
    /// own (autograd sums the draws of a repeated state into its row before
    /// the GEMMs), so this is SB3's update with fewer rows in each GEMM; only
    /// the order of float additions differs (docs/dqn.md, *Speed*).
    pub fn update<E: Env>(&mut self, env: &E) -> f64 {
        let batch: Vec<Transition> = self
            .buffer
            .sample(self.p.batch_size, &mut self.rng)
            .copied()
            .collect();
        let (loss, mut grads) = self.loss_and_grads(env, &batch);
        clip_grad_norm(&mut grads, self.p.max_grad_norm);
        self.opt.step(&mut self.online, &grads);
        self.updates += 1;
        loss
    }

    /// The Huber loss of `batch` and its gradient with respect to the online
    /// network's tensors (fresh tensors: no `zero_grad`, no accumulation),
    /// forwarding each distinct state once (see [`Learner::update`]).
    pub fn loss_and_grads<E: Env>(&mut self, env: &E, batch: &[Transition]) -> (f64, Vec<Tensor>) {
        let (scratch, obs, next) = &mut self.scratch;
        let states: Vec<u32> = batch.iter().map(|t| t.obs).collect();
        let next_states: Vec<u32> = batch.iter().map(|t| t.next_obs).collect();
        let rewards: Vec<f32> = batch.iter().map(|t| t.reward).collect();
        let not_term: Vec<f32> = batch
            .iter()
            .map(|t| if t.terminated { 0.0 } else { 1.0 })
            .collect();
        let (distinct_s, inv) = distinct(&states);
        let (distinct_next, next_inv) = distinct(&next_states);
        let f = |s: usize, out: &mut Vec<u32>| env.features(s, out);
        crate::net::active_features(f, distinct_s.iter().map(|&s| s as usize), scratch, obs);
        crate::net::active_features(f, distinct_next.iter().map(|&s| s as usize), scratch, next);
        let prec = self.p.precision;
        let y = tch::no_grad(|| {
            let next_q = forward(
                &self.target,
                &Tensor::from_slice(next),
                self.per_state,
                prec,
            );
            td_target(
                &Tensor::from_slice(&rewards),
                &Tensor::from_slice(&not_term),
                &next_q.index_select(0, &Tensor::from_slice(&next_inv)),
                self.p.gamma,
            )
        });
        // Row `inv_i` and column `a_i` of `Q_u`, as one flat index.
        let n_actions = self.shape.outputs as i64;
        let cell: Vec<i64> = inv
            .iter()
            .zip(batch)
            .map(|(&i, t)| i * n_actions + t.action as i64)
            .collect();
        let q = forward(&self.online, &Tensor::from_slice(obs), self.per_state, prec)
            .view([-1])
            .index_select(0, &Tensor::from_slice(&cell));
        let loss = huber(&q, &y);
        let grads = Tensor::run_backward(&[&loss], &self.online, false, false);
        (
            f64::try_from(loss.to_kind(Kind::Double)).expect("scalar loss"),
            grads,
        )
    }

    /// The online network's weights (flat layout).
    pub fn weights(&self) -> Vec<f32> {
        to_flat(&self.online, &self.shape, self.per_state as usize)
    }

    /// The target network's weights (flat layout).
    pub fn target_weights(&self) -> Vec<f32> {
        to_flat(&self.target, &self.shape, self.per_state as usize)
    }

    /// The network's shape.
    pub fn shape(&self) -> &NetShape {
        &self.shape
    }

    /// Environment steps observed.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Gradient steps taken.
    pub fn updates(&self) -> u64 {
        self.updates
    }
}

/// The distinct values of `xs` in ascending order, and for each `x` its
/// position among them (`xs[i] == distinct[inv[i]]`).
pub fn distinct(xs: &[u32]) -> (Vec<u32>, Vec<i64>) {
    let mut d = xs.to_vec();
    d.sort_unstable();
    d.dedup();
    let inv = xs
        .iter()
        .map(|x| d.binary_search(x).expect("a value of xs") as i64)
        .collect();
    (d, inv)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(t: &Tensor, want: &[f32]) {
        let got = Vec::<f32>::try_from(t.reshape([-1])).unwrap();
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn td_target_bootstraps_only_from_non_terminal_states() {
        let r = Tensor::from_slice(&[1f32, -1.0, 0.5]);
        let not_term = Tensor::from_slice(&[1f32, 0.0, 1.0]);
        let next_q = Tensor::from_slice(&[1f32, 3.0, 5.0, 2.0, -2.0, -4.0]).view([3, 2]);
        // 1 + 0.9·3; −1 (terminal: no bootstrap); 0.5 + 0.9·(−2).
        close(&td_target(&r, &not_term, &next_q, 0.9), &[3.7, -1.0, -1.3]);
    }

    #[test]
    fn huber_is_quadratic_inside_one_and_linear_outside() {
        let q = Tensor::from_slice(&[0f32, 0.0, 0.0]);
        let y = Tensor::from_slice(&[0.5f32, 2.0, -3.0]);
        // (½·0.25 + (2 − ½) + (3 − ½)) / 3 = 4.125 / 3.
        close(&huber(&q, &y), &[1.375]);
    }

    #[test]
    fn target_sync_hard_and_polyak() {
        let online = [Tensor::from_slice(&[3f32, 6.0])];
        let mut target = [Tensor::from_slice(&[1f32, 2.0])];
        sync_target(&mut target, &online, 0.25);
        close(&target[0], &[1.5, 3.0]); // 0.75·1 + 0.25·3, 0.75·2 + 0.25·6
        sync_target(&mut target, &online, 1.0);
        close(&target[0], &[3.0, 6.0]);
        // A copy, not an alias.
        tch::no_grad(|| {
            let _ = online[0].shallow_clone().g_add_scalar_(1.0);
        });
        close(&target[0], &[3.0, 6.0]);
    }

    #[test]
    fn epsilon_schedule_is_sb3_linear_fn() {
        let p = DqnParams::navigation(); // 0.8 → 0 over 85 %
        assert_eq!(epsilon(&p, 0, 1000), 0.8);
        assert!((epsilon(&p, 425, 1000) - 0.4).abs() < 1e-12);
        assert!(epsilon(&p, 850, 1000).abs() < 1e-12);
        assert_eq!(epsilon(&p, 900, 1000), 0.0);
        // SB3's own defaults: 1.0 → 0.05 over 10 %.
        let sb3 = DqnParams {
            exploration_initial_eps: 1.0,
            exploration_final_eps: 0.05,
            exploration_fraction: 0.1,
            ..p
        };
        assert!((epsilon(&sb3, 5, 100) - 0.525).abs() < 1e-12);
        assert_eq!(epsilon(&sb3, 11, 100), 0.05);
        // Manipulation: 0.8 → 0 over 80 %; at exactly 80 % the unclamped
        // value is −1.1e-16.
        let m = DqnParams::manipulation();
        assert_eq!(epsilon(&m, 800, 1000), 0.0);
        assert!((0..=1000).all(|t| (0.0..=0.8).contains(&epsilon(&m, t, 1000))));
    }

    #[test]
    fn distinct_values_and_their_positions() {
        let xs = [5u32, 2, 5, 9, 2, 2];
        let (d, inv) = distinct(&xs);
        assert_eq!(d, [2, 5, 9]);
        assert_eq!(inv, [1, 0, 1, 2, 0, 0]);
        assert!(xs.iter().zip(&inv).all(|(&x, &i)| d[i as usize] == x));
        assert_eq!(distinct(&[]), (vec![], vec![]));
    }

    #[test]
    fn replay_buffer_is_a_ring() {
        let mut b = ReplayBuffer::new(3);
        let t = |i: u32| Transition {
            obs: i,
            action: 0,
            reward: 0.0,
            next_obs: i + 1,
            terminated: false,
        };
        for i in 0..5 {
            b.push(t(i));
        }
        assert_eq!(b.len(), 3);
        let mut obs: Vec<u32> = b.data.iter().map(|t| t.obs).collect();
        obs.sort();
        assert_eq!(obs, [2, 3, 4]);
    }
}
