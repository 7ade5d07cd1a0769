//! The Scavenger Hunt (thesis §5.4) with the shipped parameters
//! (`configs/base/scavenger.toml`): every reward rule on hand-built
//! situations, every noise feature by its frequency over many draws.

use capfarm_tasks::scavenger::{
    Answer, DistanceStatus, ScavengerEnv, ScavengerParams, ACCEPT, ASK, C_COLOR, C_FAST, C_SIGHT,
    C_SOUND, DRIVE_FAST, DRIVE_SLOW, INFORM, REJECT,
};
use capfarm_tasks::{Env, ParamError};

const RED_BALL: usize = 0;
const CHICKPEAS: usize = 1;
const BREADSTICKS: usize = 2;
const SPEAKER: usize = 3;
const ALL: u32 = C_FAST | C_COLOR | C_SIGHT | C_SOUND;

fn params() -> ScavengerParams {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/base/scavenger.toml"
    );
    let base: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
    let mut task = base["task"].as_table().unwrap().clone();
    task.remove("name");
    toml::Value::Table(task).try_into().unwrap()
}

fn env() -> ScavengerEnv {
    ScavengerEnv::new(params()).unwrap()
}

/// An environment whose noise is switched off: scans and answers are
/// exact, the robot never sees a target unaided.
fn exact() -> ScavengerEnv {
    let mut p = params();
    p.slow_walk_prob = 0.0;
    p.enter_miss_prob = 1.0;
    p.scan_miss_prob = 0.0;
    p.speaker_observe_prob = 1.0;
    p.scan_false_positive_prob = 0.0;
    p.answer_error_prob = 0.0;
    ScavengerEnv::new(p).unwrap()
}

/// Frequency `hits / n` is within 5 standard deviations of `p`.
fn assert_freq(hits: usize, n: usize, p: f64, what: &str) {
    let f = hits as f64 / n as f64;
    let sd = (p * (1.0 - p) / n as f64).sqrt();
    assert!(
        (f - p).abs() <= 5.0 * sd + 1e-12,
        "{what}: {f} over {n} draws, expected {p}"
    );
}

#[test]
fn drive_rewards_follow_the_distance_rule() {
    let mut e = exact();
    e.set_capabilities(ALL);
    e.reset(Some(1));
    // d <= d_max: drive_fast -1, drive_slow -2.
    e.place(0, 0, Answer::None, false);
    let st = e.step(DRIVE_FAST);
    assert_eq!(
        (st.reward, e.room(), e.status()),
        (-1.0, 1, DistanceStatus::Close)
    );
    let st = e.step(DRIVE_SLOW);
    assert_eq!((st.reward, e.room()), (-2.0, 2));
    // A person without c_fast falls 6 m behind a fast drive: d > d_max.
    e.set_capabilities(C_COLOR);
    e.place(0, 0, Answer::None, false);
    let st = e.step(DRIVE_FAST);
    assert_eq!((st.reward, e.status()), (-20.0, DistanceStatus::Far));
    assert_eq!(e.distance(), 7.0);
    // A slow drive keeps the gap: still beyond d_max, -10.
    let st = e.step(DRIVE_SLOW);
    assert_eq!((st.reward, e.status()), (-10.0, DistanceStatus::Far));
    // Standing still (asking) lets the person walk up.
    e.step(ASK);
    assert_eq!(e.status(), DistanceStatus::Close);
    let st = e.step(DRIVE_SLOW);
    assert_eq!(st.reward, -2.0);
}

#[test]
fn a_fast_person_walks_slowly_one_drive_in_ten() {
    // Noise (i): on a fast drive a c_fast person falls 3 m behind (within
    // d_max: still -1) with probability 0.1.
    let mut e = env();
    e.set_capabilities(C_FAST);
    e.reset(Some(2));
    let (n, mut behind) = (20_000, 0);
    for _ in 0..n {
        e.place(0, 0, Answer::None, false);
        let st = e.step(DRIVE_FAST);
        assert_eq!(st.reward, -1.0);
        if e.status() == DistanceStatus::Safe {
            assert_eq!(e.distance(), 4.0);
            behind += 1;
        }
    }
    assert_freq(behind, n, 0.1, "slow walks of a c_fast person");
    // From 4 m behind, a second slow walk takes them beyond d_max: -20.
    let mut p = params();
    p.slow_walk_prob = 1.0;
    let mut e2 = ScavengerEnv::new(p).unwrap();
    e2.set_capabilities(C_FAST);
    e2.reset(Some(3));
    e2.place(0, 0, Answer::None, false);
    assert_eq!(e2.step(DRIVE_FAST).reward, -1.0);
    assert_eq!(e2.step(DRIVE_FAST).reward, -20.0);
}

