//! Pre-training (thesis §4.5.2) and sampling (§4.5.3).
//!
//! Pre-training learns one Q-table per capability combination `k` (the
//! simulated human has exactly `k`) plus one, `random`, whose human draws
//! every capability uniformly at random at the start of each episode.
//! Exploration is ε-greedy over all actions (`actions = "all"`: the human's
//! capabilities shape only the rewards), or over the actions the human's
//! capabilities enable (`"enabled"`, thesis §4.2), disabled actions then
//! set `disabled_gap` below the row's worst enabled value.
//!
//! Sampling runs each pre-trained agent `w` episodes with the softmax
//! behaviour policy and no exploration, and counts actions and states:
//! `P(a|k)` (eq. 4.4) and `P(s|k)` (eq. 4.7) with Laplace smoothing
//! (eq. 2.21). The 2^n + 1 pre-trainings, and the samplings, run in
//! parallel with rayon.

use crate::exploration::{uniform_in, EnabledActions};
use crate::params::{linear, PretrainActions, PretrainParams, SamplingParams};
use crate::qlearning::{self, log_softmax, write_log_policy_table};
use crate::seed::table_stream;
use crate::tables::{PolicyTables, TableDims, TablesError};
use capfarm_tasks::Env;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;

/// Pre-trains policy `index` (`k < 2^n`: combination `k`; `2^n`: random).
pub fn pretrain_one<E: Env>(
    env: &mut E,
    p: &PretrainParams,
    index: usize,
    seed: u64,
) -> (Vec<f32>, u64) {
    let (ns, na, n_comb) = (env.n_states(), env.n_actions(), env.n_combinations());
    // An action unavailable in a state (`Env::legal_actions`) is worth −∞
    // there: never greedy, never the bootstrap maximum, probability 0 in
    // the softmax (eq. 2.16); exploration draws only available ones.
    let legal: Vec<u32> = (0..ns).map(|s| env.legal_actions(s)).collect();
    let mut q = vec![0f32; ns * na];
    for (row, &m) in q.chunks_exact_mut(na).zip(&legal) {
        for (a, v) in row.iter_mut().enumerate() {
            if m & 1 << a == 0 {
                *v = f32::NEG_INFINITY;
            }
        }
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(table_stream(seed, 2, index));
    let episodes = p.episodes as usize;
    let restrict = p.actions == PretrainActions::Enabled;
    // The actions whose C(a) ⊆ caps (§4.2), with `actions = "enabled"`.
    let enabled = EnabledActions::of_env(env);
    // The Q iterates are averaged over the last `iterate_average` of the
    // episodes (Polyak–Ruppert; docs/method.md), or the last one is kept.
    let average_from = episodes - (p.iterate_average * episodes as f64).round() as usize;
    let mut average = IterateAverage::new(if p.iterate_average > 0.0 { q.len() } else { 0 });
    let mut env_steps = 0u64;
    for ep in 0..episodes {
        let caps = if index < n_comb {
            index as u32
        } else if p.random_weights.is_empty() {
            rng.random_range(0..n_comb as u32)
        } else {
            draw_combination(&p.random_weights, rng.random())
        };
        env.set_capabilities(caps);
        let mut s = env.reset((ep == 0).then(|| table_stream(seed, 1, index)));
        let eps = linear(p.epsilon_start, p.epsilon_end, ep, episodes);
        let averaging = p.iterate_average > 0.0 && ep >= average_from;
        loop {
            let row = &q[s * na..(s + 1) * na];
            let a = if !restrict {
                // Every action (the first model; kept bit for bit).
                if rng.random_bool(eps) {
                    uniform_in(legal[s], na, &mut rng)
                } else {
                    qlearning::argmax(row)
                }
            } else {
                let choice = enabled.available(caps, legal[s]);
                if rng.random_bool(eps) {
                    uniform_in(choice, na, &mut rng)
                } else {
                    qlearning::argmax_masked(row, choice)
                }
            };
            let st = env.step(a);
            if averaging {
                average.before_update(s * na + a, q[s * na + a]);
            }
            // Bootstrap over the actions the policy may take (an
            // unavailable action's −∞ never wins).
            let next_row = &q[st.obs * na..(st.obs + 1) * na];
            let next = match (st.terminated, restrict) {
                (true, _) => 0.0,
                (false, false) => qlearning::max(next_row),
                (false, true) => {
                    qlearning::max_masked(next_row, enabled.available(caps, legal[st.obs]))
                }
            };
            qlearning::update_cell(&mut q[s * na + a], st.reward, next, p.alpha, p.gamma);
            env_steps += 1;
            s = st.obs;
            if st.terminated || st.truncated {
                break;
            }
        }
    }
    average.finish(&mut q);
    if restrict && index < n_comb {
        for (row, &l) in q.chunks_exact_mut(na).zip(&legal) {
            // The actions pre-training chose among here: the enabled
            // available ones, or every available one where none is
            // enabled (then nothing is set below, and the row keeps what
            // it learned).
            let chosen = enabled.available(index as u32, l);
            let floor = qlearning::min_finite_masked(row, chosen) - p.disabled_gap;
            for (a, v) in row.iter_mut().enumerate() {
                if chosen & 1 << a == 0 && v.is_finite() {
                    *v = floor;
                }
            }
        }
    }
    (q, env_steps)
}

/// The time average of every Q-table cell over the steps since averaging
/// began (Polyak–Ruppert averaging of a constant-step-size iterate),
/// kept lazily: a cell's old value is weighted by the steps it held when
/// the cell is about to change, and the rest at the end.
struct IterateAverage {
    /// Σ value × steps held, per cell.
    sum: Vec<f64>,
    /// The step at which each cell took its current value.
    since: Vec<u64>,
    /// Steps since averaging began.
    t: u64,
}

impl IterateAverage {
    fn new(cells: usize) -> Self {
        IterateAverage {
            sum: vec![0.0; cells],
            since: vec![0; cells],
            t: 0,
        }
    }

    /// Cell `c`, holding `value`, is updated at this step.
    #[inline]
    fn before_update(&mut self, c: usize, value: f32) {
        self.sum[c] += value as f64 * (self.t - self.since[c]) as f64;
        self.since[c] = self.t;
        self.t += 1;
    }

    /// Replaces every finite cell of `q` by its average (nothing if
    /// averaging never began).
    fn finish(self, q: &mut [f32]) {
        if self.t == 0 {
            return;
        }
        for (c, v) in q.iter_mut().enumerate() {
            if v.is_finite() {
                let sum = self.sum[c] + *v as f64 * (self.t - self.since[c]) as f64;
                *v = (sum / self.t as f64) as f32;
            }
        }
    }
}

/// The combination whose cumulative weight first exceeds `u · Σw`
/// (`weights` by mask, non-negative, positive sum; `u` in [0, 1)).
pub fn draw_combination(weights: &[f64], u: f64) -> u32 {
    let mut left = u * weights.iter().sum::<f64>();
    for (k, &w) in weights.iter().enumerate() {
        if left < w {
            return k as u32;
        }
        left -= w;
    }
    (weights.len() - 1) as u32
}

/// Counts of the sampling stage: `actions[k][a]`, `states[k][s]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleCounts {
    /// `[K][A]` action counts.
    pub actions: Vec<u64>,
    /// `[K][S]` state counts (the state in which each action was taken).
    pub states: Vec<u64>,
}

