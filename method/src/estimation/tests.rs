use super::*;
use crate::qlearning::log_policy_table;
use crate::tables::{PolicyTables, TableDims};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Random tables with proper (normalised) distributions.
fn random_tables(rng: &mut impl Rng, dims: TableDims, tau: f64) -> PolicyTables {
    let (s, a, k) = (dims.n_states, dims.n_actions, dims.n_combinations());
    let q: Vec<f32> = (0..(k + 1) * s * a)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let log_policy = log_policy_table(&q, s, a, k, tau);
    let dist = |rng: &mut dyn rand::RngCore, n: usize| -> Vec<f64> {
        let w: Vec<f64> = (0..n).map(|_| rng.random_range(0.1..1.0)).collect();
        let t: f64 = w.iter().sum();
        w.into_iter().map(|x| x / t).collect()
    };
    let mut la = vec![0f32; a * k];
    let mut ls = vec![0f32; s * k];
    for c in 0..k {
        for (i, p) in dist(rng, a).into_iter().enumerate() {
            la[i * k + c] = p.ln() as f32;
        }
        for (i, p) in dist(rng, s).into_iter().enumerate() {
            ls[i * k + c] = p.ln() as f32;
        }
    }
    PolicyTables::from_parts(dims, &q, &log_policy, &la, &ls).unwrap()
}

/// Brute force: product of the likelihoods of every completed batch over
/// all combinations (linear space), times the prior, normalised.
fn brute_force(
    t: &TablesView<'_>,
    kind: Estimator,
    prior: &[f64],
    traj: &[(usize, usize)],
    l: usize,
) -> Vec<f64> {
    let k = prior.len();
    let full = traj.len() / l * l;
    let mut w: Vec<f64> = prior.to_vec();
    for (c, wc) in w.iter_mut().enumerate() {
        for &(s, a) in &traj[..full] {
            let pi = (t.log_policy[(s * t.dims.n_actions + a) * k + c] as f64).exp();
            let pa = (t.log_p_action[a * k + c] as f64).exp();
            let ps = (t.log_p_state[s * k + c] as f64).exp();
            *wc *= match kind {
                Estimator::Action => pa,
                Estimator::StatePolicy => pi * ps,
                Estimator::Policy => pi,
            };
        }
    }
    let z: f64 = w.iter().sum();
    w.into_iter().map(|x| x / z).collect()
}

#[test]
fn posterior_equals_brute_force_enumeration() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(42);
    for n_caps in [1, 2, 4] {
        let dims = TableDims {
            n_states: 13,
            n_actions: 9,
            n_caps,
        };
        for _ in 0..20 {
            let tables = random_tables(&mut rng, dims, 1.0);
            let t = tables.view();
            let mut prior: Vec<f64> = (0..1 << n_caps)
                .map(|_| rng.random_range(0.05..1.0))
                .collect();
            let z: f64 = prior.iter().sum();
            prior.iter_mut().for_each(|p| *p /= z);
            let l = rng.random_range(1..6);
            let n = rng.random_range(0..16);
            let traj: Vec<(usize, usize)> = (0..n)
                .map(|_| (rng.random_range(0..13), rng.random_range(0..9)))
                .collect();
            for kind in Estimator::ALL.iter().copied() {
                let mut e = CapabilityEstimate::new(kind, &prior, l);
                for &(s, a) in &traj {
                    e.observe(&t, s, a);
                }
                let want = brute_force(&t, kind, &prior, &traj, l);
                for (got, want) in e.posterior().iter().zip(&want) {
                    assert!(
                        (got - want).abs() <= 1e-9 * want.abs(),
                        "{kind:?} l={l} n={n}: {got} vs {want}"
                    );
                }
                // Marginals are sums of the posterior.
                for i in 0..n_caps {
                    let m: f64 = want
                        .iter()
                        .enumerate()
                        .filter(|(k, _)| k & (1 << i) != 0)
                        .map(|(_, p)| p)
                        .sum();
                    assert!((e.marginals()[i] - m).abs() < 1e-9);
                }
            }
        }
    }
}

#[test]
fn long_batches_and_tiny_tau_stay_finite() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    let dims = TableDims {
        n_states: 50,
        n_actions: 9,
        n_caps: 2,
    };
    let tables = random_tables(&mut rng, dims, 1e-4);
    let t = tables.view();
    for kind in Estimator::ALL.iter().copied() {
        let mut e = CapabilityEstimate::new(kind, &[0.06, 0.06, 0.06, 0.82], 10_000);
        for _ in 0..30_000 {
            e.observe(&t, rng.random_range(0..50), rng.random_range(0..9));
        }
        assert_eq!(e.updates(), 3);
        assert!(
            e.log_posterior().iter().all(|v| !v.is_nan() && *v <= 0.0),
            "{:?}",
            e.log_posterior()
        );
        let total: f64 = e.posterior().iter().sum();
        assert!((total - 1.0).abs() < 1e-12, "{kind:?}: {total}");
        assert!(e.marginals().iter().all(|m| m.is_finite()));
    }
}

#[test]
fn batch_updates_after_exactly_l_steps() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let dims = TableDims {
        n_states: 5,
        n_actions: 9,
        n_caps: 2,
    };
    let tables = random_tables(&mut rng, dims, 1.0);
    let t = tables.view();
    let mut e = CapabilityEstimate::new(Estimator::Policy, &[0.25; 4], 4);
    let before = e.posterior();
    for i in 1..=12 {
        let updated = e.observe(&t, i % 5, i % 9);
        assert_eq!(updated, i % 4 == 0, "step {i}");
        if i < 4 {
            assert_eq!(e.posterior(), before, "no update before the batch is full");
        }
    }
    assert_eq!(e.updates(), 3);
}

#[test]
fn binary_estimates() {
    let m = [0.5, 0.49, 0.9];
    assert_eq!(
        binary_estimate(&m, BeliefPolicy::Deterministic, &[0.5; 3], || 0.0),
        0b101
    );
    let mut draws = [0.6, 0.4, 0.95].into_iter();
    assert_eq!(
        binary_estimate(&m, BeliefPolicy::Stochastic, &[0.5; 3], || draws
            .next()
            .unwrap()),
        0b010
    );
}

#[test]
#[should_panic(expected = "probability 0 under every capability combination")]
fn a_step_impossible_under_every_combination_fails_loudly() {
    // Before, the posterior became NaN for good and the unit went on.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
    let dims = TableDims {
        n_states: 2,
        n_actions: 2,
        n_caps: 1,
    };
    let tables = random_tables(&mut rng, dims, 1.0);
    let t = tables.view();
    let mut log_policy = t.log_policy.to_vec();
    log_policy[..2].fill(f32::NEG_INFINITY); // state 0, action 0, both combinations
    let q = t.q.to_vec();
    let tables =
        PolicyTables::from_parts(dims, &q, &log_policy, t.log_p_action, t.log_p_state).unwrap();
    let mut e = CapabilityEstimate::new(Estimator::Policy, &[0.5, 0.5], 1);
    e.observe(&tables.view(), 1, 1);
    assert!(e.posterior().iter().all(|p| p.is_finite()));
    e.observe(&tables.view(), 0, 0);
}