#[test]
fn accept_takes_the_answer_and_is_rewarded_80_30_or_0() {
    let mut e = exact();
    e.set_capabilities(ALL);
    e.reset(Some(4));
    // Red ball in room 2, everything else in room 5.
    e.set_layout([2, 5, 5, 5], 0);
    // Correct "yes": located, 80; the object is found; next target.
    e.place(2, RED_BALL, Answer::Yes, false);
    let st = e.step(ACCEPT);
    assert_eq!(st.reward, 80.0);
    assert_eq!(
        (e.found(), e.target(), e.answer()),
        (1, CHICKPEAS, Answer::None)
    );
    // Correct "no" for an absent object: 30.
    e.place(2, CHICKPEAS, Answer::No, false);
    assert_eq!(e.step(ACCEPT).reward, 30.0);
    // False positive and false negative: 0, nothing found.
    e.place(2, CHICKPEAS, Answer::Yes, false);
    assert_eq!(e.step(ACCEPT).reward, 0.0);
    e.place(2, RED_BALL, Answer::No, false);
    assert_eq!(e.step(ACCEPT).reward, 0.0);
    assert_eq!((e.found(), e.target()), (0, CHICKPEAS));
    // Nothing to accept before asking: a no-op that costs the step.
    let obs = e.place(2, RED_BALL, Answer::None, false);
    let st = e.step(ACCEPT);
    assert_eq!((st.reward, st.obs, e.target()), (0.0, obs, RED_BALL));
}

#[test]
fn inform_scans_and_is_rewarded_60_20_or_0() {
    let mut e = exact();
    e.set_capabilities(ALL);
    e.reset(Some(5));
    e.set_layout([2, 2, 5, 5], 0);
    e.place(2, RED_BALL, Answer::None, false);
    assert_eq!(e.step(INFORM).reward, 60.0);
    assert_eq!(e.found(), 1);
    e.place(2, BREADSTICKS, Answer::None, false);
    assert_eq!(e.step(INFORM).reward, 20.0);
    // A scan that reports everything: a false positive earns 0.
    let mut p = params();
    p.scan_false_positive_prob = 1.0;
    let mut e = ScavengerEnv::new(p).unwrap();
    e.reset(Some(5));
    e.set_layout([2, 2, 5, 5], 0);
    e.place(2, BREADSTICKS, Answer::None, false);
    assert_eq!(e.step(INFORM).reward, 0.0);
    // A target seen on entering is reported without a scan.
    let mut p = params();
    p.scan_miss_prob = 1.0;
    let mut e = ScavengerEnv::new(p).unwrap();
    e.reset(Some(5));
    e.set_layout([2, 2, 5, 5], 0);
    e.place(2, CHICKPEAS, Answer::None, true);
    assert_eq!(e.step(INFORM).reward, 60.0);
    e.place(2, CHICKPEAS, Answer::None, false);
    assert_eq!(e.step(INFORM).reward, 0.0, "scan misses with probability 1");
}

#[test]
fn reject_scans_instead_of_the_answer_and_is_rewarded_40_10_or_0() {
    let mut e = exact();
    e.set_capabilities(ALL);
    e.reset(Some(6));
    e.set_layout([2, 5, 5, 5], 0);
    // The person said "no", the robot rejects and its scan finds the ball.
    e.place(2, RED_BALL, Answer::No, false);
    assert_eq!(e.step(REJECT).reward, 40.0);
    assert_eq!(e.found(), 1);
    // The person said "yes", the scan shows nothing, rightly: 10.
    e.place(2, CHICKPEAS, Answer::Yes, false);
    assert_eq!(e.step(REJECT).reward, 10.0);
    // Nothing to reject before asking: a no-op.
    let obs = e.place(2, CHICKPEAS, Answer::None, false);
    let st = e.step(REJECT);
    assert_eq!((st.reward, st.obs), (0.0, obs));
    // A scan that misses: the rejected "yes" was right, 0.
    let mut p = params();
    p.scan_miss_prob = 1.0;
    let mut e = ScavengerEnv::new(p).unwrap();
    e.reset(Some(6));
    e.set_layout([2, 5, 5, 5], 0);
    e.place(2, RED_BALL, Answer::Yes, false);
    assert_eq!(e.step(REJECT).reward, 0.0);
}

