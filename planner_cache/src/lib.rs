//! The manipulation task's greedy motion planner and its plan cache
//! (thesis §5.3.3).
//!
//! * [`board`]: the 2×3 board, colours, goal layouts, `L_e` (§5.3.2).
//! * [`plan`]: a [`Query`] (layout as perceived, command, intent) → every
//!   equally good concrete move ([`plan::compute`]).
//! * [`PlanCache`]: the same answers from an in-process tier and, when one
//!   is given, a [`SharedTier`] used by all processes (Redis: the
//!   `capfarm-plan-redis` crate; this one links no I/O).
//!
//! The planner returns *candidates*; the caller picks one with its own
//! seeded RNG. Results are therefore identical with the cache off, in
//! process, or in Redis.

pub mod board;
mod cache;
mod codec;
pub mod plan;

pub use board::{Layout, Perception};
pub use cache::{CacheSettings, CacheStats, Candidates, PlanCache, SharedTier};
pub use codec::{decode as decode_value, encode as encode_value, RejectedValue};
pub use plan::{Command, Intent, Move, Plan, Query, PLANNER_VERSION};
