//! The manipulation task's greedy motion planner and its plan cache
//! (thesis §5.3.3).
//!
//! * [`board`]: the 2×3 board, colours, goal layouts, `L_e` (§5.3.2).
//! * [`plan`]: a [`Query`] (layout as perceived, command, intent) → every
//!   equally good concrete move ([`plan::compute`]).
//! * [`PlanCache`]: the same answers from an in-process tier and, when a
//!   `redis://` URL is given, a Redis tier shared by all processes.
//!
//! The planner returns *candidates*; the caller picks one with its own
//! seeded RNG. Results are therefore identical with the cache off, in
//! process, or in Redis.

pub mod board;
mod cache;
mod codec;
mod error;
pub mod plan;
mod redis_tier;
mod url;

pub use board::{Layout, Perception};
pub use cache::{CacheSettings, CacheStats, Candidates, PlanCache};
pub use codec::{decode as decode_value, encode as encode_value};
pub use error::CacheError;
pub use plan::{Command, Intent, Move, Plan, Query, PLANNER_VERSION};
pub use url::redact as redact_url;
pub use url::{split_password, with_password};

/// The Redis key under which `q`'s candidates are stored for task
/// `namespace` (for tools and tests that inspect the shared tier).
pub fn redis_key(namespace: &str, q: &Query) -> String {
    format!(
        "capfarm:plan:v{PLANNER_VERSION}:{namespace}:{:08x}",
        q.code()
    )
}
