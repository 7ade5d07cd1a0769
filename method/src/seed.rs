//! Seed derivation: every unit's randomness comes from (sweep seed,
//! configuration, trial), through a stable mixing function.

/// SplitMix64 finaliser (Steele et al. 2014): a bijective 64-bit mixer.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a of a string: a stable (across builds and platforms) hash.
pub fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The seed of one unit. `config_key` names the configuration by content
/// (init policy, true capabilities, estimator, exploration), not by its
/// position in a grid, so the same configuration in two grid files (e.g.
/// navigation_q and navigation_q_lowprior) sees the same random numbers.
pub fn unit_seed(sweep_seed: u64, config_key: &str, trial: u64) -> u64 {
    splitmix64(splitmix64(splitmix64(sweep_seed) ^ fnv1a(config_key)) ^ trial)
}

/// A derived stream of a seed (e.g. `stream(seed, 1)` for the environment).
pub fn stream(seed: u64, which: u64) -> u64 {
    splitmix64(seed ^ splitmix64(which.wrapping_add(0x5EED)))
}

/// Ids per stream family of the pre-trained tables: table `index` (one of
/// the 2^n combinations, or `random` = 2^n) draws from stream
/// `family · 100 + index` — pre-training's environment (family 1) and
/// agent (2), sampling's environment (3) and behaviour (4), a DQN net's
/// initial weights (5) and minibatches (6). Distinct for every table of up
/// to 6 capabilities (2^6 + 1 = 65 < 100).
pub const TABLE_STREAM_IDS: u64 = 100;

/// The stream of family `family` for pre-trained table `index` (see
/// [`TABLE_STREAM_IDS`]).
///
/// # Panics
/// If `index` ≥ [`TABLE_STREAM_IDS`] (a task with 7 or more capabilities):
/// its streams would be another table's.
pub fn table_stream(seed: u64, family: u64, index: usize) -> u64 {
    assert!(
        (index as u64) < TABLE_STREAM_IDS,
        "table {index}: the seed streams of pre-training serve at most {TABLE_STREAM_IDS} tables (6 capabilities)"
    );
    stream(seed, family * TABLE_STREAM_IDS + index as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_streams_are_the_historical_ids_and_never_collide() {
        // Bit-compatible with the ids pre-training always used.
        assert_eq!(table_stream(9, 2, 5), stream(9, 205));
        assert_eq!(table_stream(9, 1, 64), stream(9, 164));
        let mut ids: Vec<u64> = (1..=6)
            .flat_map(|f| (0..65).map(move |i| f * TABLE_STREAM_IDS + i))
            .collect();
        let n = ids.len();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), n);
        assert!(std::panic::catch_unwind(|| table_stream(9, 1, 100)).is_err());
    }

    #[test]
    fn seeds_differ_by_trial_and_config_and_are_stable() {
        let a = unit_seed(7, "random/11/policy/rlc_policy", 0);
        assert_eq!(a, unit_seed(7, "random/11/policy/rlc_policy", 0));
        assert_ne!(a, unit_seed(7, "random/11/policy/rlc_policy", 1));
        assert_ne!(a, unit_seed(7, "random/10/policy/rlc_policy", 0));
        assert_ne!(a, unit_seed(8, "random/11/policy/rlc_policy", 0));
        // FNV-1a reference value of "a".
        assert_eq!(fnv1a("a"), 0xaf63_dc4c_8601_ec8c);
    }
}