#[test]
fn a_room_is_done_after_four_decisions_and_the_hunt_ends_leaving_the_last_room() {
    let mut e = exact();
    e.set_capabilities(ALL);
    e.reset(Some(7));
    e.set_layout([0, 0, 1, 1], 0);
    let obs = e.place(0, RED_BALL, Answer::None, false);
    let mut total = 0.0;
    for _ in 0..4 {
        e.step(ASK);
        total += e.step(ACCEPT).reward;
    }
    assert_eq!(total, 80.0 + 80.0 + 30.0 + 30.0);
    assert_eq!((e.target(), e.found()), (4, 0b11));
    // Every decision is now a no-op.
    let done = e.step(ASK).obs;
    for a in [ASK, INFORM, ACCEPT, REJECT] {
        let st = e.step(a);
        assert_eq!((st.reward, st.obs, st.terminated), (0.0, done, false));
    }
    assert_ne!(obs, done);
    // Drives lead through the rooms, where the first object not found
    // yet is the target; leaving the last room terminates.
    for room in 1..6 {
        let st = e.step(DRIVE_SLOW);
        assert!(!st.terminated);
        assert_eq!((e.room(), e.target()), (room, BREADSTICKS));
    }
    assert!(e.step(DRIVE_SLOW).terminated);
}

#[test]
fn found_objects_are_not_searched_again_and_the_last_find_ends_the_hunt() {
    let mut e = exact();
    e.set_capabilities(ALL);
    e.reset(Some(18));
    // Red ball and breadsticks in room 1, chickpeas in 0, speaker in 2.
    e.set_layout([1, 0, 1, 2], 0);
    e.place(0, RED_BALL, Answer::None, false);
    assert_eq!(e.step(INFORM).reward, 20.0, "no red ball in room 0");
    assert_eq!(e.step(INFORM).reward, 60.0, "chickpeas found");
    assert_eq!((e.found(), e.target()), (0b0010, BREADSTICKS));
    e.step(INFORM);
    e.step(INFORM);
    assert_eq!(e.target(), 4);
    // Room 1: the chickpeas are skipped, after the red ball comes the
    // breadsticks.
    e.step(DRIVE_SLOW);
    assert_eq!(e.target(), RED_BALL);
    assert_eq!(e.step(INFORM).reward, 60.0);
    assert_eq!(e.target(), BREADSTICKS);
    assert_eq!(e.step(INFORM).reward, 60.0);
    assert_eq!((e.found(), e.target()), (0b0111, SPEAKER));
    e.step(INFORM);
    // Room 2: only the speaker is left; finding it ends the hunt.
    let st = e.step(DRIVE_SLOW);
    assert!(!st.terminated);
    assert_eq!(e.target(), SPEAKER);
    e.step(ASK);
    let st = e.step(ACCEPT);
    assert_eq!((st.reward, st.terminated, e.found()), (80.0, true, 0b1111));
}

#[test]
fn episodes_are_truncated_at_max_steps() {
    let mut e = env();
    e.set_capabilities(ALL);
    e.reset(Some(8));
    for t in 1..=100 {
        let st = e.step(ASK);
        assert_eq!(st.truncated, t == 100, "step {t}");
        assert!(!st.terminated);
    }
}

