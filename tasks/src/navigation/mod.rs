//! The collaborative navigation task (thesis §4.5.1, §5.2).
//!
//! The robot leads a person over a waypoint graph from a fixed start to a
//! goal; two doors are shortcuts that only the person can open. Capabilities
//! `c_fast` (bit 0) and `c_open` (bit 1). Every modelling choice the thesis
//! leaves open is written down in `docs/tasks.md`.

mod env;
mod map;
mod params;

pub use crate::env::DistanceStatus;
pub use env::{NavigationEnv, ACTION_NAMES, CAPABILITY_NAMES, OPEN_DOOR};
pub use map::{Direction, MapError, NavigationMap, Node, NodeTable};
pub use params::{NavigationParams, Rewards};
