//! `configs/navigation_dqn_small.toml` converges (feature `dqn`): with
//! EST-Policy + RLC-Policy from the `random` initial policy, every trial
//! ends with every belief on the correct side of 0.5, for each of the four
//! true capability combinations. The configurations run are exactly the
//! grid's (same parameters, same unit seeds: a unit's seed depends on its
//! configuration's content, not on which others run). Pre-training the 5
//! networks is most of its time; `CAPFARM_DQN_SMALL_STORE=<dir>` reuses
//! the Zarr store of an earlier run (its entry is keyed by every value
//! that shapes the weights, docs/dqn-farm.md), a fresh store otherwise.

#![cfg(feature = "dqn")]

mod common;

use capfarm_results::ResultsFile;
use common::*;

#[test]
fn navigation_dqn_small_rlc_policy_from_random_ends_with_correct_beliefs() {
    let dir = scratch("dqn-small");
    let out = dir.join("small.h5");
    let o = run(capfarm()
        .args([
            "sweep",
            "configs/navigation_dqn_small.toml",
            "--quiet",
            "--workers",
            "2",
            "--set",
            "grid.init_policies=[\"random\"]",
            "--set",
            "grid.explorations=[\"rlc_policy\"]",
            "--set",
            "expect_configs=4",
            "--out",
        ])
        .arg(&out)
        .arg("--store")
        .arg(
            std::env::var_os("CAPFARM_DQN_SMALL_STORE")
                .map_or(dir.join("policies.zarr"), Into::into),
        ));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let f = ResultsFile::open(&out).unwrap();
    let h = f.header();
    let (e, n) = (h.episodes, h.capabilities.len());
    let mut wrong = Vec::new();
    for c in &h.configs {
        let beliefs = f.dataset_f32(c.id, "belief").unwrap().values;
        let episodes = f.dataset_u32(c.id, "episodes").unwrap().values;
        for (t, &ep) in episodes.iter().enumerate() {
            let last = (t * e + ep as usize - 1) * n;
            for (i, &truth) in c.true_capabilities.iter().enumerate() {
                let b = beliefs[last + i];
                let right = if truth == 1 { b > 0.5 } else { b < 0.5 };
                if !right {
                    wrong.push(format!(
                        "config {} (true {:?}) trial {t}: P({}) = {b}",
                        c.id, c.true_capabilities, h.capabilities[i]
                    ));
                }
            }
        }
    }
    assert!(wrong.is_empty(), "beliefs on the wrong side: {wrong:#?}");
}
