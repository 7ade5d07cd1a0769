//! The stages of a DQN grid (thesis §5.2.2, §5.3.6 "DQN Implementation"):
//! pre-train the `2^n + 1` networks (one per capability combination, and
//! `random`) in parallel, one thread each (every DQN computation is
//! single-threaded: parallelism comes from threads and worker processes);
//! keep their weights in the Zarr store under a key of everything that
//! determines them; evaluate `Q(s, ·)` of every state with one batched
//! forward pass per network (`capfarm_dqn::q_table`) into the table
//! block's `q` part and derive `log_policy` = log softmax(Q/τ) exactly as
//! for Q-tables. The weights follow the tables in the shared block, so the
//! deployed networks start from one read-only copy (docs/dqn-farm.md).

use crate::grid::{DqnGrid, Grid};
use crate::stages::{StageCache, Staged};
use anyhow::{bail, Result};
use capfarm_dqn::NetShape;
use capfarm_method::qlearning::write_log_policy_table;
use capfarm_method::seed::fnv1a;
use capfarm_method::tables::TableDims;
use capfarm_tasks::manipulation::PlanCache;
use capfarm_tasks::task_def::WithEnv;
use capfarm_tasks::Env;
use capfarm_worker::DqnPlan;
use serde_json::{json, Map, Value};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Bump when DQN pre-training's code (here or in `capfarm_dqn`) changes
/// what it computes: old store entries are then never reused. v2: Adam
/// and clipping written out (`capfarm_dqn::adam`), other rounding; v3: dense
/// nets keep `W` as `[out, in]` (`capfarm_dqn::net::dense_first`); v4: each
/// distinct state of a minibatch forwarded once (`Learner::update`), other
/// rounding; v5: navigation's features are one one-hot per state value
/// (`NavigationEnv::features`, 32 inputs; before, one one-hot of the state
/// index, 300).
pub const DQN_PRETRAIN_CODE_VERSION: u32 = 5;

/// A DQN grid's stages, done: the plan's network part, the weights of the
/// `K + 1` networks (`[K+1][n_params]`) and their Q-tables (`[K+1][S][A]`).
pub struct DqnStaged {
    /// What workers need to build their networks.
    pub plan: DqnPlan,
    /// Pre-trained weights, the block's tail.
    pub weights: Vec<f32>,
    q: Vec<f32>,
    tau: f64,
}

impl DqnStaged {
    /// Writes the tables and the weights into `block`: `q` from the
    /// networks, `log_policy` at the deployment τ (eq. 2.16), and
    /// uniform `log P(a|k)`, `log P(s|k)` (DQN grids sample nothing and
    /// estimate with EST-Policy, which does not read them).
    pub fn fill(&self, dims: TableDims, block: &mut [f32]) -> Result<()> {
        let n = dims.block_len();
        if block.len() != n + self.weights.len() {
            bail!(
                "the shared block holds {} values, the DQN tables and weights need {}",
                block.len(),
                n + self.weights.len()
            );
        }
        let (tables, weights) = block.split_at_mut(n);
        weights.copy_from_slice(&self.weights);
        let [q, log_policy, la, ls] = dims.split_mut(tables).map_err(anyhow::Error::msg)?;
        q.copy_from_slice(&self.q);
        let k = dims.n_combinations();
        write_log_policy_table(q, dims.n_states, dims.n_actions, k, self.tau, log_policy);
        la.fill(-(dims.n_actions as f32).ln());
        ls.fill(-(dims.n_states as f32).ln());
        Ok(())
    }
}

/// The store key of a DQN grid's pre-trained networks: a hash of the task
/// definition (map included), the network shape, every learner parameter,
/// the step count, the sweep seed and the code version. Also returns the
/// readable attributes stored with the entry.
pub fn pretrain_key(grid: &Grid, d: &DqnGrid, shape: &NetShape) -> (String, Map<String, Value>) {
    let task = serde_json::to_string(&grid.task).expect("task serialises");
    let learner = serde_json::to_value(&d.learner).expect("params serialise");
    let net = json!({"inputs": shape.inputs, "hidden": shape.hidden, "outputs": shape.outputs});
    // `random`'s collaborators, where not uniform (so the keys of the
    // uniform model stay as they were).
    let random = if d.pretrain.random_weights.is_empty() {
        String::new()
    } else {
        format!("\0random {:?}", d.pretrain.random_weights)
    };
    let key = format!(
        "{:016x}",
        fnv1a(&format!(
            "dqn-pretrain v{DQN_PRETRAIN_CODE_VERSION}\0{task}\0{learner}\0{net}\0{}\0{}{random}",
            d.pretrain.steps, grid.seed
        ))
    );
    let mut m = Map::new();
    m.insert("task".into(), json!(grid.task.name()));
    m.insert("task_definition".into(), json!(task));
    m.insert("capabilities".into(), json!(grid.capabilities));
    m.insert("seed".into(), json!(grid.seed));
    m.insert("steps".into(), json!(d.pretrain.steps));
    if !d.pretrain.random_weights.is_empty() {
        m.insert("random_weights".into(), json!(d.pretrain.random_weights));
    }
    m.insert("params".into(), learner);
    m.insert("net".into(), net);
    m.insert("code_version".into(), json!(DQN_PRETRAIN_CODE_VERSION));
    m.insert("capfarm_version".into(), json!(env!("CARGO_PKG_VERSION")));
    (key, m)
}

