//! Where the EST-Policy evidence of a Scavenger Hunt deployment comes from
//! (docs/scavenger.md, "The third model", "The second model" and "The first
//! model: why the beliefs …").
//!
//! ```text
//! cargo run --release -p capfarm-method --example scavenger_evidence -- \
//!     configs/scavenger_q.toml [pretrain=1000000] [trials=20] [episodes=20]
//! ```
//!
//! Pre-trains the 17 policies here (not read from a sweep's store), prints
//! the greedy actions of `π*(random)` and of every combination in the
//! first decisions of a room, then runs deployment trials exactly as
//! `run_trial` does (EST-Policy; RL and RLC-Policy) for the grid's true
//! combinations and sums, per capability `i`, the log-likelihood ratio of
//! the truth `k` against `k` with bit `i` flipped, by (action, target,
//! answer, distance) of the non-exploratory steps: the categories that
//! push a belief to the wrong side are the negative ones.

use capfarm_method::estimation::{binary_estimate, CapabilityEstimate};
use capfarm_method::exploration::{choose_action, Decision, EnabledActions};
use capfarm_method::pretrain::{build_tables, pretrain_all, SampleCounts};
use capfarm_method::qlearning;
use capfarm_method::seed::{stream, unit_seed};
use capfarm_method::tables::TableDims;
use capfarm_method::{
    BeliefPolicy, DeployParams, Estimator, Exploration, PretrainParams, TablesView,
};
use capfarm_tasks::scavenger::{Answer, ScavengerEnv, ScavengerParams, ACTION_NAMES, OBJECT_NAMES};
use capfarm_tasks::Env;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::BTreeMap;
use std::path::Path;

mod common;
use common::read;

/// The drives of a trial: what `c_fast` is read from (docs/scavenger.md,
/// "What this simulator shows").
#[derive(Default)]
struct Drives {
    /// Distinct states in which the agent drove.
    states: usize,
    /// Greedy slow and fast drives.
    greedy: [u32; 2],
    /// Exploratory slow and fast drives.
    explored: [u32; 2],
}

impl Drives {
    fn add(&mut self, o: &Drives) {
        self.states += o.states;
        for i in 0..2 {
            self.greedy[i] += o.greedy[i];
            self.explored[i] += o.explored[i];
        }
    }
}

/// Q(ask) − Q(inform) in the red ball's decision states (before an
/// answer) that the agent visited at least 20 times: the deployed agent's
/// values at the end of a trial against the pre-trained tables'.
#[derive(Default)]
struct AskGap {
    states: usize,
    agent: f64,
    agent_positive: usize,
    truth: f64,
    flipped: f64,
    random: f64,
    greedy_ask: u32,
    greedy_inform: u32,
}

/// Decodes a state index (docs/scavenger.md, "State").
fn decode(s: usize) -> (usize, usize, usize, usize, usize) {
    let dist = s % 3;
    let answer = s / 3 % 3;
    let target = s / 9 % 5;
    let found = s / 45 % 16;
    let room = s / 720;
    (room, found, target, answer, dist)
}

fn mask_of(bits: &str) -> u32 {
    bits.chars()
        .enumerate()
        .fold(0, |m, (i, c)| if c == '1' { m | 1 << i } else { m })
}

fn name(k: usize) -> String {
    (0..4)
        .map(|i| if k >> i & 1 == 1 { '1' } else { '0' })
        .collect()
}

