//! ε-greedy action selection with capability-guided exploration,
//! thesis Algorithm 3.
//!
//! With probability `1 − ε` the greedy action of the current Q; with
//! probability ε an exploratory action: RL draws uniformly over all actions;
//! RLC, with probability κ, uniformly over the actions *enabled* by the
//! binary estimate (all of `C(a)` estimated present), else over all; and
//! RLC-Policy, with probability κ, either (with probability κ_pre) an enabled
//! action or `a ~ π*(a|s, c_est)`, else any action.

use crate::params::{linear, DeployParams, Exploration};
use crate::qlearning::{argmax, argmax_masked};
use crate::tables::TablesView;
use capfarm_tasks::Env;
use rand::Rng;

/// The enabled actions of every binary estimate.
#[derive(Debug, Clone)]
pub struct EnabledActions {
    /// `lists[mask]`: actions whose `C(a)` ⊆ mask.
    lists: Vec<Vec<u8>>,
    /// `bits[mask]`: the same as a bit mask over actions.
    bits: Vec<u32>,
    n_actions: usize,
}

impl EnabledActions {
    /// From `C(a)` of every action, for `n_caps` capabilities.
    pub fn new(required: &[u32], n_caps: usize) -> Self {
        assert!(required.len() <= 32, "at most 32 actions");
        let mut lists = Vec::with_capacity(1 << n_caps);
        let mut bits = Vec::with_capacity(1 << n_caps);
        for mask in 0..1u32 << n_caps {
            let list: Vec<u8> = (0..required.len())
                .filter(|&a| required[a] & !mask == 0)
                .map(|a| a as u8)
                .collect();
            bits.push(list.iter().fold(0u32, |b, &a| b | 1 << a));
            lists.push(list);
        }
        EnabledActions {
            lists,
            bits,
            n_actions: required.len(),
        }
    }

    /// From the task's own `C(a)` (`Env::required_capabilities`).
    pub fn of_env<E: Env + ?Sized>(env: &E) -> Self {
        let required: Vec<u32> = (0..env.n_actions())
            .map(|a| env.required_capabilities(a))
            .collect();
        Self::new(&required, env.n_capabilities())
    }

    /// The enabled actions under estimate `mask`.
    pub fn list(&self, mask: u32) -> &[u8] {
        &self.lists[mask as usize]
    }

    /// The enabled actions under estimate `mask`, as a bit mask.
    pub fn bits(&self, mask: u32) -> u32 {
        self.bits[mask as usize]
    }

    fn uniform_enabled(&self, mask: u32, rng: &mut impl Rng) -> usize {
        let list = &self.lists[mask as usize];
        if list.is_empty() {
            rng.random_range(0..self.n_actions)
        } else {
            list[rng.random_range(0..list.len())] as usize
        }
    }
}

/// `a ~ π*(a|s,k)` from the log-policy table (eq. 2.16).
#[inline]
pub fn sample_policy(t: &TablesView<'_>, s: usize, k: u32, rng: &mut impl Rng) -> usize {
    let (na, nk) = (t.dims.n_actions, t.dims.n_combinations());
    let base = s * na * nk + k as usize;
    let mut u: f64 = rng.random();
    for a in 0..na {
        u -= (t.log_policy[base + a * nk] as f64).exp();
        if u < 0.0 {
            return a;
        }
    }
    // Rounding left a sliver of mass: take the most likely action.
    (0..na)
        .max_by(|&x, &y| t.log_policy[base + x * nk].total_cmp(&t.log_policy[base + y * nk]))
        .unwrap_or(0)
}

/// One decision's inputs.
#[derive(Debug, Clone, Copy)]
pub struct Decision {
    /// ε of this episode.
    pub epsilon: f64,
    /// κ of this episode (after `decay(n)`).
    pub kappa: f64,
    /// κ_pre.
    pub kappa_pre: f64,
    /// The binary estimate `c_est` (mask).
    pub estimate: u32,
    /// Mask greedy actions by the estimate (default off).
    pub mask_exploitation: bool,
}

impl Decision {
    /// The inputs of episode `episode` of a deployment `p` under estimate
    /// `estimate`: ε linear over the episodes, κ after `decay(n)`
    /// (Algorithm 3).
    pub fn of_episode(p: &DeployParams, episode: usize, estimate: u32) -> Self {
        Decision {
            epsilon: linear(p.epsilon_start, p.epsilon_end, episode, p.episodes),
            kappa: p.kappa_decay.kappa(p.kappa, episode, p.episodes),
            kappa_pre: p.kappa_pre,
            estimate,
            mask_exploitation: p.mask_exploitation,
        }
    }
}

/// Picks an action for state `s` from Q-row `q_row`. Returns the action and
/// whether it was exploratory (exploratory steps are kept out of the
/// estimation trajectory, Algorithm 2 line 5).
#[inline]
pub fn choose_action(
    kind: Exploration,
    q_row: &[f32],
    s: usize,
    d: &Decision,
    enabled: &EnabledActions,
    tables: &TablesView<'_>,
    rng: &mut impl Rng,
) -> (usize, bool) {
    if !rng.random_bool(d.epsilon) {
        let a = if d.mask_exploitation {
            argmax_masked(q_row, enabled.bits(d.estimate))
        } else {
            argmax(q_row)
        };
        return (a, false);
    }
    let n_actions = q_row.len();
    let a = match kind {
        Exploration::Rl => rng.random_range(0..n_actions),
        Exploration::Rlc => {
            if rng.random::<f64>() < d.kappa {
                enabled.uniform_enabled(d.estimate, rng)
            } else {
                rng.random_range(0..n_actions)
            }
        }
        Exploration::RlcPolicy => {
            if rng.random::<f64>() < d.kappa {
                if rng.random::<f64>() < d.kappa_pre {
                    enabled.uniform_enabled(d.estimate, rng)
                } else {
                    sample_policy(tables, s, d.estimate, rng)
                }
            } else {
                rng.random_range(0..n_actions)
            }
        }
    };
    (a, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enabled_actions_follow_required_capabilities() {
        // Navigation's C(a): 4 slow (none), 4 fast (c_fast), open_door (c_open).
        let req = [0, 0, 0, 0, 1, 1, 1, 1, 2];
        let e = EnabledActions::new(&req, 2);
        assert_eq!(e.list(0b00), &[0, 1, 2, 3]);
        assert_eq!(e.list(0b01), &[0, 1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(e.list(0b10), &[0, 1, 2, 3, 8]);
        assert_eq!(e.bits(0b11), 0x1ff);
    }
}