#[test]
fn the_person_perceives_what_their_capabilities_allow() {
    let mut e = exact();
    e.reset(Some(9));
    // Red ball in room 0, a decoy in room 1; breadsticks and speaker in 1.
    e.set_layout([0, 2, 1, 1], 0b10);
    let ask = |e: &mut ScavengerEnv, room, target| {
        e.place(room, target, Answer::None, false);
        e.step(ASK);
        e.answer()
    };
    // c_color tells the decoy from the red ball; without, a decoy is a yes.
    e.set_capabilities(C_COLOR);
    assert_eq!(ask(&mut e, 1, RED_BALL), Answer::No);
    assert_eq!(ask(&mut e, 0, RED_BALL), Answer::Yes);
    e.set_capabilities(0);
    assert_eq!(ask(&mut e, 1, RED_BALL), Answer::Yes);
    assert_eq!(ask(&mut e, 0, RED_BALL), Answer::Yes);
    assert_eq!(ask(&mut e, 2, RED_BALL), Answer::No);
    // Chickpeas: anyone.
    assert_eq!(ask(&mut e, 2, CHICKPEAS), Answer::Yes);
    assert_eq!(ask(&mut e, 1, CHICKPEAS), Answer::No);
    // Breadsticks: without c_sight the person looks round the room (below,
    // a_person_without_c_sight_looks_round_the_room) and finds them.
    assert_eq!(ask(&mut e, 1, BREADSTICKS), Answer::Yes);
    assert_eq!(ask(&mut e, 2, BREADSTICKS), Answer::No);
    e.set_capabilities(C_SIGHT);
    assert_eq!(ask(&mut e, 1, BREADSTICKS), Answer::Yes);
    assert_eq!(ask(&mut e, 2, BREADSTICKS), Answer::No);
    // The speaker needs c_sound: without, the music is "here" everywhere.
    e.set_capabilities(0);
    assert_eq!(ask(&mut e, 2, SPEAKER), Answer::Yes);
    e.set_capabilities(C_SOUND);
    assert_eq!(ask(&mut e, 2, SPEAKER), Answer::No);
    assert_eq!(ask(&mut e, 1, SPEAKER), Answer::Yes);
}

#[test]
fn the_person_answers_wrongly_one_time_in_ten() {
    // Noise (vi), for a capable person and a present object.
    let mut e = env();
    e.set_capabilities(ALL);
    e.reset(Some(10));
    e.set_layout([0, 0, 1, 1], 0);
    let (n, mut wrong) = (20_000, 0);
    for _ in 0..n {
        e.place(0, CHICKPEAS, Answer::None, false);
        e.step(ASK);
        wrong += (e.answer() == Answer::No) as usize;
    }
    assert_freq(wrong, n, 0.1, "wrong answers");
}

/// Drives from room 0 into room 1, where object `target`'s layout puts
/// it iff `present`, and decides the objects before it by inform.
fn enter_room_1(e: &mut ScavengerEnv, target: usize) -> bool {
    e.place(0, 4, Answer::None, false);
    e.step(DRIVE_SLOW);
    for _ in 0..target {
        // Move the target on without looking at the robot's sight flag of
        // the earlier objects (their rooms are elsewhere).
        e.step(INFORM);
    }
    assert_eq!(e.target(), target);
    e.seen()
}

#[test]
fn the_robot_sees_a_target_on_entering_half_the_time() {
    // Noise (ii), and the speaker's (iv) 0.1; an absent target is never seen.
    let mut e = env();
    e.set_capabilities(ALL);
    e.reset(Some(11));
    let n = 20_000;
    for (target, p) in [(RED_BALL, 0.5), (CHICKPEAS, 0.5), (SPEAKER, 0.1)] {
        let mut layout = [3; 4];
        layout[target] = 1;
        let mut seen = 0;
        for _ in 0..n {
            e.set_layout(layout, 0);
            seen += enter_room_1(&mut e, target) as usize;
        }
        assert_freq(seen, n, p, &format!("sight of object {target} on entering"));
    }
    e.set_layout([3; 4], 0);
    assert!((0..1000).all(|_| !enter_room_1(&mut e, CHICKPEAS)));
}

