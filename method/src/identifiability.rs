//! How well the pre-trained tables tell capability combinations apart, in
//! the states a deployed agent actually visits (docs/manipulation.md).
//!
//! For each true combination `k`, a converged deployed agent is simulated:
//! it acts greedily on a behaviour Q-table `B_k` (what deployment learns
//! towards with a collaborator of capabilities `k`; in docs/manipulation.md a
//! Q-table pre-trained for `k` from *another seed*, so that its arbitrary
//! choices between equally good actions are not those of the tables), in an
//! environment whose human has `k`. Every step is a non-exploratory step of Algorithm 2, and for
//! every other combination `j` we add the estimator's per-step log-likelihood
//! ratio `ℓ_k(s, a) − ℓ_j(s, a)`:
//!
//! * EST-Action (eq. 4.3): `ℓ_k = log P(a|k)`;
//! * EST-State-Policy (eq. 4.6): `ℓ_k = log π*(a|s,k) + log P(s|k)`;
//! * EST-Policy (eq. 4.10): `ℓ_k = log π*(a|s,k)`.
//!
//! The mean over the visited steps is the expected evidence per
//! non-exploratory step for the truth against `j`: a batch of `l` steps
//! moves the log posterior odds by about `l` times it. A mean near 0 means
//! `j` cannot be told from `k`; a negative mean means the evidence points
//! the wrong way. Beside it, how often the greedy actions of `π*(·|s,k)` and
//! `π*(·|s,j)` differ in the visited states, and which actions the agent
//! takes.

use crate::params::Estimator;
use crate::qlearning::argmax;
use crate::tables::TablesView;
use capfarm_tasks::Env;

/// The measure for one estimator, `[true k][other j]` tables.
#[derive(Debug, Clone, PartialEq)]
pub struct Identifiability {
    /// `K = 2^n`.
    pub n_combinations: usize,
    /// Mean per-step log-likelihood ratio of `k` against `j`, `[k][j]`
    /// (0 on the diagonal).
    pub llr: Vec<f64>,
    /// Share of visited steps in which the greedy action of the table `Q_j`
    /// differs from the agent's (`B_k`), `[k][j]`.
    pub differ: Vec<f64>,
    /// Share of visited steps in which the agent took action `a`, `[k][a]`.
    pub action_share: Vec<f64>,
    /// Steps simulated per true combination.
    pub steps: Vec<u64>,
}

impl Identifiability {
    /// `llr[k][j]`.
    pub fn llr(&self, k: usize, j: usize) -> f64 {
        self.llr[k * self.n_combinations + j]
    }
    /// `differ[k][j]`.
    pub fn differ(&self, k: usize, j: usize) -> f64 {
        self.differ[k * self.n_combinations + j]
    }
    /// The smallest `llr[k][j]` over `j ≠ k`: the hardest alternative.
    pub fn worst(&self, k: usize) -> f64 {
        (0..self.n_combinations)
            .filter(|&j| j != k)
            .map(|j| self.llr(k, j))
            .fold(f64::INFINITY, f64::min)
    }
}

/// The estimator's log-likelihood term of step `(s, a)` for every
/// combination, written into `out` (length `K`).
fn terms(kind: Estimator, t: &TablesView<'_>, s: usize, a: usize, out: &mut [f64]) {
    let k = out.len();
    let i = s * t.dims.n_actions + a;
    for (c, o) in out.iter_mut().enumerate() {
        *o = match kind {
            Estimator::Action => t.log_p_action[a * k + c] as f64,
            Estimator::StatePolicy => {
                t.log_policy[i * k + c] as f64 + t.log_p_state[s * k + c] as f64
            }
            Estimator::Policy => t.log_policy[i * k + c] as f64,
        };
    }
}

/// Simulates `episodes` episodes per true combination `k`, greedy on
/// `behaviour[k]` (`K` Q-tables `[S][A]`; the environment reseeded with
/// `seed + k`), and measures every estimator's per-step evidence. Returned
/// in the order of `kinds`.
pub fn measure<E: Env>(
    env: &mut E,
    t: &TablesView<'_>,
    behaviour: &[f32],
    kinds: &[Estimator],
    episodes: usize,
    seed: u64,
) -> Vec<Identifiability> {
    let (na, nk) = (t.dims.n_actions, t.dims.n_combinations());
    let ns = t.dims.n_states;
    let mut out: Vec<Identifiability> = kinds
        .iter()
        .map(|_| Identifiability {
            n_combinations: nk,
            llr: vec![0.0; nk * nk],
            differ: vec![0.0; nk * nk],
            action_share: vec![0.0; nk * na],
            steps: vec![0; nk],
        })
        .collect();
    let greedy = |j: usize, s: usize| argmax(&t.q_table(j)[s * na..(s + 1) * na]);
    let mut buf = vec![0f64; nk];
    for k in 0..nk {
        let len = t.dims.q_len();
        let q = &behaviour[k * len..(k + 1) * len];
        env.set_capabilities(k as u32);
        let mut steps = 0u64;
        let mut differ = vec![0u64; nk];
        let mut actions = vec![0u64; na];
        let mut sums = vec![vec![0f64; nk]; kinds.len()];
        for ep in 0..episodes {
            let mut s = env.reset((ep == 0).then_some(seed.wrapping_add(k as u64)));
            loop {
                debug_assert!(s < ns);
                let a = argmax(&q[s * na..(s + 1) * na]);
                steps += 1;
                actions[a] += 1;
                for (j, d) in differ.iter_mut().enumerate() {
                    *d += (greedy(j, s) != a) as u64;
                }
                for (kind, sum) in kinds.iter().zip(sums.iter_mut()) {
                    terms(*kind, t, s, a, &mut buf);
                    for j in 0..nk {
                        sum[j] += buf[k] - buf[j];
                    }
                }
                let st = env.step(a);
                s = st.obs;
                if st.terminated || st.truncated {
                    break;
                }
            }
        }
        let n = steps.max(1) as f64;
        for (m, sum) in out.iter_mut().zip(&sums) {
            m.steps[k] = steps;
            for (j, (x, d)) in sum.iter().zip(&differ).enumerate() {
                m.llr[k * nk + j] = x / n;
                m.differ[k * nk + j] = *d as f64 / n;
            }
            for (share, &c) in m.action_share[k * na..(k + 1) * na]
                .iter_mut()
                .zip(&actions)
            {
                *share = c as f64 / n;
            }
        }
    }
    out
}
