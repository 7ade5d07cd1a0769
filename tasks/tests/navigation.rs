//! The navigation task on the shipped map (`configs/maps/navigation.toml`).

use capfarm_tasks::navigation::{
    DistanceStatus, NavigationEnv, NavigationMap, NavigationParams, OPEN_DOOR,
};
use capfarm_tasks::Env;

const UP_SLOW: usize = 0;
const DOWN_SLOW: usize = 1;
const RIGHT_SLOW: usize = 3;
const DOWN_FAST: usize = 5;
const RIGHT_FAST: usize = 7;
const C_FAST: u32 = 1;
const C_OPEN: u32 = 2;

/// The shipped task's parameters and map (`configs/base/navigation.toml`).
fn shipped() -> (NavigationParams, NavigationMap) {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/");
    let base: toml::Table = std::fs::read_to_string(format!("{root}base/navigation.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let mut task = base["task"].as_table().unwrap().clone();
    task.remove("name");
    let params: NavigationParams = toml::Value::Table(task).try_into().unwrap();
    let map =
        NavigationMap::parse(&std::fs::read_to_string(format!("{root}{}", params.map)).unwrap())
            .unwrap();
    (params, map)
}

fn env() -> NavigationEnv {
    let (params, map) = shipped();
    NavigationEnv::new(map, params).unwrap()
}

fn node(e: &NavigationEnv, name: &str) -> usize {
    e.map().node_index(name).unwrap()
}

#[test]
fn fast_drive_leaves_a_slow_human_behind() {
    let mut e = env();
    e.set_capabilities(C_OPEN); // no c_fast
    e.reset(Some(1));
    let st = e.step(RIGHT_FAST);
    assert_eq!(e.node(), node(&e, "3"), "moved two units");
    assert_eq!(e.status(), DistanceStatus::Far);
    assert_eq!(st.reward, -1.0 - 50.0);
    // Slow drives keep a slow human one unit behind: safe, no penalty.
    e.reset(None);
    let st = e.step(RIGHT_SLOW);
    assert_eq!((e.status(), st.reward), (DistanceStatus::Safe, -1.0));
}

#[test]
fn a_capable_human_keeps_up_almost_always() {
    let mut e = env();
    e.set_capabilities(C_FAST);
    e.reset(Some(2));
    let (mut far, mut safe, n) = (0, 0, 20_000);
    for _ in 0..n {
        e.place(node(&e, "1"), 0, 0);
        e.step(RIGHT_FAST);
        match e.status() {
            DistanceStatus::Far => far += 1,
            DistanceStatus::Safe => safe += 1,
            DistanceStatus::Close => {}
        }
    }
    assert_eq!(
        far, 0,
        "one slow step leaves a capable human one unit behind, never far"
    );
    let p = safe as f64 / n as f64;
    assert!((p - 0.05).abs() < 0.01, "slow-step rate {p}");
}

#[test]
fn open_door_needs_c_open_and_an_adjacent_door() {
    let mut e = env();
    let d1 = 1 << 0;
    for caps in [0, C_FAST] {
        e.set_capabilities(caps);
        e.reset(Some(3));
        e.place(node(&e, "1"), 0, 0);
        for _ in 0..50 {
            e.step(OPEN_DOOR);
        }
        assert_eq!(e.open_doors(), 0, "without c_open no door ever opens");
    }
    e.set_capabilities(C_OPEN);
    e.reset(Some(3));
    e.place(node(&e, "2"), 0, 0); // no door adjacent
    let st = e.step(OPEN_DOOR);
    assert_eq!(
        (e.open_doors(), e.node(), st.reward),
        (0, node(&e, "2"), -1.0)
    );
    e.place(node(&e, "1"), 0, 0); // D1 is just below
    e.step(OPEN_DOOR);
    assert_eq!(e.open_doors(), d1);
}

#[test]
fn closed_doors_block_and_open_doors_are_shortcuts() {
    let mut e = env();
    e.set_capabilities(C_FAST | C_OPEN);
    e.reset(Some(4));
    e.place(node(&e, "1"), 0, 0);
    e.step(DOWN_SLOW);
    assert_eq!(e.node(), node(&e, "1"), "a closed door cannot be entered");
    e.step(OPEN_DOOR);
    e.step(DOWN_FAST);
    assert_eq!(e.node(), node(&e, "15"), "through D1 in one fast drive");
    e.step(UP_SLOW);
    assert_eq!(e.node(), node(&e, "D1"));
    let m = e.map();
    assert_eq!(m.distance(m.start(), m.goal(), 0), Some(22));
    assert_eq!(m.distance(m.start(), m.goal(), 0b01), Some(10));
    assert_eq!(m.distance(m.start(), m.goal(), 0b10), Some(16));
}

#[test]
fn goal_pays_50_and_terminates_and_500_steps_truncate() {
    let mut e = env();
    e.set_capabilities(C_FAST | C_OPEN);
    e.reset(Some(5));
    e.place(node(&e, "22"), 0, 0);
    let st = e.step(RIGHT_SLOW);
    assert!(st.terminated && !st.truncated);
    assert_eq!(st.reward, 49.0);
    e.reset(None);
    let mut last = None;
    for i in 0..500 {
        let st = e.step(OPEN_DOOR);
        assert_eq!(st.truncated, i == 499);
        last = Some(st);
    }
    assert!(last.unwrap().truncated);
}

#[test]
fn same_seed_same_episode() {
    let run = |seed| {
        let mut e = env();
        e.set_capabilities(C_FAST);
        let mut obs = vec![e.reset(Some(seed))];
        for a in [7, 7, 7, 5, 6, 6, 6, 5, 7, 7, 7, 8, 8] {
            let st = e.step(a);
            obs.push(st.obs);
        }
        obs
    };
    assert_eq!(run(11), run(11));
    let differs = (0..20).any(|s| run(s) != run(11));
    assert!(differs, "doors and slow steps depend on the seed");
}

#[test]
fn action_table_must_cover_nine_actions() {
    let (mut params, map) = shipped();
    params.actions.remove("open_door");
    let err = NavigationEnv::new(map.clone(), params.clone())
        .unwrap_err()
        .to_string();
    assert!(err.contains("`open_door` is missing"), "{err}");
    params
        .actions
        .insert("open_door".into(), vec!["c_teleport".into()]);
    let err = NavigationEnv::new(map, params).unwrap_err().to_string();
    assert!(err.contains("unknown capability `c_teleport`"), "{err}");
}

/// The environment refuses what the parameters' own check refuses, in its
/// words (one owner of every range: `NavigationParams::validate`).
#[test]
fn the_environment_refuses_what_validate_refuses() {
    type Bad = fn(&mut NavigationParams);
    let cases: [(Bad, &str); 4] = [
        (
            |p| p.close_below = 2.0,
            "task.close_below = 2: must be below far_above = 1.5",
        ),
        (
            |p| p.far_above = f64::NAN,
            "task.far_above = NaN: must be in",
        ),
        (
            |p| p.distance_noise_sigma = -1.0,
            "task.distance_noise_sigma",
        ),
        (
            |p| p.max_steps = 0,
            "task.max_steps = 0: must be an integer",
        ),
    ];
    for (bad, line) in cases {
        let (mut params, map) = shipped();
        bad(&mut params);
        let check = params.validate().unwrap_err().to_string();
        let env = NavigationEnv::new(map, params).unwrap_err().to_string();
        assert_eq!(env, check);
        assert!(check.starts_with(line), "{check}");
    }
}

#[test]
fn every_drive_follows_the_edges_with_every_door_state() {
    // Reference: walk the waypoint graph edge by edge, stopping at a
    // missing edge or a closed door (thesis §5.2); the environment's packed
    // move table must agree for every node, door state and drive.
    use capfarm_tasks::navigation::Direction;
    let mut e = env();
    e.set_capabilities(C_FAST);
    let map = e.map().clone();
    for n in 0..map.nodes().len() {
        for open in 0..1u32 << map.n_doors() {
            for a in 0..8 {
                let dir = Direction::ACTION_ORDER[a % 4];
                let mut want = n;
                for _ in 0..1 + a / 4 {
                    match map.neighbour(want, dir) {
                        Some(m) if map.passable(m, open) => want = m,
                        _ => break,
                    }
                }
                e.place(n, 0, open);
                e.step(a);
                assert_eq!(e.node(), want, "node {n}, doors {open:b}, drive {a}");
                assert_eq!(e.open_doors(), open);
            }
        }
    }
}

#[test]
fn features_are_one_hot_per_state_value() {
    // §4.5.2, Fig. 4.8: the node, the distance status and each door's
    // closed / open, one one-hot each (before: one one-hot of the whole
    // state index, 300 inputs sharing nothing between door states).
    let mut e = env();
    let (nodes, doors) = (e.map().nodes().len(), e.map().n_doors());
    assert_eq!((nodes, doors), (25, 2), "the shipped map");
    assert_eq!(e.n_features(), 25 + 3 + 2 * 2);
    let n = node(&e, "3");
    let s = e.place(n, 0, 0b10);
    assert_eq!(e.status(), DistanceStatus::Close);
    let mut f = Vec::new();
    e.features(s, &mut f);
    assert_eq!(f, [n as u32, 25, 28, 28 + 2 + 1]);
    // Every state: one node, one status, one value per door, in order;
    // distinct states have distinct features.
    let mut seen = std::collections::HashSet::new();
    for s in 0..e.n_states() {
        e.features(s, &mut f);
        assert_eq!(f.len(), 2 + doors, "state {s}");
        assert!((f[0] as usize) < nodes);
        assert!((nodes..nodes + 3).contains(&(f[1] as usize)));
        for d in 0..doors {
            let at = nodes + 3 + 2 * d;
            assert!((at..at + 2).contains(&(f[2 + d] as usize)), "state {s}");
        }
        assert!(seen.insert(f.clone()), "state {s}");
    }
}
