//! The reader bins a DQN configuration's per-episode datasets (`return`,
//! `steps`, `belief`) by steps, as the trainer bins its label metrics
//! (docs/dqn.md, "Intervals are formed by steps"), and a Q-learning one by
//! episode; on a real file written through the store.

use capfarm_results::report::load;
use capfarm_results::{ConfigMeta, ReportError, ResultsStore, SweepHeader, UnitRecord};
use std::path::Path;

const NAN: f64 = f64::NAN;
/// The step budget T (= the root `episodes` of a DQN file) and K.
const T: usize = 20;
const K: usize = 4;

fn header(algorithm: &str) -> SweepHeader {
    let meta = |id: usize, algorithm: &str| ConfigMeta {
        id,
        task: "navigation".into(),
        algorithm: algorithm.into(),
        init_policy: "11".into(),
        true_capabilities: vec![1, 0],
        estimator: "policy".into(),
        exploration: ["rl", "rlc"][id].into(),
        params: Vec::new(),
    };
    SweepHeader {
        capfarm_version: "test".into(),
        grid: "dqn_bins".into(),
        grid_hash: "b1".into(),
        grid_toml: "name = \"dqn_bins\"\n".into(),
        capabilities: vec!["c_fast".into(), "c_open".into()],
        // Config 0 of `algorithm`, config 1 Q-learning with the same data.
        configs: vec![meta(0, algorithm), meta(1, "q")],
        trials: 2,
        episodes: T,
        intervals: K,
    }
}

/// Trial 0: 6 episodes of 3, 2, 7, 1, 4, 3 steps; trial 1: 3 of 10, 5, 5
/// (trial 1's last one `last` steps: 5 makes the 20 of the budget).
fn write(path: &Path, h: &SweepHeader, last: u32) {
    let steps: [Vec<u32>; 2] = [vec![3, 2, 7, 1, 4, 3], vec![10, 5, last]];
    let returns: [Vec<f32>; 2] = [vec![1., 2., 3., 4., 5., 6.], vec![10., 20., 30.]];
    let beliefs: [Vec<f32>; 2] = [
        vec![0.1, 0.9, 0.2, 0.8, 0.3, 0.7, 0.4, 0.6, 0.5, 0.5, 0.6, 0.4],
        vec![0.2, 1.0, 0.4, 0.0, 0.8, 0.5],
    ];
    let metric = vec![0.5f32; K];
    let mut s = ResultsStore::open(path, h, true).unwrap();
    for c in 0..2 {
        for t in 0..2 {
            s.write_unit(&UnitRecord {
                config: c,
                trial: t,
                returns: &returns[t],
                steps: &steps[t],
                beliefs: &beliefs[t],
                accuracy: &metric,
                precision: &metric,
                recall: &metric,
                hamming: &metric,
            })
            .unwrap();
        }
    }
    s.finish().unwrap();
}

fn assert_rows(got: &[Vec<f64>], want: &[[f64; K]; 2], what: &str) {
    for (t, (g, w)) in got.iter().zip(want).enumerate() {
        for i in 0..K {
            let ok = (g[i].is_nan() && w[i].is_nan()) || (g[i] - w[i]).abs() < 1e-6;
            assert!(ok, "{what}, trial {t}, interval {i}: {} vs {}", g[i], w[i]);
        }
    }
}

