//! `capfarm bench dqn`: the DQN's speed on this machine (docs/dqn.md).
//!
//! * updates/s of both thesis networks (navigation 3 × 64, manipulation 2 ×
//!   1024) at batch 2048: one update = online forward + target forward +
//!   Huber + backward + clipping + Adam, fp32 and bf16, per wall second and
//!   per CPU second of the measuring thread (a fair figure on a shared
//!   machine; `scripts/bench_pytorch_dqn.py` reports both the same way);
//! * env steps/s of a deployment trial (env + Algorithm 3 + estimation +
//!   learning every `train_freq` steps), one thread, and of the same trial
//!   with learning off;
//! * the projected wall time of each full DQN grid with 2 worker processes
//!   (one thread each): pre-training 2,000,000 steps × (2^n + 1) networks,
//!   then 36 × 20 trials × 350,000 steps (navigation) and 24 × 20 ×
//!   200,000 (manipulation), each step costing a step without learning
//!   plus `1/train_freq` of an fp32 update at the measured rate (an upper
//!   bound: see `measure`).

use crate::grid::Grid;
use crate::out::outln;
use anyhow::{anyhow, Result};
use capfarm_dqn::learn::{Learner, Transition};
use capfarm_dqn::net::init_weights;
use capfarm_dqn::pretrain::per_state;
use capfarm_dqn::{
    q_table, run_trial, DqnDeployParams, DqnParams, DqnTrialSpec, NetShape, Precision,
};
use capfarm_method::params::{BeliefPolicy, Estimator, Exploration, InitPolicy};
use capfarm_method::pretrain::{build_tables, SampleCounts};
use capfarm_method::seed::splitmix64;
use capfarm_method::tables::TableDims;
use capfarm_tasks::Env;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// Options of `capfarm bench dqn`.
#[derive(clap::Args, Debug, Clone)]
pub struct DqnBenchArgs {
    /// Threads of libtorch for the update measurement (the farm uses 1).
    #[arg(long, default_value_t = 1)]
    pub threads: i32,
    /// Seconds of updates per network and precision.
    #[arg(long, default_value_t = 6.0)]
    pub seconds: f64,
    /// Deployment steps measured, navigation.
    #[arg(long, default_value_t = 8000)]
    pub nav_steps: u64,
    /// Deployment steps measured, manipulation.
    #[arg(long, default_value_t = 600)]
    pub manip_steps: u64,
    /// Updates after which bf16 and fp32 Q-values are compared.
    #[arg(long, default_value_t = 100)]
    pub compare_updates: u64,
    /// The grid whose manipulation task is used.
    #[arg(long, default_value = "configs/manipulation_q.toml")]
    pub manip_grid: PathBuf,
}

/// One network of the thesis: its task's environment and learner.
struct Case<E> {
    name: &'static str,
    env: E,
    learner: DqnParams,
    tau: f64,
    steps: u64,
    trials: u64,
    configs: u64,
}

/// Runs the benchmark; `grid` names the navigation task.
pub fn run(
    grid: &std::path::Path,
    sets: &[String],
    json_out: bool,
    a: &DqnBenchArgs,
) -> Result<()> {
    let nav = Grid::load(grid, sets)?;
    let manip = Grid::load(&a.manip_grid, &[])?;
    let nav = Case {
        name: "navigation",
        env: nav.task.navigation().map_err(|e| anyhow!(e))?,
        learner: DqnParams::navigation(),
        tau: 1e-4,
        steps: 350_000,
        trials: 20,
        configs: 36,
    };
    let manip = Case {
        name: "manipulation",
        env: {
            let cache = capfarm_worker::PlanCacheChoice::Memory
                .connect("manipulation")
                .map_err(|e| anyhow!("{e}"))?;
            manip
                .task
                .manipulation(Arc::new(cache))
                .map_err(|e| anyhow!(e))?
        },
        learner: DqnParams::manipulation(),
        tau: 0.01,
        steps: 200_000,
        trials: 20,
        configs: 24,
    };
    let mut out = json!({ "threads": a.threads, "batch_size": 2048, "workers_projected": 2 });
    let n = measure(nav, a, a.nav_steps, json_out)?;
    let m = measure(manip, a, a.manip_steps, json_out)?;
    for (key, v) in [("navigation", n), ("manipulation", m)] {
        for (field, x) in v.as_object().expect("object") {
            out[field.as_str()][key] = x.clone();
        }
    }
    if json_out {
        outln!("{out}");
    }
    Ok(())
}

