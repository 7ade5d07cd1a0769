//! One DQN deployment trial (thesis Fig. 4.6, green; §5.2.2, §5.3.6):
//! online DQN from a pre-trained initial network, with a new collaborator
//! of fixed true capabilities, capability estimation (Algorithm 2) and
//! capability-guided exploration (Algorithm 3). Reads top to bottom, line
//! for line with `capfarm_method::trial` where it can.
//!
//! Differences from the tabular trial, all written down in docs/dqn.md:
//! * the trial is a budget of `steps` environment steps; the budget cuts
//!   the last episode, which counts as an episode (so the number of
//!   episodes varies per trial);
//! * ε follows SB3's schedule over the trial's steps (0.8 → 0 at 85 % / 80
//!   % of them), per step;
//! * the metrics' intervals are formed by steps: an episode whose last
//!   step is step `t_end` (1-based) belongs to interval
//!   `⌊I·(t_end − 1) / steps⌋`, the one in which that step falls (an
//!   empty interval is NaN; docs/dqn.md);
//! * actions come from Algorithm 3 from the first step (the net is
//!   pre-trained; SB3's random warm-up is for pre-training), gradient steps
//!   begin after `learning_starts` steps as in SB3.

use crate::learn::{epsilon, Learner, Transition};
use crate::net::active_features;
use crate::params::{DqnTrialSpec, NetShape};
use crate::pretrain::{per_state, single_threaded};
use capfarm_method::estimation::{binary_estimate, CapabilityEstimate};
use capfarm_method::exploration::{choose_action, Decision, EnabledActions};
use capfarm_method::metrics::EpisodeMetrics;
use capfarm_method::seed::stream;
use capfarm_method::{BeliefPolicy, TablesView, TrialOutput};
use capfarm_tasks::Env;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Runs one trial of `spec` on `env`. The online network starts from
/// `init_weights` (the initial policy's pre-trained weights, read only) and
/// learns in private memory; estimation and exploration read `tables`,
/// whose `log_policy` holds `π*` of the pre-trained networks. All
/// randomness comes from `seed`: stream 1 drives the environment, stream 2
/// the agent, stream 3 the minibatches.
pub fn run_trial<E: Env>(
    env: &mut E,
    init_weights: &[f32],
    tables: &TablesView<'_>,
    spec: &DqnTrialSpec,
    seed: u64,
) -> TrialOutput {
    single_threaded();
    let p = &spec.deploy;
    let dims = tables.dims;
    let n_actions = dims.n_actions;
    assert_eq!(
        env.n_states(),
        dims.n_states,
        "tables were made for another task definition"
    );
    assert_eq!(env.n_actions(), n_actions);
    assert_eq!(env.n_capabilities(), dims.n_caps);

    // The agent: a copy of one pre-trained network (§4.5.4), learning online.
    let shape = NetShape::of(env, &p.learner.hidden);
    let mut learner = Learner::new(
        &shape,
        &p.learner,
        init_weights,
        per_state(env),
        stream(seed, 3),
    );
    let enabled = EnabledActions::of_env(env);
    let mut estimate = CapabilityEstimate::new(spec.estimator, &spec.prior, p.batch_len);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(stream(seed, 2));
    env.set_capabilities(spec.true_capabilities);

    let mut out = TrialOutput::default();
    let mut metrics = EpisodeMetrics::default();
    let mut episode_end = Vec::new();
    let mut c_est = binary_estimate(estimate.marginals(), p.belief, &p.thresholds, || {
        rng.random()
    });
    let (mut features, mut active, mut q) = (Vec::new(), Vec::new(), vec![0f32; n_actions]);

    let mut taken = 0u64;
    while taken < p.steps {
        let mut s = env.reset((taken == 0).then(|| stream(seed, 1)));
        let (mut ret, mut steps) = (0f32, 0u32);
        loop {
            if p.belief == BeliefPolicy::Stochastic {
                c_est = binary_estimate(estimate.marginals(), p.belief, &p.thresholds, || {
                    rng.random()
                });
            }
            let d = Decision {
                epsilon: epsilon(&p.learner, taken, p.steps),
                kappa: p.kappa,
                kappa_pre: p.kappa_pre,
                estimate: c_est,
                mask_exploitation: p.mask_exploitation,
                legal: env.legal_actions(s),
            };
            active_features(|s, f| env.features(s, f), [s], &mut features, &mut active);
            learner.q_row(&active, &mut q);
            let (a, explored) =
                choose_action(spec.exploration, &q, s, &d, &enabled, tables, &mut rng);
            let step = env.step(a);
            // DQN (SB3's order): store, sync the target, train when due; no
            // bootstrap from a terminal state.
            learner.observe(env, Transition::of(s, a, &step));
            if !explored {
                out.estimated_steps += 1;
                if estimate.observe(tables, s, a) && p.belief == BeliefPolicy::Deterministic {
                    c_est = binary_estimate(estimate.marginals(), p.belief, &p.thresholds, || 0.0);
                }
            }
            ret += step.reward;
            steps += 1;
            taken += 1;
            s = step.obs;
            if step.terminated || step.truncated || taken == p.steps {
                break;
            }
        }
        out.env_steps += steps as u64;
        out.returns.push(ret);
        out.steps.push(steps);
        episode_end.push(taken);
        let beliefs = estimate.marginals();
        out.beliefs.extend(beliefs.iter().map(|&b| b as f32));
        metrics.record(beliefs, &p.thresholds, spec.true_capabilities);
    }
    [out.accuracy, out.precision, out.recall, out.hamming] =
        metrics.interval_means(|v| interval_means_by_steps(v, &episode_end, p.steps, p.intervals));
    out.estimator_updates = estimate.updates();
    out
}

/// Mean of `values` (one per episode) per interval of steps: episode `e`,
/// whose last step is step `end[e]` (1-based) of `total`, belongs to
/// interval `⌊I·(end[e] − 1) / total⌋`; an empty interval is NaN.
pub fn interval_means_by_steps(
    values: &[f64],
    end: &[u64],
    total: u64,
    intervals: usize,
) -> Vec<f32> {
    let mut sum = vec![0f64; intervals];
    let mut count = vec![0usize; intervals];
    for (&v, &e) in values.iter().zip(end) {
        let i = ((intervals as u64 * (e - 1)) / total.max(1)).min(intervals as u64 - 1) as usize;
        sum[i] += v;
        count[i] += 1;
    }
    sum.iter()
        .zip(&count)
        .map(|(&s, &n)| {
            if n == 0 {
                f32::NAN
            } else {
                (s / n as f64) as f32
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_by_steps() {
        // 100 steps, 4 intervals of 25 steps: episodes ending at steps 10,
        // 25 (interval 0), 26 (1), 90, 100 (3); interval 2 is empty.
        let v = [1.0, 2.0, 3.0, 4.0, 6.0];
        let m = interval_means_by_steps(&v, &[10, 25, 26, 90, 100], 100, 4);
        assert_eq!(m[0], 1.5);
        assert_eq!(m[1], 3.0);
        assert!(m[2].is_nan());
        assert_eq!(m[3], 5.0);
    }
}
