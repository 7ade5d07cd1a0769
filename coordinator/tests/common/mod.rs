//! Helpers for the end-to-end tests: they run the real `capfarm` binary.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `capfarm` binary under test.
pub fn capfarm() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_capfarm"));
    c.current_dir(repo());
    c
}

/// The repository root (grid files are under `configs/`).
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A fresh scratch directory under the target directory.
pub fn scratch(name: &str) -> PathBuf {
    let dir = repo()
        .join("target")
        .join("test-scratch")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small navigation sweep: all 108 configurations, short schedules
/// (a few seconds on two cores).
pub const SMALL: &[&str] = &[
    "--set",
    "trials=4",
    "--set",
    "deploy.episodes=4000",
    "--set",
    "pretrain.episodes=30000",
    "--set",
    "sampling.episodes=3000",
];

/// Runs the command and returns its output.
pub fn run(c: &mut Command) -> Output {
    c.output().expect("capfarm runs")
}

/// Asserts a failed command: exit ≠ 0, one line on stderr naming `needle`,
/// and no panic.
pub fn assert_one_line_error(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "expected a failure, got success; stderr: {err}"
    );
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected: {err}"
    );
    assert!(err.contains(needle), "`{needle}` not in: {err}");
}

/// The pids whose parent is `pid` (from /proc), e.g. a coordinator's workers.
pub fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
            continue;
        };
        let after = &stat[stat.rfind(')').unwrap() + 2..];
        if after.split(' ').nth(1).and_then(|x| x.parse().ok()) == Some(pid) {
            out.push(p);
        }
    }
    out
}

/// The grid of the cluster tests (Slurm and queue): 12 configurations × 2
/// trials = 24 units of about a second each.
pub const CLUSTER_GRID: &str = "configs/navigation_q.toml";
/// Its overrides.
pub const CLUSTER_SETS: &[&str] = &[
    "--set",
    "trials=2",
    "--set",
    "deploy.episodes=6000",
    "--set",
    "pretrain.episodes=3000",
    "--set",
    "sampling.episodes=300",
    "--set",
    "grid.estimators=[\"policy\"]",
    "--set",
    "grid.explorations=[\"rlc\"]",
    "--set",
    "expect_configs=12",
];
