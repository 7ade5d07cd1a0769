//! Counts, in the first episodes of a navigation deployment, how often the
//! robot stands beside a closed door and how often it asks for it
//! (`open_door`) there, for RLC and RLC-Policy (docs/fidelity.md, issue 10
//! point 4(a): why RLC-Policy finds `c_open` of {0,1} later than RLC).
//!
//! ```text
//! cargo run --release -p capfarm-method --example navigation_doors -- \
//!     configs/navigation_q.toml [truth=2] [init=4] [estimator=2] [trials=30] [episodes=3750]
//! ```
//!
//! `truth` is the true combination's mask (2 = {c_fast 0, c_open 1}),
//! `init` the initial table (4 = `random`), `estimator` 0/1/2 = EST-Action /
//! EST-State-Policy / EST-Policy. Pre-training and sampling run here with
//! the grid's parameters and seed; trial `t` is seeded with
//! `stream(seed ^ 0xd00c, t)`, the same for both explorations (paired).

use capfarm_method::estimation::{binary_estimate, CapabilityEstimate};
use capfarm_method::exploration::{choose_action, Decision, EnabledActions};
use capfarm_method::pretrain::{build_tables, pretrain_all, sample_all};
use capfarm_method::qlearning;
use capfarm_method::qtable::CowQTable;
use capfarm_method::seed::stream;
use capfarm_method::tables::TableDims;
use capfarm_method::TablesView;
use capfarm_method::{
    run_trial, DeployParams, Estimator, Exploration, InitPolicy, PretrainParams, SamplingParams,
    TrialSpec,
};
use capfarm_tasks::navigation::{NavigationEnv, NavigationMap, NavigationParams};
use capfarm_tasks::{Collaboration, Env, Step};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::path::Path;

mod common;
use common::read;

/// Counts, per episode, the steps beside a closed door and the
/// `open_door` requests made there.
struct Counting {
    env: NavigationEnv,
    state: usize,
    episode: usize,
    limit: usize,
    beside: u64,
    asked: u64,
    opened_episodes: u64,
    opened_now: bool,
}

impl Counting {
    fn closed_adjacent(&self, s: usize) -> bool {
        let map = self.env.map();
        let n_doors = map.n_doors();
        let open = (s as u32) & ((1 << n_doors) - 1);
        let node = (s >> n_doors) / 3;
        map.adjacent_doors(node) & !open != 0
    }
}

impl Env for Counting {
    fn n_states(&self) -> usize {
        self.env.n_states()
    }
    fn collaboration(&self) -> &Collaboration {
        self.env.collaboration()
    }
    fn collaboration_mut(&mut self) -> &mut Collaboration {
        self.env.collaboration_mut()
    }
    fn reset(&mut self, seed: Option<u64>) -> usize {
        if self.opened_now && self.episode <= self.limit {
            self.opened_episodes += 1;
        }
        self.opened_now = false;
        self.episode += 1;
        self.state = self.env.reset(seed);
        self.state
    }
    fn step(&mut self, a: usize) -> Step {
        let early = self.episode <= self.limit;
        let beside = self.closed_adjacent(self.state);
        let before = self.env.open_doors();
        let st = self.env.step(a);
        if early && beside {
            self.beside += 1;
            if self.env.action_names()[a] == "open_door" {
                self.asked += 1;
            }
        }
        if self.env.open_doors() != before {
            self.opened_now = true;
        }
        self.state = st.obs;
        st
    }
}