fn main() {
    let (path, args) = common::command_line("usage: scavenger_evidence GRID.toml [key=value…]");
    let args: BTreeMap<String, u64> = args.into_iter().collect();
    let grid = read(Path::new(&path));
    let mut task = grid["task"].as_table().unwrap().clone();
    task.remove("name");
    let params: ScavengerParams = toml::Value::Table(task).try_into().unwrap();
    let make = || ScavengerEnv::new(params.clone()).unwrap();
    let mut pre: PretrainParams = grid["pretrain"].clone().try_into().unwrap();
    let prior: Vec<f64> = {
        let p = grid["prior"].as_table().unwrap();
        let mut w = [0.0; 16];
        for (k, v) in p {
            w[mask_of(k) as usize] = v.as_float().unwrap();
        }
        let s: f64 = w.iter().sum();
        w.iter().map(|x| x / s).collect::<Vec<f64>>()
    };
    if pre.random_capabilities == capfarm_method::RandomCapabilities::Prior {
        pre.random_weights = prior.clone();
    }
    pre.episodes = *args.get("pretrain").unwrap_or(&1_000_000);
    // Counterfactual diagnostics only (not the thesis's values):
    // `alpha_milli=20` pre-trains with α = 0.020.
    if let Some(a) = args.get("alpha_milli") {
        pre.alpha = *a as f32 / 1000.0;
    }
    let mut deploy: DeployParams = grid["deploy"].clone().try_into().unwrap();
    deploy.episodes = *args.get("episodes").unwrap_or(&(deploy.episodes as u64)) as usize;
    let trials = *args.get("trials").unwrap_or(&20);
    let seed = grid["seed"].as_integer().unwrap() as u64;
    let env = make();
    let dims = TableDims::of_env(&env);
    let nk = 16;
    let (q, _) = pretrain_all(make, &pre, seed);
    if args.contains_key("seeds") {
        // How often two pre-trainings of the same combination (two seeds)
        // pick different greedy actions, in the states the first one's
        // greedy agent visits with its own collaborator.
        let (q2, _) = pretrain_all(make, &pre, seed ^ 0x5eed);
        let na = env.n_actions();
        let len = env.n_states() * na;
        let mut rows = Vec::new();
        for k in 0..16usize {
            let (a, b) = (&q[k * len..(k + 1) * len], &q2[k * len..(k + 1) * len]);
            let mut e = make();
            e.set_capabilities(k as u32);
            let (mut n, mut differ, mut gap) = (0u64, 0u64, 0f64);
            for ep in 0..2000u64 {
                let mut s = e.reset((ep == 0).then_some(7));
                loop {
                    let r = &a[s * na..(s + 1) * na];
                    let g = qlearning::argmax(r);
                    let g2 = qlearning::argmax(&b[s * na..(s + 1) * na]);
                    let mut sorted = r.to_vec();
                    sorted.sort_by(|x, y| y.total_cmp(x));
                    gap += (sorted[0] - sorted[1]) as f64;
                    n += 1;
                    differ += (g != g2) as u64;
                    let st = e.step(g);
                    s = st.obs;
                    if st.terminated || st.truncated {
                        break;
                    }
                }
            }
            rows.push(format!(
                "{}: {:.2} (mean best-second gap {:.1})",
                name(k),
                differ as f64 / n as f64,
                gap / n as f64
            ));
        }
        println!(
            "greedy actions differing between two seeds: {}",
            rows.join(", ")
        );
    }
    let counts = SampleCounts {
        actions: vec![0; nk * dims.n_actions],
        states: vec![0; nk * dims.n_states],
    };
    let tables = build_tables(dims, &q, &counts, 1.0, deploy.tau);
    let t = tables.view();
    let na = dims.n_actions;

    // Greedy actions of every table in the first decisions of room 1.
    println!("greedy action per table, room 1, nothing found, person close");
    println!("| target | answer | random | 0000 … 1111 |");
    for (target, object) in OBJECT_NAMES.iter().enumerate() {
        // (answer, distance): the person stays close, or (after a "yes")
        // walked to what they located ("safe", docs/scavenger.md).
        for (answer, given, dist) in [
            (0, Answer::None, 0),
            (1, Answer::Yes, 0),
            (1, Answer::Yes, 1),
            (2, Answer::No, 0),
        ] {
            let s = make().place(1, target, given, false) + dist;
            let g = |i: usize| ACTION_NAMES[qlearning::argmax(&t.q_table(i)[s * na..(s + 1) * na])];
            let row: Vec<String> = (0..nk)
                .map(|k| format!("{}:{}", name(k), &g(k)[..3]))
                .collect();
            println!(
                "| {} | {answer} d{dist} | {} | {} |",
                object,
                g(nk),
                row.join(" ")
            );
        }
    }
    for (target, object) in OBJECT_NAMES.iter().enumerate() {
        let s = make().place(1, target, Answer::None, false);
        let row: Vec<String> = (0..=nk)
            .map(|k| {
                let r = &t.q_table(k)[s * na..(s + 1) * na];
                format!(
                    "{}:{:.1}/{:.1}",
                    if k == nk { "rand".into() } else { name(k) },
                    r[2],
                    r[3]
                )
            })
            .collect();
        println!("Q(ask)/Q(inform) {object}: {}", row.join(" "));
    }
    for dist in 0..3 {
        let s = make().place(1, 4, Answer::None, false) + dist;
        let g = |i: usize| {
            let r = &t.q_table(i)[s * na..(s + 1) * na];
            format!(
                "{}({:.1}/{:.1})",
                &ACTION_NAMES[qlearning::argmax(r)][6..],
                r[0],
                r[1]
            )
        };
        println!(
            "drive, room 1 done, dist {dist}: random {} | 1111 {} | 0111 {} | 1110 {}",
            g(nk),
            g(15),
            g(14),
            g(7)
        );
    }

    let trues: Vec<u32> = grid["grid"]["true_capabilities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| mask_of(v.as_str().unwrap()))
        .collect();
    for exploration in [Exploration::Rl, Exploration::RlcPolicy] {
        for &truth in &trues {
            let mut evidence: BTreeMap<(usize, String), f64> = BTreeMap::new();
            let mut finals = [0f64; 4];
            let mut ret = 0.0;
            let (mut distinct, mut visits) = (0usize, 0u32);
            let mut drives = Drives::default();
            let mut gap = AskGap::default();
            for trial in 0..trials {
                let useed = unit_seed(seed, &format!("evidence/{truth}/{exploration:?}"), trial);
                let (b, r, (d, v), dr) = run(
                    &mut make(),
                    &t,
                    &deploy,
                    exploration,
                    truth,
                    &prior,
                    useed,
                    &mut evidence,
                    &mut gap,
                );
                for i in 0..4 {
                    finals[i] += b[i] / trials as f64;
                }
                ret += r / trials as f64;
                distinct += d;
                visits += v;
                drives.add(&dr);
            }
            println!(
                "\n{exploration:?} truth {}: final beliefs {:.2?}, mean return {ret:.1}",
                name(truth as usize),
                finals
            );
            // How often the agent meets each state that tells `c_sight`
            // apart: the breadsticks decision before asking, rooms 1, 3, 5.
            println!(
                "  breadsticks decision states (rooms 1, 3, 5, not asked): {:.1} distinct a trial, {:.2} visits each",
                distinct as f64 / trials as f64,
                visits as f64 / distinct.max(1) as f64
            );
            let per = |x: u32| x as f64 / trials as f64;
            println!(
                "  drives a trial: in {:.1} distinct states; greedy slow {:.1}, fast {:.1}; exploratory slow {:.1}, fast {:.1}",
                drives.states as f64 / trials as f64,
                per(drives.greedy[0]),
                per(drives.greedy[1]),
                per(drives.explored[0]),
                per(drives.explored[1])
            );
            let n = gap.states.max(1) as f64;
            println!(
                "  red ball, before an answer, states visited >= 20 times: {:.1} a trial; Q(ask) - Q(inform): agent {:+.2} (> 0 in {:.0} %), truth's table {:+.2}, with c_color flipped {:+.2}, random {:+.2}; greedy asks {:.1} / informs {:.1} a trial there",
                gap.states as f64 / trials as f64,
                gap.agent / n,
                100.0 * gap.agent_positive as f64 / n,
                gap.truth / n,
                gap.flipped / n,
                gap.random / n,
                per(gap.greedy_ask),
                per(gap.greedy_inform)
            );
            for i in 0..4 {
                let mut rows: Vec<_> = evidence
                    .iter()
                    .filter(|((c, _), _)| *c == i)
                    .map(|((_, cat), v)| (cat.clone(), *v / trials as f64))
                    .collect();
                let total: f64 = rows.iter().map(|r| r.1).sum();
                rows.sort_by(|a, b| a.1.abs().total_cmp(&b.1.abs()).reverse());
                let top: Vec<String> = rows
                    .iter()
                    .take(if i == 1 { 14 } else { 6 })
                    .map(|(c, v)| format!("{c} {v:+.1}"))
                    .collect();
                println!(
                    "  {}: total {total:+.1} nats/trial; {}",
                    capfarm_tasks::scavenger::CAPABILITY_NAMES[i],
                    top.join(", ")
                );
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run(
    env: &mut ScavengerEnv,
    tables: &TablesView<'_>,
    p: &DeployParams,
    exploration: Exploration,
    truth: u32,
    prior: &[f64],
    seed: u64,
    evidence: &mut BTreeMap<(usize, String), f64>,
    gap: &mut AskGap,
) -> ([f64; 4], f64, (usize, u32), Drives) {
    let na = tables.dims.n_actions;
    // Visits of each state so far.
    let mut seen: BTreeMap<usize, u32> = BTreeMap::new();
    let mut drives = Drives::default();
    let mut drive_states = std::collections::BTreeSet::new();
    let nk = 16;
    let mut q = tables.q_table(nk).to_vec();
    let required: Vec<u32> = (0..na).map(|a| env.required_capabilities(a)).collect();
    let enabled = EnabledActions::new(&required, 4);
    let mut estimate = CapabilityEstimate::new(Estimator::Policy, prior, p.batch_len);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(stream(seed, 2));
    env.set_capabilities(truth);
    let mut c_est = binary_estimate(
        estimate.marginals(),
        BeliefPolicy::Deterministic,
        &p.thresholds,
        || 0.0,
    );
    let mut total = 0.0;
    for episode in 0..p.episodes {
        let d0 = Decision::of_episode(p, episode, 0);
        let mut s = env.reset((episode == 0).then(|| stream(seed, 1)));
        loop {
            let d = Decision {
                estimate: c_est,
                legal: env.legal_actions(s),
                ..d0
            };
            let (a, explored) = choose_action(
                exploration,
                &q[s * na..(s + 1) * na],
                s,
                &d,
                &enabled,
                tables,
                &mut rng,
            );
            if a <= 1 {
                drive_states.insert(s);
                let count = if explored {
                    &mut drives.explored
                } else {
                    &mut drives.greedy
                };
                count[a] += 1;
            }
            let visits = seen.entry(s).or_default();
            let before = *visits;
            *visits += 1;
            let step = env.step(a);
            let next =
                qlearning::bootstrap(step.terminated, &q[step.obs * na..(step.obs + 1) * na]);
            qlearning::update_cell(&mut q[s * na + a], step.reward, next, p.alpha, p.gamma);
            total += step.reward as f64;
            if !explored {
                let (_, _, target, answer, dist) = decode(s);
                if target == 0 && answer == 0 && before >= 20 {
                    gap.greedy_ask += (a == 2) as u32;
                    gap.greedy_inform += (a == 3) as u32;
                }
                let lp = |k: u32| tables.log_policy[(s * na + a) * nk + k as usize] as f64;
                let bucket = match before {
                    0 => "v0",
                    1 => "v1",
                    2..=4 => "v2-4",
                    5..=19 => "v5-19",
                    _ => "v20+",
                };
                for i in 0..4 {
                    let cat = if target == 0 && i == 1 && a > 1 {
                        format!("{}/red_ball/a{answer}d{dist}/{bucket}", ACTION_NAMES[a])
                    } else if a <= 1 {
                        format!("{}@d{dist}", ACTION_NAMES[a])
                    } else {
                        format!(
                            "{}/{}/a{answer}d{dist}",
                            ACTION_NAMES[a],
                            OBJECT_NAMES.get(target).unwrap_or(&"done")
                        )
                    };
                    *evidence.entry((i, cat)).or_default() += lp(truth) - lp(truth ^ 1 << i);
                }
                if estimate.observe(tables, s, a) {
                    c_est = binary_estimate(
                        estimate.marginals(),
                        BeliefPolicy::Deterministic,
                        &p.thresholds,
                        || 0.0,
                    );
                }
            }
            s = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
    }
    // The breadsticks decision states before asking (rooms 1, 3, 5) that
    // the agent met, and how often.
    let (mut distinct, mut visits) = (0usize, 0u32);
    for (&st, &n) in &seen {
        let (room, _, target, answer, _) = decode(st);
        if target == 2 && answer == 0 && room % 2 == 1 {
            distinct += 1;
            visits += n;
        }
        if target == 0 && answer == 0 && n >= 20 {
            let d = |r: &[f32]| (r[st * na + 2] - r[st * na + 3]) as f64;
            let agent = d(&q);
            gap.states += 1;
            gap.agent += agent;
            gap.agent_positive += (agent > 0.0) as usize;
            gap.truth += d(tables.q_table(truth as usize));
            gap.flipped += d(tables.q_table((truth ^ 2) as usize));
            gap.random += d(tables.q_table(nk));
        }
    }
    let _ = rng.random::<u8>();
    let m = estimate.marginals();
    drives.states = drive_states.len();
    (
        [m[0], m[1], m[2], m[3]],
        total / p.episodes as f64,
        (distinct, visits),
        drives,
    )
}
