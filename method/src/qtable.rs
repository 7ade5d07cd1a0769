//! The deployment agent's Q-table: copy-on-write over a pre-trained one.
//!
//! A trial starts from a copy of a pre-trained Q-table (§4.5.4). The
//! pre-trained tables live once in shared memory; copying a whole table per
//! trial would give every worker a private table as large as the shared one.
//! [`CowQTable`] reads the shared rows until a block of rows is first
//! written, and copies only that block, so a worker's private memory grows
//! with the states a trial visits, not with `|S|`. Values are identical to
//! a full copy.

/// Rows per copied block (64 rows × 9 actions × 4 bytes ≈ 2.3 KiB).
pub const BLOCK_ROWS: usize = 64;

/// A Q-table `[S][A]` that copies blocks of rows on first write.
#[derive(Debug, Clone)]
pub struct CowQTable<'a> {
    base: &'a [f32],
    n_actions: usize,
    blocks: Vec<Option<Box<[f32]>>>,
}

impl<'a> CowQTable<'a> {
    /// A table that reads `base` (`[S][A]`) until written.
    pub fn new(base: &'a [f32], n_actions: usize) -> Self {
        assert!(n_actions > 0 && base.len().is_multiple_of(n_actions));
        let rows = base.len() / n_actions;
        CowQTable {
            base,
            n_actions,
            blocks: vec![None; rows.div_ceil(BLOCK_ROWS)],
        }
    }

    /// `Q(s, ·)`.
    #[inline]
    pub fn row(&self, s: usize) -> &[f32] {
        let na = self.n_actions;
        match &self.blocks[s / BLOCK_ROWS] {
            Some(block) => {
                let o = (s % BLOCK_ROWS) * na;
                &block[o..o + na]
            }
            None => &self.base[s * na..(s + 1) * na],
        }
    }

    /// `Q(s, ·)`, writable (copies its block on the first write).
    #[inline]
    pub fn row_mut(&mut self, s: usize) -> &mut [f32] {
        let na = self.n_actions;
        let b = s / BLOCK_ROWS;
        let block = self.blocks[b].get_or_insert_with(|| {
            let start = b * BLOCK_ROWS * na;
            let end = (start + BLOCK_ROWS * na).min(self.base.len());
            self.base[start..end].into()
        });
        let o = (s % BLOCK_ROWS) * na;
        &mut block[o..o + na]
    }

    /// Number of blocks copied so far.
    pub fn copied_blocks(&self) -> usize {
        self.blocks.iter().filter(|b| b.is_some()).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn behaves_like_a_copy_and_copies_only_written_blocks() {
        let base: Vec<f32> = (0..200 * 3).map(|i| i as f32).collect();
        let mut cow = CowQTable::new(&base, 3);
        let mut copy = base.clone();
        for (s, a, v) in [(0, 1, -1.0), (199, 2, 5.0), (70, 0, 2.5), (0, 2, 9.0)] {
            cow.row_mut(s)[a] = v;
            copy[s * 3 + a] = v;
        }
        for s in 0..200 {
            assert_eq!(cow.row(s), &copy[s * 3..s * 3 + 3], "row {s}");
        }
        assert_eq!(cow.copied_blocks(), 3, "blocks 0, 1 and 3 of 4");
        assert_eq!(base[1], 1.0, "the base is never written");
    }
}
