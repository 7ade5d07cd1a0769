//! The two-tier plan cache: in-process (bounded, sharded) in front of an
//! optional shared tier (Redis, in the `capfarm-plan-redis` crate) used by
//! every process of a sweep. It stores candidate lists, never choices, so
//! results do not depend on it.

use crate::codec::{self, RejectedValue};
use crate::plan::{compute, Plan, Query};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};

/// A candidate list, shared.
pub type Candidates = Arc<[Plan]>;

const SHARDS: usize = 16;

/// Plan-cache settings (the grid file's `[plan_cache]` table, overridden
/// by `--plan-cache URL`). They never change results, only speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CacheSettings {
    /// `redis://[user:password@]host:port/db`; absent or empty: no Redis.
    #[serde(default)]
    pub redis_url: Option<String>,
    /// Entries of the in-process tier; 0 turns it off (every lookup then
    /// goes to Redis or the planner: for measurements).
    pub local_capacity: usize,
}

/// Lookup statistics; add those of several workers with [`merge`](Self::merge).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CacheStats {
    /// Lookups answered by the in-process tier.
    pub local_hits: u64,
    /// Lookups answered by Redis (after validation).
    pub redis_hits: u64,
    /// Lookups the planner had to compute.
    pub misses: u64,
    /// Redis values discarded as invalid (then recomputed and overwritten).
    pub rejected: u64,
}

impl CacheStats {
    /// Adds `other` into `self`.
    pub fn merge(&mut self, other: &CacheStats) {
        self.local_hits += other.local_hits;
        self.redis_hits += other.redis_hits;
        self.misses += other.misses;
        self.rejected += other.rejected;
    }

    /// All lookups.
    pub fn lookups(&self) -> u64 {
        self.local_hits + self.redis_hits + self.misses
    }
}

/// `N lookups: N in-process hits (x %), N Redis hits (x %), N planned
/// (x %); N bad Redis entries rejected`, the shares with the formatter's
/// precision (one decimal unless asked, e.g. `{:.3}`).
impl std::fmt::Display for CacheStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let d = f.precision().unwrap_or(1);
        let pct = |v: u64| 100.0 * v as f64 / self.lookups().max(1) as f64;
        write!(
            f,
            "{} lookups: {} in-process hits ({:.d$} %), {} Redis hits ({:.d$} %), {} planned ({:.d$} %); {} bad Redis entries rejected",
            self.lookups(),
            self.local_hits,
            pct(self.local_hits),
            self.redis_hits,
            pct(self.redis_hits),
            self.misses,
            pct(self.misses),
            self.rejected
        )
    }
}

#[derive(Default)]
struct Counters {
    local_hits: AtomicU64,
    redis_hits: AtomicU64,
    misses: AtomicU64,
    rejected: AtomicU64,
}

/// A tier shared between processes, behind the in-process one: the plan
/// cache's only I/O, implemented outside this crate (`capfarm-plan-redis`)
/// so that the planner, the tasks and the method link no I/O. Values are
/// [`codec`](crate::encode_value)-encoded candidate lists keyed by
/// [`Query::code`]; whatever a tier returns is verified against the planner
/// before use, so a tier can make lookups faster, never results different.
pub trait SharedTier: Send {
    /// The values stored for `codes`, in order (`None`: absent); `None`
    /// overall when the tier is unavailable.
    fn get_many(&mut self, codes: &[u32]) -> Option<Vec<Option<Vec<u8>>>>;
    /// Stores the values; `false` when the tier is unavailable.
    fn put_many(&mut self, entries: &[(u32, Vec<u8>)]) -> bool;
    /// Where the tier is, fit for output (no password).
    fn describe(&self) -> String;
}

/// The plan cache. Cheap to share behind an `Arc`; safe across threads.
pub struct PlanCache {
    shards: Vec<Mutex<HashMap<u32, Candidates>>>,
    per_shard: usize,
    shared: Option<Mutex<Box<dyn SharedTier>>>,
    counters: Counters,
}

impl std::fmt::Debug for PlanCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlanCache")
            .field("local_capacity", &(self.per_shard * SHARDS))
            .field("shared", &self.shared_tier())
            .field("stats", &self.stats())
            .finish()
    }
}

impl PlanCache {
    /// The default: in-process tier only, `capacity` entries (0: no cache).
    pub fn in_process(capacity: usize) -> Self {
        PlanCache {
            shards: (0..SHARDS).map(|_| Mutex::new(HashMap::new())).collect(),
            per_shard: capacity.div_ceil(SHARDS),
            shared: None,
            counters: Counters::default(),
        }
    }

    /// An in-process tier of `capacity` entries in front of `tier`.
    pub fn with_shared(capacity: usize, tier: Box<dyn SharedTier>) -> Self {
        PlanCache {
            shared: Some(Mutex::new(tier)),
            ..Self::in_process(capacity)
        }
    }

    /// Where the shared tier is (no password), if there is one.
    pub fn shared_tier(&self) -> Option<String> {
        self.shared.as_ref().map(|r| lock(r).describe())
    }

    /// The statistics so far.
    pub fn stats(&self) -> CacheStats {
        let c = &self.counters;
        CacheStats {
            local_hits: c.local_hits.load(Relaxed),
            redis_hits: c.redis_hits.load(Relaxed),
            misses: c.misses.load(Relaxed),
            rejected: c.rejected.load(Relaxed),
        }
    }

    /// Empties the in-process tier (statistics are kept).
    pub fn clear_local(&self) {
        for s in &self.shards {
            lock(s).clear();
        }
    }

