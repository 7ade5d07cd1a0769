//! A unit of a sweep: trial `trial` of configuration `config`, run with
//! `seed`. The one identity every path to a worker carries: the
//! shared-memory channels (`capfarm-shm`), the Slurm spool and manifest and
//! the Redis queue (`capfarm-cluster`). The seed is derived from (sweep
//! seed, configuration, trial) by `capfarm_method::seed::unit_seed`; this
//! crate only carries it.

/// One unit's identity, as handed to a worker.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct UnitId {
    /// Unit id ([`UnitId::number`]: `config × trials + trial`).
    pub unit: u64,
    /// Configuration id.
    pub config: u32,
    /// Trial.
    pub trial: u32,
    /// The unit's seed (from sweep seed, configuration, trial).
    pub seed: u64,
}

impl UnitId {
    /// The id of trial `trial` of configuration `config` in a grid of
    /// `trials` trials: `config × trials + trial`, the results file's order.
    pub fn number(config: usize, trial: usize, trials: usize) -> u64 {
        (config * trials + trial) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::UnitId;

    #[test]
    fn numbers_follow_the_results_files_order() {
        let trials = 30;
        let ids: Vec<u64> = (0..4)
            .flat_map(|c| (0..trials).map(move |t| UnitId::number(c, t, trials)))
            .collect();
        assert_eq!(ids, (0..4 * trials as u64).collect::<Vec<_>>());
        assert_eq!(UnitId::number(2, 5, 30), 65);
    }
}
