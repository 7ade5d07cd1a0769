//! The method of thesis chapter 4, free of I/O.
//!
//! * [`qlearning`] — tabular Q-learning and the softmax policy (eq. 2.16);
//! * [`pretrain`] — the `2^n + 1` pre-trainings and the sampling of
//!   `P(a|k)` (eq. 4.4) and `P(s|k)` (eq. 4.7);
//! * [`tables`] — the pre-trained tables as one flat block of `f32`, owned
//!   or borrowed (the worker borrows them from shared memory);
//! * [`estimation`] — EST-Action (eq. 4.3), EST-State-Policy (eq. 4.6),
//!   EST-Policy (eq. 4.10) and beliefs (eqs. 4.11, 4.12), Algorithm 2;
//! * [`exploration`] — RL, RLC, RLC-Policy, Algorithm 3;
//! * [`identifiability`] — how far apart the pre-trained tables put the
//!   combinations in the states a deployed agent visits (docs/manipulation.md);
//! * [`metrics`] — Accuracy, Precision, Recall, Hamming loss (eqs. 5.1–5.4);
//! * [`trial`] — one deployment trial, top to bottom.
//!
//! Capability combinations are bit masks (bit `i` = capability `i`).

pub mod estimation;
pub mod exploration;
pub mod identifiability;
pub mod metrics;
pub mod params;
pub mod pretrain;
pub mod qlearning;
pub mod qtable;
pub mod seed;
pub mod tables;
pub mod trial;

pub use params::{
    BeliefPolicy, DeployParams, Estimator, Exploration, InitPolicy, KappaDecay, PretrainActions,
    PretrainParams, RandomCapabilities, SamplingParams, TrialSpec,
};
pub use tables::{PolicyTables, TablesError, TablesView};
pub use trial::{run_trial, TrialOutput};
