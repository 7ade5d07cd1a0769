//! Are the pre-trained navigation networks good enough for EST-Policy
//! (thesis eq. 4.10) to tell the four capability combinations apart?
//! (docs/dqn-farm.md, "Status of navigation_dqn_small".)
//!
//! For each combination `k`, the network pre-trained for `k` drives the
//! real navigation task (shipped map) with a collaborator of exactly `k`,
//! greedily; at every step the evidence `log π*(a|s,k')` of every network
//! `k'` (τ = 1e-4, the thesis's navigation τ) is summed. EST-Policy can only
//! converge when an agent that behaves like `π*_k` collects more evidence
//! for `k` than for any other `k'` — that is what this asserts, on
//! `CAPFARM_NAV_PRETRAIN_STEPS` (default 60,000) steps of pre-training with
//! the `[dqn]` values of `configs/navigation_dqn_small.toml`.
//! Slow (minutes), so ignored by default:
//! `ct.sh --test nav_pretrain -- --ignored --nocapture`.

use capfarm_dqn::{pretrain, q_table, DqnParams, NetShape};
use capfarm_method::qlearning::{argmax, log_softmax};
use capfarm_tasks::navigation::{NavigationEnv, NavigationMap, NavigationParams};
use capfarm_tasks::Env;
use std::thread;

fn toml_of(path: &str) -> toml::Table {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/");
    std::fs::read_to_string(format!("{root}{path}"))
        .unwrap()
        .parse()
        .unwrap()
}

fn env() -> NavigationEnv {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/");
    let mut task = toml_of("base/navigation.toml")["task"]
        .as_table()
        .unwrap()
        .clone();
    task.remove("name");
    let params: NavigationParams = toml::Value::Table(task).try_into().unwrap();
    let map =
        NavigationMap::parse(&std::fs::read_to_string(format!("{root}{}", params.map)).unwrap())
            .unwrap();
    NavigationEnv::new(map, params).unwrap()
}

/// The `[dqn]` section of navigation_dqn_small: SB3 defaults, the
/// navigation base, then the small grid's own values.
fn small_params() -> DqnParams {
    let mut p = DqnParams::navigation();
    let small = toml_of("navigation_dqn_small.toml");
    if let Some(d) = small.get("dqn").and_then(|d| d.as_table()) {
        let get = |k: &str| d.get(k).and_then(|v| v.as_integer());
        if let Some(v) = get("batch_size") {
            p.batch_size = v as usize;
        }
        if let Some(v) = get("target_update_interval") {
            p.target_update_interval = v as u64;
        }
        if let Some(v) = get("learning_starts") {
            p.learning_starts = v as u64;
        }
        if let Some(v) = d.get("learning_rate").and_then(|v| v.as_float()) {
            p.learning_rate = v;
        }
    }
    p
}

#[test]
#[ignore = "minutes of pre-training; a diagnostic of navigation_dqn_small (docs/dqn-farm.md)"]
fn each_pretrained_network_collects_the_most_evidence_for_its_own_combination() {
    let steps: u64 = std::env::var("CAPFARM_NAV_PRETRAIN_STEPS")
        .map(|s| s.parse().unwrap())
        .unwrap_or(60_000);
    let p = small_params();
    let e = env();
    let n_comb = e.n_combinations();
    let shape = NetShape::of(&e, &p.hidden);
    // 2^n + 1 networks, two at a time (2 cores).
    let mut nets = vec![Vec::new(); n_comb + 1];
    for chunk in (0..=n_comb).collect::<Vec<_>>().chunks(2) {
        let done: Vec<_> = thread::scope(|sc| {
            let hs: Vec<_> = chunk
                .iter()
                .map(|&i| {
                    let (mut e, p) = (e.clone(), p.clone());
                    sc.spawn(move || (i, pretrain(&mut e, &p, steps, i, 2024).weights))
                })
                .collect();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        });
        for (i, w) in done {
            nets[i] = w;
        }
    }
    let na = e.n_actions();
    let qs: Vec<Vec<f32>> = nets.iter().map(|w| q_table(&shape, w, &e)).collect();
    let tau = 1e-4;
    let mut lp = vec![0f64; na];
    let mut failures = Vec::new();
    println!("pre-training {steps} steps, {p:?}");
    for driver in 0..=n_comb {
        for caps in 0..n_comb {
            if driver < n_comb && driver != caps {
                continue;
            }
            let mut e = e.clone();
            e.set_capabilities(caps as u32);
            let (mut evidence, mut ret, mut len) = (vec![0f64; n_comb], 0f32, 0u32);
            let episodes = 20;
            for ep in 0..episodes {
                let mut s = e.reset((ep == 0).then_some(7 + caps as u64));
                loop {
                    let a = argmax(&qs[driver][s * na..(s + 1) * na]);
                    for (k, ev) in evidence.iter_mut().enumerate() {
                        log_softmax(&qs[k][s * na..(s + 1) * na], tau, &mut lp);
                        *ev += lp[a];
                    }
                    let st = e.step(a);
                    ret += st.reward;
                    len += 1;
                    s = st.obs;
                    if st.terminated || st.truncated {
                        break;
                    }
                }
            }
            let best = (0..n_comb)
                .max_by(|&x, &y| evidence[x].total_cmp(&evidence[y]))
                .unwrap();
            let name = |k: usize| {
                if k == n_comb {
                    "random".to_string()
                } else {
                    format!("{}{}", k & 1, k >> 1)
                }
            };
            println!(
                "net {:>6} with a {} human: mean return {:7.1}, mean steps {:6.1}; \
                 evidence per step {:?} → {}",
                name(driver),
                name(caps),
                ret / episodes as f32,
                len as f32 / episodes as f32,
                evidence
                    .iter()
                    .map(|v| (v / len as f64 * 10.0).round() / 10.0)
                    .collect::<Vec<_>>(),
                name(best)
            );
            if driver < n_comb && best != caps {
                failures.push(format!("net {} points at {}", name(driver), name(best)));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}
