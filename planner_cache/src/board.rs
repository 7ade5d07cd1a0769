//! The 2×3 board of the manipulation task (thesis §5.3.1): slots, colours,
//! adjacency, the acceptable goal layouts and `L_e` (§5.3.2).
//!
//! Slots are numbered row-major: the top row is slots 0, 1, 2 and the bottom
//! row 3, 4, 5. Two slots are adjacent when they are horizontal or vertical
//! neighbours (7 pairs; diagonals are not adjacent).

use std::sync::OnceLock;

/// Number of slots on the board (2 rows × 3 columns).
pub const SLOTS: usize = 6;
/// Number of board columns.
pub const COLS: usize = 3;
/// Objects of each colour (two red, two orange, two blue).
pub const PER_COLOUR: u8 = 2;

/// A slot's content: [`EMPTY`], [`RED`], [`ORANGE`] or [`BLUE`].
pub type Cell = u8;
/// The board: one [`Cell`] per slot, in slot order.
pub type Layout = [Cell; SLOTS];

/// An empty slot.
pub const EMPTY: Cell = 0;
/// A red object.
pub const RED: Cell = 1;
/// An orange object.
pub const ORANGE: Cell = 2;
/// A blue object.
pub const BLUE: Cell = 3;
/// The three colours, in action order.
pub const COLOURS: [Cell; 3] = [RED, ORANGE, BLUE];

/// How the acting party sees colours (thesis §5.3.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Perception {
    /// Every colour as it is (the robot; a human with `c_green`).
    Full = 0,
    /// Red and orange look the same (a human without `c_green`,
    /// Deuteranomaly). Orange is then written as red in a perceived layout.
    RedOrangeAlike = 1,
}

impl Perception {
    /// The colour as this party perceives it.
    #[inline]
    pub fn see(self, c: Cell) -> Cell {
        match self {
            Perception::RedOrangeAlike if c == ORANGE => RED,
            _ => c,
        }
    }

    /// The layout as this party perceives it.
    #[inline]
    pub fn see_layout(self, l: &Layout) -> Layout {
        l.map(|c| self.see(c))
    }

    /// Objects of perceived colour `c` that exist in total (2, or 4 for the
    /// merged red/orange).
    #[inline]
    pub fn total(self, c: Cell) -> u8 {
        if self == Perception::RedOrangeAlike && c == RED {
            2 * PER_COLOUR
        } else {
            PER_COLOUR
        }
    }

    /// The colours this party can tell apart, in order.
    pub fn colours(self) -> &'static [Cell] {
        match self {
            Perception::Full => &COLOURS,
            Perception::RedOrangeAlike => &[RED, BLUE],
        }
    }
}

/// The 7 adjacent slot pairs `(a, b)`, `a < b`.
pub fn adjacent_pairs() -> Vec<(usize, usize)> {
    let mut v = Vec::new();
    for a in 0..SLOTS {
        for b in a + 1..SLOTS {
            let (ra, ca, rb, cb) = (a / COLS, a % COLS, b / COLS, b % COLS);
            if ra.abs_diff(rb) + ca.abs_diff(cb) == 1 {
                v.push((a, b));
            }
        }
    }
    v
}

/// Whether `l` is an acceptable goal layout: every slot filled and the two
/// objects of each colour adjacent.
pub fn is_goal(l: &Layout) -> bool {
    let adj = adjacent_pairs();
    COLOURS.iter().all(|&c| {
        let at: Vec<usize> = (0..SLOTS).filter(|&i| l[i] == c).collect();
        at.len() == PER_COLOUR as usize && adj.contains(&(at[0], at[1]))
    })
}

/// Every acceptable goal layout, in lexicographic order (18: the 3 domino
/// tilings of the 2×3 board × the 3! ways to colour their dominoes; see
/// `docs/manipulation.md`).
pub fn goal_layouts() -> &'static [Layout] {
    static GOALS: OnceLock<Vec<Layout>> = OnceLock::new();
    GOALS.get_or_init(|| {
        let mut out = Vec::new();
        for code in 0..4usize.pow(SLOTS as u32) {
            let l = decode_index(code);
            if is_goal(&l) {
                out.push(l);
            }
        }
        out.sort();
        out
    })
}

/// The goal layouts as a party with perception `p` sees them.
fn perceived_goals(p: Perception) -> &'static [Layout] {
    static SEEN: OnceLock<[Vec<Layout>; 2]> = OnceLock::new();
    let all = SEEN.get_or_init(|| {
        [Perception::Full, Perception::RedOrangeAlike]
            .map(|p| goal_layouts().iter().map(|g| p.see_layout(g)).collect())
    });
    &all[p as usize]
}

/// `L_e` (thesis §5.3.2): the number of objects out of place with respect
/// to the nearest acceptable goal layout, i.e. `min_g |{i : l_i ≠ g_i}|`.
///
/// An empty slot counts once (its object is still on the table), a slot
/// holding a wrong colour counts once; with two objects of each colour the
/// two counts are exactly the objects out of place. Under `p` both the
/// layout and the goals are compared as `p` sees them.
pub fn l_e(l: &Layout, p: Perception) -> u8 {
    let seen = p.see_layout(l);
    perceived_goals(p)
        .iter()
        .map(|g| g.iter().zip(seen.iter()).filter(|(a, b)| a != b).count() as u8)
        .min()
        .unwrap_or(SLOTS as u8)
}

/// Objects of perceived colour `c` still on the table.
pub fn on_table(l: &Layout, p: Perception, c: Cell) -> u8 {
    let on_board = l.iter().filter(|&&x| p.see(x) == c).count() as u8;
    p.total(c).saturating_sub(on_board)
}

/// Whether a layout is physically possible: cells in `0..=3`, at most two
/// objects of each colour.
pub fn is_valid(l: &Layout) -> bool {
    l.iter().all(|&c| c <= BLUE)
        && COLOURS
            .iter()
            .all(|&c| l.iter().filter(|&&x| x == c).count() <= PER_COLOUR as usize)
}

/// The state index of a layout: the base-4 number `Σ l_i · 4^i` (slot 0 is
/// the least significant digit), `0..4096`.
#[inline]
pub fn index(l: &Layout) -> usize {
    l.iter()
        .rev()
        .fold(0usize, |acc, &c| acc * 4 + (c & 3) as usize)
}

/// The layout of a state index (inverse of [`index`]).
#[inline]
pub fn decode_index(mut code: usize) -> Layout {
    let mut l = [EMPTY; SLOTS];
    for c in l.iter_mut() {
        *c = (code % 4) as Cell;
        code /= 4;
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seven_adjacent_pairs() {
        assert_eq!(
            adjacent_pairs(),
            vec![(0, 1), (0, 3), (1, 2), (1, 4), (2, 5), (3, 4), (4, 5)]
        );
    }

    #[test]
    fn index_round_trips() {
        for code in [0, 1, 4095, 1234] {
            assert_eq!(index(&decode_index(code)), code);
        }
        assert_eq!(index(&[RED, 0, 0, 0, 0, 0]), 1);
        assert_eq!(index(&[0, 0, 0, 0, 0, BLUE]), 3 * 4usize.pow(5));
    }

    #[test]
    fn colour_blind_sees_orange_as_red() {
        let l = [RED, ORANGE, BLUE, EMPTY, ORANGE, RED];
        assert_eq!(
            Perception::RedOrangeAlike.see_layout(&l),
            [RED, RED, BLUE, EMPTY, RED, RED]
        );
        assert_eq!(on_table(&l, Perception::RedOrangeAlike, RED), 0);
        assert_eq!(on_table(&l, Perception::Full, BLUE), 1);
    }
}
