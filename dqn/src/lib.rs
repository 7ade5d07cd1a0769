//! The thesis's DQN (§2.3, §4.5, §5.2.2, §5.3.6) on libtorch through `tch`,
//! with Stable-Baselines3's algorithm and defaults where the thesis is
//! silent (docs/dqn.md):
//!
//! * [`params`] — hyperparameters ([`DqnParams`], SB3 names), the network's
//!   shape, the deployment parameters;
//! * [`net`] — the MLP over one-hot features and its flat weight layout;
//! * [`adam`] — clipping and Adam (torch's defaults) on owned tensors;
//! * [`learn`] — the learner, top to bottom: replay buffer, ε schedule, TD
//!   target, Huber loss, Adam, clipping, target sync;
//! * [`mod@pretrain`] — pre-training of one policy and the Q-table of every
//!   state in one batched forward pass;
//! * [`trial`] — one deployment trial with capability estimation and
//!   capability-guided exploration (the method crate's).
//!
//! Every computation is single-threaded ([`pretrain::single_threaded`]).

pub mod adam;
pub mod learn;
pub mod net;
pub mod params;
pub mod pretrain;
pub mod trial;

pub use params::{DqnDeployParams, DqnParams, DqnTrialSpec, NetShape, Precision};
pub use pretrain::{pretrain, pretrain_with, q_table, Pretrained};
pub use tch;
pub use trial::run_trial;