#[test]
fn dqn_episodes_are_binned_by_their_last_step_q_episodes_by_index() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("dqn.h5");
    write(&p, &header("dqn"), 5);
    let sweep = load(&p).unwrap();
    let metric = |c: usize, m: &str| sweep.configs[c].metric(m).unwrap().values.clone();

    // DQN, by steps: interval ⌊4·(t_e − 1)/20⌋ = ⌊(t_e − 1)/5⌋ of the last
    // step t_e. Trial 0 ends episodes at steps 3, 5 (interval 0), 12, 13
    // (2), 17, 20 (3): interval 1 has no episode end. Trial 1 ends them at
    // 10 (1), 15 (2), 20 (3): interval 0 is empty.
    assert_rows(
        &metric(0, "return"),
        &[[1.5, NAN, 3.5, 5.5], [NAN, 10.0, 20.0, 30.0]],
        "dqn return",
    );
    assert_rows(
        &metric(0, "steps"),
        &[[2.5, NAN, 4.0, 3.5], [NAN, 10.0, 5.0, 5.0]],
        "dqn steps",
    );
    assert_rows(
        &metric(0, "belief_c_fast"),
        &[[0.15, NAN, 0.35, 0.55], [NAN, 0.2, 0.4, 0.8]],
        "dqn belief_c_fast",
    );
    assert_rows(
        &metric(0, "belief_c_open"),
        &[[0.85, NAN, 0.65, 0.45], [NAN, 1.0, 0.0, 0.5]],
        "dqn belief_c_open",
    );
    // The label metrics are the file's, per interval, untouched.
    assert_rows(&metric(0, "accuracy"), &[[0.5; K]; 2], "dqn accuracy");

    // Q-learning, by episode: [⌊i·E/4⌋, ⌊(i+1)·E/4⌋). Trial 0 (E = 6):
    // episodes {0}, {1, 2}, {3}, {4, 5}; trial 1 (E = 3): {}, {0}, {1}, {2}.
    assert_rows(
        &metric(1, "return"),
        &[[1.0, 2.5, 4.0, 5.5], [NAN, 10.0, 20.0, 30.0]],
        "q return",
    );
    assert_rows(
        &metric(1, "steps"),
        &[[3.0, 4.5, 1.0, 3.5], [NAN, 10.0, 5.0, 5.0]],
        "q steps",
    );
}

#[test]
fn a_dqn_trial_short_of_its_step_budget_is_a_damaged_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("short.h5");
    // Trial 1 takes 19 of the 20 steps.
    write(&p, &header("dqn"), 4);
    let e = load(&p).unwrap_err();
    let m = e.to_string();
    assert!(matches!(e, ReportError::Store(_)), "{m}");
    assert!(!m.contains('\n'), "{m}");
    assert!(
        m.contains("/configs/0000/steps, trial 1: its 3 episodes take 19 steps")
            && m.contains("root `episodes` (20)"),
        "{m}"
    );
    // A Q-learning configuration's episodes need no such sum.
    write(&p, &header("q"), 4);
    load(&p).unwrap();
}

#[test]
fn a_dqn_files_curves_are_placed_by_step_a_q_files_by_episode() {
    let dir = tempfile::tempdir().unwrap();
    let mut axes = Vec::new();
    for algorithm in ["dqn", "q"] {
        let p = dir.path().join(format!("{algorithm}.h5"));
        let mut h = header(algorithm);
        h.configs[1].algorithm = algorithm.into();
        write(&p, &h, 5);
        let sweep = load(&p).unwrap();
        let figures = capfarm_results::plot::figures(&sweep, false).unwrap();
        let interval_panels: Vec<_> = figures
            .iter()
            .filter(|f| !f.name.starts_with("beliefs_early"))
            .flat_map(|f| &f.panels)
            .collect();
        assert!(!interval_panels.is_empty(), "{algorithm}: no figure");
        for panel in interval_panels {
            for s in &panel.series {
                axes.push((algorithm, panel.x_label.clone(), s.x.clone()));
            }
        }
    }
    // DQN: the middle step of each of the K intervals of the budget T = 20;
    // Q: the middle episode of the most episodes any trial has (6).
    for (algorithm, label, x) in axes {
        let (want_label, want_x) = match algorithm {
            "dqn" => ("Step", [2.5, 7.5, 12.5, 17.5]),
            _ => ("Episode", [0.75, 2.25, 3.75, 5.25]),
        };
        assert_eq!(label, want_label, "{algorithm}");
        assert_eq!(x, want_x, "{algorithm}");
    }
}