fn measure<E: Env>(
    mut c: Case<E>,
    a: &DqnBenchArgs,
    deploy_steps: u64,
    json_out: bool,
) -> Result<Value> {
    let shape = NetShape::of(&c.env, &c.learner.hidden);
    let per = per_state(&c.env);
    let mut rates = serde_json::Map::new();
    for precision in [Precision::F32, Precision::Bf16] {
        capfarm_dqn::tch::set_num_threads(a.threads);
        let mut l = filled(&c.env, &shape, &c.learner, precision, per);
        for _ in 0..3 {
            l.update(&c.env); // warm-up
        }
        // Best of three windows, per wall second and per CPU second of this
        // thread (with 1 thread libtorch runs every op in the caller, so the
        // CPU rate is what a busy machine's other processes do not change).
        let (mut best, mut best_cpu) = (0f64, 0f64);
        for _ in 0..3 {
            let (t, cpu, mut k) = (Instant::now(), thread_cpu_secs(), 0u64);
            while t.elapsed().as_secs_f64() < a.seconds / 3.0 {
                l.update(&c.env);
                k += 1;
            }
            best = best.max(k as f64 / t.elapsed().as_secs_f64());
            best_cpu = best_cpu.max(k as f64 / (thread_cpu_secs() - cpu));
        }
        let (key, cpu_key) = match precision {
            Precision::F32 => ("updates_per_sec", "updates_per_cpu_sec"),
            Precision::Bf16 => ("updates_per_sec_bf16", "updates_per_cpu_sec_bf16"),
        };
        if !json_out {
            outln!(
                "{:<13} {:?}  {:>8.1} updates/s, {:>8.1} per CPU second  (batch 2048, {} thread(s), {} parameters)",
                c.name,
                precision,
                best,
                best_cpu,
                a.threads,
                shape.n_params()
            );
        }
        rates.insert(key.into(), json!(best));
        rates.insert(cpu_key.into(), json!(best_cpu));
    }
    // The numeric difference of bf16: the same start, the same minibatches
    // (same seed, same buffer), `compare_updates` updates each, then
    // max |ΔQ| over every state and action, and max |Q| for scale.
    capfarm_dqn::tch::set_num_threads(1);
    let mut qs = Vec::new();
    for precision in [Precision::F32, Precision::Bf16] {
        let mut l = filled(&c.env, &shape, &c.learner, precision, per);
        for _ in 0..a.compare_updates {
            l.update(&c.env);
        }
        qs.push(q_table(&shape, &l.weights(), &c.env));
    }
    let max_dq = qs[0]
        .iter()
        .zip(&qs[1])
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    let max_q = qs[0].iter().map(|x| x.abs()).fold(0f32, f32::max);
    if !json_out {
        outln!(
            "{:<13} bf16 vs fp32 after {} updates: max |ΔQ| = {:.3e} (max |Q| = {:.3e})",
            c.name,
            a.compare_updates,
            max_dq,
            max_q
        );
    }
    rates.insert(
        "bf16_max_abs_dq".into(),
        json!({ "updates": a.compare_updates, "max_abs_dq": max_dq, "max_abs_q": max_q }),
    );
    // A deployment trial, one thread, on tables made from untrained nets
    // (their values do not change the work done per step).
    let dims = TableDims::of_env(&c.env);
    let k = dims.n_combinations();
    let q: Vec<f32> = (0..=k)
        .flat_map(|i| q_table(&shape, &init_weights(&shape, i as u64), &c.env))
        .collect();
    let counts = SampleCounts {
        actions: vec![1; k * dims.n_actions],
        states: vec![1; k * dims.n_states],
    };
    let tables = build_tables(dims, &q, &counts, 1.0, c.tau);
    let spec = DqnTrialSpec {
        estimator: Estimator::Policy,
        exploration: Exploration::RlcPolicy,
        init_policy: InitPolicy::Random,
        true_capabilities: (k - 1) as u32,
        prior: vec![1.0 / k as f64; k],
        deploy: DqnDeployParams {
            steps: deploy_steps,
            learner: c.learner.clone(),
            batch_len: 4,
            kappa: 0.5,
            kappa_pre: 0.5,
            thresholds: vec![0.5; dims.n_caps],
            belief: BeliefPolicy::Deterministic,
            mask_exploitation: false,
            intervals: 20,
        },
    };
    // The deployment's rate, and its rate with learning off (env,
    // Algorithm 3, estimation and the action's forward pass only).
    let mut trial_rate = |learning: bool| {
        let mut spec = spec.clone();
        if !learning {
            spec.deploy.learner.learning_starts = u64::MAX;
        }
        let t = Instant::now();
        let o = run_trial(
            &mut c.env,
            &init_weights(&shape, k as u64),
            &tables.view(),
            &spec,
            1,
        );
        (o.env_steps as f64 / t.elapsed().as_secs_f64(), o.env_steps)
    };
    let (steps_per_sec, env_steps) = trial_rate(true);
    let (no_learning_per_sec, _) = trial_rate(false);
    // Projection: every step of pre-training (2^n + 1 nets × 2 M steps)
    // and deployment (configs × trials × steps) costs one step without
    // learning plus 1/train_freq of an update at the rate measured above.
    // That rate is on minibatches of uniform draws over every state, the
    // most distinct states a minibatch can hold: a long run's buffer holds
    // the visited states only, so this bounds its cost from above (the
    // short trial's buffer holds fewer still, hence its higher rate).
    let fp32_rate = rates["updates_per_sec"].as_f64().expect("measured");
    let per_step = 1.0 / no_learning_per_sec + 1.0 / (c.learner.train_freq as f64 * fp32_rate);
    let pretrain_steps = (k as u64 + 1) * 2_000_000;
    let deploy_total = c.configs * c.trials * c.steps;
    let hours = |steps: u64| steps as f64 * per_step / 2.0 / 3600.0;
    if !json_out {
        outln!(
            "{:<13} deployment {:>8.1} env steps/s (1 thread; {} steps, learning every {} steps), {:.1} without learning",
            c.name,
            steps_per_sec,
            env_steps,
            c.learner.train_freq,
            no_learning_per_sec
        );
        outln!(
            "{:<13} projected on 2 workers: pre-training {:.1} h + {} × {} × {} steps {:.1} h = {:.1} h",
            c.name,
            hours(pretrain_steps),
            c.configs,
            c.trials,
            c.steps,
            hours(deploy_total),
            hours(pretrain_steps + deploy_total)
        );
    }
    rates.insert(
        "deploy_steps_per_sec_no_learning".into(),
        json!(no_learning_per_sec),
    );
    rates.insert("deploy_steps_per_sec".into(), json!(steps_per_sec));
    rates.insert(
        "projected_hours".into(),
        json!({
            "pretrain": hours(pretrain_steps),
            "deploy": hours(deploy_total),
            "total": hours(pretrain_steps + deploy_total),
        }),
    );
    Ok(Value::Object(rates))
}

