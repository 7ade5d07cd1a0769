//! The plan cache's shared tier in Redis (thesis §5.3.3): one key per
//! motion-planning query, namespaced by planner version and task, shared by
//! every process of a sweep. This is the plan cache's only I/O; it lives
//! apart from `capfarm-planner` so that the planner, the tasks and the
//! method link no Redis client (docs/architecture.md).
//!
//! [`connect`] builds a [`PlanCache`] with an in-process tier in front of
//! Redis. Every value read from Redis is checked against the planner before
//! use (`capfarm_planner::PlanCache`), so a poisoned or stale Redis costs
//! time, never a different result.

mod error;
pub mod server;
mod tier;
mod url;

pub use error::{CacheError, ServerError};
pub use server::PrivateRedis;
pub use url::redact as redact_url;
pub use url::{check as check_url, split_password, with_password};

use capfarm_planner::{CacheSettings, PlanCache, Query, PLANNER_VERSION};

/// Builds the cache of `settings`; with a Redis URL, connects now and fails
/// with a one-line error (password redacted) when it cannot. `namespace`
/// (the task name) separates tasks sharing one Redis.
pub fn connect(settings: &CacheSettings, namespace: &str) -> Result<PlanCache, CacheError> {
    match settings.redis_url.as_deref().filter(|u| !u.is_empty()) {
        Some(url) => Ok(PlanCache::with_shared(
            settings.local_capacity,
            Box::new(tier::RedisTier::connect(url, namespace)?),
        )),
        None => Ok(PlanCache::in_process(settings.local_capacity)),
    }
}

/// The Redis key under which `q`'s candidates are stored for task
/// `namespace` (for tools and tests that inspect the shared tier).
pub fn redis_key(namespace: &str, q: &Query) -> String {
    format!("{}{:08x}", key_prefix(namespace), q.code())
}

fn key_prefix(namespace: &str) -> String {
    format!("capfarm:plan:v{PLANNER_VERSION}:{namespace}:")
}
