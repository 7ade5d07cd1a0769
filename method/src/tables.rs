//! The pre-trained tables, as one flat block of `f32`.
//!
//! Block layout (`K = 2^n` combinations, `S` states, `A` actions):
//!
//! | part | shape | what |
//! |---|---|---|
//! | `q` | `[K+1][S][A]` | pre-trained Q-tables; index `K` is `random` |
//! | `log_policy` | `[S][A][K]` | `log π*(a|s,k)` at the deployment τ (eq. 2.16) |
//! | `log_p_action` | `[A][K]` | `log P(a|k)` (eq. 4.4, smoothed) |
//! | `log_p_state` | `[S][K]` | `log P(s|k)` (eq. 4.7, smoothed) |
//!
//! The combination index is innermost in the estimation tables, so one step
//! of estimation reads `K` contiguous values. A worker borrows the block
//! straight from shared memory as a [`TablesView`].

use serde::{Deserialize, Serialize};

/// A table block, or the sampling counts that fill it, of the wrong size
/// for its dimensions.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TablesError {
    /// The block's length is not [`TableDims::block_len`].
    #[error("table block holds {have} values, its dimensions need {need}")]
    BlockLength {
        /// Values in the block.
        have: usize,
        /// Values the dimensions need.
        need: usize,
    },
    /// The sampling counts are not `K·A` action and `K·S` state entries.
    #[error(
        "sampling counts hold {actions} action and {states} state entries, the tables need {need_actions} and {need_states}"
    )]
    CountsLength {
        /// Action entries given.
        actions: usize,
        /// State entries given.
        states: usize,
        /// Action entries needed, `K·A`.
        need_actions: usize,
        /// State entries needed, `K·S`.
        need_states: usize,
    },
}

/// The dimensions of a table block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TableDims {
    /// `|S|`.
    pub n_states: usize,
    /// `|A|`.
    pub n_actions: usize,
    /// `n`; there are `2^n` combinations.
    pub n_caps: usize,
}

impl TableDims {
    /// The dimensions of `env`'s tables: its states, actions and
    /// capabilities.
    pub fn of_env<E: capfarm_tasks::Env + ?Sized>(env: &E) -> Self {
        TableDims {
            n_states: env.n_states(),
            n_actions: env.n_actions(),
            n_caps: env.n_capabilities(),
        }
    }
    /// `K = 2^n`.
    pub fn n_combinations(&self) -> usize {
        1 << self.n_caps
    }
    /// Length of one Q-table, `S·A`.
    pub fn q_len(&self) -> usize {
        self.n_states * self.n_actions
    }
    fn offsets(&self) -> [usize; 5] {
        let (s, a, k) = (self.n_states, self.n_actions, self.n_combinations());
        let q = (k + 1) * s * a;
        let lp = q + s * a * k;
        let la = lp + a * k;
        let ls = la + s * k;
        [0, q, lp, la, ls]
    }
    /// Total number of `f32` in a block.
    pub fn block_len(&self) -> usize {
        self.offsets()[4]
    }

    fn check_len(&self, len: usize) -> Result<(), TablesError> {
        if len != self.block_len() {
            return Err(TablesError::BlockLength {
                have: len,
                need: self.block_len(),
            });
        }
        Ok(())
    }

    /// Splits a writable block into its four parts, in layout order
    /// (`q`, `log_policy`, `log_p_action`, `log_p_state`); fails if its
    /// length does not match.
    pub fn split_mut<'b>(&self, block: &'b mut [f32]) -> Result<[&'b mut [f32]; 4], TablesError> {
        self.check_len(block.len())?;
        let o = self.offsets();
        let (q, rest) = block.split_at_mut(o[1]);
        let (lp, rest) = rest.split_at_mut(o[2] - o[1]);
        let (la, ls) = rest.split_at_mut(o[3] - o[2]);
        Ok([q, lp, la, ls])
    }
}

/// Borrowed tables: what the deployment loop reads.
#[derive(Debug, Clone, Copy)]
pub struct TablesView<'a> {
    /// Dimensions.
    pub dims: TableDims,
    /// `[K+1][S][A]` Q-tables.
    pub q: &'a [f32],
    /// `[S][A][K]` log-policies.
    pub log_policy: &'a [f32],
    /// `[A][K]` log action distributions.
    pub log_p_action: &'a [f32],
    /// `[S][K]` log state distributions.
    pub log_p_state: &'a [f32],
}

impl<'a> TablesView<'a> {
    /// Splits a block; fails if its length does not match `dims`.
    pub fn new(dims: TableDims, block: &'a [f32]) -> Result<Self, TablesError> {
        dims.check_len(block.len())?;
        let o = dims.offsets();
        Ok(TablesView {
            dims,
            q: &block[o[0]..o[1]],
            log_policy: &block[o[1]..o[2]],
            log_p_action: &block[o[2]..o[3]],
            log_p_state: &block[o[3]..o[4]],
        })
    }

    /// The Q-table of policy `index` (`k`, or `K` for random).
    pub fn q_table(&self, index: usize) -> &'a [f32] {
        let n = self.dims.q_len();
        &self.q[index * n..(index + 1) * n]
    }
}

/// Owned tables in one block.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyTables {
    /// Dimensions.
    pub dims: TableDims,
    /// The block (see the module docs for the layout).
    pub block: Vec<f32>,
}

impl PolicyTables {
    /// Assembles a block from its parts (each in the layout above).
    pub fn from_parts(
        dims: TableDims,
        q: &[f32],
        log_policy: &[f32],
        log_p_action: &[f32],
        log_p_state: &[f32],
    ) -> Result<Self, TablesError> {
        let mut block = Vec::with_capacity(dims.block_len());
        for part in [q, log_policy, log_p_action, log_p_state] {
            block.extend_from_slice(part);
        }
        TablesView::new(dims, &block)?;
        Ok(PolicyTables { dims, block })
    }

    /// Borrows the tables.
    pub fn view(&self) -> TablesView<'_> {
        TablesView::new(self.dims, &self.block).expect("length checked at construction")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pretrain::{fill_tables, SampleCounts};

    #[test]
    fn blocks_and_counts_of_the_wrong_size_are_refused_with_both_sizes() {
        // S = 2, A = 3, n = 1: K = 2; q 3·2·3, log π 2·3·2, P(a) 3·2, P(s) 2·2.
        let dims = TableDims {
            n_states: 2,
            n_actions: 3,
            n_caps: 1,
        };
        assert_eq!(dims.block_len(), 18 + 12 + 6 + 4);
        let short = vec![0.0; 39];
        assert_eq!(
            TablesView::new(dims, &short).unwrap_err(),
            TablesError::BlockLength { have: 39, need: 40 }
        );
        let mut block = vec![0.0; 40];
        assert!(TablesView::new(dims, &block).is_ok());
        let counts = SampleCounts {
            actions: vec![1; 6],
            states: vec![1; 3],
        };
        assert_eq!(
            fill_tables(dims, &counts, 1.0, 1.0, &mut block).unwrap_err(),
            TablesError::CountsLength {
                actions: 6,
                states: 3,
                need_actions: 6,
                need_states: 4
            }
        );
    }
}
