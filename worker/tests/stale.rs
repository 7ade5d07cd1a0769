//! Shared memory left by a SIGKILLed pool (the coordinator's process group
//! and its workers' groups, all at once) does not block the next pool, even one that
//! uses the very same service names, and is removed: also a segment that a
//! kill left half-created (a file of size zero, on which iceoryx2 0.10's
//! own clean-up waits without end; shm/src/stale.rs).

mod common;

use capfarm_worker::pool::WorkerPool;
use common::*;
use crossbeam_channel::unbounded;
use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

const CHILD_ENV: &str = "CAPFARM_STALE_CHILD";

/// The two tests take turns: the parent counts this process's shared
/// memory files, which a pool of the other would change.
static TURNS: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn shm_files() -> BTreeSet<String> {
    std::fs::read_dir(capfarm_shm::SHM_DIR)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.starts_with("iox2"))
        .collect()
}

/// The child process of `a_killed_pool_does_not_block_the_next`: starts a
/// pool under `$CAPFARM_STALE_CHILD`, says `READY <worker pids>` once its
/// two workers are, and waits to be killed. Run on its own (no such
/// variable), it starts the same pool, which must get ready, and shuts it
/// down: the workers are reaped.
#[test]
fn child_pool_entry() {
    let _turn = TURNS.lock().unwrap_or_else(|e| e.into_inner());
    let id = std::env::var(CHILD_ENV).ok();
    let is_child = id.is_some();
    let plan = small_plan(2);
    let block = random_tables(plan.dims, 2);
    let mut opts = pool_options(2);
    opts.sweep_id = id;
    let mut pool = WorkerPool::start(
        opts,
        &capfarm_worker::WorkerHeader::new(plan.clone()).to_json(),
        &block,
    )
    .unwrap();
    pool.wait_ready(Duration::from_secs(30)).unwrap();
    let pids = pool.worker_pids();
    assert_eq!(pids.len(), 2, "both workers are ready");
    if !is_child {
        drop(pool);
        for (_, pid) in pids {
            assert!(!process_exists(pid), "worker {pid} was reaped");
        }
        return;
    }
    let pids: Vec<String> = pids.iter().map(|p| p.1.to_string()).collect();
    println!("READY {}", pids.join(" "));
    std::thread::sleep(Duration::from_secs(120));
}

/// Starts a pool in a child process under sweep id `id`, SIGKILLs the
/// coordinator's process group and its workers' (each has its own), all at
/// once, and returns the shared-memory files it left.
fn killed_pool(id: &str) -> BTreeSet<String> {
    let before = shm_files();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_pool_entry",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env(CHILD_ENV, id)
        .stdout(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap();
    let pgid = child.id();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let ready = lines
        .find_map(|l| {
            l.ok()
                .and_then(|l| l.split_once("READY").map(|(_, p)| p.to_string()))
        })
        .expect("the child pool started");
    let workers: Vec<String> = ready.split_whitespace().map(String::from).collect();
    assert_eq!(workers.len(), 2);
    let during = shm_files();
    let left: BTreeSet<_> = during.difference(&before).cloned().collect();
    assert!(!left.is_empty(), "the child pool made shared memory");
    let mut targets = vec![format!("-{pgid}")];
    targets.extend(workers.iter().map(|w| format!("-{w}")));
    Command::new("kill")
        .arg("-9")
        .arg("--")
        .args(&targets)
        .status()
        .unwrap();
    child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let gone: Vec<_> = left.difference(&shm_files()).cloned().collect();
    assert!(
        gone.is_empty(),
        "SIGKILL leaves the shared memory behind, yet these went: {gone:?}"
    );
    left
}

/// A process killed between creating a segment's file and sizing it
/// leaves the file at size zero, write-only: makes one of the dead pool's
/// connections (among `left`) so, and returns its path.
fn half_create(left: &BTreeSet<String>) -> std::path::PathBuf {
    let half = left
        .iter()
        .find(|n| n.ends_with(".connection"))
        .expect("the pool had connections");
    let half = Path::new(capfarm_shm::SHM_DIR).join(half);
    std::fs::OpenOptions::new()
        .write(true)
        .open(&half)
        .unwrap()
        .set_len(0)
        .unwrap();
    std::fs::set_permissions(&half, std::fs::Permissions::from_mode(0o200)).unwrap();
    half
}

/// Starts a pool of two workers (under `sweep_id`, or a fresh one), which
/// must get ready, runs a small plan on it and checks every result.
fn run_a_pool(sweep_id: Option<String>) {
    let plan = small_plan(3);
    let block = random_tables(plan.dims, 4);
    let units = units(&plan, 1);
    let reference = reference(&plan, &block, &units);
    let mut opts = pool_options(2);
    opts.sweep_id = sweep_id;
    let mut pool = WorkerPool::start(
        opts,
        &capfarm_worker::WorkerHeader::new(plan.clone()).to_json(),
        &block,
    )
    .unwrap();
    pool.wait_ready(Duration::from_secs(30))
        .expect("the workers get ready despite the half-created segment");
    let (tx, rx) = unbounded();
    let summary = pool
        .run(units.clone(), &tx, &AtomicBool::new(false))
        .unwrap();
    assert_eq!(summary.done, units.len());
    for e in rx.try_iter() {
        if let capfarm_worker::pool::PoolEvent::Done(u, out) = e {
            assert_eq!(bits(&out.output), bits(&reference[u.unit as usize]));
        }
    }
}

#[test]
fn a_killed_pool_does_not_block_the_next() {
    let _turn = TURNS.lock().unwrap_or_else(|e| e.into_inner());
    let id = format!("stale-{}", std::process::id());
    let left = killed_pool(&id);
    half_create(&left);

    // The next pool, same names: starts, runs, and the stale files go.
    run_a_pool(Some(id));
    let remaining: Vec<_> = shm_files().intersection(&left).cloned().collect();
    assert!(
        remaining.is_empty(),
        "stale shared memory remains: {remaining:?}"
    );
}

/// A half-created segment of a dead pool that a live process still holds
/// open (as its creator would, mid-creation) is not removed, and iceoryx2's
/// clean-up of the dead pool waits on it; the workers of the next pool
/// must not: they run none of iceoryx2's automatic dead-node clean-ups
/// (with them on, every worker hung in creating its node). The next
/// pool's own clean-up gives up after its 10 s bound; once the file is let
/// go, the clean-up at the pool's end removes it and the rest.
#[test]
fn a_held_half_created_segment_does_not_stop_the_workers() {
    let _turn = TURNS.lock().unwrap_or_else(|e| e.into_inner());
    let left = killed_pool(&format!("stale-held-{}", std::process::id()));
    let half = half_create(&left);
    let holder = std::fs::OpenOptions::new().write(true).open(&half).unwrap();
    run_a_pool(None);
    assert!(half.exists(), "a segment held open is not removed");
    drop(holder);
    // One more pool: its clean-ups (at its start and end) remove what the
    // dead pool left, the let-go segment included. (The clean-up that gave
    // up is still at work on another thread, and opens the segment every
    // millisecond until it is gone: a look for holders may catch it, so
    // look again a few times.)
    run_a_pool(None);
    let t = std::time::Instant::now();
    while !shm_files().is_disjoint(&left) && t.elapsed() < Duration::from_secs(10) {
        capfarm_shm::cleanup_dead_nodes().unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    let remaining: Vec<_> = shm_files().intersection(&left).cloned().collect();
    assert!(
        remaining.is_empty(),
        "stale shared memory remains: {remaining:?}"
    );
}
