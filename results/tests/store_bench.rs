//! Benchmark (not a timed test; ignored by default): the store at the full
//! navigation scale, 108 configurations × 30 trials × 15,000 episodes, two
//! capabilities, 20 intervals (≈ 1 GB raw), checkpointing every 324 units
//! (≈ every 30 s at the 5-minute sweep's pace). Run with
//!
//! ```text
//! cargo test --release -p capfarm-results --test store_bench -- --ignored --nocapture
//! ```

mod store_util;

use std::time::{Duration, Instant};

use capfarm_results::{ResultsStore, UnitRecord};
use store_util::Unit;

/// Data shaped like a navigation trial, into `buf`: small step counts,
/// returns derived from them, beliefs drifting towards the truth (the
/// metrics are left as they are).
fn nav_unit(config: usize, trial: usize, episodes: usize, buf: &mut Unit) {
    let mut s = (config as u64) << 32 | trial as u64 | 1;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    (buf.config, buf.trial) = (config, trial);
    let (r, st, b) = (&mut buf.returns, &mut buf.steps, &mut buf.beliefs);
    r.clear();
    st.clear();
    b.clear();
    let (mut b0, mut b1) = (0.5f32, 0.5f32);
    for i in 0..episodes {
        let steps = 20 + (next() % (300 - (i * 250 / episodes) as u64)) as u32;
        let success = next() % 4 != 0;
        st.push(steps);
        r.push(if success { 100.0 } else { 0.0 } - steps as f32);
        b0 += 0.01 * ((config & 1) as f32 - b0) + (next() % 1000) as f32 * 1e-6 - 5e-4;
        b1 += 0.01 * (((config >> 1) & 1) as f32 - b1) + (next() % 1000) as f32 * 1e-6 - 5e-4;
        b.push(b0);
        b.push(b1);
    }
}

fn stats(v: &mut [Duration]) -> String {
    v.sort();
    let mean = v.iter().sum::<Duration>() / v.len() as u32;
    format!(
        "n={} mean={:.2?} p50={:.2?} p99={:.2?} max={:.2?}",
        v.len(),
        mean,
        v[v.len() / 2],
        v[v.len() * 99 / 100],
        v[v.len() - 1]
    )
}

#[test]
#[ignore = "benchmark: run explicitly, in release mode"]
fn full_navigation_scale() {
    let dir =
        tempfile::tempdir_in(std::env::var("BENCH_DIR").unwrap_or_else(|_| "/tmp".into())).unwrap();
    let path = dir.path().join("navigation_q.h5");
    let (configs, trials, episodes) = (108, 30, 15_000);
    let h = store_util::header(configs, trials, episodes, "bench");
    let raw = configs * trials * (episodes * (4 + 4 + 8) + 4 * 20 * 4 + 4 + 1);
    println!("raw size of all datasets: {:.1} MB", raw as f64 / 1e6);

    let t0 = Instant::now();
    let mut s = ResultsStore::open(&path, &h, false).unwrap();
    println!("open (create) : {:.2?}", t0.elapsed());

    let metrics = vec![0.5f32; 20];
    let mut buf = Unit {
        config: 0,
        trial: 0,
        returns: Vec::new(),
        steps: Vec::new(),
        beliefs: Vec::new(),
        metrics: [(); 4].map(|_| metrics.clone()),
    };
    let mut writes = Vec::new();
    let mut checkpoints = Vec::new();
    let order = store_util::shuffled(store_util::all_units(&h), 5);
    let start = Instant::now();
    for (i, &(c, t)) in order.iter().enumerate() {
        nav_unit(c, t, episodes, &mut buf);
        let t1 = Instant::now();
        s.write_unit(&buf.rec()).unwrap();
        writes.push(t1.elapsed());
        if (i + 1) % 324 == 0 {
            let t2 = Instant::now();
            s.checkpoint().unwrap();
            let d = t2.elapsed();
            let size = std::fs::metadata(&path).unwrap().len();
            println!(
                "checkpoint after {:4} units: {:.2?} (file {:.1} MB, {:.1} % of raw so far)",
                i + 1,
                d,
                size as f64 / 1e6,
                100.0 * size as f64 / (raw as f64 * (i + 1) as f64 / order.len() as f64)
            );
            checkpoints.push(d);
        }
    }
    let t3 = Instant::now();
    s.finish().unwrap();
    println!("finish (nothing new): {:.2?}", t3.elapsed());
    println!(
        "all 3240 units written and checkpointed in {:.2?}",
        start.elapsed()
    );
    println!("write_unit: {}", stats(&mut writes));
    println!(
        "checkpoint (324 new units each): {}",
        stats(&mut checkpoints)
    );

    // One more unit on the full file: the cost of a checkpoint of a full
    // file with little new.
    let t4 = Instant::now();
    let mut s = ResultsStore::open(&path, &h, false).unwrap();
    println!("open (resume, full file): {:.2?}", t4.elapsed());
    nav_unit(0, 0, episodes, &mut buf);
    s.write_unit(&buf.rec()).unwrap();
    let t5 = Instant::now();
    s.checkpoint().unwrap();
    println!(
        "checkpoint of the full file, 1 new unit: {:.2?}",
        t5.elapsed()
    );

    // Batched small units (the overhead benchmark's case: 1 episode each).
    let tiny = store_util::header(108, 30, 1, "tiny");
    let tpath = dir.path().join("tiny.h5");
    let mut ts = ResultsStore::open(&tpath, &tiny, false).unwrap();
    let one = ([1.0f32], [3u32], [0.5f32, 0.5]);
    let all = store_util::all_units(&tiny);
    let t6 = Instant::now();
    for chunk in all.chunks(16) {
        let recs: Vec<_> = chunk
            .iter()
            .map(|&(c, t)| UnitRecord {
                config: c,
                trial: t,
                returns: &one.0,
                steps: &one.1,
                beliefs: &one.2,
                accuracy: &metrics,
                precision: &metrics,
                recall: &metrics,
                hamming: &metrics,
            })
            .collect();
        ts.write_units(&recs).unwrap();
    }
    let w = t6.elapsed();
    let t7 = Instant::now();
    ts.finish().unwrap();
    println!(
        "3240 one-episode units in batches of 16: write {:.2?} ({:.1} µs/unit), final checkpoint {:.2?}",
        w,
        w.as_secs_f64() * 1e6 / 3240.0,
        t7.elapsed()
    );
}
