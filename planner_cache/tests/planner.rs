//! The planner against brute force, over every valid layout.

use capfarm_planner::board::{self, decode_index, is_valid, l_e, Layout, BLUE, EMPTY, ORANGE, RED};
use capfarm_planner::plan::{compute, is_legal};
use capfarm_planner::{Command, Intent, Move, Perception, PlanCache, Query};

fn valid_layouts() -> impl Iterator<Item = Layout> {
    (0..4096).map(decode_index).filter(is_valid)
}

/// Every move of any shape, legal or not.
fn all_moves() -> Vec<Move> {
    let mut v = Vec::new();
    for slot in 0..6 {
        for colour in 0..4 {
            v.push(Move::Place { slot, colour });
        }
    }
    for a in 0..6 {
        for b in 0..6 {
            v.push(Move::Swap { a, b });
        }
    }
    v
}

#[test]
fn candidates_are_legal_and_equally_good_and_greedy() {
    let moves = all_moves();
    let mut checked = 0;
    for l in valid_layouts() {
        for p in [Perception::Full, Perception::RedOrangeAlike] {
            for cmd in Command::ALL {
                let q = Query::new(&l, p, cmd, Intent::Improve);
                let legal: Vec<Move> = moves.iter().copied().filter(|&m| is_legal(&q, m)).collect();
                let best = legal.iter().map(|m| l_e(&m.apply(q.layout()), p)).min();
                let c = compute(&q);
                assert_eq!(c.is_empty(), legal.is_empty(), "{l:?} {cmd:?}");
                for plan in &c {
                    assert!(legal.contains(&plan.mv));
                    assert_eq!(Some(plan.l_e_after), best, "{l:?} {cmd:?} {plan:?}");
                }
                let n_best = legal
                    .iter()
                    .filter(|m| Some(l_e(&m.apply(q.layout()), p)) == best)
                    .count();
                assert_eq!(c.len(), n_best, "every equally good plan is offered");
                let w = compute(&Query::new(&l, p, cmd, Intent::Worsen));
                let before = l_e(q.layout(), p);
                let n_worse = legal
                    .iter()
                    .filter(|m| l_e(&m.apply(q.layout()), p) >= before)
                    .count();
                assert_eq!(w.len(), n_worse);
                checked += 1;
            }
        }
    }
    assert!(checked > 10_000, "{checked}");
}

#[test]
fn place_rules_follow_the_table() {
    // Both blue objects on the board: no blue left on the table.
    let l = [BLUE, BLUE, EMPTY, EMPTY, EMPTY, EMPTY];
    assert!(compute(&Query::new(
        &l,
        Perception::Full,
        Command::Place(BLUE),
        Intent::Improve
    ))
    .is_empty());
    // Greedy placement next to the red already there (L_e 5 → 4).
    let l = [RED, EMPTY, EMPTY, EMPTY, EMPTY, EMPTY];
    let c = compute(&Query::new(
        &l,
        Perception::Full,
        Command::Place(RED),
        Intent::Improve,
    ));
    assert_eq!(l_e(&l, Perception::Full), 5);
    let slots: Vec<Move> = c.iter().map(|p| p.mv).collect();
    assert_eq!(
        slots,
        vec![
            Move::Place {
                slot: 1,
                colour: RED
            },
            Move::Place {
                slot: 3,
                colour: RED
            }
        ]
    );
    assert!(c.iter().all(|p| p.l_e_after == 4));
}

#[test]
fn colour_blind_swap_never_pairs_red_with_orange() {
    // Red and orange are misplaced against each other; a colour-blind party
    // cannot see that and can only swap red/orange with blue.
    let l = [RED, ORANGE, BLUE, ORANGE, RED, BLUE];
    let seen = compute(&Query::new(
        &l,
        Perception::RedOrangeAlike,
        Command::Swap(RED),
        Intent::Improve,
    ));
    for p in &seen {
        let Move::Swap { a, b } = p.mv else {
            panic!("{p:?}")
        };
        assert!(l[a as usize] == BLUE || l[b as usize] == BLUE, "{p:?}");
    }
    let full = compute(&Query::new(
        &l,
        Perception::Full,
        Command::Swap(RED),
        Intent::Improve,
    ));
    assert!(full.iter().all(|p| p.l_e_after < l_e(&l, Perception::Full)));
    assert_eq!(
        l_e(&l, Perception::RedOrangeAlike),
        0,
        "the mix-up is invisible without c_green"
    );
}

#[test]
fn goal_layouts_are_the_domino_colourings() {
    let goals = board::goal_layouts();
    assert_eq!(goals.len(), 18);
    // Independent check: all 90 full layouts, each colour's pair at
    // Manhattan distance 1.
    let mut n = 0;
    for l in valid_layouts().filter(|l| l.iter().all(|&c| c != EMPTY)) {
        let grouped = [RED, ORANGE, BLUE].iter().all(|&c| {
            let at: Vec<usize> = (0..6).filter(|&i| l[i] == c).collect();
            (at[0] / 3).abs_diff(at[1] / 3) + (at[0] % 3).abs_diff(at[1] % 3) == 1
        });
        assert_eq!(grouped, goals.contains(&l));
        n += grouped as usize;
    }
    assert_eq!(n, 18);
    assert!(goals.iter().all(|g| l_e(g, Perception::Full) == 0));
}

#[test]
fn cached_equals_uncached() {
    let cache = PlanCache::in_process(1 << 17);
    let mut misses = Vec::new();
    let mut lookups = 0;
    for round in 0..2 {
        for l in valid_layouts().step_by(3) {
            for cmd in Command::ALL {
                let q = Query::new(&l, Perception::RedOrangeAlike, cmd, Intent::Worsen);
                assert_eq!(*cache.candidates(&q), *compute(&q), "round {round}");
                lookups += 1;
            }
        }
        misses.push(cache.stats().misses);
    }
    assert!(misses[0] > 0);
    assert_eq!(misses[1], misses[0], "the second round is all hits");
    assert_eq!(cache.stats().lookups(), lookups);
}
