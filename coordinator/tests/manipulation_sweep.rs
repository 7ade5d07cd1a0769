//! A small manipulation sweep through the real `capfarm` binary, two worker
//! processes, with the plan cache off, in memory and in Redis: the datasets
//! are equal bit for bit; a poisoned Redis entry is rejected and counted in
//! the file's `plan_cache_*` attributes; Redis killed mid-sweep changes
//! nothing. Needs `CAPFARM_TEST_REDIS_URL` (`scripts/test.sh` starts a
//! redis-server and exports it) and `redis-server` / `redis-cli` on PATH.

mod common;

use capfarm_plan_redis::PrivateRedis;
use capfarm_results::store::{AttrValue, DATASETS};
use capfarm_results::ResultsFile;
use common::*;
use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

const GRID: &str = "configs/manipulation_q.toml";

/// Long enough that Redis can be killed while the workers run.
const LONGER: &[&str] = &[
    "--set",
    "trials=6",
    "--set",
    "deploy.episodes=4000",
    "--set",
    "pretrain.episodes=20000",
    "--set",
    "sampling.episodes=2000",
];

/// `capfarm sweep` of the manipulation grid into `out`, stages under `store`.
fn sweep(out: &Path, store: &Path, cache: &str, sets: &[&str]) -> Command {
    let mut c = sweep_command(GRID, 2, sets, out, store);
    c.args(["--plan-cache", cache]);
    c
}

/// Asserts that `b` holds the datasets of `a` (all 72 configurations).
fn assert_same(a: &Path, b: &Path) {
    let want = bits(a);
    assert_eq!(want.len(), 72 * DATASETS.len());
    assert_same_bits(b, &want, &format!("from {}", a.display()));
}

fn attr_u64(path: &Path, name: &str) -> u64 {
    match ResultsFile::open(path).unwrap().root_attribute(name) {
        Some(AttrValue::U64(v)) => v,
        other => panic!("{}: attribute {name} is {other:?}", path.display()),
    }
}

fn attr_str(path: &Path, name: &str) -> String {
    match ResultsFile::open(path).unwrap().root_attribute(name) {
        Some(AttrValue::Str(v)) => v,
        other => panic!("{}: attribute {name} is {other:?}", path.display()),
    }
}

#[test]
fn off_memory_and_redis_give_the_same_datasets_and_a_poisoned_entry_is_rejected() {
    let dir = scratch("manip-tiers");
    let url = test_redis(3);
    redis_cli(&url, &["FLUSHDB"]);
    let store = dir.join("policies.zarr");
    let off = dir.join("off.h5");
    let memory = dir.join("memory.h5");
    let redis = dir.join("redis.h5");
    ok(&mut sweep(&off, &store, "off", &SHORT));
    ok(&mut sweep(&memory, &store, "memory", &SHORT));
    ok(&mut sweep(&redis, &store, &url, &SHORT));
    assert_same(&off, &memory);
    assert_same(&off, &redis);

    // Every lookup is counted in the file; each tier answers its own way.
    let lookups = |p: &Path| {
        [
            "plan_cache_local_hits",
            "plan_cache_redis_hits",
            "plan_cache_misses",
        ]
        .iter()
        .map(|n| attr_u64(p, n))
        .sum::<u64>()
    };
    assert!(lookups(&off) > 0);
    assert_eq!(
        attr_u64(&off, "plan_cache_misses"),
        lookups(&off),
        "no cache: every lookup is planned"
    );
    assert_eq!(attr_u64(&off, "plan_cache_local_hits"), 0);
    assert!(attr_u64(&memory, "plan_cache_local_hits") > 0);
    assert_eq!(attr_u64(&memory, "plan_cache_redis_hits"), 0);
    assert_eq!(attr_str(&memory, "plan_cache"), "memory");
    assert_eq!(attr_str(&redis, "plan_cache"), url);
    for p in [&off, &memory, &redis] {
        assert_eq!(attr_u64(p, "plan_cache_rejected"), 0, "{}", p.display());
    }

    // Poison one entry the sweep wrote. A fresh stage store makes the
    // coordinator plan again too, so the same lookups happen and the
    // entry's family is fetched by some process.
    let keys = redis_cli(
        &url,
        &["--scan", "--pattern", "capfarm:plan:v*:manipulation:*"],
    );
    let key = keys
        .lines()
        .next()
        .expect("the Redis sweep stored plans")
        .to_string();
    assert_eq!(redis_cli(&url, &["SET", &key, "not a plan list"]), "OK");
    let poisoned = dir.join("poisoned.h5");
    ok(&mut sweep(&poisoned, &dir.join("fresh.zarr"), &url, &SHORT));
    assert_same(&off, &poisoned);
    assert!(
        attr_u64(&poisoned, "plan_cache_rejected") >= 1,
        "the poisoned entry was not counted"
    );
    assert!(attr_u64(&poisoned, "plan_cache_redis_hits") > 0);
    assert_ne!(
        redis_cli(&url, &["GET", &key]),
        "not a plan list",
        "the bad entry was overwritten"
    );
}

#[test]
fn redis_killed_mid_sweep_changes_nothing() {
    let dir = scratch("manip-kill");
    let store = dir.join("policies.zarr");
    let reference = dir.join("memory.h5");
    ok(&mut sweep(&reference, &store, "memory", LONGER));

    let mut redis = PrivateRedis::start(&[]).unwrap();
    let url = redis.url();
    let out = dir.join("killed.h5");
    let mut c = sweep(&out, &store, &url, LONGER);
    c.args(["--checkpoint-secs", "3600"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = c.spawn().unwrap();
    // Once the first unit is in the journal the workers are running.
    wait_for_units(&mut child, &out);
    std::thread::sleep(Duration::from_millis(300));
    let running = child.try_wait().unwrap().is_none();
    redis.kill();
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    let status = child.wait().unwrap();
    assert!(
        status.success(),
        "the sweep failed after Redis was killed: {stderr}"
    );
    assert!(
        running,
        "the sweep finished before Redis was killed; lengthen LONGER"
    );
    assert!(
        stderr.contains("lost Redis"),
        "no worker warned that Redis was lost: {stderr}"
    );
    let warnings = stderr.matches("lost Redis").count();
    assert!(
        warnings <= 3,
        "each process warns once (2 workers + respawns at most): {stderr}"
    );
    assert!(
        !stderr.contains('\u{1b}'),
        "colour codes in warnings written to a pipe: {stderr:?}"
    );
    assert_same(&reference, &out);
}

#[test]
fn unreachable_redis_is_one_line_before_anything_is_written() {
    let dir = scratch("manip-unreachable");
    let out = dir.join("never.h5");
    let port = free_port();
    let url = format!("redis://user:hunter2@127.0.0.1:{port}/0");
    let o = sweep(&out, &dir.join("p.zarr"), &url, &SHORT)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains(&format!("127.0.0.1:{port}")) && err.contains("--plan-cache memory"),
        "{err}"
    );
    assert!(!err.contains("hunter2"), "the password leaked: {err}");
    assert!(!out.exists(), "a results file was written");
    let bad = sweep(&out, &dir.join("p.zarr"), "memcached://x", &SHORT)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("expected off, memory or redis://"));
}
