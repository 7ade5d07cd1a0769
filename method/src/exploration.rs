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
use capfarm_tasks::env::all_actions;
use capfarm_tasks::Env;
use rand::Rng;

/// The enabled actions of every binary estimate.
#[derive(Debug, Clone)]
pub struct EnabledActions {
    /// `bits[mask]`: the actions whose `C(a)` ⊆ mask, as a bit mask.
    bits: Vec<u32>,
    n_actions: usize,
}

impl EnabledActions {
    /// From `C(a)` of every action, for `n_caps` capabilities.
    pub fn new(required: &[u32], n_caps: usize) -> Self {
        assert!(required.len() <= 32, "at most 32 actions");
        let bits = (0..1u32 << n_caps)
            .map(|mask| {
                (0..required.len())
                    .filter(|&a| required[a] & !mask == 0)
                    .fold(0u32, |b, a| b | 1 << a)
            })
            .collect();
        EnabledActions {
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

    /// The enabled actions under estimate `mask`, as a bit mask.
    pub fn bits(&self, mask: u32) -> u32 {
        self.bits[mask as usize]
    }

    /// The actions enabled under `mask` that are available (`legal`), or
    /// the available ones if none is enabled.
    #[inline]
    pub fn available(&self, mask: u32, legal: u32) -> u32 {
        match self.bits[mask as usize] & legal {
            0 => legal,
            both => both,
        }
    }

    /// Uniform over [`available`](Self::available). With every action
    /// available it is the draw the method always made.
    fn uniform_enabled(&self, mask: u32, legal: u32, rng: &mut impl Rng) -> usize {
        uniform_in(self.available(mask, legal), self.n_actions, rng)
    }
}

/// Uniform over the actions in `mask` (of `n_actions`; not empty). With
/// every action in it, one draw `0..n_actions`.
#[inline]
pub fn uniform_in(mask: u32, n_actions: usize, rng: &mut impl Rng) -> usize {
    let mask = mask & all_actions(n_actions);
    if mask == all_actions(n_actions) {
        return rng.random_range(0..n_actions);
    }
    debug_assert!(mask != 0, "no available action");
    let mut j = rng.random_range(0..mask.count_ones());
    let mut m = mask;
    loop {
        let a = m.trailing_zeros();
        if j == 0 {
            return a as usize;
        }
        j -= 1;
        m &= m - 1;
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
    /// The actions available in this state (`Env::legal_actions`).
    pub legal: u32,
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
            legal: u32::MAX,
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
        let all = all_actions(q_row.len());
        let legal = d.legal & all;
        let a = if d.mask_exploitation {
            argmax_masked(q_row, enabled.available(d.estimate, legal))
        } else if legal != all {
            argmax_masked(q_row, legal)
        } else {
            argmax(q_row)
        };
        return (a, false);
    }
    let n_actions = q_row.len();
    let a = match kind {
        Exploration::Rl => uniform_in(d.legal, n_actions, rng),
        Exploration::Rlc => {
            if rng.random::<f64>() < d.kappa {
                enabled.uniform_enabled(d.estimate, d.legal, rng)
            } else {
                uniform_in(d.legal, n_actions, rng)
            }
        }
        Exploration::RlcPolicy => {
            if rng.random::<f64>() < d.kappa {
                if rng.random::<f64>() < d.kappa_pre {
                    enabled.uniform_enabled(d.estimate, d.legal, rng)
                } else {
                    // Unavailable actions have probability 0 (log −∞).
                    sample_policy(tables, s, d.estimate, rng)
                }
            } else {
                uniform_in(d.legal, n_actions, rng)
            }
        }
    };
    (a, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_in_draws_only_the_mask_and_all_of_it_like_one_range_draw() {
        use rand::SeedableRng;
        use rand_xoshiro::Xoshiro256PlusPlus;
        // Every action in the mask: the very draw `random_range(0..n)`.
        let (mut a, mut b) = (
            Xoshiro256PlusPlus::seed_from_u64(5),
            Xoshiro256PlusPlus::seed_from_u64(5),
        );
        for _ in 0..100 {
            assert_eq!(uniform_in(u32::MAX, 6, &mut a), b.random_range(0..6));
        }
        // A part: only its actions, each about equally often.
        let mut counts = [0u32; 6];
        for _ in 0..30_000 {
            counts[uniform_in(0b10_0110, 6, &mut a)] += 1;
        }
        assert_eq!([counts[0], counts[3], counts[4]], [0, 0, 0]);
        for c in [counts[1], counts[2], counts[5]] {
            assert!((9_500..10_500).contains(&c), "{counts:?}");
        }
    }

    #[test]
    fn no_exploration_takes_an_unavailable_action() {
        use crate::tables::TableDims;
        use rand::SeedableRng;
        use rand_xoshiro::Xoshiro256PlusPlus;
        // One state, 3 actions, 1 capability; action 1 is unavailable
        // (its value −∞, as pre-training leaves it, and log π* = −∞).
        let dims = TableDims {
            n_states: 1,
            n_actions: 3,
            n_caps: 1,
        };
        let q = [0.0, f32::NEG_INFINITY, 1.0].repeat(3);
        let half = 0.5f32.ln();
        let lp = [half, f32::NEG_INFINITY, half]
            .iter()
            .flat_map(|&v| [v, v])
            .collect::<Vec<f32>>();
        let (la, ls) = (vec![0f32; 6], vec![0f32; 2]);
        let tables = TablesView {
            dims,
            q: &q,
            log_policy: &lp,
            log_p_action: &la,
            log_p_state: &ls,
        };
        let enabled = EnabledActions::new(&[0, 0, 1], 1);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(6);
        for kind in [Exploration::Rl, Exploration::Rlc, Exploration::RlcPolicy] {
            let d = Decision {
                epsilon: 1.0,
                kappa: 0.5,
                kappa_pre: 0.5,
                estimate: 0,
                mask_exploitation: false,
                legal: 0b101,
            };
            let mut seen = [0u32; 3];
            for _ in 0..3_000 {
                seen[choose_action(kind, &q[..3], 0, &d, &enabled, &tables, &mut rng).0] += 1;
            }
            assert_eq!(seen[1], 0, "{kind:?}: {seen:?}");
            assert!(seen[2] > 0, "{kind:?}: {seen:?}");
        }
    }

    #[test]
    fn enabled_actions_follow_required_capabilities() {
        // Navigation's C(a): 4 slow (none), 4 fast (c_fast), open_door (c_open).
        let req = [0, 0, 0, 0, 1, 1, 1, 1, 2];
        let e = EnabledActions::new(&req, 2);
        assert_eq!(e.bits(0b00), 0b1111);
        assert_eq!(e.bits(0b01), 0xff);
        assert_eq!(e.bits(0b10), 0b1_0000_1111);
        assert_eq!(e.bits(0b11), 0x1ff);
    }
}
