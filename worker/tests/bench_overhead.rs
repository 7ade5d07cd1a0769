//! Benchmark (ignored; run in release):
//! `cargo test --release -p capfarm-worker --test bench_overhead -- --ignored --nocapture`
//!
//! Orchestration overhead per unit: 3240 units that do almost no work
//! (1 deploy episode), 2 worker processes, start-up and shutdown included.
//! overhead/unit = (pool wall time − in-process compute time / 2) / units.

mod common;

use capfarm_worker::pool::WorkerPool;
use common::*;
use crossbeam_channel::unbounded;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

#[test]
#[ignore = "benchmark"]
fn orchestration_overhead_per_unit() {
    let plan = small_plan(1);
    let block = random_tables(plan.dims, 1);
    let units = units(&plan, 360);
    let n = units.len();
    let t = Instant::now();
    let reference = reference(&plan, &block, &units);
    let compute = t.elapsed().as_secs_f64();

    let json = capfarm_worker::WorkerHeader::new(plan.clone()).to_json();
    let t = Instant::now();
    let mut pool = WorkerPool::start(pool_options(2), &json, &block).unwrap();
    let (tx, rx) = unbounded();
    let writer = std::thread::spawn(move || rx.iter().count());
    let summary = pool.run(units, &tx, &AtomicBool::new(false)).unwrap();
    drop(pool);
    drop(tx);
    let wall = t.elapsed().as_secs_f64();
    assert_eq!(writer.join().unwrap(), n);
    assert_eq!(summary.done, n);
    assert_eq!(reference.len(), n);
    let overhead = (wall - compute / 2.0) / n as f64;
    println!(
        "units {n}; in-process compute {:.1} ms ({:.1} µs/unit); pool wall {:.1} ms ({:.1} µs/unit); overhead {:.1} µs/unit",
        compute * 1e3,
        compute * 1e6 / n as f64,
        wall * 1e3,
        wall * 1e6 / n as f64,
        overhead * 1e6
    );
}
