//! The greedy motion planner (thesis §5.3.3): a high-level command becomes
//! every concrete move that is best for `L_e`; the caller's seeded RNG picks
//! one of them, so the planner (and its cache) never makes a choice.

use crate::board::{l_e, on_table, Cell, Layout, Perception, BLUE, EMPTY, ORANGE, RED, SLOTS};

/// Version of the planner and of its cache encoding; part of every cache
/// key, so a changed planner never reads an old planner's entries.
pub const PLANNER_VERSION: u32 = 1;

/// A high-level command of the acting party.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// Put an object of this colour from the table into an empty slot.
    Place(Cell),
    /// Swap an object of this colour on the board with one of a different
    /// colour on the board.
    Swap(Cell),
    /// Any move at all (the human's own turn): any placement, and any swap
    /// when `swaps` (the human has `c_swap`).
    AnyMove {
        /// Swaps allowed.
        swaps: bool,
    },
}

impl Command {
    /// Every command there is (colours [`RED`], [`ORANGE`], [`BLUE`]).
    pub const ALL: [Command; 8] = [
        Command::Place(RED),
        Command::Place(ORANGE),
        Command::Place(BLUE),
        Command::Swap(RED),
        Command::Swap(ORANGE),
        Command::Swap(BLUE),
        Command::AnyMove { swaps: false },
        Command::AnyMove { swaps: true },
    ];
}

/// What the acting party is trying to do to `L_e`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Intent {
    /// Greedy: the moves with the smallest resulting `L_e`.
    Improve = 0,
    /// A mistake: every move with `ΔL_e ≥ 0` (thesis §5.3.5).
    Worsen = 1,
}

/// One concrete move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Move {
    /// Put an object of (perceived) `colour` from the table into `slot`.
    Place {
        /// Target slot, empty before the move.
        slot: u8,
        /// Colour as the acting party perceives it.
        colour: Cell,
    },
    /// Exchange the objects in slots `a < b`.
    Swap {
        /// First slot.
        a: u8,
        /// Second slot.
        b: u8,
    },
}

impl Move {
    /// The layout after this move (with the perceived colour for a place).
    pub fn apply(self, l: &Layout) -> Layout {
        let mut out = *l;
        match self {
            Move::Place { slot, colour } => out[slot as usize] = colour,
            Move::Swap { a, b } => out.swap(a as usize, b as usize),
        }
        out
    }
}

/// A candidate plan: the move and the `L_e` it leads to (as perceived).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Plan {
    /// The move.
    pub mv: Move,
    /// `L_e` after the move, under the query's perception.
    pub l_e_after: u8,
}

/// One planner question; also the cache key.
///
/// The layout is stored as the acting party perceives it, and the command's
/// colour likewise, so that equal views share one entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Query {
    layout: Layout,
    perception: Perception,
    command: Command,
    intent: Intent,
}

impl Query {
    /// A question about the true layout `l` asked by a party that sees with
    /// `p`. Cells outside `0..=3` are read modulo 4.
    pub fn new(l: &Layout, p: Perception, command: Command, intent: Intent) -> Self {
        let command = match command {
            Command::Place(c) => Command::Place(p.see(c & 3)),
            Command::Swap(c) => Command::Swap(p.see(c & 3)),
            any => any,
        };
        Query {
            layout: p.see_layout(&l.map(|c| c & 3)),
            perception: p,
            command,
            intent,
        }
    }

    /// The perceived layout.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }
    /// The perception.
    pub fn perception(&self) -> Perception {
        self.perception
    }
    /// The command (colour as perceived).
    pub fn command(&self) -> Command {
        self.command
    }
    /// The intent.
    pub fn intent(&self) -> Intent {
        self.intent
    }

    /// A compact, unique 32-bit code: layout (12 bits), perception (1),
    /// command (3), intent (1).
    pub fn code(&self) -> u32 {
        let cmd = match self.command {
            Command::Place(c) => c.saturating_sub(1) as u32 % 3,
            Command::Swap(c) => 3 + c.saturating_sub(1) as u32 % 3,
            Command::AnyMove { swaps } => 6 + swaps as u32,
        };
        (crate::board::index(&self.layout) as u32) << 5
            | (self.perception as u32) << 4
            | cmd << 1
            | self.intent as u32
    }

