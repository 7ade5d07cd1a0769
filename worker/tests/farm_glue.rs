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
    // Workers encode the series as the results file's chunks.
    let layout = capfarm_chunk_codec::ChunkLayout::new(2, 2, 1);
    let header = capfarm_worker::WorkerHeader {
        chunks: Some(layout),
        ..capfarm_worker::WorkerHeader::new(plan.clone())
    };
    // A failing fill is reported as is, and nothing starts.
    let err = farm::start_filled(common::pool_options(1), &header, |_| {
        Err("the stage store went away".into())
    })
    .err()
    .unwrap();
    assert!(err.contains("the stage store went away"), "{err}");
    let mut pool = farm::start_filled(common::pool_options(1), &header, |dst| {
        dst.copy_from_slice(&block);
        Ok(())
    })
    .unwrap();
    let (tx, rx) = unbounded();
    let units = common::units(&plan, 1);
    let summary = pool
        .run(units.clone(), &tx, &AtomicBool::new(false))
        .unwrap();
    assert_eq!(summary.done, units.len());
    let reference = common::reference(&plan, &block, &units);
    let mut done = 0;
    for e in rx.try_iter() {
        let farm::PoolEvent::Done(u, r) = e else {
            panic!("unexpected event {e:?}");
        };
        let want = &reference[u.unit as usize];
        let series = r.series.expect("encoded by the worker");
        assert_eq!(
            series,
            layout
                .encode(&want.returns, &want.steps, &want.beliefs)
                .unwrap()
        );
        let returns =
            capfarm_chunk_codec::decode_chunk(&series.returns[0], layout.series_chunk).unwrap();
        let want_bits: Vec<u32> = want.returns.iter().map(|v| v.to_bits()).collect();
        assert_eq!(returns[..want.returns.len()], want_bits[..]);
        assert_eq!(
            (r.output.accuracy.clone(), r.output.env_steps),
            (want.accuracy.clone(), want.env_steps)
        );
        done += 1;
    }
    assert_eq!(done, units.len());
}
