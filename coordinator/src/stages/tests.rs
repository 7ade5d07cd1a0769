//! Tests of the stages: their keys and code versions, the table blocks,
//! and what pre-training and sampling compute (pinned to the versions).

use super::*;
use std::path::Path;

fn keys_of(grid: &str, sets: &[&str]) -> StageKeys {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(grid);
    StageKeys::of(&Grid::load(&path, &sets).unwrap()).expect("a tabular grid has stage keys")
}

fn keys(sets: &[&str]) -> StageKeys {
    keys_of("manipulation_q.toml", sets)
}

/// Every unit goes to the block of its variant's tables, in the order
/// given; blocks without units are left out; a unit's id is
/// `config × trials + trial` with the configuration's seed.
#[test]
fn units_go_to_their_table_block_in_order() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/navigation_q.toml");
    // κ does not change the tables, the pre-training length does:
    // 4 variants in 2 blocks.
    let sweeps = [
        "deploy.kappa=0.3,0.7".to_string(),
        "pretrain.episodes=1000,2000".to_string(),
    ];
    let g = Grid::load_with(&path, &["trials=2".into()], &sweeps).unwrap();
    let groups = block_groups(&g);
    assert_eq!(groups.len(), 2, "{groups:?}");
    let units: Vec<_> = (0..g.configs.len())
        .rev()
        .flat_map(|c| (0..g.trials).map(move |t| (c, t)))
        .map(|(c, t)| g.unit(c, t))
        .collect();
    for u in &units {
        let c = u.config as usize;
        assert_eq!(u.unit, (c * g.trials + u.trial as usize) as u64);
        assert_eq!(u.seed, g.unit_seed(&g.configs[c], u.trial as usize));
    }
    let blocks = by_block(&g, units.iter().copied(), |u| u.config as usize);
    assert_eq!(
        blocks.iter().map(|(g, _)| g.clone()).collect::<Vec<_>>(),
        groups
    );
    let mut seen = 0;
    for (group, us) in &blocks {
        assert!(us
            .iter()
            .all(|u| group.contains(&g.configs[u.config as usize].variant)));
        let at: Vec<_> = us
            .iter()
            .map(|u| units.iter().position(|v| v == u).unwrap())
            .collect();
        assert!(at.windows(2).all(|w| w[0] < w[1]), "order kept: {at:?}");
        seen += us.len();
    }
    assert_eq!(seen, units.len());
    // Units of one block only: the other is left out.
    let first: Vec<_> = units
        .iter()
        .filter(|u| groups[1].contains(&g.configs[u.config as usize].variant))
        .collect();
    let blocks = by_block(&g, first, |u| u.config as usize);
    assert_eq!(blocks.len(), 1);
    assert_eq!(blocks[0].0, groups[1]);
}

/// What the stages compute on small grids of every task model (enabled
/// actions for the Scavenger Hunt, whose finished rooms offer only the
/// drives), pinned to the code versions that key the cache: a change in
/// what pre-training or sampling computes fails here until the version
/// is bumped and the new fingerprint recorded, so that no store serves
/// tables of the old code.
const STAGES_FINGERPRINT: (u32, u32, u64) = (
    PRETRAIN_CODE_VERSION,
    SAMPLING_CODE_VERSION,
    0x5c3e_4405_c7b9_7534,
);