/// Runs combination `k`'s pre-trained agent `w` episodes with the softmax
/// behaviour policy (no exploration) and counts actions and states.
pub fn sample_one<E: Env>(
    env: &mut E,
    q_k: &[f32],
    p: &SamplingParams,
    k: usize,
    seed: u64,
) -> (Vec<u64>, Vec<u64>) {
    let (ns, na) = (env.n_states(), env.n_actions());
    // Cumulative behaviour distribution per state, computed once.
    let mut cdf = vec![0f64; ns * na];
    // Where rounding leaves `u` above a row's total: its last action of
    // positive probability (never an unavailable one).
    let mut last = vec![na - 1; ns];
    let mut buf = vec![0f64; na];
    for s in 0..ns {
        log_softmax(&q_k[s * na..(s + 1) * na], p.tau, &mut buf);
        let mut c = 0.0;
        for a in 0..na {
            c += buf[a].exp();
            cdf[s * na + a] = c;
        }
        if let Some(a) = (0..na).rev().find(|&a| buf[a] > f64::NEG_INFINITY) {
            last[s] = a;
        }
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(table_stream(seed, 4, k));
    let (mut actions, mut states) = (vec![0u64; na], vec![0u64; ns]);
    env.set_capabilities(k as u32);
    for ep in 0..p.episodes {
        let mut s = env.reset((ep == 0).then(|| table_stream(seed, 3, k)));
        loop {
            let u: f64 = rng.random();
            let row = &cdf[s * na..(s + 1) * na];
            let a = row.iter().position(|&c| u < c).unwrap_or(last[s]);
            actions[a] += 1;
            states[s] += 1;
            let st = env.step(a);
            s = st.obs;
            if st.terminated || st.truncated {
                break;
            }
        }
    }
    (actions, states)
}

/// Laplace-smoothed log distribution `log ((c + α) / (N + α·|X|))`
/// (eqs. 4.4, 4.7 with eq. 2.21), written with stride `k` at offset `c`.
fn smoothed_log(counts: &[u64], alpha: f64, out: &mut [f32], c: usize, k: usize) {
    let total: f64 = counts.iter().sum::<u64>() as f64 + alpha * counts.len() as f64;
    for (i, &n) in counts.iter().enumerate() {
        out[i * k + c] = ((n as f64 + alpha) / total).ln() as f32;
    }
}

/// The pre-trained Q-tables of every policy, `[K+1][S][A]`, in parallel.
pub fn pretrain_all<E: Env + Send>(
    make_env: impl Fn() -> E + Sync,
    p: &PretrainParams,
    seed: u64,
) -> (Vec<f32>, u64) {
    let n_comb = make_env().n_combinations();
    let parts: Vec<(Vec<f32>, u64)> = (0..=n_comb)
        .into_par_iter()
        .map(|i| pretrain_one(&mut make_env(), p, i, seed))
        .collect();
    let steps = parts.iter().map(|p| p.1).sum();
    (parts.into_iter().flat_map(|p| p.0).collect(), steps)
}

/// Samples every combination in parallel.
pub fn sample_all<E: Env + Send>(
    make_env: impl Fn() -> E + Sync,
    q: &[f32],
    p: &SamplingParams,
    seed: u64,
) -> SampleCounts {
    let env = make_env();
    let (n_comb, len) = (env.n_combinations(), env.n_states() * env.n_actions());
    let parts: Vec<(Vec<u64>, Vec<u64>)> = (0..n_comb)
        .into_par_iter()
        .map(|k| sample_one(&mut make_env(), &q[k * len..(k + 1) * len], p, k, seed))
        .collect();
    SampleCounts {
        actions: parts.iter().flat_map(|p| p.0.iter().copied()).collect(),
        states: parts.iter().flat_map(|p| p.1.iter().copied()).collect(),
    }
}

/// Assembles the deployment tables from the pre-trained Q-tables, the
/// sampling counts, the Laplace α and the deployment τ.
pub fn build_tables(
    dims: TableDims,
    q: &[f32],
    counts: &SampleCounts,
    laplace: f64,
    tau: f64,
) -> PolicyTables {
    let mut block = vec![0f32; dims.block_len()];
    block[..q.len()].copy_from_slice(q);
    fill_tables(dims, counts, laplace, tau, &mut block).expect("block sized for dims");
    PolicyTables { dims, block }
}

/// Completes a table block whose `q` part already holds the pre-trained
/// Q-tables (e.g. loaded straight into shared memory): writes the
/// log-policies at τ (eq. 2.16) and the smoothed log distributions
/// (eqs. 4.4, 4.7). Fails if the block's length does not match `dims`.
pub fn fill_tables(
    dims: TableDims,
    counts: &SampleCounts,
    laplace: f64,
    tau: f64,
    block: &mut [f32],
) -> Result<(), TablesError> {
    let (ns, na, k) = (dims.n_states, dims.n_actions, dims.n_combinations());
    if counts.actions.len() != k * na || counts.states.len() != k * ns {
        return Err(TablesError::CountsLength {
            actions: counts.actions.len(),
            states: counts.states.len(),
            need_actions: k * na,
            need_states: k * ns,
        });
    }
    let [q, log_policy, la, ls] = dims.split_mut(block)?;
    write_log_policy_table(q, ns, na, k, tau, log_policy);
    for c in 0..k {
        smoothed_log(&counts.actions[c * na..(c + 1) * na], laplace, la, c, k);
        smoothed_log(&counts.states[c * ns..(c + 1) * ns], laplace, ls, c, k);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_iterate_average_weights_each_value_by_the_steps_it_held() {
        // Pinned: cell 0 holds 1.0 for steps 0-2, becomes 4.0 at step 3 and
        // holds it to the end (step 4); cell 1 never changes (2.0); cell 2
        // is unavailable (−∞) and stays so.
        let mut avg = IterateAverage::new(3);
        let mut q = [1.0f32, 2.0, f32::NEG_INFINITY];
        avg.before_update(1, 2.0); // step 0: cell 1 updated to the same value
        avg.before_update(1, 2.0); // step 1
        avg.before_update(1, 2.0); // step 2
        avg.before_update(0, 1.0); // step 3: cell 0 was 1.0 for 3 steps
        q[0] = 4.0;
        avg.finish(&mut q);
        // t = 4 steps: cell 0 = (1.0 · 3 + 4.0 · 1) / 4.
        assert_eq!(q[0], 1.75);
        assert_eq!(q[1], 2.0);
        assert_eq!(q[2], f32::NEG_INFINITY);
        // Averaging never begun: the last iterate.
        let mut q = [5.0f32];
        IterateAverage::new(1).finish(&mut q);
        assert_eq!(q, [5.0]);
    }

    #[test]
    fn laplace_smoothing_matches_eq_2_21() {
        let mut out = vec![0f32; 3];
        smoothed_log(&[2, 0, 8], 1.0, &mut out, 0, 1);
        let want = [3.0 / 13.0, 1.0 / 13.0, 9.0 / 13.0];
        for (o, w) in out.iter().zip(want) {
            assert!((o.exp() as f64 - w).abs() < 1e-6);
        }
    }
}