#[test]
fn scans_miss_one_in_five_and_report_one_in_five_absent_objects() {
    // Noise (iii) misses, (iv) the speaker found by the robot itself, (v)
    // false positives, measured through inform's rewards.
    let mut e = env();
    e.set_capabilities(ALL);
    e.reset(Some(12));
    e.set_layout([1, 1, 3, 1], 0);
    let n = 20_000;
    for (target, reward, p, what) in [
        (RED_BALL, 60.0, 0.8, "scan finds a present target"),
        (SPEAKER, 60.0, 0.1, "scan finds the speaker"),
        (BREADSTICKS, 0.0, 0.2, "false positive of a scan"),
    ] {
        let mut hits = 0;
        for _ in 0..n {
            e.place(1, target, Answer::None, false);
            hits += (e.step(INFORM).reward == reward) as usize;
        }
        assert_freq(hits, n, p, what);
    }
}

#[test]
fn the_referee_places_objects_by_the_weights_and_decoys_with_p_one_half() {
    let p = params();
    let mut e = ScavengerEnv::new(p.clone()).unwrap();
    e.set_capabilities(ALL);
    e.reset(Some(13));
    let n = 30_000;
    let mut rooms = [[0usize; 6]; 4];
    let mut decoys = [0usize; 6];
    for _ in 0..n {
        e.reset(None);
        for (o, &r) in e.object_rooms().iter().enumerate() {
            rooms[o][r] += 1;
        }
        let ball = e.object_rooms()[RED_BALL];
        for (r, d) in decoys.iter_mut().enumerate() {
            if e.decoys() & (1 << r) != 0 {
                assert_ne!(r, ball, "a decoy where the red ball is");
                *d += 1;
            }
        }
    }
    for (o, w) in p.placement.lists().iter().enumerate() {
        let total: f64 = w.iter().sum();
        for r in 0..6 {
            assert_freq(
                rooms[o][r],
                n,
                w[r] / total,
                &format!("object {o} in room {r}"),
            );
        }
    }
    // A decoy in a ball room r with probability P(ball not in r) * 0.5.
    for (r, &d) in decoys.iter().enumerate() {
        let w = &p.placement.red_ball;
        let want = if w[r] > 0.0 {
            (1.0 - w[r] / 4.0) * 0.5
        } else {
            0.0
        };
        assert_freq(d, n, want, &format!("decoy in room {r}"));
    }
}

#[test]
fn the_same_seed_gives_the_same_episodes() {
    let run = |seed| {
        let mut e = env();
        e.set_capabilities(C_SIGHT | C_FAST);
        let mut out = vec![e.reset(Some(seed))];
        for i in 0..500 {
            let st = e.step(i * 7 % 6);
            out.push(st.obs * 1000 + st.reward as i32 as usize % 1000);
            if st.terminated || st.truncated {
                out.push(e.reset(None));
            }
        }
        out
    };
    assert_eq!(run(14), run(14));
    assert_ne!(run(14), run(15));
}

#[test]
fn observations_are_distinct_states_in_range() {
    let mut e = env();
    let n = e.n_states();
    assert_eq!(n, 6 * 16 * 5 * 3 * 3);
    let mut seen = std::collections::HashSet::new();
    e.reset(Some(16));
    for room in 0..6 {
        for target in 0..5 {
            for answer in [Answer::None, Answer::Yes, Answer::No] {
                let obs = e.place(room, target, answer, false);
                assert!(obs < n);
                assert!(seen.insert(obs), "two situations share state {obs}");
                // What the robot saw on entering is not in the state
                // (the thesis's state list, §5.4.2).
                assert_eq!(e.place(room, target, answer, true), obs);
            }
        }
    }
}

#[test]
fn after_an_answer_only_accept_and_reject_decide() {
    // §5.4.2: "ask ... Then, the robot has two actions: accept and
    // reject"; inform is the claim made without asking.
    let mut e = exact();
    e.set_capabilities(ALL);
    e.reset(Some(17));
    e.set_layout([2, 5, 5, 5], 0);
    for answer in [Answer::Yes, Answer::No] {
        for a in [ASK, INFORM] {
            let obs = e.place(2, RED_BALL, answer, false);
            let st = e.step(a);
            assert_eq!(
                (st.reward, st.obs, e.target(), e.answer(), e.found()),
                (0.0, obs, RED_BALL, answer, 0),
                "action {a} after answer {answer:?}"
            );
        }
    }
    // Before an answer, inform decides (60: the ball is here) and ask
    // stores an answer.
    e.place(2, RED_BALL, Answer::None, false);
    assert_eq!(e.step(INFORM).reward, 60.0);
    e.place(2, RED_BALL, Answer::None, false);
    e.step(ASK);
    assert_eq!(e.answer(), Answer::Yes);
}