#[test]
fn what_the_stages_compute_is_pinned_to_their_code_versions() {
    // navigation_q with the collaborators it had when the fingerprint
    // was recorded (the grid's choice is not the code's; manipulation_q
    // pins the "prior" path).
    let cases: [(&str, &[&str]); 3] = [
        (
            "navigation_q.toml",
            &[
                "pretrain.episodes=2000",
                "sampling.episodes=200",
                "pretrain.random_capabilities=uniform",
            ],
        ),
        (
            "manipulation_q.toml",
            &["pretrain.episodes=300", "sampling.episodes=30"],
        ),
        (
            "scavenger_q_wide.toml",
            &[
                "pretrain.episodes=400",
                "pretrain.actions=enabled",
                "sampling.episodes=40",
            ],
        ),
    ];
    let dir = std::env::temp_dir().join(format!("capfarm-fingerprint-{}", std::process::id()));
    let mut bits = String::new();
    for (grid, sets) in cases {
        let (g, mut store) = small_grid(grid, sets, &dir);
        let t = prepare(&g, &mut store).unwrap();
        assert!(t.block.iter().all(|v| !v.is_nan()), "{grid}: a NaN table");
        for v in &t.block {
            bits.push_str(&format!("{:08x}", v.to_bits()));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let got = (PRETRAIN_CODE_VERSION, SAMPLING_CODE_VERSION, fnv1a(&bits));
    assert_eq!(
        got, STAGES_FINGERPRINT,
        "the stages compute something else: bump PRETRAIN_CODE_VERSION or SAMPLING_CODE_VERSION (whichever changed) and record {:#018x}",
        got.2
    );
}

#[test]
fn versions_conflict_on_a_part_both_name() {
    let now = "pretrain v5, sampling v2, unit v1";
    assert_eq!(versions_conflict(now, now), None);
    // A file from before a part was recorded is continued.
    assert_eq!(versions_conflict("pretrain v5, sampling v2", now), None);
    assert_eq!(
        versions_conflict("pretrain v5, sampling v2, unit v0", now),
        Some(("unit v0".into(), "unit v1".into()))
    );
    assert_eq!(
        versions_conflict("pretrain v4, sampling v1", now),
        Some(("pretrain v4".into(), "pretrain v5".into()))
    );
    // Tabular and DQN files share only the unit part.
    assert_eq!(versions_conflict("dqn-pretrain v4, unit v1", now), None);
    assert_eq!(
        versions_conflict("dqn-pretrain v4, unit v2", now),
        Some(("unit v2".into(), "unit v1".into()))
    );
}

#[test]
fn stage_keys_follow_the_task_model() {
    // A cached stage of another task model is never reused.
    let base = keys(&[]);
    for set in [
        "task.robot_swap_takes_human_turn=false",
        "task.human_improve_prob=0.8",
        "task.rewards.human_idle=-4.0",
    ] {
        let other = keys(&[set]);
        assert_ne!(other.pretrain, base.pretrain, "{set}");
        assert_ne!(other.sampling, base.sampling, "{set}");
    }
    // The collaborators of pi*(random) (docs/scavenger.md): drawn from
    // the prior, a new key, and a new one when the prior changes.
    let scav = |sets: &[&str]| keys_of("scavenger_q.toml", sets);
    let uniform = scav(&["pretrain.random_capabilities=uniform"]);
    let prior = scav(&["pretrain.random_capabilities=prior"]);
    assert_ne!(prior.pretrain, uniform.pretrain);
    let other = scav(&["pretrain.random_capabilities=prior", "prior.1111=0.7"]);
    assert_ne!(other.pretrain, prior.pretrain);
    // With uniform collaborators the prior is a deployment parameter.
    let uniform_other = scav(&["pretrain.random_capabilities=uniform", "prior.1111=0.7"]);
    assert_eq!(uniform_other.pretrain, uniform.pretrain);
    // The low-prior navigation grid (thesis §5.2.5) deploys with its own
    // prior but pre-trains with navigation_q's (`[pretrain.prior]`):
    // the same pre-trained tables, a stage key of its own without it.
    let nav = keys_of("navigation_q.toml", &[]);
    let low = keys_of("navigation_q_lowprior.toml", &[]);
    assert_eq!(low.pretrain, nav.pretrain);
    let low_own = keys_of(
        "navigation_q_lowprior.toml",
        &["pretrain.prior.00=0.7", "pretrain.prior.11=0.1"],
    );
    assert_ne!(low_own.pretrain, nav.pretrain);
    // Deployment parameters do not touch the stages.
    assert_eq!(keys(&["deploy.kappa=0.4"]), base);
    assert_eq!(keys(&[]), base);
}

#[test]
fn a_deploy_axis_shares_the_stages_and_a_pretrain_axis_has_its_own() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/manipulation_q.toml");
    let sweeps = [
        "deploy.kappa=0.3,0.7".to_string(),
        "pretrain.episodes=1000,2000".to_string(),
    ];
    let g = Grid::load_with(&path, &[], &sweeps).unwrap();
    // deploy.kappa (the first key) varies slowest.
    let of = |v: usize| StageKeys::of(&g.at_variant(v)).unwrap();
    assert_eq!(g.variants.len(), 4);
    assert_eq!(of(0), of(2), "κ changes no stage");
    assert_eq!(of(1), of(3));
    assert_ne!(of(0).pretrain, of(1).pretrain, "pre-training has its own");
    assert_ne!(of(0).sampling, of(1).sampling, "and so sampling");
    assert_eq!(block_groups(&g), vec![vec![0, 2], vec![1, 3]]);
    // The stages of the file's own pre-training are the grid's without
    // the axis: shared with it in the store.
    let plain = Grid::load(&path, &["pretrain.episodes=1000".into()]).unwrap();
    assert_eq!(of(0), StageKeys::of(&plain).unwrap());
    // τ changes no stage but the deployment tables: its own block.
    let tau = Grid::load_with(&path, &[], &["deploy.tau=0.01,0.1".into()]).unwrap();
    assert_eq!(
        StageKeys::of(&tau.at_variant(0)),
        StageKeys::of(&tau.at_variant(1))
    );
    assert_eq!(block_groups(&tau), vec![vec![0], vec![1]]);
}
