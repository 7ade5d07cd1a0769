//! Shared helpers of the integration tests: a tiny navigation plan, random
//! tables of the right shape, units, and the in-process reference.
#![allow(dead_code)]

use capfarm_method::params::{
    BeliefPolicy, DeployParams, Estimator, Exploration, InitPolicy, KappaDecay, TrialSpec,
};
use capfarm_method::tables::TableDims;
use capfarm_method::{TablesView, TrialOutput};
use capfarm_tasks::navigation::{NavigationMap, NavigationParams, Rewards};
use capfarm_tasks::TaskDef;
use capfarm_worker::pool::{PoolOptions, WorkerPool};
use capfarm_worker::{run_unit, SweepPlan, UnitId};
use std::collections::BTreeMap;

/// The navigation task parameters of `configs/base/navigation.toml`, with a
/// short step limit.
pub fn nav_params(max_steps: u32) -> NavigationParams {
    let mut actions = BTreeMap::new();
    for a in ["up_slow", "down_slow", "left_slow", "right_slow"] {
        actions.insert(a.to_string(), vec![]);
    }
    for a in ["up_fast", "down_fast", "left_fast", "right_fast"] {
        actions.insert(a.to_string(), vec!["c_fast".to_string()]);
    }
    actions.insert("open_door".into(), vec!["c_open".to_string()]);
    NavigationParams {
        map: "maps/navigation.toml".into(),
        max_steps,
        door_open_prob: 0.1,
        distance_noise_sigma: 0.05,
        human_slow_step_prob: 0.05,
        close_below: 0.5,
        far_above: 1.5,
        rewards: Rewards {
            step: -1.0,
            goal: 50.0,
            far: -50.0,
        },
        actions,
    }
}

/// The thesis map's text.
pub fn nav_map() -> String {
    std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/maps/navigation.toml"
    ))
    .expect("the navigation map")
}

/// A corridor of `n` nodes with one door: a map with many states.
pub fn corridor_map(n: usize) -> String {
    let mut s = String::from("start = \"n0\"\n");
    s += &format!("goal = \"n{}\"\ndoors = [\"D1\"]\nnodes = [\n", n - 1);
    for i in 0..n {
        s += &format!("  {{ name = \"n{i}\", x = {i}, y = 0 }},\n");
    }
    s += "  { name = \"D1\", x = 1, y = 1 },\n]\nedges = [\n";
    for i in 0..n - 1 {
        s += &format!(
            "  [\"n{i}\", \"n{}\", \"right\"],\n  [\"n{}\", \"n{i}\", \"left\"],\n",
            i + 1,
            i + 1
        );
    }
    s += "  [\"n1\", \"D1\", \"down\"],\n  [\"D1\", \"n1\", \"up\"],\n]\n";
    s
}

fn deploy(episodes: usize) -> DeployParams {
    DeployParams {
        episodes,
        alpha: 0.3,
        gamma: 0.99,
        epsilon_start: 0.5,
        epsilon_end: 0.1,
        kappa: 0.5,
        kappa_pre: 0.5,
        kappa_decay: KappaDecay::None,
        tau: 0.01,
        batch_len: 4,
        thresholds: vec![0.5, 0.5],
        belief: BeliefPolicy::Deterministic,
        mask_exploitation: false,
        intervals: 20.min(episodes.max(1)),
    }
}

/// A plan over `map_text`: every estimator × exploration, alternating
/// initial policies and true capabilities (9 configurations).
pub fn plan(map_text: String, max_steps: u32, episodes: usize) -> SweepPlan {
    let task = TaskDef::Navigation {
        params: nav_params(max_steps),
        map: std::sync::Arc::new(NavigationMap::parse(&map_text).expect("a valid map")),
    };
    let env = task.navigation().expect("a valid task");
    let dims = TableDims::of_env(&env);
    let inits = [
        InitPolicy::Combination(3),
        InitPolicy::Combination(0),
        InitPolicy::Random,
    ];
    let mut specs = Vec::new();
    for (i, estimator) in [Estimator::Action, Estimator::StatePolicy, Estimator::Policy]
        .into_iter()
        .enumerate()
    {
        for (j, exploration) in [Exploration::Rl, Exploration::Rlc, Exploration::RlcPolicy]
            .into_iter()
            .enumerate()
        {
            specs.push(TrialSpec {
                estimator,
                exploration,
                init_policy: inits[(i + j) % 3],
                true_capabilities: ((i + 2 * j) % 4) as u32,
                prior: vec![0.06, 0.06, 0.06, 0.82],
                deploy: deploy(episodes),
            });
        }
    }
    SweepPlan {
        task,
        dims,
        specs,
        dqn: None,
    }
}

