//! Prints the identifiability measure (docs/manipulation.md) of a grid's
//! pre-trained tables: for every estimator, the mean per-step
//! log-likelihood ratio of the true combination against each other one,
//! and how often the greedy actions differ, in the states a converged
//! deployed agent visits.
//!
//! ```text
//! cargo run --release -p capfarm-method --example identifiability -- \
//!     configs/manipulation_q.toml [episodes=20000] [pretrain=500000] [sampling=300000] [init=I]
//! ```
//!
//! `init=I` makes the agent act on the shared table of policy `I` (3 =
//! `{1,1}`, 4 = `random` for two capabilities) instead of its own.
//!
//! Pre-training and sampling are run here (not read from a sweep's Zarr
//! store), with the grid's parameters and seed unless overridden.

use capfarm_method::identifiability::{measure, Identifiability};
use capfarm_method::pretrain::{build_tables, pretrain_all, sample_all};
use capfarm_method::tables::TableDims;
use capfarm_method::{Estimator, PolicyTables, PretrainParams, SamplingParams};
use capfarm_tasks::manipulation::{ManipulationEnv, ManipulationParams, PlanCache};
use capfarm_tasks::navigation::{NavigationEnv, NavigationMap, NavigationParams};
use capfarm_tasks::Env;
use std::path::Path;
use std::sync::Arc;

mod common;
use common::read;

fn run<E: Env + Send>(
    make: impl Fn() -> E + Sync,
    grid: &toml::Table,
    args: &[(String, usize)],
) -> (PolicyTables, Vec<Identifiability>) {
    let arg = |k: &str| args.iter().find(|a| a.0 == k).map(|a| a.1);
    let mut pre: PretrainParams = grid["pretrain"].clone().try_into().unwrap();
    let mut samp: SamplingParams = grid["sampling"].clone().try_into().unwrap();
    pre.episodes = arg("pretrain").map_or(pre.episodes, |v| v as _);
    samp.episodes = arg("sampling").map_or(samp.episodes, |v| v as _);
    let tau = grid["deploy"]["tau"].as_float().unwrap();
    let seed = grid["seed"].as_integer().unwrap() as u64;
    let env = make();
    let dims = TableDims::of_env(&env);
    let (q, _) = pretrain_all(&make, &pre, seed);
    // The deployed agent's own Q: the same pre-training from another seed.
    let (behaviour, _) = pretrain_all(&make, &pre, seed ^ 0x5eed);
    let counts = sample_all(&make, &q, &samp, seed);
    let tables = build_tables(dims, &q, &counts, samp.laplace, tau);
    let kinds = [Estimator::Action, Estimator::StatePolicy, Estimator::Policy];
    // `init=I`: the agent acts on the shared table of initial policy I
    // (a combination index, or K for `random`) whatever the truth: the
    // deployed agent at its start.
    let nk = dims.n_combinations();
    let behaviour = match arg("init") {
        Some(i) => tables.view().q_table(i).repeat(nk),
        None => behaviour[..nk * dims.q_len()].to_vec(),
    };
    let m = measure(
        &mut make(),
        &tables.view(),
        &behaviour,
        &kinds,
        arg("episodes").unwrap_or(20_000),
        seed ^ 0x1d,
    );
    (tables, m)
}

fn print<E: Env>(env: &E, m: &[Identifiability]) {
    let nk = env.n_combinations();
    let name = |k: usize| {
        (0..env.n_capabilities())
            .map(|i| if k >> i & 1 == 1 { '1' } else { '0' })
            .collect::<String>()
    };
    for (kind, x) in ["EST-Action", "EST-State-Policy", "EST-Policy"]
        .iter()
        .zip(m)
    {
        println!("\n{kind}: mean log-likelihood ratio per step, true k (rows) vs j (columns)");
        print!("| k \\ j |");
        (0..nk).for_each(|j| print!(" {} |", name(j)));
        println!(" steps |");
        println!("|---|{}---|", "---|".repeat(nk));
        for k in 0..nk {
            print!("| {} |", name(k));
            (0..nk).for_each(|j| print!(" {:.3} |", x.llr(k, j)));
            println!(" {} |", x.steps[k]);
        }
    }
    let x = &m[2];
    println!(
        "\nshare of visited steps where the agent's greedy action differs from that of table Q_j"
    );
    for k in 0..nk {
        print!("| {} |", name(k));
        (0..nk).for_each(|j| print!(" {:.3} |", x.differ(k, j)));
        println!();
    }
    println!("\nactions of the greedy agent (share of steps)");
    let na = env.n_actions();
    print!("| k |");
    env.action_names().iter().for_each(|a| print!(" {a} |"));
    println!();
    for k in 0..nk {
        print!("| {} |", name(k));
        (0..na).for_each(|a| print!(" {:.3} |", x.action_share[k * na + a]));
        println!();
    }
}

fn main() {
    let (path, args) = common::command_line("usage: identifiability GRID.toml [key=value…]");
    let args: Vec<(String, usize)> = args.into_iter().map(|(k, v)| (k, v as usize)).collect();
    let grid = read(Path::new(&path));
    let mut task = grid["task"].as_table().unwrap().clone();
    let name = task.remove("name").unwrap();
    match name.as_str().unwrap() {
        "manipulation" => {
            let p: ManipulationParams = toml::Value::Table(task).try_into().unwrap();
            let cache = Arc::new(PlanCache::in_process(1 << 17));
            let make = || ManipulationEnv::new(p.clone(), Arc::clone(&cache)).unwrap();
            let (_, m) = run(make, &grid, &args);
            print(&make(), &m);
            // Episode lengths of the greedy agent.
        }
        "navigation" => {
            let p: NavigationParams = toml::Value::Table(task).try_into().unwrap();
            let configs = Path::new(&path).parent().unwrap().to_path_buf();
            let text = std::fs::read_to_string(configs.join(&p.map)).unwrap();
            let map = NavigationMap::parse(&text).unwrap();
            let make = || NavigationEnv::new(map.clone(), p.clone()).unwrap();
            let (_, m) = run(make, &grid, &args);
            print(&make(), &m);
        }
        other => panic!("unknown task {other}"),
    }
}
