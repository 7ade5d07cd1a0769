//! Online capability estimation, thesis Algorithm 2.
//!
//! The posterior over all `K = 2^n` capability combinations (Label
//! Powerset, §4.4) is kept in log space. Non-exploratory steps add their
//! log-likelihood terms to a batch accumulator; after exactly `l` of them
//! the batch is folded into the posterior, which is normalised with
//! log-sum-exp and becomes the prior of the next batch. Accumulating the
//! batch's log-likelihood is the same as keeping the trajectory `τ` and
//! evaluating the product over it:
//!
//! * EST-Action, eq. (4.3): `log P(k|τ_a) ∝ Σ_i log P(a_i|k) + log Pr(k)`;
//! * EST-State-Policy, eq. (4.6):
//!   `∝ Σ_i [log π*(a_i|s_{i-1},k) + log P(s_{i-1}|k)] + log Pr(k)`;
//! * EST-Policy, eq. (4.10): `∝ Σ_i log π*(a_i|s_{i-1},k) + log Pr(k)`.
//!
//! The estimate lives for the whole trial: batches cross episode boundaries.

use crate::params::{BeliefPolicy, Estimator};
use crate::tables::TablesView;

/// The running estimate of one trial.
#[derive(Debug, Clone)]
pub struct CapabilityEstimate {
    kind: Estimator,
    n_caps: usize,
    batch_len: usize,
    /// `log P(k|τ)`, normalised.
    log_post: Vec<f64>,
    /// Log-likelihood of the current, unfinished batch.
    acc: Vec<f64>,
    in_batch: usize,
    updates: u64,
    /// `P(k|τ)`, normalised (kept beside the log to avoid a second `exp`).
    post: Vec<f64>,
    /// Marginal beliefs `P(c_i = 1|τ)`.
    marginals: Vec<f64>,
}

/// `log Σ exp(x)` with the max-subtraction trick.
pub fn log_sum_exp(x: &[f64]) -> f64 {
    let m = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return m;
    }
    m + x.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
}

impl CapabilityEstimate {
    /// Starts from the prior `Pr(k)` (indexed by combination mask).
    pub fn new(kind: Estimator, prior: &[f64], batch_len: usize) -> Self {
        assert!(prior.len().is_power_of_two() && batch_len > 0);
        let n_caps = prior.len().trailing_zeros() as usize;
        let mut e = CapabilityEstimate {
            kind,
            n_caps,
            batch_len,
            log_post: prior.iter().map(|p| p.ln()).collect(),
            acc: vec![0.0; prior.len()],
            in_batch: 0,
            updates: 0,
            post: vec![0.0; prior.len()],
            marginals: vec![0.0; n_caps],
        };
        e.normalise();
        e
    }

    /// Records one non-exploratory step: action `a` taken in state `s`
    /// (`s_{i-1}`). Returns `true` when it completed a batch and the
    /// posterior was updated. Exploratory steps must not be passed here.
    #[inline]
    pub fn observe(&mut self, t: &TablesView<'_>, s: usize, a: usize) -> bool {
        let k = self.acc.len();
        match self.kind {
            Estimator::Action => {
                let row = &t.log_p_action[a * k..(a + 1) * k];
                for (acc, &l) in self.acc.iter_mut().zip(row) {
                    *acc += l as f64;
                }
            }
            Estimator::StatePolicy => {
                let i = s * t.dims.n_actions + a;
                let pol = &t.log_policy[i * k..(i + 1) * k];
                let st = &t.log_p_state[s * k..(s + 1) * k];
                for ((acc, &lp), &ls) in self.acc.iter_mut().zip(pol).zip(st) {
                    *acc += lp as f64 + ls as f64;
                }
            }
            Estimator::Policy => {
                let i = s * t.dims.n_actions + a;
                let pol = &t.log_policy[i * k..(i + 1) * k];
                for (acc, &lp) in self.acc.iter_mut().zip(pol) {
                    *acc += lp as f64;
                }
            }
        }
        self.in_batch += 1;
        if self.in_batch < self.batch_len {
            return false;
        }
        for (p, acc) in self.log_post.iter_mut().zip(self.acc.iter_mut()) {
            *p += *acc;
            *acc = 0.0;
        }
        // A batch impossible under every combination (a step the tables
        // give probability 0 everywhere) has no posterior (eq. 4.1): fail
        // the unit in one line rather than carry NaN beliefs on.
        assert!(
            self.log_post.iter().any(|p| p.is_finite()),
            "estimation: the last {} steps have probability 0 under every capability combination",
            self.batch_len
        );
        self.in_batch = 0;
        self.updates += 1;
        self.normalise();
        true
    }

    /// Normalises the posterior with log-sum-exp and refreshes the
    /// marginals, with one `exp` per combination and one `ln`.
    fn normalise(&mut self) {
        let m = self
            .log_post
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let mut sum = 0.0;
        for (p, lp) in self.post.iter_mut().zip(&self.log_post) {
            *p = (lp - m).exp();
            sum += *p;
        }
        let log_z = m + sum.ln();
        let inv = 1.0 / sum;
        self.marginals.iter_mut().for_each(|x| *x = 0.0);
        for (k, (lp, p)) in self
            .log_post
            .iter_mut()
            .zip(self.post.iter_mut())
            .enumerate()
        {
            *lp -= log_z;
            *p *= inv;
            for (i, x) in self.marginals.iter_mut().enumerate() {
                if k & (1 << i) != 0 {
                    *x += *p;
                }
            }
        }
    }

    /// The posterior `P(k|τ)` over combinations.
    pub fn posterior(&self) -> Vec<f64> {
        self.post.clone()
    }

    /// `log P(k|τ)`.
    pub fn log_posterior(&self) -> &[f64] {
        &self.log_post
    }

    /// Marginal beliefs `P(c_i=1|τ) = Σ_{k: k_i=1} P(k|τ)` (§4.4).
    pub fn marginals(&self) -> &[f64] {
        &self.marginals
    }

    /// Completed batches so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Steps in the current, unfinished batch.
    pub fn pending(&self) -> usize {
        self.in_batch
    }

    /// Number of capabilities.
    pub fn n_caps(&self) -> usize {
        self.n_caps
    }
}

/// The binary estimate `c_est` as a mask: eq. (4.11) compares each belief
/// with its threshold `d_i`; eq. (4.12) with a uniform draw from `uniform`.
pub fn binary_estimate(
    marginals: &[f64],
    policy: BeliefPolicy,
    thresholds: &[f64],
    mut uniform: impl FnMut() -> f64,
) -> u32 {
    let mut mask = 0;
    for (i, &b) in marginals.iter().enumerate() {
        let bar = match policy {
            BeliefPolicy::Deterministic => thresholds[i],
            BeliefPolicy::Stochastic => uniform(),
        };
        if b >= bar {
            mask |= 1 << i;
        }
    }
    mask
}

#[cfg(test)]
mod tests;