    /// The candidates for `q`: exactly [`compute`]`(q)`, from whichever tier
    /// has it. On an in-process miss with a shared tier, the whole family
    /// of `q` is fetched in one request; absent or invalid entries are
    /// computed and written back in one more.
    pub fn candidates(&self, q: &Query) -> Candidates {
        let code = q.code();
        if let Some(c) = self.local_get(code) {
            self.counters.local_hits.fetch_add(1, Relaxed);
            return c;
        }
        let found = match &self.shared {
            Some(r) => self.lookup_shared(&mut **lock(r), q),
            None => None,
        };
        found.unwrap_or_else(|| {
            self.counters.misses.fetch_add(1, Relaxed);
            let c: Candidates = compute(q).into();
            self.local_put(code, c.clone());
            c
        })
    }

    /// Looks `q`'s family up in the shared tier, fills the local tier,
    /// repairs what is missing or bad; `None` when `q` itself was not a
    /// valid hit.
    fn lookup_shared(&self, r: &mut dyn SharedTier, q: &Query) -> Option<Candidates> {
        let family = q.family();
        let codes: Vec<u32> = family.iter().map(Query::code).collect();
        let values = r.get_many(&codes)?;
        let mut writes = Vec::new();
        let mut hit = None;
        for ((fq, &code), value) in family.iter().zip(&codes).zip(values) {
            let valid = value.and_then(|bytes| match verify(fq, &bytes) {
                Ok(plans) => Some(plans),
                Err(why) => {
                    self.counters.rejected.fetch_add(1, Relaxed);
                    tracing::debug!(code, %why, "plan cache: rejected a shared-tier entry");
                    None
                }
            });
            let is_q = code == q.code();
            let plans: Candidates = match valid {
                Some(p) => {
                    if is_q {
                        self.counters.redis_hits.fetch_add(1, Relaxed);
                    }
                    p.into()
                }
                None => {
                    if is_q {
                        self.counters.misses.fetch_add(1, Relaxed);
                    }
                    let p = compute(fq);
                    writes.push((code, codec::encode(&p)));
                    p.into()
                }
            };
            self.local_put(code, plans.clone());
            if is_q {
                hit = Some(plans);
            }
        }
        r.put_many(&writes);
        hit
    }

    fn local_get(&self, code: u32) -> Option<Candidates> {
        if self.per_shard == 0 {
            return None;
        }
        lock(&self.shards[shard(code)]).get(&code).cloned()
    }

    fn local_put(&self, code: u32, c: Candidates) {
        if self.per_shard == 0 {
            return;
        }
        let mut s = lock(&self.shards[shard(code)]);
        if s.len() >= self.per_shard && !s.contains_key(&code) {
            // Bounded: drop an arbitrary entry (the key space is small,
            // 4096 layouts × 2 views × 16 questions, so this is rare).
            if let Some(&k) = s.keys().next() {
                s.remove(&k);
            }
        }
        s.insert(code, c);
    }
}

/// Accepts a value read from Redis only if it is exactly what the planner
/// answers for `q`: decoded, then compared with [`compute`]`(q)`. A value
/// from outside is never trusted: a well-formed but incomplete list (one
/// plan of several, or none) would change which move the seeded RNG picks,
/// so checking each plan alone is not enough (docs/reliability.md). Every
/// Redis value is checked once per process, on its first use; afterwards
/// it lives in the in-process tier, so stages (coordinator) and units
/// (workers) only ever see verified candidates. Cost: one planning
/// (≈ 1.5 µs) per fetched entry, next to the ≈ 56 µs `MGET` round trip
/// that brought its family (docs/manipulation.md).
fn verify(q: &Query, bytes: &[u8]) -> Result<Vec<Plan>, RejectedValue> {
    let plans = codec::decode(bytes)?;
    let want = compute(q);
    if plans != want {
        return Err(RejectedValue::NotThePlannersAnswer {
            stored: plans.len(),
            want: want.len(),
        });
    }
    Ok(plans)
}

#[inline]
fn shard(code: u32) -> usize {
    (code.wrapping_mul(0x9E37_79B9) >> 28) as usize % SHARDS
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::{Perception, BLUE, RED};
    use crate::plan::{Command, Intent};

    #[test]
    fn in_process_counts_hits_and_misses() {
        let cache = PlanCache::in_process(1024);
        let q = Query::new(
            &[RED, 0, 0, BLUE, 0, 0],
            Perception::Full,
            Command::Place(RED),
            Intent::Improve,
        );
        let a = cache.candidates(&q);
        let b = cache.candidates(&q);
        assert_eq!(a, b);
        assert_eq!(*a, *compute(&q));
        assert_eq!(
            cache.stats(),
            CacheStats {
                local_hits: 1,
                misses: 1,
                ..Default::default()
            }
        );
    }

    #[test]
    fn capacity_bounds_the_local_tier() {
        let cache = PlanCache::in_process(16);
        for code in 0..4096 {
            let l = crate::board::decode_index(code);
            cache.candidates(&Query::new(
                &l,
                Perception::Full,
                Command::Place(RED),
                Intent::Improve,
            ));
        }
        let held: usize = cache.shards.iter().map(|s| lock(s).len()).sum();
        assert!(held <= 16, "{held}");
        let off = PlanCache::in_process(0);
        let q = Query::new(
            &[0; 6],
            Perception::Full,
            Command::Place(RED),
            Intent::Improve,
        );
        off.candidates(&q);
        off.candidates(&q);
        assert_eq!(off.stats().misses, 2);
    }
}
