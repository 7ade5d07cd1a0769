//! DQN grids on the farm, end to end (feature `dqn`): real `capfarm`
//! processes and worker processes, real shared memory, real HDF5 and Zarr
//! files. The same DQN unit gives the same bits alone (`capfarm trial`),
//! in a sweep with 1 or 2 workers, and resumed after the coordinator was
//! SIGKILLed; pre-trained weights are kept in the Zarr store under a key
//! that covers what determines them; episode counts vary per trial and the
//! file pads the rest.

#![cfg(feature = "dqn")]

mod common;

use capfarm_results::ResultsFile;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

/// A tiny DQN grid: navigation_dqn_small restricted to 6 configurations,
/// 2 trials, short runs (seconds on two cores).
const TINY: &[&str] = &[
    "--set",
    "grid.init_policies=[\"11\", \"random\"]",
    "--set",
    "grid.true_capabilities=[\"10\"]",
    "--set",
    "expect_configs=6",
    "--set",
    "trials=2",
    "--set",
    "pretrain.steps=3000",
    "--set",
    "deploy.steps=1500",
    "--set",
    "dqn.batch_size=32",
];

fn sweep(out: &Path, store: &Path, workers: usize) -> Command {
    let grid = "configs/navigation_dqn_small.toml";
    let mut c = sweep_command(grid, workers, TINY, out, store);
    c.args(["--checkpoint-secs", "1"]);
    c
}

/// The reference sweep (2 workers) and how long it took with cached stages.
fn reference() -> &'static (PathBuf, PathBuf, Duration) {
    static R: OnceLock<(PathBuf, PathBuf, Duration)> = OnceLock::new();
    R.get_or_init(|| reference_sweep("dqn-reference", |out, store| sweep(out, store, 2)))
}

/// `capfarm trial --json` of configuration `config` of the tiny grid
/// (`extra` added), with the policy store `store`: its JSON.
fn trial_json(config: usize, extra: &[&str], store: &Path) -> serde_json::Value {
    let o = run(capfarm()
        .args(["trial", "configs/navigation_dqn_small.toml", "--json"])
        .args(["--config", &config.to_string()])
        .args(TINY)
        .args(extra)
        .arg("--store")
        .arg(store));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// Entries of kind `kind` in a policy store.
fn entries(store: &Path, kind: &str) -> Vec<PathBuf> {
    match std::fs::read_dir(store.join(kind)) {
        Ok(d) => d
            .flatten()
            .filter(|e| e.file_type().unwrap().is_dir())
            .map(|e| e.path())
            .collect(),
        Err(_) => Vec::new(),
    }
}

#[test]
fn dqn_grids_have_the_thesis_counts() {
    for (grid, n) in [
        ("configs/navigation_dqn.toml", "36"),
        ("configs/manipulation_dqn.toml", "24"),
        ("configs/navigation_dqn_small.toml", "36"),
    ] {
        let o = run(capfarm().args(["grid", grid, "--count"]));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), n, "{grid}");
    }
}

#[test]
fn bad_dqn_parameters_are_one_line() {
    for (set, needle) in [
        ("dqn.gamma=1.5", "dqn.gamma = 1.5: must be in [0, 1]"),
        (
            "dqn.batch_size=0",
            "dqn.batch_size = 0: must be an integer in 1..=1048576",
        ),
        (
            "pretrain.steps=0",
            "pretrain.steps = 0: must be an integer in 1..=",
        ),
        (
            "deploy.steps=0",
            "deploy.steps = 0: must be an integer in 1..=",
        ),
        (
            "deploy.steps=-5",
            "--set deploy.steps = -5: must be an integer in 1..=",
        ),
        (
            "dqn.batch_size=-1",
            "--set dqn.batch_size = -1: must be an integer in 1..=1048576",
        ),
        // An interval is a share of the deployment's steps.
        (
            "deploy.intervals=-1",
            "--set deploy.intervals = -1: must be an integer in 1..=48000 (deploy.steps)",
        ),
        (
            "deploy.intervals=48001",
            "--set deploy.intervals = 48001: must be an integer in 1..=48000 (deploy.steps)",
        ),
        ("deploy.tau=0", "deploy.tau = 0"),
        // A stage that would take no gradient step or never sync its
        // target (before, accepted: its network stayed at its random start).
        (
            "dqn.learning_starts=48000",
            "dqn.learning_starts = 48000, dqn.train_freq = 4: the first gradient step would be at step 48004, after the 48000 steps of deploy.steps",
        ),
        (
            "dqn.target_update_interval=400000",
            "dqn.target_update_interval = 400000: must be at most pretrain.steps = 300000",
        ),
        (
            "grid.estimators=[\"action\"]",
            "`action` is not available with DQN",
        ),
    ] {
        let o = run(capfarm().args([
            "grid",
            "configs/navigation_dqn_small.toml",
            "--count",
            "--set",
            set,
        ]));
        assert_one_line_error(&o, needle);
    }
    // The Scavenger Hunt is Q-learning only (thesis §5.4.8).
    let o = run(capfarm().args([
        "grid",
        "configs/scavenger_q.toml",
        "--count",
        "--set",
        "algorithm=dqn",
    ]));
    assert_one_line_error(&o, "the Scavenger Hunt has no DQN grid");
}

