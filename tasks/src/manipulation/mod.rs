//! The collaborative manipulation task (thesis §5.3).
//!
//! Robot and human sort two red, two orange and two blue objects onto a
//! 2×3 board, taking turns; a greedy motion planner (crate
//! `capfarm-planner`, cached in-process or in Redis) turns every
//! high-level command into a concrete move. Capabilities `c_green` (bit 0)
//! and `c_swap` (bit 1). Every choice the thesis leaves open is written
//! down in `docs/manipulation.md`.

mod env;
mod params;

pub use capfarm_planner::board::{
    goal_layouts, index as layout_index, l_e, Layout, BLUE, EMPTY, ORANGE, RED,
};
pub use capfarm_planner::{CacheSettings, CacheStats, Perception, PlanCache};
pub use env::{ActionKind, ManipulationEnv, ACTION_NAMES, CAPABILITY_NAMES, C_GREEN, C_SWAP};
pub use params::{ManipulationParams, Rewards};