/// CPU seconds this thread has run (`CLOCK_THREAD_CPUTIME_ID`).
fn thread_cpu_secs() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the call.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// A learner from fixed weights whose replay buffer holds the same 100,000
/// transitions every time, drawn as `scripts/bench_pytorch_dqn.py` draws
/// them: `s` and `s'` uniform over the task's states, actions uniform,
/// rewards in ±1, 1 % terminal. The minibatches then repeat states exactly
/// as the reference's do (2,048 uniform draws over manipulation's 4,096
/// states: ≈ 1,610 distinct), so the two programs do the same work
/// (`Learner::update` forwards each distinct state once).
fn filled<E: Env>(
    env: &E,
    shape: &NetShape,
    learner: &DqnParams,
    precision: Precision,
    per: usize,
) -> Learner {
    // No updates while filling; `update` is then called directly.
    let p = DqnParams {
        precision,
        learning_starts: u64::MAX,
        buffer_size: 100_000,
        ..learner.clone()
    };
    let mut l = Learner::new(shape, &p, &init_weights(shape, 7), per, 3);
    let (n_states, n_actions) = (env.n_states() as u64, env.n_actions() as u64);
    for i in 0..100_000u64 {
        let r = |k: u64| splitmix64(4 * i + k);
        l.observe(
            env,
            Transition {
                obs: (r(0) % n_states) as u32,
                action: (r(1) % n_actions) as u8,
                reward: (r(2) % 2001) as f32 / 1000.0 - 1.0,
                next_obs: (r(3) % n_states) as u32,
                terminated: r(2) % 100 == 0,
            },
        );
    }
    l
}