/// The thesis map, short episodes.
pub fn small_plan(episodes: usize) -> SweepPlan {
    plan(nav_map(), 60, episodes)
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn log_normalise(v: &mut [f32], stride: usize, count: usize, offset: usize) {
    let sum: f32 = (0..count).map(|i| v[offset + i * stride]).sum();
    for i in 0..count {
        let x = &mut v[offset + i * stride];
        *x = (*x / sum).ln();
    }
}

/// Random tables of `dims`: Q values in [-10, 0), the log tables proper
/// log-distributions (over actions, actions, states).
pub fn random_tables(dims: TableDims, seed: u64) -> Vec<f32> {
    let (s, a, k) = (dims.n_states, dims.n_actions, dims.n_combinations());
    let mut rng = Rng(seed | 1);
    let mut block: Vec<f32> = (0..dims.block_len()).map(|_| rng.next() + 0.01).collect();
    let q = (k + 1) * s * a;
    for v in &mut block[..q] {
        *v *= -10.0;
    }
    let lp = &mut block[q..q + s * a * k];
    for si in 0..s {
        for ki in 0..k {
            log_normalise(lp, k, a, si * a * k + ki);
        }
    }
    let la = &mut block[q + s * a * k..q + s * a * k + a * k];
    for ki in 0..k {
        log_normalise(la, k, a, ki);
    }
    let ls = &mut block[q + s * a * k + a * k..];
    for ki in 0..k {
        log_normalise(ls, k, s, ki);
    }
    block
}

/// `trials` units of every configuration, ids in order.
pub fn units(plan: &SweepPlan, trials: u32) -> Vec<UnitId> {
    let mut out = Vec::new();
    for config in 0..plan.specs.len() as u32 {
        for trial in 0..trials {
            out.push(UnitId {
                unit: UnitId::number(config as usize, trial as usize, trials as usize),
                config,
                trial,
                seed: 0x5eed_0000 + 1000 * u64::from(config) + u64::from(trial),
            });
        }
    }
    out
}

/// The in-process result of every unit.
pub fn reference(plan: &SweepPlan, block: &[f32], units: &[UnitId]) -> Vec<TrialOutput> {
    let view = TablesView::new(plan.dims, block).expect("block fits");
    units
        .iter()
        .map(|u| run_unit(plan, &view, u.config as usize, u.seed).expect("unit runs"))
        .collect()
}

/// Options for the test binary's workers.
pub fn pool_options(workers: usize) -> PoolOptions {
    let mut o = PoolOptions::new(workers, env!("CARGO_BIN_EXE_capfarm-worker"));
    o.service_prefix = "capfarm-test".into();
    o
}

/// A result as bytes, for exact comparison (NaN payloads included): its
/// wire encoding, which holds every field bit for bit.
pub fn bits(o: &TrialOutput) -> Vec<u8> {
    capfarm_worker::wire::encode(o)
}

/// A test sweep: the plan, random tables, `trials` units of every
/// configuration and their in-process results.
pub struct Case {
    pub plan: SweepPlan,
    pub block: Vec<f32>,
    pub units: Vec<UnitId>,
    pub reference: Vec<TrialOutput>,
}

impl Case {
    /// [`small_plan`] of `episodes`, tables from `table_seed`.
    pub fn new(episodes: usize, table_seed: u64, trials: u32) -> Case {
        let plan = small_plan(episodes);
        let block = random_tables(plan.dims, table_seed);
        let units = units(&plan, trials);
        let reference = reference(&plan, &block, &units);
        Case {
            plan,
            block,
            units,
            reference,
        }
    }

    /// A pool of `opts` serving this sweep.
    pub fn start(&self, opts: PoolOptions) -> WorkerPool {
        let json = capfarm_worker::WorkerHeader::new(self.plan.clone()).to_json();
        WorkerPool::start(opts, &json, &self.block).unwrap()
    }
}

/// Whether process `pid` still exists (a zombie counts).
pub fn process_exists(pid: u32) -> bool {
    std::path::Path::new(&format!("/proc/{pid}")).exists()
}
