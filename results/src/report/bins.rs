//! Which episodes of a trial make up each of the file's `K` learning
//! intervals, for the reduction of the per-episode datasets (`return`,
//! `steps`, `belief`) in [`mod@super::load`] (docs/reports.md, "Reading the
//! file"):
//!
//! * Q-learning: by episode. Interval `i` of a trial with `E` episodes
//!   holds episodes `[⌊i·E/K⌋, ⌊(i+1)·E/K⌋)` (thesis §5.2.3, Fig. 5.4:
//!   "x = 0 denotes the initial 5 %"; `method::metrics::interval_range`).
//! * DQN: by steps, as the trainer stores the label metrics (docs/dqn.md,
//!   "Intervals are formed by steps"; `dqn::trial::interval_means_by_steps`):
//!   episode `e`, whose last step is step `t_e` (1-based) of the trial's
//!   `T`, belongs to interval `min(⌊K·(t_e − 1)/T⌋, K − 1)`. `T` is the
//!   step budget, which a DQN file stores as its root `episodes`
//!   (docs/results.md), and which every trial takes whole (the budget cuts
//!   its last episode): a done trial whose steps sum to anything else is a
//!   damaged file.
//!
//! Either way an interval is a run of consecutive episodes (end steps grow
//! with `e`), given as `K + 1` boundaries: interval `i` is episodes
//! `bounds[i]..bounds[i + 1]`, empty (its means NaN) where no episode of
//! the trial ends in it.

use crate::store::{ConfigMeta, ResultsFile, StoreError};

/// The `algorithm` of DQN configurations (`docs/results.md`).
pub const DQN: &str = "dqn";

/// The boundaries of `k` intervals of `n` episodes, by episode.
pub fn by_episode(n: usize, k: usize) -> Vec<usize> {
    (0..=k).map(|i| i * n / k).collect()
}

/// The boundaries of `k` intervals by steps, fed the episodes' step counts
/// in order, a block at a time.
#[derive(Clone, Debug)]
pub struct StepBins {
    total: u64,
    ended: u64,
    counts: Vec<usize>,
}

impl StepBins {
    /// `k` (at least 1) intervals of a trial of `total` steps.
    pub fn new(k: usize, total: u64) -> Self {
        StepBins {
            total,
            ended: 0,
            counts: vec![0; k.max(1)],
        }
    }

    /// The next episodes, `steps[j]` steps each.
    pub fn push(&mut self, steps: &[u32]) {
        let k = self.counts.len() as u128;
        for &s in steps {
            self.ended += u64::from(s);
            let i = (k * u128::from(self.ended.saturating_sub(1)) / u128::from(self.total.max(1)))
                .min(k - 1);
            self.counts[i as usize] += 1;
        }
    }

    /// Steps of the episodes pushed so far.
    pub fn steps(&self) -> u64 {
        self.ended
    }

    /// The `k + 1` boundaries.
    pub fn bounds(&self) -> Vec<usize> {
        let mut b = Vec::with_capacity(self.counts.len() + 1);
        b.push(0);
        for c in &self.counts {
            b.push(b[b.len() - 1] + c);
        }
        b
    }
}

/// Per trial of configuration `meta`, the boundaries of its `k` intervals
/// (`None` for a trial not done); `episodes[t]` is trial `t`'s episode
/// count. A DQN trial's `steps` are read in blocks of about `block_bytes`.
pub(crate) fn trial_bounds(
    f: &ResultsFile,
    meta: &ConfigMeta,
    done: &[bool],
    episodes: &[usize],
    k: usize,
    block_bytes: usize,
) -> Result<Vec<Option<Vec<usize>>>, StoreError> {
    let dqn = meta.algorithm == DQN;
    let total = f.header().episodes as u64;
    let ce = f.chunk_layout().series_chunk.max(1);
    let be = (block_bytes / 4).max(1).div_ceil(ce) * ce;
    (0..done.len())
        .map(|t| {
            if !done[t] {
                return Ok(None);
            }
            let n = episodes[t];
            if !dqn {
                return Ok(Some(by_episode(n, k)));
            }
            let mut bins = StepBins::new(k, total);
            for e0 in (0..n).step_by(be) {
                bins.push(&f.steps_block(meta.id, t, e0..(e0 + be).min(n))?);
            }
            if bins.steps() != total {
                return Err(StoreError::Layout {
                    path: f.path().into(),
                    what: format!(
                        "/configs/{:04}/steps, trial {t}: its {n} episodes take {} steps, but a DQN trial takes its whole step budget, the root `episodes` ({total})",
                        meta.id,
                        bins.steps()
                    ),
                });
            }
            Ok(Some(bins.bounds()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_bins_are_the_trainers_intervals() {
        // The trainer's own example (dqn::trial tests): 100 steps, 4
        // intervals; episodes ending at steps 10, 25 (interval 0), 26 (1),
        // 90, 100 (3); interval 2 empty.
        let mut b = StepBins::new(4, 100);
        b.push(&[10, 15]);
        b.push(&[1, 64, 10]);
        assert_eq!(b.steps(), 100);
        assert_eq!(b.bounds(), vec![0, 2, 3, 3, 5]);
        assert_eq!(by_episode(5, 4), vec![0, 1, 2, 3, 5]);
    }
}
