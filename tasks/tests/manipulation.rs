//! The manipulation task (thesis §5.3) with the real base config.

use capfarm_planner::PlanCache;
use capfarm_tasks::manipulation::{
    goal_layouts, l_e as l_e_seen, Layout, ManipulationEnv, ManipulationParams, BLUE, C_GREEN,
    C_SWAP, EMPTY, ORANGE, RED,
};
use capfarm_tasks::Env;
use std::sync::Arc;

const R: u8 = RED;
const O: u8 = ORANGE;
const B: u8 = BLUE;
const E: u8 = EMPTY;
const ALL: u32 = C_GREEN | C_SWAP;

fn l_e(l: &Layout) -> u8 {
    l_e_seen(l, capfarm_planner::Perception::Full)
}

fn params() -> ManipulationParams {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/base/manipulation.toml"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let mut file: toml::Table = toml::from_str(&text).unwrap();
    let mut task = file
        .remove("task")
        .unwrap()
        .try_into::<toml::Table>()
        .unwrap();
    assert_eq!(task.remove("name").unwrap().as_str(), Some("manipulation"));
    toml::Value::Table(task).try_into().unwrap()
}

fn env_with(p: ManipulationParams, caps: u32, cache: PlanCache) -> ManipulationEnv {
    let mut env = ManipulationEnv::new(p, Arc::new(cache)).unwrap();
    env.set_capabilities(caps);
    env.reset(Some(7));
    env
}

/// A human that always makes the greedy move.
fn careful(caps: u32) -> ManipulationEnv {
    let mut p = params();
    p.human_improve_prob = 1.0;
    env_with(p, caps, PlanCache::in_process(1 << 16))
}

fn act(name: &str) -> usize {
    capfarm_tasks::manipulation::ACTION_NAMES
        .iter()
        .position(|a| *a == name)
        .unwrap()
}

fn empties(l: &Layout) -> usize {
    l.iter().filter(|&&c| c == E).count()
}

#[test]
fn eighteen_goal_layouts() {
    let goals = goal_layouts();
    assert_eq!(goals.len(), 18, "3 domino tilings × 3! colourings");
    for g in goals {
        assert!(g.iter().all(|&c| c != E));
        assert_eq!(l_e(g), 0);
    }
    let mut seen = goals.to_vec();
    seen.dedup();
    assert_eq!(seen.len(), 18);
}

#[test]
fn l_e_hand_cases() {
    assert_eq!(l_e(&[E; 6]), 6);
    assert_eq!(l_e(&[R, E, E, E, E, E]), 5);
    assert_eq!(l_e(&[R, O, B, E, E, E]), 3, "nearest: three vertical pairs");
    assert_eq!(l_e(&[R, R, O, O, B, B]), 2, "orange split across the board");
    assert_eq!(l_e(&[R, R, O, B, B, O]), 0);
    assert_eq!(l_e(&[R, B, O, B, R, O]), 2);
}

#[test]
fn state_space_and_capability_table() {
    let env = careful(ALL);
    assert_eq!(env.n_states(), 4096);
    assert_eq!(env.n_actions(), 9);
    assert_eq!(env.capability_names(), ["c_green", "c_swap"]);
    let c: Vec<u32> = (0..9).map(|a| env.required_capabilities(a)).collect();
    assert_eq!(
        c,
        [0, 0, 0, 0, 0, 0, C_GREEN | C_SWAP, C_GREEN | C_SWAP, C_SWAP]
    );
}

#[test]
fn place_costs_one() {
    let mut env = careful(ALL);
    env.place([R, R, E, E, E, E]);
    let s = env.step(act("place_blue"));
    assert_eq!(s.reward, -1.0);
    assert_eq!(empties(env.layout()), 2, "robot and human each placed one");
    assert!(!s.terminated && !s.truncated);
}

#[test]
fn no_layout_change_costs_ten_more() {
    let mut env = careful(ALL);
    env.place([B, B, R, E, E, E]);
    let s = env.step(act("place_blue"));
    assert_eq!(s.reward, -1.0 - 10.0, "no blue left on the table");
}