#[test]
fn bad_parameters_are_rejected_with_the_key() {
    let mut p = params();
    p.placement.speaker.pop();
    let err = ScavengerEnv::new(p).unwrap_err().to_string();
    assert!(err.contains("task.placement.speaker"), "{err}");
    // The list whose length is wrong is named, whichever it is (the
    // rooms are as many as the other lists have).
    let mut p = params();
    p.placement.red_ball = vec![1.0; 3];
    let err = ScavengerEnv::new(p).unwrap_err().to_string();
    assert_eq!(
        err,
        "task.placement.red_ball: 3 weights, but the rooms are 6 (as the other lists have): each list must have 6, one weight per room"
    );
    let mut p = params();
    p.placement.red_ball = vec![1.0; 3];
    p.placement.chickpeas = vec![1.0; 3];
    let err = ScavengerEnv::new(p).unwrap_err().to_string();
    assert!(
        err.contains("red_ball has 3, chickpeas has 3, breadsticks has 6, speaker has 6"),
        "{err}"
    );
    let mut p = params();
    p.scan_miss_prob = 1.5;
    let err = ScavengerEnv::new(p).unwrap_err();
    assert!(
        matches!(&err, ParamError::OutOfRange { key, value, .. }
            if key == "task.scan_miss_prob" && *value == 1.5),
        "{err}"
    );
    let mut p = params();
    p.placement.chickpeas = vec![0.0; 6];
    let err = ScavengerEnv::new(p).unwrap_err().to_string();
    assert!(err.contains("sum to 0"), "{err}");
    let mut p = params();
    p.actions.remove("reject");
    let err = ScavengerEnv::new(p).unwrap_err().to_string();
    assert!(err.contains("`reject` is missing"), "{err}");
    let mut p = params();
    p.actions.insert("ask".into(), vec!["c_smell".into()]);
    let err = ScavengerEnv::new(p).unwrap_err().to_string();
    assert!(err.contains("c_smell"), "{err}");
    for gap in [1.0, 4.5] {
        let mut p = params();
        p.point_gap = gap;
        let err = ScavengerEnv::new(p).unwrap_err().to_string();
        assert!(err.contains("task.point_gap"), "{err}");
    }
    for gap in [4.0, 2.0] {
        let mut p = params();
        p.search_gap = gap;
        let err = ScavengerEnv::new(p).unwrap_err().to_string();
        assert!(err.contains("task.search_gap"), "{err}");
    }
    // Every refusal above is the parameters' own check, word for word
    // (one owner of every range: `ScavengerParams::validate`), so a grid
    // refuses it when it loads.
    let mut p = params();
    p.follow_gap = -1.0;
    let check = p.validate().unwrap_err().to_string();
    assert_eq!(
        check,
        "task.follow_gap = -1: must be a non-negative distance (m)"
    );
    assert_eq!(ScavengerEnv::new(p).unwrap_err().to_string(), check);
}

