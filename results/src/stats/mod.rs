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

/// The SplitMix64 finaliser of `z` (Steele et al. 2014), a bijective 64-bit
/// mixer: the bootstrap's resample seeds and the synthetic files' noise
/// come from it. `rand_xoshiro`'s SplitMix64 computes it (its first output
/// from state `x` is the finaliser of `x + φ`), so it is not written again
/// here; the seeds fed to it are as they always were, so every report
/// keeps its numbers. (The unit seeds of a sweep use the same function,
/// `capfarm_method::seed::splitmix64`, which this crate does not link.)
pub fn mix64(z: u64) -> u64 {
    use rand_xoshiro::rand_core::{RngCore, SeedableRng};
    const PHI: u64 = 0x9E37_79B9_7F4A_7C15;
    rand_xoshiro::SplitMix64::seed_from_u64(z.wrapping_sub(PHI)).next_u64()
}

/// The confidence level of every interval in the reports (95 %).
pub const LEVEL: f64 = 0.95;

#[cfg(test)]
mod tests {
    #[test]
    fn mix64_is_the_splitmix64_finaliser() {
        // rand_xoshiro's reference vector: from state 1477776061723855037
        // the first output is 1985237415132408290.
        let state: u64 = 1_477_776_061_723_855_037;
        assert_eq!(
            super::mix64(state.wrapping_add(0x9E37_79B9_7F4A_7C15)),
            1_985_237_415_132_408_290
        );
        // Bijective: nearby inputs differ.
        assert_ne!(super::mix64(0), super::mix64(1));
    }
}