    /// Every query about the same perceived layout (all commands, both
    /// intents): what one batched cache round-trip fetches.
    pub fn family(&self) -> Vec<Query> {
        let mut out = Vec::with_capacity(16);
        for command in Command::ALL {
            for intent in [Intent::Improve, Intent::Worsen] {
                let q = Query::new(&self.layout, self.perception, command, intent);
                if !out.contains(&q) {
                    out.push(q);
                }
            }
        }
        out
    }
}

/// Whether `mv` is a legal move for the query's layout and command.
pub fn is_legal(q: &Query, mv: Move) -> bool {
    let (l, p) = (&q.layout, q.perception);
    match mv {
        Move::Place { slot, colour } => {
            let cmd_ok = match q.command {
                Command::Place(c) => c == colour,
                Command::AnyMove { .. } => true,
                Command::Swap(_) => false,
            };
            cmd_ok
                && (slot as usize) < SLOTS
                && l[slot as usize] == EMPTY
                && p.colours().contains(&colour)
                && on_table(l, p, colour) > 0
        }
        Move::Swap { a, b } => {
            if a >= b || b as usize >= SLOTS {
                return false;
            }
            let (x, y) = (l[a as usize], l[b as usize]);
            let cmd_ok = match q.command {
                Command::Swap(c) => x == c || y == c,
                Command::AnyMove { swaps } => swaps,
                Command::Place(_) => false,
            };
            cmd_ok && x != EMPTY && y != EMPTY && x != y
        }
    }
}

/// Every legal move for the query, in canonical (sorted) order.
fn legal_moves(q: &Query) -> Vec<Move> {
    let mut moves = Vec::new();
    for slot in 0..SLOTS as u8 {
        for &colour in q.perception.colours() {
            moves.push(Move::Place { slot, colour });
        }
    }
    for a in 0..SLOTS as u8 {
        for b in a + 1..SLOTS as u8 {
            moves.push(Move::Swap { a, b });
        }
    }
    moves.retain(|&m| is_legal(q, m));
    moves.sort();
    moves
}

/// The planner's answer, uncached: with [`Intent::Improve`] the legal moves
/// of minimal resulting `L_e` (all equally good); with [`Intent::Worsen`]
/// the legal moves with `ΔL_e ≥ 0`. Sorted canonically; empty when no
/// move qualifies.
pub fn compute(q: &Query) -> Vec<Plan> {
    let before = l_e(&q.layout, q.perception);
    let plans: Vec<Plan> = legal_moves(q)
        .into_iter()
        .map(|mv| Plan {
            mv,
            l_e_after: l_e(&mv.apply(&q.layout), q.perception),
        })
        .collect();
    match q.intent {
        Intent::Improve => {
            let best = plans.iter().map(|p| p.l_e_after).min();
            plans
                .into_iter()
                .filter(|p| Some(p.l_e_after) == best)
                .collect()
        }
        Intent::Worsen => plans
            .into_iter()
            .filter(|p| p.l_e_after >= before)
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_unique_over_the_key_space() {
        let mut seen = std::collections::HashSet::new();
        for code in (0..4096).step_by(7) {
            let l = crate::board::decode_index(code);
            for p in [Perception::Full, Perception::RedOrangeAlike] {
                for q in Query::new(&l, p, Command::Place(RED), Intent::Improve).family() {
                    seen.insert((q, q.code()));
                }
            }
        }
        let codes: std::collections::HashSet<u32> = seen.iter().map(|x| x.1).collect();
        assert_eq!(codes.len(), seen.len());
    }

    #[test]
    fn colour_blind_family_merges_red_and_orange() {
        let q = Query::new(
            &[0; 6],
            Perception::RedOrangeAlike,
            Command::Place(ORANGE),
            Intent::Improve,
        );
        assert_eq!(q.command(), Command::Place(RED));
        assert_eq!(q.family().len(), 12);
        let full = Query::new(
            &[0; 6],
            Perception::Full,
            Command::Place(ORANGE),
            Intent::Improve,
        );
        assert_eq!(full.family().len(), 16);
    }
}