#[test]
fn a_person_without_c_sight_looks_round_the_room() {
    // The box is far from the room's centre (§5.4.4): a person without
    // c_sight cannot see it from beside the robot, walks round the room to
    // look (search_gap = 6 m, beyond d_max: "far") and finds it if it is
    // there. A capable person sees it from the centre.
    let mut e = exact();
    e.reset(Some(22));
    // Breadsticks in room 1.
    e.set_layout([0, 2, 1, 4], 0);
    let ask = |e: &mut ScavengerEnv, room| {
        e.place(room, BREADSTICKS, Answer::None, false);
        e.step(ASK);
        (e.answer(), e.status(), e.distance())
    };
    let far = DistanceStatus::Far;
    e.set_capabilities(ALL & !C_SIGHT);
    assert_eq!(ask(&mut e, 1), (Answer::Yes, far, 6.0));
    assert_eq!(ask(&mut e, 3), (Answer::No, far, 6.0));
    // Only the breadsticks send them round the room.
    e.place(2, CHICKPEAS, Answer::None, false);
    e.step(ASK);
    assert_eq!(
        (e.answer(), e.status()),
        (Answer::Yes, DistanceStatus::Safe)
    );
    e.set_capabilities(ALL);
    assert_eq!(ask(&mut e, 1), (Answer::Yes, DistanceStatus::Safe, 3.0));
    assert_eq!(ask(&mut e, 3), (Answer::No, DistanceStatus::Close, 1.0));
    // The states after the look are the person's own: (no, far) and
    // (no, close) differ.
    e.set_capabilities(ALL & !C_SIGHT);
    e.place(3, BREADSTICKS, Answer::None, false);
    let looked = e.step(ASK).obs;
    e.set_capabilities(ALL);
    e.place(3, BREADSTICKS, Answer::None, false);
    let seen = e.step(ASK).obs;
    assert_ne!(looked, seen);
    // They come back on the next action: accepting the "no" of an empty
    // room pays 30 and the person is close again.
    e.set_capabilities(ALL & !C_SIGHT);
    e.place(3, BREADSTICKS, Answer::None, false);
    e.step(ASK);
    assert_eq!(e.step(ACCEPT).reward, 30.0);
    assert_eq!(e.status(), DistanceStatus::Close);
    // A drive straight after the look leaves them beyond d_max: -10 slow.
    e.place(3, BREADSTICKS, Answer::None, false);
    e.step(ASK);
    assert_eq!(e.step(DRIVE_SLOW).reward, -10.0);
    // Noise (vi) reverses the answer, not the walk: by frequency, "yes"
    // one time in ten in a room without the box.
    let mut e = env();
    e.set_capabilities(ALL & !C_SIGHT);
    e.reset(Some(23));
    e.set_layout([0, 2, 1, 4], 0);
    let (n, mut yes, mut far_count) = (20_000, 0, 0);
    for _ in 0..n {
        e.place(3, BREADSTICKS, Answer::None, false);
        e.step(ASK);
        yes += (e.answer() == Answer::Yes) as usize;
        far_count += (e.status() == far) as usize;
    }
    assert_eq!(far_count, n);
    assert_freq(yes, n, 0.1, "yes after looking round an empty room");
}

#[test]
fn a_done_room_offers_only_the_drives() {
    // With nothing left to decide there is no target to ask about,
    // inform on, accept or reject: only the two drives are available.
    let mut e = exact();
    e.set_capabilities(ALL);
    e.reset(Some(24));
    let drives = 1 << DRIVE_SLOW | 1 << DRIVE_FAST;
    let all = (1 << 6) - 1;
    for room in 0..e.n_rooms() {
        for answer in [Answer::None, Answer::Yes, Answer::No] {
            for target in 0..4 {
                let s = e.place(room, target, answer, false);
                assert_eq!(e.legal_actions(s), all, "room {room} target {target}");
            }
            let s = e.place(room, 4, answer, false);
            assert_eq!(e.legal_actions(s), drives, "room {room} done");
        }
    }
    // Deciding the last object of a room leads into a done state.
    e.set_layout([2, 5, 5, 5], 0);
    e.place(2, RED_BALL, Answer::None, false);
    e.step(INFORM); // red ball, found
    for _ in 0..3 {
        e.step(INFORM);
    }
    assert_eq!(e.target(), 4);
    let next = e.step(DRIVE_SLOW).obs;
    assert_eq!(e.legal_actions(next), all);
}

