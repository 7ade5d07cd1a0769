//! Two workers read the same shared tables, not copies: both map the same
//! shared-memory file, and the proportional set size (PSS) of that mapping
//! is split between the processes that touch it.

mod common;

use capfarm_worker::pool::{PoolEvent, WorkerPool};
use common::*;
use crossbeam_channel::unbounded;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// `(path, inode, size kB, pss kB)` of the largest `/dev/shm` mapping of `pid`.
fn shm_mapping(pid: u32) -> (String, u64, u64, u64) {
    let smaps = std::fs::read_to_string(format!("/proc/{pid}/smaps")).expect("smaps readable");
    let mut best: Option<(String, u64, u64, u64)> = None;
    let mut cur: Option<(String, u64, u64, u64)> = None;
    let flush = |cur: &mut Option<(String, u64, u64, u64)>,
                 best: &mut Option<(String, u64, u64, u64)>| {
        if let Some(c) = cur.take() {
            if c.0.starts_with("/dev/shm/") && best.as_ref().is_none_or(|b| c.2 > b.2) {
                *best = Some(c);
            }
        }
    };
    for line in smaps.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.first()
            .is_some_and(|a| a.contains('-') && !a.ends_with(':'))
        {
            flush(&mut cur, &mut best);
            let path = f.get(5).copied().unwrap_or("").to_string();
            cur = Some((
                path,
                f.get(4).and_then(|i| i.parse().ok()).unwrap_or(0),
                0,
                0,
            ));
        } else if let Some(c) = cur.as_mut() {
            match f.first().copied() {
                Some("Size:") => c.2 = f[1].parse().unwrap(),
                Some("Pss:") => c.3 = f[1].parse().unwrap(),
                _ => {}
            }
        }
    }
    flush(&mut cur, &mut best);
    best.expect("a /dev/shm mapping")
}

#[test]
fn two_workers_share_one_copy_of_the_tables() {
    let plan = plan(corridor_map(32_900), 20, 1);
    let block = random_tables(plan.dims, 9);
    let table_kib = (block.len() * 4 / 1024) as u64;
    assert!(table_kib >= 64 * 1024, "{table_kib} KiB");
    let json = capfarm_worker::WorkerHeader::new(plan.clone()).to_json();
    let mut opts = pool_options(2);
    opts.prefault = true;
    let mut pool = WorkerPool::start(opts, &json, &block).unwrap();
    drop(block); // only the shared copy is left
    pool.wait_ready(Duration::from_secs(60)).unwrap();

    let workers: Vec<_> = pool
        .worker_pids()
        .iter()
        .map(|&(_, pid)| shm_mapping(pid))
        .collect();
    let me = shm_mapping(std::process::id());
    eprintln!("tables {table_kib} KiB; coordinator {me:?}; workers {workers:?}");
    for w in &workers {
        assert_eq!(
            (&w.0, w.1),
            (&me.0, me.1),
            "every process maps the same file"
        );
        assert!(w.2 >= table_kib, "the mapping holds the whole block");
        // Three processes touch every page: a third each, never a copy.
        assert!(
            w.3 < table_kib * 6 / 10,
            "worker PSS {} KiB of {table_kib}",
            w.3
        );
        assert!(
            w.3 > table_kib / 5,
            "worker mapped the block: PSS {} KiB",
            w.3
        );
    }
    let total = me.3 + workers.iter().map(|w| w.3).sum::<u64>();
    assert!(
        total < table_kib * 12 / 10,
        "total PSS {total} KiB for {table_kib} KiB of tables"
    );

    // And the workers run units on it.
    let (tx, rx) = unbounded();
    let units = units(&plan, 1);
    let summary = pool
        .run(units[..2].to_vec(), &tx, &AtomicBool::new(false))
        .unwrap();
    assert_eq!(
        summary.done,
        2,
        "{:?}",
        rx.try_iter().collect::<Vec<PoolEvent>>()
    );
}
