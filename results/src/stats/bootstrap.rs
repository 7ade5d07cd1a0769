//! The stratified bootstrap (Agarwal et al., NeurIPS 2021): resample the
//! runs of every stratum (task) independently, with replacement, keeping
//! each stratum's size; recompute the statistic; the interval is the
//! percentile interval of the resampled statistics.

use rand::Rng;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;

/// A point estimate with its percentile bootstrap interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BootstrapCi {
    /// The statistic on the data as it is.
    pub value: f64,
    /// Lower percentile (`(1 − level)/2`).
    pub ci_low: f64,
    /// Upper percentile (`(1 + level)/2`).
    pub ci_high: f64,
    /// Number of resamples that gave a finite statistic.
    pub resamples: usize,
}

/// The seed of resample `r`: SplitMix64 of the run seed and `r`, so every
/// resample is the same whatever the number of threads.
fn resample_seed(seed: u64, r: usize) -> u64 {
    super::mix64(seed ^ (r as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// Stratified bootstrap of `stat` over `strata` (each resampled on its
/// own), `resamples` times in parallel (rayon), seeded by `seed`: the same
/// inputs and seed give the same interval. `None` where the statistic of
/// the data itself is undefined, a stratum is empty or `resamples` is 0.
pub fn stratified_bootstrap<F>(
    strata: &[Vec<f64>],
    resamples: usize,
    seed: u64,
    level: f64,
    stat: F,
) -> Option<BootstrapCi>
where
    F: Fn(&[Vec<f64>]) -> Option<f64> + Sync,
{
    if resamples == 0 || strata.iter().any(|s| s.is_empty()) {
        return None;
    }
    let value = stat(strata)?;
    let mut stats: Vec<f64> = (0..resamples)
        .into_par_iter()
        .map(|r| {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(resample_seed(seed, r));
            let sample: Vec<Vec<f64>> = strata
                .iter()
                .map(|s| {
                    (0..s.len())
                        .map(|_| s[rng.random_range(0..s.len())])
                        .collect()
                })
                .collect();
            stat(&sample).unwrap_or(f64::NAN)
        })
        .collect();
    stats.retain(|v| v.is_finite());
    if stats.is_empty() {
        return None;
    }
    stats.sort_unstable_by(f64::total_cmp);
    Some(BootstrapCi {
        value,
        ci_low: percentile(&stats, (1.0 - level) / 2.0),
        ci_high: percentile(&stats, (1.0 + level) / 2.0),
        resamples: stats.len(),
    })
}

/// The `q` quantile of sorted values, linear interpolation between order
/// statistics (NumPy's default).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}