#[test]
fn episode_counts_vary_per_trial_and_the_rest_is_padding() {
    let (out, _, _) = reference().clone();
    let f = ResultsFile::open(&out).unwrap();
    let e = f.header().episodes;
    assert_eq!(e, 1500, "room for the step budget's most episodes");
    let mut counts = Vec::new();
    for c in 0..f.header().configs.len() {
        assert_eq!(f.done(c).unwrap(), vec![1, 1]);
        let n = f.dataset_u32(c, "episodes").unwrap().values;
        let steps = f.dataset_u32(c, "steps").unwrap().values;
        let ret = f.dataset_f32(c, "return").unwrap().values;
        for (t, &n) in n.iter().enumerate() {
            let n = n as usize;
            assert!(n >= 1 && n < e, "trial {t} of config {c}: {n} episodes");
            let row = &steps[t * e..(t + 1) * e];
            // Every step of the budget is in some episode.
            assert_eq!(row[..n].iter().map(|&s| s as u64).sum::<u64>(), 1500);
            assert!(row[..n].iter().all(|&s| s >= 1));
            assert!(row[n..].iter().all(|&s| s == 0), "steps padding");
            let r = &ret[t * e..(t + 1) * e];
            assert!(r[..n].iter().all(|v| v.is_finite()));
            assert!(
                r[n..].iter().all(|v| v.to_bits() == 0x7fc0_0000),
                "NaN padding"
            );
            counts.push(n);
        }
    }
    counts.sort();
    counts.dedup();
    assert!(counts.len() > 1, "episode counts vary: {counts:?}");
}

#[test]
fn one_worker_gives_the_bits_of_two() {
    let (ref_out, store, _) = reference().clone();
    let out = scratch("dqn-one-worker").join("one.h5");
    let o = run(&mut sweep(&out, &store, 1));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same_bits(&out, &bits(&ref_out), "with 1 worker");
}

#[test]
fn capfarm_trial_reproduces_a_unit_of_the_sweep() {
    let (ref_out, store, _) = reference().clone();
    let f = ResultsFile::open(&ref_out).unwrap();
    for (config, trial) in [(5usize, 1usize), (0, 0)] {
        let v = trial_json(config, &["--trial", &trial.to_string()], &store);
        let n = f.dataset_u32(config, "episodes").unwrap().values[trial];
        assert_eq!(v["episodes"].as_u64(), Some(n as u64));
        assert_eq!(v["env_steps"].as_u64(), Some(1500));
        let i = f.header().intervals;
        for metric in ["accuracy", "precision", "recall", "hamming"] {
            let want = &f.dataset_f32(config, metric).unwrap().values[trial * i..(trial + 1) * i];
            let got: Vec<Option<f32>> = v[metric]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().map(|x| x as f32))
                .collect();
            for (g, w) in got.iter().zip(want) {
                match g {
                    Some(g) => assert_eq!(g.to_bits(), w.to_bits(), "{metric}"),
                    None => assert!(w.is_nan(), "{metric}: null is NaN"),
                }
            }
        }
        // The last interval's mean return, binned by steps as the report
        // bins it (docs/dqn.md): the episodes ending in the last 1/I of
        // the 1,500 steps.
        let e = f.header().episodes;
        let returns = &f.dataset_f32(config, "return").unwrap().values[trial * e..][..n as usize];
        let steps = &f.dataset_u32(config, "steps").unwrap().values[trial * e..][..n as usize];
        let mut end = 0u64;
        let last: Vec<f64> = returns
            .iter()
            .zip(steps)
            .filter_map(|(&r, &s)| {
                end += s as u64;
                ((i as u64 * (end - 1)) / 1500 == i as u64 - 1).then_some(r as f64)
            })
            .collect();
        let got = v["mean_return_last_interval"].as_f64();
        if last.is_empty() {
            assert_eq!(got, None, "no episode ends in the last interval: null");
        } else {
            let want = last.iter().sum::<f64>() / last.len() as f64;
            let got = got.expect("a mean");
            assert!(
                (got - want).abs() < 1e-4 * want.abs().max(1.0),
                "last interval: {got} vs {want}"
            );
        }
        let beliefs = f.dataset_f32(config, "belief").unwrap().values;
        let last = (trial * e + n as usize - 1) * 2;
        for (k, name) in ["c_fast", "c_open"].iter().enumerate() {
            let got = v["final_beliefs"][name].as_f64().unwrap() as f32;
            assert_eq!(got.to_bits(), beliefs[last + k].to_bits(), "{name}");
        }
    }
}

