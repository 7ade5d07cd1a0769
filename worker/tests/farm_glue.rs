//! The coordinator's `farm` module compiles against this crate and starts
//! a pool (with the test worker binary in place of `capfarm worker`).

mod common;
#[allow(dead_code, unused_imports)]
#[path = "../../coordinator/src/farm/mod.rs"]
mod farm;

use crossbeam_channel::unbounded;
use std::sync::atomic::AtomicBool;

#[test]
fn farm_glue_starts_and_runs_a_pool() {
    let plan = common::small_plan(2);
    let block = common::random_tables(plan.dims, 3);
    let opts = farm::options(2).unwrap();
    assert_eq!(opts.args_before, ["worker"]);
    assert!(
        farm::start_with(common::pool_options(1), &plan, &block[1..])
            .err()
            .unwrap()
            .contains("table block")
    );
    let mut pool = farm::start_with(common::pool_options(1), &plan, &block).unwrap();
    let (tx, rx) = unbounded();
    let units = common::units(&plan, 1);
    let summary = pool
        .run(units.clone(), &tx, &AtomicBool::new(false))
        .unwrap();
    assert_eq!(summary.done, units.len());
    assert_eq!(rx.try_iter().count(), units.len());
}
