//! Statistics of the reports: Student t intervals of a mean, Welch
//! intervals of a difference of means, the interquartile mean, the
//! stratified bootstrap and the probability of improvement (rliable,
//! Agarwal et al., NeurIPS 2021), and the grouping arithmetic.
//!
//! Quantiles come from `statrs`; nothing here is a hand-written table.

pub mod bootstrap;
pub mod group;
pub mod iqm;
pub mod poi;
pub mod t;
pub mod welch;

pub use bootstrap::{stratified_bootstrap, BootstrapCi};
pub use group::per_trial_group_means;
pub use iqm::iqm;
pub use poi::probability_of_improvement;
pub use t::{mean_ci, t_quantile, Estimate};
pub use welch::{welch_diff, Difference};

/// The confidence level of every interval in the reports (95 %).
pub const LEVEL: f64 = 0.95;