#[test]
fn a_person_who_locates_the_target_walks_to_it() {
    // §5.4.1 "the person identifying objects": asked about the target, a
    // person who located it walks to it (point_gap = 3 m, "safe"); one who
    // did not stays by the robot. Without c_sound the music is heard but
    // not located: "yes", and no walk.
    let mut e = exact();
    e.reset(Some(19));
    // Red ball in room 0, a decoy in room 1; chickpeas in 2; breadsticks
    // and speaker in 1.
    e.set_layout([0, 2, 1, 1], 0b10);
    let ask = |e: &mut ScavengerEnv, room, target| {
        e.place(room, target, Answer::None, false);
        e.step(ASK);
        (e.answer(), e.status())
    };
    let (yes, no) = (Answer::Yes, Answer::No);
    let (close, safe) = (DistanceStatus::Close, DistanceStatus::Safe);
    e.set_capabilities(ALL);
    assert_eq!(ask(&mut e, 2, CHICKPEAS), (yes, safe));
    assert_eq!(e.distance(), 3.0);
    assert_eq!(ask(&mut e, 1, CHICKPEAS), (no, close));
    assert_eq!(ask(&mut e, 1, SPEAKER), (yes, safe));
    assert_eq!(ask(&mut e, 2, SPEAKER), (no, close));
    assert_eq!(ask(&mut e, 1, BREADSTICKS), (yes, safe));
    // Without c_sound: "yes" everywhere, never a walk.
    e.set_capabilities(ALL & !C_SOUND);
    assert_eq!(ask(&mut e, 1, SPEAKER), (yes, close));
    assert_eq!(ask(&mut e, 2, SPEAKER), (yes, close));
    // Without c_sight: the person looks round the room (far), below.
    e.set_capabilities(ALL & !C_SIGHT);
    assert_eq!(ask(&mut e, 1, BREADSTICKS), (yes, DistanceStatus::Far));
    // Without c_color: the decoy is taken for the red ball and shown.
    e.set_capabilities(ALL & !C_COLOR);
    assert_eq!(ask(&mut e, 1, RED_BALL), (yes, safe));
    e.set_capabilities(ALL);
    assert_eq!(ask(&mut e, 1, RED_BALL), (no, close));
    // The walk is part of the state: (yes, safe) and (yes, close) differ.
    e.set_capabilities(ALL);
    e.place(1, SPEAKER, Answer::None, false);
    let shown = e.step(ASK).obs;
    e.set_capabilities(ALL & !C_SOUND);
    e.place(1, SPEAKER, Answer::None, false);
    let heard = e.step(ASK).obs;
    assert_ne!(shown, heard);
    // The person comes back on the next action: accepting, 80, close.
    e.set_capabilities(ALL);
    e.place(2, CHICKPEAS, Answer::None, false);
    e.step(ASK);
    assert_eq!(e.step(ACCEPT).reward, 80.0);
    assert_eq!(e.status(), close);
    // A drive straight after the answer: the gap (3 m) is within d_max.
    e.place(2, CHICKPEAS, Answer::None, false);
    e.step(ASK);
    assert_eq!(e.step(DRIVE_SLOW).reward, -2.0);
    assert_eq!(e.distance(), 3.0);
    // Asking again (a no-op once answered) moves no one.
    e.place(2, CHICKPEAS, Answer::Yes, false);
    e.step(ASK);
    assert_eq!(e.status(), close);
}

#[test]
fn a_wrong_answer_does_not_change_the_walk() {
    // Noise (vi) reverses the answer, not what the person located.
    let mut p = params();
    p.answer_error_prob = 1.0;
    p.enter_miss_prob = 1.0;
    let mut e = ScavengerEnv::new(p).unwrap();
    e.set_capabilities(ALL);
    e.reset(Some(20));
    e.set_layout([0, 2, 1, 1], 0);
    e.place(2, CHICKPEAS, Answer::None, false);
    e.step(ASK);
    assert_eq!((e.answer(), e.status()), (Answer::No, DistanceStatus::Safe));
    e.place(1, CHICKPEAS, Answer::None, false);
    e.step(ASK);
    assert_eq!(
        (e.answer(), e.status()),
        (Answer::Yes, DistanceStatus::Close)
    );
    // Over many draws with (vi) = 0.1, a walk comes with "yes" 9 times in 10.
    let mut e = env();
    e.set_capabilities(ALL);
    e.reset(Some(21));
    e.set_layout([0, 2, 1, 1], 0);
    let (n, mut walked, mut yes) = (20_000, 0, 0);
    for _ in 0..n {
        e.place(2, CHICKPEAS, Answer::None, false);
        e.step(ASK);
        walked += (e.status() == DistanceStatus::Safe) as usize;
        yes += (e.answer() == Answer::Yes) as usize;
    }
    assert_eq!(walked, n);
    assert_freq(yes, n, 0.9, "yes of a person who located the target");
}