#[test]
fn robot_swap_costs_two_and_the_goal_pays_fifty() {
    let mut env = careful(ALL);
    env.place([R, B, O, B, R, O]);
    let s = env.step(act("swap_red"));
    assert!(s.terminated && !s.truncated);
    assert_eq!(s.reward, -2.0 + 50.0);
    assert_eq!(l_e(env.layout()), 0);
    assert_eq!(
        s.obs,
        capfarm_tasks::manipulation::layout_index(env.layout())
    );
}

#[test]
fn robot_swap_takes_the_whole_step_and_idles_the_human() {
    // Thesis §5.3.2 (iii) "requires three steps": the human gets no turn in
    // that step and is left with nothing to do (−5, §5.3.2 (v)).
    let mut env = careful(ALL);
    let l = [R, B, E, B, R, E];
    env.place(l);
    let s = env.step(act("swap_red"));
    assert_eq!(s.reward, -2.0 - 5.0);
    assert_eq!(empties(env.layout()), 2, "nobody placed anything");
    assert_eq!(l_e(env.layout()), l_e(&l) - 2, "the robot's greedy swap");
    assert!(!s.terminated);
}

#[test]
fn a_robot_swap_that_finds_nothing_to_swap_leaves_the_human_its_turn() {
    // No red on the board: the swap is a no-op (−2 −10), the human places.
    let mut env = careful(ALL);
    env.place([B, B, E, E, E, E]);
    let s = env.step(act("swap_red"));
    assert_eq!(s.reward, -2.0 - 10.0);
    assert_eq!(empties(env.layout()), 3, "the human placed one");
}

#[test]
fn the_first_model_lets_the_human_move_after_a_robot_swap() {
    let mut p = params();
    p.human_improve_prob = 1.0;
    p.robot_swap_takes_human_turn = false;
    let mut env = env_with(p, ALL, PlanCache::in_process(1 << 16));
    env.place([R, B, E, B, R, E]);
    let s = env.step(act("swap_red"));
    assert_eq!(s.reward, -2.0);
    assert_eq!(empties(env.layout()), 1, "the human placed after the swap");
}

#[test]
fn a_swapper_swaps_on_its_own_turn_unless_it_swaps_only_when_asked() {
    // Full, unsorted board; the robot's `place_red` is a no-op (−1 −10).
    let l = [R, B, O, B, R, O];
    // Default reading: the human's own turn may be a swap (greedy: sorted).
    let mut env = careful(ALL);
    env.place(l);
    let s = env.step(act("place_red"));
    assert_eq!(s.reward, -1.0 - 10.0 + 50.0);
    assert!(s.terminated);
    // `human_swaps_only_when_asked`: its own turn is a placement or
    // nothing; on a full board it is idle (−5, §5.3.2 (v)).
    let mut p = params();
    p.human_improve_prob = 1.0;
    p.human_swaps_only_when_asked = true;
    let mut env = env_with(p.clone(), ALL, PlanCache::in_process(1 << 16));
    env.place(l);
    let s = env.step(act("place_red"));
    assert_eq!(s.reward, -1.0 - 10.0 - 5.0);
    assert_eq!(*env.layout(), l, "nobody moved");
    // A request is still answered: −0.1, and the swap sorts the board.
    let mut env = env_with(p, ALL, PlanCache::in_process(1 << 16));
    env.place(l);
    let s = env.step(act("ask_swap_red"));
    assert!((s.reward - (-0.1 + 50.0)).abs() < 1e-4, "{}", s.reward);
    assert!(s.terminated);
}

#[test]
fn answered_request_costs_a_tenth_and_uses_the_human_turn() {
    let mut env = careful(ALL);
    let l = [R, B, E, B, R, E];
    env.place(l);
    let s = env.step(act("ask_swap_red"));
    assert!((s.reward - -0.1).abs() < 1e-6, "{}", s.reward);
    assert_eq!(
        empties(env.layout()),
        2,
        "the human swapped and did nothing else"
    );
    assert!(l_e(env.layout()) < l_e(&l));
}

