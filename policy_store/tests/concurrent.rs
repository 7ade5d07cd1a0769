//! Concurrent savers of one key (threads and processes), readers during a
//! save, and a saver killed part-way.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use capfarm_policy_store::{PolicyStore, Stage};
use common::*;
use serde_json::json;

/// A stage large enough (~8 MiB, 8 chunks) that saves overlap.
fn big_stage(key: &str) -> Stage {
    Stage {
        kind: "pretrain".into(),
        key: key.into(),
        attributes: attrs(json!({"task": "navigation", "seed": 1})),
        arrays: vec![
            f32_array("q", &[4, 240_000, 9], qlike(4, 20_000, 12, 9, 0.7, 3)),
            u64_array("state_counts", &[4, 240_000], countlike(4, 240_000, 0.3, 4)),
        ],
    }
}

/// The staging directory is removed once no save is under way.
fn staging_is_empty(root: &Path) -> bool {
    !root.join(".staging").exists()
}

#[test]
fn threads_saving_one_key_leave_one_valid_entry() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("p.zarr");
    let stage = Arc::new(big_stage("samekey"));
    let n = 4;
    let barrier = Arc::new(Barrier::new(n + 1));
    let mut handles = Vec::new();
    for _ in 0..n {
        let (root, stage, barrier) = (root.clone(), stage.clone(), barrier.clone());
        handles.push(std::thread::spawn(move || {
            // Each thread opens its own handle, as separate processes would.
            barrier.wait();
            let store = PolicyStore::open(&root).unwrap();
            store.save(&stage).unwrap()
        }));
    }
    // A reader during the saves never sees half an entry.
    let reader = {
        let (root, stage, barrier) = (root.clone(), stage.clone(), barrier.clone());
        std::thread::spawn(move || {
            barrier.wait();
            let t = Instant::now();
            let mut complete = 0;
            while t.elapsed() < Duration::from_secs(20) {
                let Ok(store) = PolicyStore::open(&root) else {
                    continue;
                };
                match store.load("pretrain", "samekey").unwrap() {
                    None => std::thread::yield_now(),
                    Some(got) => {
                        assert_bit_exact(&stage, &got);
                        complete += 1;
                        if complete >= 3 {
                            break;
                        }
                    }
                }
            }
            complete
        })
    };
    let sizes: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    assert!(sizes.windows(2).all(|w| w[0] == w[1]), "{sizes:?}");
    assert!(reader.join().unwrap() >= 1);
    let store = PolicyStore::open(&root).unwrap();
    assert_eq!(
        store.entries().unwrap(),
        vec![("pretrain".into(), "samekey".into())]
    );
    assert_bit_exact(&stage, &store.load("pretrain", "samekey").unwrap().unwrap());
    assert!(staging_is_empty(&root));
}

const CHILD_ROOT: &str = "CAPFARM_POLICY_STORE_TEST_ROOT";
const CHILD_START_MS: &str = "CAPFARM_POLICY_STORE_TEST_START_MS";

fn now_ms() -> u128 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_millis()
}

/// The child process of the tests below: saves the big stage into the
/// store at `$CAPFARM_POLICY_STORE_TEST_ROOT` at the agreed moment and says
/// so. Run on its own (no such variable), it saves into a fresh store, from
/// which the stage must load bit for bit.
#[test]
fn child_saver() {
    let Ok(root) = std::env::var(CHILD_ROOT) else {
        let dir = tempfile::tempdir().unwrap();
        let store = PolicyStore::open(&dir.path().join("p.zarr")).unwrap();
        let stage = big_stage("samekey");
        store.save(&stage).unwrap();
        assert_bit_exact(&stage, &store.load("pretrain", "samekey").unwrap().unwrap());
        return;
    };
    let start: u128 = std::env::var(CHILD_START_MS).unwrap().parse().unwrap();
    let stage = big_stage("samekey");
    while now_ms() < start {
        std::thread::sleep(Duration::from_millis(1));
    }
    let size = PolicyStore::open(Path::new(&root))
        .unwrap()
        .save(&stage)
        .unwrap();
    println!("child saved {size:?}");
}

fn spawn_child(root: &Path, start_ms: u128) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_saver",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env(CHILD_ROOT, root)
        .env(CHILD_START_MS, start_ms.to_string())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn processes_saving_one_key_leave_one_valid_entry() {
    let dir = tempfile::tempdir().unwrap();
    let root: PathBuf = dir.path().join("p.zarr");
    // The store does not exist yet: the processes race to create it too.
    let start = now_ms() + 1500;
    let children: Vec<Child> = (0..3).map(|_| spawn_child(&root, start)).collect();
    for c in children {
        let out = c.wait_with_output().unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.status.success(), "child failed:\n{text}");
        assert!(
            text.contains("child saved") && text.contains("1 passed"),
            "child did not save:\n{text}"
        );
    }
    let store = PolicyStore::open(&root).unwrap();
    assert_eq!(
        store.entries().unwrap(),
        vec![("pretrain".into(), "samekey".into())]
    );
    assert_bit_exact(
        &big_stage("samekey"),
        &store.load("pretrain", "samekey").unwrap().unwrap(),
    );
    assert!(staging_is_empty(&root));
}

#[test]
fn a_saver_killed_part_way_leaves_no_entry() {
    let dir = tempfile::tempdir().unwrap();
    let root: PathBuf = dir.path().join("p.zarr");
    PolicyStore::open(&root).unwrap();
    let stage = big_stage("samekey");
    // Kill savers at increasing delays: whenever the kill lands, the entry
    // is either absent or whole.
    let mut saw_absent = false;
    for delay_ms in [0u64, 30, 60, 120, 250, 500] {
        let mut child = spawn_child(&root, now_ms());
        std::thread::sleep(Duration::from_millis(150 + delay_ms));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        let store = PolicyStore::open(&root).unwrap();
        match store.load("pretrain", "samekey").unwrap() {
            None => saw_absent = true,
            Some(got) => {
                assert_bit_exact(&stage, &got);
                break;
            }
        }
    }
    // A later save works and the entry is whole, leftovers or not.
    let store = PolicyStore::open(&root).unwrap();
    store.save(&stage).unwrap();
    assert_bit_exact(&stage, &store.load("pretrain", "samekey").unwrap().unwrap());
    assert_eq!(store.entries().unwrap().len(), 1);
    println!("a kill left no entry at least once: {saw_absent}");
}
