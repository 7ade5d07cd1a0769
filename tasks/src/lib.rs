//! The collaborative tasks of the thesis (ch. 5), each behind one contract.
//!
//! Every task speaks Gymnasium's `reset(seed)` / `step(action)` and returns
//! an observation, a reward, and the `terminated` / `truncated` flags. The
//! observation of a tabular task is a state index in `0..n_states()`.
//!
//! Capabilities are bit masks: bit `i` of a mask is capability `i` in the
//! order of [`Env::capability_names`]. A capability *combination* `k` (the
//! Label Powerset class of thesis §4.4) is such a mask, `0..2^n`.

pub mod action_table;
pub mod env;
pub mod error;
pub mod manipulation;
pub mod navigation;
pub mod ranges;
pub mod scavenger;
pub mod task_def;

pub use env::{Collaboration, DistanceStatus, Env, Step};
pub use error::ParamError;
pub use task_def::TaskDef;