/// Per-category sums over the estimated (non-exploratory) steps of the
/// first `limit` episodes: the EST-Policy log-likelihood ratio of the truth
/// against the truth without `c_open`, `log π*(a|s,truth) − log π*(a|s,truth
/// − c_open)`, and the number of steps. Categories: 0 `open_door` beside a
/// closed door, 1 another action beside a closed door, 2/3 a door open and the two
/// tables' greedy actions agree/differ, 4/5 the rest, agree/differ. The loop is `run_trial`'s (method/src/trial.rs), deterministic
/// beliefs only.
fn evidence(
    env: &mut NavigationEnv,
    t: &TablesView<'_>,
    spec: &TrialSpec,
    seed: u64,
    limit: usize,
) -> ([f64; 6], [u64; 6]) {
    let p = &spec.deploy;
    let (na, nk) = (t.dims.n_actions, t.dims.n_combinations());
    let without = spec.true_capabilities & !2;
    let open_door = env
        .action_names()
        .iter()
        .position(|a| *a == "open_door")
        .unwrap();
    let n_doors = env.map().n_doors();
    let mut q = CowQTable::new(t.q_table(spec.init_policy.table_index(nk)), na);
    let enabled = EnabledActions::of_env(env);
    let mut est = CapabilityEstimate::new(spec.estimator, &spec.prior, p.batch_len);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(stream(seed, 2));
    env.set_capabilities(spec.true_capabilities);
    let mut c_est = binary_estimate(est.marginals(), p.belief, &p.thresholds, || 0.0);
    let (mut llr, mut n) = ([0f64; 6], [0u64; 6]);
    for episode in 0..limit.min(p.episodes) {
        let d = Decision::of_episode(p, episode, 0);
        let mut s = env.reset((episode == 0).then(|| stream(seed, 1)));
        loop {
            let d = Decision {
                estimate: c_est,
                ..d
            };
            let (a, explored) =
                choose_action(spec.exploration, q.row(s), s, &d, &enabled, t, &mut rng);
            let step = env.step(a);
            let next = qlearning::bootstrap(step.terminated, q.row(step.obs));
            qlearning::update_cell(&mut q.row_mut(s)[a], step.reward, next, p.alpha, p.gamma);
            if !explored {
                let open = (s as u32) & ((1 << n_doors) - 1);
                let node = (s >> n_doors) / 3;
                let beside = env.map().adjacent_doors(node) & !open != 0;
                let best = |k: u32| {
                    (0..na)
                        .max_by(|&x, &y| {
                            let (ix, iy) = ((s * na + x) * nk, (s * na + y) * nk);
                            t.log_policy[ix + k as usize].total_cmp(&t.log_policy[iy + k as usize])
                        })
                        .unwrap()
                };
                let agree = best(spec.true_capabilities) == best(without);
                let cat = match (beside, a == open_door, open != 0) {
                    (true, true, _) => 0,
                    (true, false, _) => 1,
                    (false, _, true) => 2 + !agree as usize,
                    _ => 4 + !agree as usize,
                };
                let i = (s * na + a) * nk;
                llr[cat] += (t.log_policy[i + spec.true_capabilities as usize]
                    - t.log_policy[i + without as usize]) as f64;
                n[cat] += 1;
                if est.observe(t, s, a) {
                    c_est = binary_estimate(est.marginals(), p.belief, &p.thresholds, || 0.0);
                }
            }
            s = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
    }
    (llr, n)
}

fn main() {
    let (path, args) = common::command_line("usage: navigation_doors GRID.toml [key=value…]");
    let arg = |k: &str, d: u64| args.iter().find(|a| a.0 == k).map_or(d, |a| a.1);
    let grid = read(Path::new(&path));
    let mut task = grid["task"].as_table().unwrap().clone();
    task.remove("name");
    let p: NavigationParams = toml::Value::Table(task).try_into().unwrap();
    let configs = Path::new(&path).parent().unwrap().to_path_buf();
    let map =
        NavigationMap::parse(&std::fs::read_to_string(configs.join(&p.map)).unwrap()).unwrap();
    let make = || NavigationEnv::new(map.clone(), p.clone()).unwrap();
    let pre: PretrainParams = grid["pretrain"].clone().try_into().unwrap();
    let samp: SamplingParams = grid["sampling"].clone().try_into().unwrap();
    let deploy: DeployParams = grid["deploy"].clone().try_into().unwrap();
    let seed = grid["seed"].as_integer().unwrap() as u64;
    let env = make();
    let dims = TableDims::of_env(&env);
    let (q, _) = pretrain_all(make, &pre, seed);
    let counts = sample_all(make, &q, &samp, seed);
    let tables = build_tables(dims, &q, &counts, samp.laplace, deploy.tau);
    let nk = dims.n_combinations();
    let mut prior = vec![0.0; nk];
    for (bits, v) in grid["prior"].as_table().unwrap() {
        let k = bits
            .chars()
            .enumerate()
            .fold(0, |m, (i, c)| m | ((c == '1') as usize) << i);
        prior[k] = v.as_float().unwrap();
    }
    let truth = arg("truth", 2) as u32;
    let init = match arg("init", 4) as usize {
        i if i < nk => InitPolicy::Combination(i as u32),
        _ => InitPolicy::Random,
    };
    let estimator = [Estimator::Action, Estimator::StatePolicy, Estimator::Policy]
        [arg("estimator", 2) as usize];
    let (trials, limit) = (arg("trials", 30), arg("episodes", 3750) as usize);
    println!("truth {truth}, init {init:?}, {estimator:?}, {trials} trials, episodes 1..={limit}");
    println!("| exploration | steps beside a closed door / episode | open_door there / episode | episodes with a door opened | final-of-window belief c_open (mean) |");
    println!("|---|---|---|---|---|");
    for exploration in [Exploration::Rlc, Exploration::RlcPolicy] {
        let spec = TrialSpec {
            estimator,
            exploration,
            init_policy: init,
            true_capabilities: truth,
            prior: prior.clone(),
            deploy: deploy.clone(),
        };
        let (mut beside, mut asked, mut opened, mut belief) = (0u64, 0u64, 0u64, 0.0);
        for t in 0..trials {
            let mut c = Counting {
                env: make(),
                state: 0,
                episode: 0,
                limit,
                beside: 0,
                asked: 0,
                opened_episodes: 0,
                opened_now: false,
            };
            let out = run_trial(&mut c, &tables.view(), &spec, stream(seed ^ 0xd00c, t));
            beside += c.beside;
            asked += c.asked;
            opened += c.opened_episodes;
            belief += out.beliefs[(limit - 1) * dims.n_caps + 1] as f64;
        }
        let (mut l4, mut n4) = ([0f64; 6], [0u64; 6]);
        for t in 0..trials {
            let (l, n) = evidence(
                &mut make(),
                &tables.view(),
                &spec,
                stream(seed ^ 0xd00c, t),
                limit,
            );
            (0..6).for_each(|c| {
                l4[c] += l[c];
                n4[c] += n[c];
            });
        }
        let per = (trials as usize * limit) as f64;
        println!(
            "evidence {exploration:?}: per episode, estimated steps and summed log-LR truth vs truth−c_open by category \
             [open_door beside closed door | other beside closed door | a door open, tables agree | differ | rest, agree | differ]: steps {:?}, LLR {:?}",
            n4.map(|x| format!("{:.2}", x as f64 / per)),
            l4.map(|x| format!("{:.1}", x / per))
        );
        println!(
            "| {exploration:?} | {:.3} | {:.4} | {:.3} | {:.3} |",
            beside as f64 / per,
            asked as f64 / per,
            opened as f64 / per,
            belief / trials as f64
        );
    }
}
