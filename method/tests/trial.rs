//! Deployment trials on the navigation task with the thesis's navigation_q
//! parameters (read from `configs/`), on a shortened schedule.

use capfarm_method::pretrain::{build_tables, pretrain_all, sample_all};
use capfarm_method::tables::TableDims;
use capfarm_method::{
    run_trial, DeployParams, Estimator, Exploration, InitPolicy, PolicyTables, PretrainParams,
    SamplingParams, TrialSpec,
};
use capfarm_tasks::navigation::{NavigationEnv, NavigationMap, NavigationParams};
use std::sync::OnceLock;

struct Setup {
    env: NavigationEnv,
    deploy: DeployParams,
    prior: Vec<f64>,
    tables: PolicyTables,
}

fn read(rel: &str) -> toml::Table {
    let p = format!("{}/../configs/{rel}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(&p).unwrap().parse().unwrap()
}

/// The thesis's parameters, with sampling shortened.
fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        let grid = read("navigation_q.toml");
        let base = read("base/navigation.toml");
        let mut task = base["task"].as_table().unwrap().clone();
        task.remove("name");
        let params: NavigationParams = toml::Value::Table(task).try_into().unwrap();
        let map_text = std::fs::read_to_string(format!(
            "{}/../configs/{}",
            env!("CARGO_MANIFEST_DIR"),
            params.map
        ))
        .unwrap();
        let make = || {
            NavigationEnv::new(NavigationMap::parse(&map_text).unwrap(), params.clone()).unwrap()
        };
        // Pre-training at the thesis's 800,000 episodes; sampling shortened
        // (EST-Policy does not use it).
        let pre: PretrainParams = grid["pretrain"].clone().try_into().unwrap();
        let mut samp: SamplingParams = grid["sampling"].clone().try_into().unwrap();
        samp.episodes = 20_000;
        let deploy: DeployParams = grid["deploy"].clone().try_into().unwrap();
        let prior_t = grid["prior"].as_table().unwrap();
        let mut prior: Vec<f64> = ["00", "10", "01", "11"]
            .iter()
            .map(|k| prior_t[*k].as_float().unwrap())
            .collect();
        let z: f64 = prior.iter().sum();
        prior.iter_mut().for_each(|p| *p /= z);
        let env = make();
        let dims = TableDims::of_env(&env);
        let (q, _) = pretrain_all(make, &pre, 2024);
        let counts = sample_all(make, &q, &samp, 2024);
        let tables = build_tables(dims, &q, &counts, samp.laplace, deploy.tau);
        Setup {
            env: make(),
            deploy,
            prior,
            tables,
        }
    })
}

fn spec(s: &Setup, est: Estimator, expl: Exploration, truth: u32, episodes: usize) -> TrialSpec {
    let mut deploy = s.deploy.clone();
    deploy.episodes = episodes;
    TrialSpec {
        estimator: est,
        exploration: expl,
        init_policy: InitPolicy::Random,
        true_capabilities: truth,
        prior: s.prior.clone(),
        deploy,
    }
}

#[test]
fn beliefs_end_on_the_correct_side_for_every_true_combination() {
    let s = setup();
    for truth in 0..4u32 {
        let sp = spec(s, Estimator::Policy, Exploration::RlcPolicy, truth, 5000);
        let out = run_trial(&mut s.env.clone(), &s.tables.view(), &sp, 17 + truth as u64);
        for (i, &b) in out.final_beliefs(2).iter().enumerate() {
            let want = truth >> i & 1 == 1;
            assert_eq!(
                b >= 0.5,
                want,
                "truth {truth:02b}: belief of capability {i} = {b}"
            );
        }
        assert!(
            out.accuracy[19] > 0.9,
            "truth {truth:02b}: accuracy {:?}",
            out.accuracy
        );
    }
}

#[test]
fn same_seed_same_trial_and_different_seed_different_trial() {
    let s = setup();
    for est in Estimator::ALL.iter().copied() {
        let sp = spec(s, est, Exploration::RlcPolicy, 0b01, 200);
        let a = run_trial(&mut s.env.clone(), &s.tables.view(), &sp, 5);
        let b = run_trial(&mut s.env.clone(), &s.tables.view(), &sp, 5);
        assert_eq!(a, b, "{est:?}: a trial is a function of its seed");
        let c = run_trial(&mut s.env.clone(), &s.tables.view(), &sp, 6);
        assert_ne!(a.returns, c.returns);
    }
}

#[test]
fn exploratory_steps_never_enter_the_trajectory() {
    let s = setup();
    // ε = 1: every step explores, nothing is estimated, beliefs stay at the prior.
    let mut sp = spec(s, Estimator::Policy, Exploration::RlcPolicy, 0b00, 30);
    sp.deploy.epsilon_start = 1.0;
    sp.deploy.epsilon_end = 1.0;
    let out = run_trial(&mut s.env.clone(), &s.tables.view(), &sp, 1);
    assert!(out.env_steps > 0);
    assert_eq!((out.estimated_steps, out.estimator_updates), (0, 0));
    let prior_fast = (s.prior[1] + s.prior[3]) as f32;
    assert!((out.final_beliefs(2)[0] - prior_fast).abs() < 1e-6);
    // ε = 0: every step is estimated; one update per l steps.
    sp.deploy.epsilon_start = 0.0;
    sp.deploy.epsilon_end = 0.0;
    let out = run_trial(&mut s.env.clone(), &s.tables.view(), &sp, 1);
    assert_eq!(out.estimated_steps, out.env_steps);
    assert_eq!(
        out.estimator_updates,
        out.env_steps / sp.deploy.batch_len as u64
    );
    // In between: updates follow the non-exploratory steps only.
    sp.deploy.epsilon_start = 0.5;
    sp.deploy.epsilon_end = 0.5;
    let out = run_trial(&mut s.env.clone(), &s.tables.view(), &sp, 1);
    assert!(out.estimated_steps < out.env_steps);
    assert_eq!(
        out.estimator_updates,
        out.estimated_steps / sp.deploy.batch_len as u64
    );
}
