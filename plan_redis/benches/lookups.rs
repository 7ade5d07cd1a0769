//! Plan-cache lookups per second: in-process hit, Redis hit, miss (the
//! planner itself). `cargo bench -p capfarm-planner`; the Redis figure
//! needs `CAPFARM_TEST_REDIS_URL` (`bash scripts/redis-test-server.sh start`).

use capfarm_planner::board::{decode_index, is_valid};
use capfarm_planner::{CacheSettings, Command, Intent, Perception, PlanCache, Query};
use std::hint::black_box;
use std::time::Instant;

fn queries() -> Vec<Query> {
    (0..4096)
        .map(decode_index)
        .filter(is_valid)
        .flat_map(|l| {
            [
                Command::Place(1),
                Command::Swap(3),
                Command::AnyMove { swaps: true },
            ]
            .map(|c| Query::new(&l, Perception::Full, c, Intent::Improve))
        })
        .collect()
}

fn rate(cache: &PlanCache, qs: &[Query], rounds: usize) -> f64 {
    let t = Instant::now();
    for _ in 0..rounds {
        for q in qs {
            black_box(cache.candidates(black_box(q)));
        }
    }
    (rounds * qs.len()) as f64 / t.elapsed().as_secs_f64()
}

fn main() {
    let qs = queries();
    let local = PlanCache::in_process(1 << 17);
    rate(&local, &qs, 1);
    println!("in-process hit: {:>12.0} lookups/s", rate(&local, &qs, 50));
    let off = PlanCache::in_process(0);
    println!("miss (planner): {:>12.0} lookups/s", rate(&off, &qs, 5));
    match std::env::var("CAPFARM_TEST_REDIS_URL") {
        Ok(url) => {
            let ns = format!("bench-{}", std::process::id());
            let settings = CacheSettings {
                redis_url: Some(url),
                local_capacity: 0,
            };
            let redis =
                capfarm_plan_redis::connect(&settings, &ns).unwrap_or_else(|e| panic!("{e}"));
            rate(&redis, &qs, 1);
            let s = redis.stats();
            let r = rate(&redis, &qs, 1);
            let hits = redis.stats().redis_hits - s.redis_hits;
            println!("Redis hit:      {r:>12.0} lookups/s  ({hits} of {} were Redis hits; one MGET of the query's family each)", qs.len());
            let shared = capfarm_plan_redis::connect(
                &CacheSettings {
                    local_capacity: 1 << 17,
                    ..settings
                },
                &ns,
            )
            .unwrap();
            let t = Instant::now();
            for q in &qs {
                black_box(shared.candidates(q));
            }
            let s = shared.stats();
            println!(
                "cold process, Redis warm, local tier on: {:>12.0} lookups/s ({} Redis hits, {} local hits)",
                qs.len() as f64 / t.elapsed().as_secs_f64(),
                s.redis_hits,
                s.local_hits
            );
        }
        Err(_) => println!("Redis hit: skipped (CAPFARM_TEST_REDIS_URL unset)"),
    }
}