#[test]
fn killed_coordinator_resumes_to_bit_identical_datasets() {
    let (ref_out, store, took) = reference().clone();
    let want = bits(&ref_out);
    let out = scratch("dqn-killed").join("int.h5");
    let mut interrupted = 0;
    for fraction in [0.3, 0.6] {
        kill_after(sweep(&out, &store, 2), took.mul_f64(fraction));
        if !out.exists() {
            interrupted += 1;
            continue;
        }
        let f = ResultsFile::open(&out).expect("a killed sweep leaves a readable file");
        if (0..f.header().configs.len()).any(|c| f.done(c).unwrap().contains(&0)) {
            interrupted += 1;
        }
    }
    assert!(interrupted >= 1, "a kill should land part-way");
    resume_to(&out, &store, &want);
}

#[test]
fn weights_are_stored_keyed_by_what_determines_them() {
    let dir = scratch("dqn-store");
    let store = dir.join("policies.zarr");
    let trial = |extra: &[&str]| trial_json(1, extra, &store);
    let first = trial(&[]);
    let stored = entries(&store, "dqn_pretrain");
    assert_eq!(stored.len(), 1, "one entry of pre-trained weights");
    let attrs: serde_json::Value =
        serde_json::from_slice(&std::fs::read(stored[0].join("zarr.json")).unwrap()).unwrap();
    let a = &attrs["attributes"];
    assert_eq!(a["steps"], 3000);
    assert_eq!(a["params"]["batch_size"], 32);
    assert!(a["capfarm_arrays"].to_string().contains("weights"));
    // Again: from the store, the same unit.
    assert_eq!(trial(&[]), first);
    assert_eq!(entries(&store, "dqn_pretrain").len(), 1);
    // Any pre-training parameter, the task or the seed: a new entry, never
    // the stale one.
    for (i, set) in [
        "pretrain.steps=3001",
        "dqn.learning_starts=101",
        "task.door_open_prob=0.2",
        "seed=7",
    ]
    .iter()
    .enumerate()
    {
        trial(&["--set", set]);
        assert_eq!(
            entries(&store, "dqn_pretrain").len(),
            2 + i,
            "{set} gives a new entry"
        );
    }
    // A damaged weights chunk: one warning naming the entry, the weights
    // trained again, the same unit (before, the trial stopped).
    std::fs::write(a_chunk(&stored[0].join("weights")), b"not zstd").unwrap();
    let mut c = capfarm();
    c.args([
        "trial",
        "configs/navigation_dqn_small.toml",
        "--config",
        "1",
        "--json",
    ])
    .args(TINY)
    .arg("--store")
    .arg(&store);
    let o = run(&mut c);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("damaged policy-store entry") && err.contains("computing it again"),
        "{err}"
    );
    let again: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(again, first, "the weights trained again are the same");
}

#[test]
fn report_and_figures_of_the_dqn_families() {
    let (out, _, _) = reference().clone();
    let o = run(capfarm()
        .args(["report"])
        .arg(&out)
        .args(["--format", "json"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        !v.to_string().contains("NaN"),
        "padding never reaches a mean"
    );
    let dir = scratch("dqn-plot");
    let o = run(capfarm().args(["plot"]).arg(&out).arg("--out").arg(&dir));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Figs. 5.13–5.15 / 5.37–5.38 (beliefs per initial policy) and 5.19 /
    // 5.42 (Return and steps), EST-Policy.
    for name in [
        "beliefs_policy_11",
        "beliefs_policy_random",
        "return_steps_policy",
    ] {
        let png = dir.join(format!("{name}.png"));
        assert!(
            std::fs::metadata(&png)
                .map(|m| m.len() > 1000)
                .unwrap_or(false),
            "{} drawn",
            png.display()
        );
    }
}