#[test]
fn idle_human_costs_five() {
    // Full board, not sorted; the human cannot swap; the robot's place is a no-op.
    let mut env = careful(C_GREEN);
    let l = [R, B, O, B, R, O];
    env.place(l);
    let s = env.step(act("place_red"));
    assert_eq!(s.reward, -1.0 - 10.0 - 5.0);
    assert_eq!(*env.layout(), l);
}

#[test]
fn without_c_swap_requests_go_unanswered_and_the_human_never_swaps() {
    let mut env = careful(C_GREEN);
    let l = [R, B, E, B, R, E];
    env.place(l);
    let s = env.step(act("ask_swap_red"));
    assert_eq!(
        s.reward, -10.0,
        "not answered: no −0.1, no layout change by the robot's command"
    );
    for (i, &cell) in l.iter().enumerate() {
        if cell != E {
            assert_eq!(env.layout()[i], cell, "nothing swapped");
        }
    }
    assert_eq!(empties(env.layout()), 1, "the human placed one instead");
    // Over many random situations, with a no-op robot command, the human
    // (mistakes included) only ever places.
    let mut env = env_with(params(), C_GREEN, PlanCache::in_process(1 << 16));
    let mut placed = 0;
    for seed in 0..300 {
        env.reset(Some(seed));
        let mut l = *env.layout();
        for c in &mut l {
            if *c == B {
                *c = E;
            }
        }
        l[0] = B;
        l[1] = B;
        env.place(l);
        env.step(act("place_blue"));
        for i in 0..6 {
            if l[i] != E {
                assert_eq!(
                    env.layout()[i],
                    l[i],
                    "seed {seed}: {l:?} -> {:?}",
                    env.layout()
                );
            }
        }
        placed += empties(&l) - empties(env.layout());
    }
    assert!(placed > 250, "{placed}");
}

#[test]
fn colour_blind_human_cannot_fix_red_orange_mixups() {
    // Red and orange are crossed; blue is fine. A human with c_green fixes
    // it at once; one without sees nothing wrong and swaps with blue.
    let l = [R, O, B, O, R, B];
    let mut seeing = careful(ALL);
    seeing.place(l);
    let s = seeing.step(act("ask_swap_red"));
    assert!(s.terminated, "{:?}", seeing.layout());
    for seed in 0..50 {
        let mut blind = careful(C_SWAP);
        blind.reset(Some(seed));
        blind.place(l);
        let s = blind.step(act("ask_swap_red"));
        assert!(!s.terminated);
        let after = blind.layout();
        assert!(
            after[2] != B || after[5] != B,
            "seed {seed}: the swap involved a blue: {after:?}"
        );
    }
}

#[test]
fn colour_blind_human_takes_red_or_orange_alike_from_the_table() {
    let mut p = params();
    p.human_improve_prob = 1.0;
    let mut env = env_with(p, C_SWAP, PlanCache::in_process(1 << 16));
    let mut got = [0usize; 4];
    for seed in 0..400 {
        env.reset(Some(seed));
        // Blue sorted on the board, red and orange all on the table: the
        // robot's place_blue is a no-op, the human places a "red".
        let l = [B, E, E, B, E, E];
        env.place(l);
        env.step(act("place_blue"));
        let placed: Vec<u8> = env
            .layout()
            .iter()
            .zip(l)
            .filter(|(a, b)| *a != b)
            .map(|(a, _)| *a)
            .collect();
        assert_eq!(placed.len(), 1);
        got[placed[0] as usize] += 1;
    }
    assert!(got[R as usize] > 120 && got[O as usize] > 120, "{got:?}");
}

#[test]
fn ten_steps_truncate() {
    // Nobody can do anything: full unsorted board, human without c_swap.
    let mut env = careful(0);
    env.place([R, B, O, B, R, O]);
    for i in 1..=10 {
        let s = env.step(act("place_red"));
        assert!(!s.terminated);
        assert_eq!(s.truncated, i == 10, "step {i}");
    }
}

