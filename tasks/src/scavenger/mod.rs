//! The collaborative Scavenger Hunt (thesis §5.4), in simulation.
//!
//! The robot leads a person through six rooms and, in every room, decides
//! for each object not found yet whether it is there: by asking the person and
//! accepting or rejecting the answer, or by scanning itself (`inform`).
//! Capabilities `c_fast` (bit 0), `c_color` (bit 1), `c_sight` (bit 2) and
//! `c_sound` (bit 3). Every modelling choice the thesis leaves open is
//! written down in `docs/scavenger.md`.

mod env;
mod params;

pub use crate::env::DistanceStatus;
pub use env::{
    Answer, ScavengerEnv, ACCEPT, ACTION_NAMES, ASK, CAPABILITY_NAMES, C_COLOR, C_FAST, C_SIGHT,
    C_SOUND, DRIVE_FAST, DRIVE_SLOW, INFORM, OBJECT_NAMES, REJECT,
};
pub use params::{Placement, Rewards, ScavengerParams};
