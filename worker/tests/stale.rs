//! Shared memory left by a SIGKILLed pool (the whole process group: the
//! coordinator and its workers) does not block the next pool, even one that
//! uses the very same service names, and is removed.

mod common;

use capfarm_worker::pool::WorkerPool;
use common::*;
use crossbeam_channel::unbounded;
use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

const CHILD_ENV: &str = "CAPFARM_STALE_CHILD";

fn shm_files() -> BTreeSet<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.starts_with("iox2"))
        .collect()
}

/// In the child process: start a pool and wait to be killed.
#[test]
fn child_pool_entry() {
    let Ok(id) = std::env::var(CHILD_ENV) else {
        return;
    };
    let plan = small_plan(2);
    let block = random_tables(plan.dims, 2);
    let mut opts = pool_options(2);
    opts.sweep_id = Some(id);
    let mut pool = WorkerPool::start(opts, &serde_json::to_vec(&plan).unwrap(), &block).unwrap();
    pool.wait_ready(Duration::from_secs(30)).unwrap();
    println!("READY");
    std::thread::sleep(Duration::from_secs(120));
}

#[test]
fn a_killed_pool_does_not_block_the_next() {
    let id = format!("stale-{}", std::process::id());
    let before = shm_files();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_pool_entry",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env(CHILD_ENV, &id)
        .stdout(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap();
    let pgid = child.id();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    assert!(
        lines.any(|l| l.is_ok_and(|l| l.contains("READY"))),
        "the child pool started"
    );
    let during = shm_files();
    let left: BTreeSet<_> = during.difference(&before).cloned().collect();
    assert!(!left.is_empty(), "the child pool made shared memory");
    Command::new("kill")
        .args(["-9", "--", &format!("-{pgid}")])
        .status()
        .unwrap();
    child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(300)); // the workers die too
    assert!(
        shm_files().is_superset(&left),
        "SIGKILL left the shared memory behind"
    );

    // The next pool, same names: starts, runs, and the stale files go.
    let plan = small_plan(3);
    let block = random_tables(plan.dims, 4);
    let units = units(&plan, 1);
    let reference = reference(&plan, &block, &units);
    let mut opts = pool_options(2);
    opts.sweep_id = Some(id);
    let mut pool = WorkerPool::start(opts, &serde_json::to_vec(&plan).unwrap(), &block).unwrap();
    let (tx, rx) = unbounded();
    let summary = pool
        .run(units.clone(), &tx, &AtomicBool::new(false))
        .unwrap();
    assert_eq!(summary.done, units.len());
    for e in rx.try_iter() {
        if let capfarm_worker::pool::PoolEvent::Done(u, out) = e {
            assert_eq!(bits(&out), bits(&reference[u.unit as usize]));
        }
    }
    drop(pool);
    let remaining: Vec<_> = shm_files().intersection(&left).cloned().collect();
    assert!(
        remaining.is_empty(),
        "stale shared memory remains: {remaining:?}"
    );
}
