//! Without the `dqn` feature a DQN grid is refused with one line saying
//! how to build capfarm with it, before anything is written.

#![cfg(not(feature = "dqn"))]

mod common;

use common::*;

#[test]
fn a_dqn_grid_without_the_feature_is_one_line_naming_the_build() {
    let dir = scratch("dqn-refused");
    let out = dir.join("x.h5");
    for args in [
        vec!["grid", "configs/navigation_dqn.toml", "--count"],
        vec!["trial", "configs/manipulation_dqn.toml", "--config", "0"],
    ] {
        assert_one_line_error(&run(capfarm().args(&args)), "--features dqn");
    }
    let o = run(capfarm()
        .args([
            "sweep",
            "configs/navigation_dqn_small.toml",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .arg("--store")
        .arg(dir.join("p.zarr")));
    assert_one_line_error(&o, "--features dqn");
    assert!(!out.exists(), "nothing written");
    assert!(!dir.join("p.zarr").exists(), "nothing written");
}
