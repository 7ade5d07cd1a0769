//! The identifiability measure on toy cases whose answer is known by hand.

use capfarm_method::identifiability::measure;
use capfarm_method::qlearning::log_policy_table;
use capfarm_method::tables::TableDims;
use capfarm_method::{Estimator, PolicyTables};

mod common;
use common::OneStep;

/// One state, two actions, one capability; every episode is one step.
fn bandit() -> OneStep {
    OneStep::new(&["c"], &["a0", "a1"], &[0, 0], &[0.0, 0.0])
}

/// Tables from the two combinations' Q rows (τ = 1) and `P(a|k)`.
fn tables(q0: [f32; 2], q1: [f32; 2], p_action: [[f64; 2]; 2]) -> PolicyTables {
    let dims = TableDims {
        n_states: 1,
        n_actions: 2,
        n_caps: 1,
    };
    let q = [q0[0], q0[1], q1[0], q1[1], 0.0, 0.0];
    let lp = log_policy_table(&q, 1, 2, 2, 1.0);
    // [A][K]
    let la: Vec<f32> = (0..2)
        .flat_map(|a| (0..2).map(move |k| p_action[k][a].ln() as f32))
        .collect();
    PolicyTables::from_parts(dims, &q, &lp, &la, &[0.0, 0.0]).unwrap()
}

#[test]
fn opposite_policies_give_the_known_log_ratio() {
    // π*(·|0) = softmax(1, 0), π*(·|1) = softmax(0, 1): the truth 0 takes
    // action 0, log π*(0|0) − log π*(0|1) = 1 exactly; P(a|k) 3:1 gives ln 3.
    let t = tables([1.0, 0.0], [0.0, 1.0], [[0.75, 0.25], [0.25, 0.75]]);
    let kinds = [Estimator::Policy, Estimator::StatePolicy, Estimator::Action];
    let m = measure(&mut bandit(), &t.view(), &t.block[..4], &kinds, 100, 7);
    for (i, want) in [1.0, 1.0, 3f64.ln()].iter().enumerate() {
        assert!((m[i].llr(0, 1) - want).abs() < 1e-6, "{:?}", m[i]);
        assert!((m[i].llr(1, 0) - want).abs() < 1e-6, "{:?}", m[i]);
        assert_eq!(m[i].llr(0, 0), 0.0);
        assert_eq!(m[i].differ(0, 1), 1.0);
        assert_eq!(m[i].worst(1), m[i].llr(1, 0));
        assert_eq!(m[i].steps, vec![100, 100]);
    }
    assert_eq!(m[0].action_share, vec![1.0, 0.0, 0.0, 1.0]);
}

#[test]
fn identical_policies_carry_no_evidence() {
    let t = tables([2.0, 0.5], [2.0, 0.5], [[0.6, 0.4], [0.6, 0.4]]);
    let m = measure(
        &mut bandit(),
        &t.view(),
        &t.block[..4],
        &[Estimator::Policy, Estimator::Action],
        10,
        1,
    );
    for x in &m {
        assert_eq!(x.llr, vec![0.0; 4]);
        assert_eq!(x.differ, vec![0.0; 4]);
    }
}

#[test]
fn same_greedy_action_but_sharper_policy_is_weak_evidence() {
    // Both pick action 0; the truth is sharper: log-ratio = log σ(3) − log σ(1).
    let t = tables([3.0, 0.0], [1.0, 0.0], [[0.5, 0.5], [0.5, 0.5]]);
    let m = measure(
        &mut bandit(),
        &t.view(),
        &t.block[..4],
        &[Estimator::Policy],
        5,
        1,
    );
    let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
    assert!((m[0].llr(0, 1) - (sig(3.0).ln() - sig(1.0).ln())).abs() < 1e-6);
    assert_eq!(m[0].differ(0, 1), 0.0);
}

#[test]
fn the_agent_is_its_behaviour_table_not_the_tables() {
    // Tables as in the first test, but the agent of combination 0 acts on
    // combination 1's preference: the evidence points the wrong way.
    let t = tables([1.0, 0.0], [0.0, 1.0], [[0.75, 0.25], [0.25, 0.75]]);
    let behaviour = [0.0, 1.0, 0.0, 1.0];
    let m = measure(
        &mut bandit(),
        &t.view(),
        &behaviour,
        &[Estimator::Policy],
        3,
        1,
    );
    assert!((m[0].llr(0, 1) + 1.0).abs() < 1e-6);
    assert!((m[0].llr(1, 0) - 1.0).abs() < 1e-6);
    assert_eq!(m[0].differ(0, 0), 1.0);
}
