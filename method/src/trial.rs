//! One deployment trial (thesis Fig. 4.6, green): online Q-learning from a
//! pre-trained initial policy, with a new collaborator of fixed true
//! capabilities, capability estimation (Algorithm 2) and capability-guided
//! exploration (Algorithm 3). Reads top to bottom.

use crate::estimation::{binary_estimate, CapabilityEstimate};
use crate::exploration::{choose_action, Decision, EnabledActions};
use crate::metrics::{interval_means, EpisodeMetrics};
use crate::params::TrialSpec;
use crate::qlearning;
use crate::qtable::CowQTable;
use crate::seed::stream;
use crate::tables::TablesView;
use capfarm_tasks::Env;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Everything a trial reports, per episode and per interval.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrialOutput {
    /// Undiscounted return of each episode.
    pub returns: Vec<f32>,
    /// Steps of each episode.
    pub steps: Vec<u32>,
    /// Marginal beliefs at each episode's end, `[episodes][n_caps]`.
    pub beliefs: Vec<f32>,
    /// Accuracy per interval (eq. 5.1).
    pub accuracy: Vec<f32>,
    /// Precision per interval (eq. 5.2, standard denominator).
    pub precision: Vec<f32>,
    /// Recall per interval (eq. 5.3, standard denominator).
    pub recall: Vec<f32>,
    /// Hamming loss per interval (eq. 5.4).
    pub hamming: Vec<f32>,
    /// Environment steps in total.
    pub env_steps: u64,
    /// Completed estimation batches.
    pub estimator_updates: u64,
    /// Steps that went into the estimation trajectory.
    pub estimated_steps: u64,
}

impl TrialOutput {
    /// Final marginal beliefs.
    pub fn final_beliefs(&self, n_caps: usize) -> &[f32] {
        &self.beliefs[self.beliefs.len() - n_caps..]
    }
}

/// Runs one trial of `spec` on `env` with the pre-trained `tables`. All
/// randomness comes from `seed`: stream 1 drives the environment, stream 2
/// the agent.
pub fn run_trial<E: Env>(
    env: &mut E,
    tables: &TablesView<'_>,
    spec: &TrialSpec,
    seed: u64,
) -> TrialOutput {
    let p = &spec.deploy;
    let dims = tables.dims;
    let (n_actions, n_caps, n_comb) = (dims.n_actions, dims.n_caps, dims.n_combinations());
    assert_eq!(
        env.n_states(),
        dims.n_states,
        "tables were made for another task definition"
    );
    assert_eq!(env.n_actions(), n_actions);
    assert_eq!(env.n_capabilities(), n_caps);

    // The agent: a copy of one pre-trained Q (§4.5.4), copy-on-write over
    // the shared table.
    let mut q = CowQTable::new(
        tables.q_table(spec.init_policy.table_index(n_comb)),
        n_actions,
    );
    let enabled = EnabledActions::of_env(env);
    let mut estimate = CapabilityEstimate::new(spec.estimator, &spec.prior, p.batch_len);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(stream(seed, 2));
    env.set_capabilities(spec.true_capabilities);

    let mut out = TrialOutput {
        returns: Vec::with_capacity(p.episodes),
        steps: Vec::with_capacity(p.episodes),
        beliefs: Vec::with_capacity(p.episodes * n_caps),
        ..Default::default()
    };
    let mut metrics = EpisodeMetrics::default();
    let mut c_est = binary_estimate(estimate.marginals(), p.belief, &p.thresholds, || {
        rng.random()
    });

    for episode in 0..p.episodes {
        let decision_base = Decision::of_episode(p, episode, 0);
        let mut s = env.reset((episode == 0).then(|| stream(seed, 1)));
        let (mut ret, mut steps) = (0f32, 0u32);
        loop {
            if p.belief == crate::BeliefPolicy::Stochastic {
                c_est = binary_estimate(estimate.marginals(), p.belief, &p.thresholds, || {
                    rng.random()
                });
            }
            let d = Decision {
                estimate: c_est,
                legal: env.legal_actions(s),
                ..decision_base
            };
            let (a, explored) = choose_action(
                spec.exploration,
                q.row(s),
                s,
                &d,
                &enabled,
                tables,
                &mut rng,
            );
            let step = env.step(a);
            // Q-learning (eq. 2.12), no bootstrap from a terminal state.
            let next = qlearning::bootstrap(step.terminated, q.row(step.obs));
            qlearning::update_cell(&mut q.row_mut(s)[a], step.reward, next, p.alpha, p.gamma);
            if !explored {
                out.estimated_steps += 1;
                if estimate.observe(tables, s, a) && p.belief == crate::BeliefPolicy::Deterministic
                {
                    c_est = binary_estimate(estimate.marginals(), p.belief, &p.thresholds, || 0.0);
                }
            }
            ret += step.reward;
            steps += 1;
            s = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
        out.env_steps += steps as u64;
        out.returns.push(ret);
        out.steps.push(steps);
        let beliefs = estimate.marginals();
        out.beliefs.extend(beliefs.iter().map(|&b| b as f32));
        metrics.record(beliefs, &p.thresholds, spec.true_capabilities);
    }
    [out.accuracy, out.precision, out.recall, out.hamming] =
        metrics.interval_means(|v| interval_means(v, p.intervals));
    out.estimator_updates = estimate.updates();
    out
}
