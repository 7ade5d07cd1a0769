//! `capfarm-plan-probe URL NAMESPACE FROM TO`: asks the plan cache for
//! every family of layouts `FROM..TO` (full perception) and prints the
//! statistics and a digest of the answers, one line. Used by the
//! two-process test and handy to inspect a shared Redis.

use capfarm_planner::board::decode_index;
use capfarm_planner::{CacheSettings, Command, Intent, Perception, Query};
use std::hash::{Hash, Hasher};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 4 {
        eprintln!("usage: capfarm-plan-probe URL NAMESPACE FROM TO");
        std::process::exit(2);
    }
    let (Ok(from), Ok(to)) = (args[2].parse::<usize>(), args[3].parse::<usize>()) else {
        eprintln!("capfarm-plan-probe: FROM and TO must be layout indices 0..=4096");
        std::process::exit(2);
    };
    let settings = CacheSettings {
        redis_url: Some(args[0].clone()),
        local_capacity: 1 << 17,
    };
    let cache = match capfarm_plan_redis::connect(&settings, &args[1]) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for code in from..to.min(4096) {
        let q = Query::new(
            &decode_index(code),
            Perception::Full,
            Command::Place(1),
            Intent::Improve,
        );
        for fq in q.family() {
            cache.candidates(&fq).hash(&mut h);
        }
    }
    let s = cache.stats();
    println!(
        "local_hits={} redis_hits={} misses={} rejected={} digest={:016x}",
        s.local_hits,
        s.redis_hits,
        s.misses,
        s.rejected,
        h.finish()
    );
}