/// Runs (or loads) a DQN grid's pre-training and evaluates its networks.
pub fn stage(
    grid: &Grid,
    d: &DqnGrid,
    cache: &mut dyn StageCache,
    plans: &Arc<PlanCache>,
) -> Result<Staged> {
    grid.task
        .with_env(plans, DqnStages { grid, d, cache })
        .map_err(anyhow::Error::msg)?
}

struct DqnStages<'a> {
    grid: &'a Grid,
    d: &'a DqnGrid,
    cache: &'a mut dyn StageCache,
}

impl WithEnv for DqnStages<'_> {
    type Output = Result<Staged>;

    fn run<E: Env + Send, F: Fn() -> E + Sync>(self, make_env: F) -> Result<Staged> {
        let DqnStages { grid, d, cache } = self;
        let started = Instant::now();
        let env = make_env();
        let dims = TableDims::of_env(&env);
        let shape = NetShape::of(&env, &d.learner.hidden);
        let n_params = shape.n_params();
        let policies = dims.n_combinations() + 1;
        let (key, attributes) = pretrain_key(grid, d, &shape);
        let mut weights = vec![0f32; policies * n_params];
        let cached = cache.load_weights_into(&key, n_params, &mut weights)?;
        if !cached {
            weights = pretrain_all(&make_env, d, policies, n_params, grid.seed)?;
            cache.save_weights(&key, n_params, &weights, attributes)?;
        }
        // Q(s, ·) of every state, one batched forward pass per network.
        let mut q = Vec::with_capacity(policies * dims.q_len());
        for w in weights.chunks_exact(n_params) {
            let table = capfarm_dqn::q_table(&shape, w, &env);
            if table.len() != dims.q_len() {
                bail!(
                    "capfarm_dqn::q_table gave {} values, the task has {} states × {} actions",
                    table.len(),
                    dims.n_states,
                    dims.n_actions
                );
            }
            q.extend_from_slice(&table);
        }
        let plan = DqnPlan {
            learner: serde_json::to_value(&d.learner).expect("params serialise"),
            inputs: shape.inputs,
            outputs: shape.outputs,
            n_params,
            steps: d.deploy_steps,
        };
        Ok(Staged::dqn(
            dims,
            DqnStaged {
                plan,
                weights,
                q,
                tau: grid.deploy.tau,
            },
            cached,
            started.elapsed().as_secs_f64(),
        ))
    }
}

/// Pre-trains networks `0..policies` (index `K` = `random`) on one thread
/// each, at most one thread per core; every network is deterministic in
/// (sweep seed, index), whatever thread runs it.
fn pretrain_all<E: Env, F: Fn() -> E + Sync>(
    make_env: &F,
    d: &DqnGrid,
    policies: usize,
    n_params: usize,
    seed: u64,
) -> Result<Vec<f32>> {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(policies);
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<Vec<f32>>>> = Mutex::new(vec![None; policies]);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| loop {
                let index = next.fetch_add(1, Ordering::Relaxed);
                if index >= policies {
                    break;
                }
                let mut env = make_env();
                let p = capfarm_dqn::pretrain_with(
                    &mut env,
                    &d.learner,
                    d.pretrain.steps,
                    index,
                    seed,
                    &d.pretrain.random_weights,
                );
                out.lock().expect("no thread panicked")[index] = Some(p.weights);
            });
        }
    });
    let mut all = Vec::with_capacity(policies * n_params);
    for (index, w) in out
        .into_inner()
        .expect("no thread panicked")
        .into_iter()
        .enumerate()
    {
        let w = w.expect("every index pre-trained");
        if w.len() != n_params {
            bail!(
                "pre-trained network {index} has {} weights, its shape needs {n_params}",
                w.len()
            );
        }
        all.extend_from_slice(&w);
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Algo;
    use std::path::Path;

    fn key_of(sets: &[&str]) -> String {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/manipulation_dqn.toml");
        let g = Grid::load(&path, &sets).unwrap();
        #[allow(irrefutable_let_patterns)]
        let Algo::Dqn(d) = &g.algo
        else {
            panic!("a DQN grid")
        };
        let shape = NetShape {
            inputs: 8,
            hidden: d.learner.hidden.clone(),
            outputs: 4,
        };
        pretrain_key(&g, d, &shape).0
    }

    #[test]
    fn randoms_collaborators_are_part_of_the_pretraining_key() {
        let uniform = key_of(&["pretrain.random_capabilities=uniform"]);
        let prior = key_of(&["pretrain.random_capabilities=prior"]);
        assert_ne!(prior, uniform);
        // The grid's own (manipulation_dqn: the prior, docs/dqn.md).
        assert_eq!(key_of(&[]), prior);
        let other = key_of(&["pretrain.random_capabilities=prior", "prior.11=0.5"]);
        assert_ne!(other, prior, "another prior, other collaborators");
        // With uniform collaborators the prior is a deployment parameter.
        let uniform_other = key_of(&["pretrain.random_capabilities=uniform", "prior.11=0.5"]);
        assert_eq!(uniform_other, uniform);
    }
}