#[test]
fn starts_are_random_valid_and_unsorted() {
    let mut env = env_with(params(), ALL, PlanCache::in_process(0));
    let mut on_board = [0usize; 7];
    for seed in 0..2000 {
        env.reset(Some(seed));
        let l = *env.layout();
        let n = 6 - empties(&l);
        assert!(n >= 2, "at most 4 empty slots: {l:?}");
        for c in [R, O, B] {
            assert!(l.iter().filter(|&&x| x == c).count() <= 2);
        }
        assert!(l_e(&l) > 0);
        on_board[n] += 1;
    }
    assert!(on_board[2..].iter().all(|&k| k > 200), "{on_board:?}");
}

fn rollout(env: &mut ManipulationEnv, seed: u64) -> Vec<(usize, f32, bool, bool)> {
    let mut out = Vec::new();
    env.reset(Some(seed));
    for ep in 0..200u64 {
        if ep > 0 {
            env.reset(None);
        }
        for t in 0.. {
            let s = env.step(((ep * 7 + t * 5) % 9) as usize);
            out.push((s.obs, s.reward, s.terminated, s.truncated));
            if s.terminated || s.truncated {
                break;
            }
        }
    }
    out
}

#[test]
fn deterministic_for_a_seed_whatever_the_cache() {
    for caps in 0..4 {
        let mut off = env_with(params(), caps, PlanCache::in_process(0));
        let mut on = env_with(params(), caps, PlanCache::in_process(1 << 17));
        let mut tiny = env_with(params(), caps, PlanCache::in_process(16));
        let a = rollout(&mut off, 11);
        assert_eq!(a, rollout(&mut on, 11));
        assert_eq!(a, rollout(&mut tiny, 11));
        assert_ne!(a, rollout(&mut off, 12), "another seed, another run");
        assert!(
            a.iter().any(|x| x.2),
            "some episodes reach the goal (caps {caps})"
        );
    }
}

#[test]
fn bad_params_are_one_line_errors() {
    let mut p = params();
    p.actions.insert("fly".into(), vec![]);
    let e = ManipulationEnv::new(p, Arc::new(PlanCache::in_process(0)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("fly") && !e.contains('\n'), "{e}");
    let mut p = params();
    p.actions.insert("swap_red".into(), vec!["c_fly".into()]);
    assert!(ManipulationEnv::new(p, Arc::new(PlanCache::in_process(0)))
        .unwrap_err()
        .to_string()
        .contains("c_fly"));
    // What the parameters' own check refuses, the environment refuses in
    // its words (one owner of every range: `ManipulationParams::validate`).
    type Bad = fn(&mut ManipulationParams);
    let cases: [(Bad, &str); 3] = [
        (
            |p| p.human_improve_prob = 1.5,
            "task.human_improve_prob = 1.5: must be in [0, 1]",
        ),
        (
            |p| p.max_empty_slots = 7,
            "task.max_empty_slots = 7: must be an integer in 0..=6",
        ),
        (
            |p| p.max_steps = 0,
            "task.max_steps = 0: must be an integer in 1..=1000000",
        ),
    ];
    for (bad, line) in cases {
        let mut p = params();
        bad(&mut p);
        let check = p.validate().unwrap_err().to_string();
        let env = ManipulationEnv::new(p, Arc::new(PlanCache::in_process(0)))
            .unwrap_err()
            .to_string();
        assert_eq!((env.as_str(), check.as_str()), (line, line));
    }
}

#[test]
fn features_are_one_hot_slots() {
    // §5.3.2: each slot one-hot over {empty, red, orange, blue}.
    let mut env = careful(ALL);
    assert_eq!(env.n_features(), 24);
    let s = env.place([R, O, B, E, R, B]);
    let mut f = Vec::new();
    env.features(s, &mut f);
    assert_eq!(f, [1, 4 + 2, 8 + 3, 12, 16 + 1, 20 + 3]);
    // Every state has six active features, one per slot, and distinct
    // states have distinct features.
    let mut seen = std::collections::HashSet::new();
    for s in 0..env.n_states() {
        env.features(s, &mut f);
        assert_eq!(f.len(), 6);
        assert!(f.iter().enumerate().all(|(i, &x)| x as usize / 4 == i));
        assert!(seen.insert(f.clone()));
    }
}
