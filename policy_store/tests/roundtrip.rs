//! Save → load round trips: bit-exact data, attributes, shapes, order.

mod common;

use capfarm_policy_store::{ArrayData, PolicyStore, Stage, StoreError, ARRAYS_ATTRIBUTE};
use common::*;
use serde_json::json;

fn store() -> (tempfile::TempDir, PolicyStore) {
    let dir = tempfile::tempdir().unwrap();
    let store = PolicyStore::open(&dir.path().join("runs/policies.zarr")).unwrap();
    (dir, store)
}

#[test]
fn round_trip_is_bit_exact_for_many_shapes() {
    let (_dir, store) = store();
    let mut rng = Rng::new(42);
    // Awkward f32 values: signed zero, subnormal, extremes, infinities, NaN payloads.
    let special = vec![
        0.0f32,
        -0.0,
        f32::MIN_POSITIVE / 4.0,
        f32::MAX,
        f32::MIN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::from_bits(0x7fc0_0001),
        f32::from_bits(0xffa0_0000),
        1.0 / 3.0,
    ];
    let random_f32 = |rng: &mut Rng, n: usize| {
        (0..n)
            .map(|_| f32::from_bits(rng.next_u64() as u32))
            .collect::<Vec<_>>()
    };
    let arrays = vec![
        f32_array("special", &[10], special),
        f32_array("q", &[3, 70, 9], qlike(3, 7, 10, 9, 0.8, 3)),
        // Spans several ~1 MiB chunks, the last one partial: [1, 29127, 9] chunks.
        f32_array("big", &[2, 40_000, 9], random_f32(&mut rng, 2 * 40_000 * 9)),
        f32_array("four_d", &[2, 3, 4, 5], random_f32(&mut rng, 120)),
        f32_array("scalar_like", &[1], vec![2.5]),
        f32_array("scalar", &[], vec![-7.25]),
        u64_array("scalar_u64", &[], vec![u64::MAX]),
        u64_array("action_counts", &[4, 9], countlike(4, 9, 1.0, 8)),
        u64_array("state_counts", &[4, 300_000], countlike(4, 300_000, 0.2, 9)),
        u64_array("extremes", &[2, 2], vec![0, 1, u64::MAX, u64::MAX - 1]),
        u64_array("empty", &[0, 9], vec![]),
    ];
    let stage = Stage {
        kind: "pretrain".into(),
        key: "0123456789abcdef0123456789abcdef".into(),
        attributes: attrs(json!({
            "task": "navigation",
            "map": {"name": "navigation", "nodes": 25},
            "params": {"episodes": 800000, "alpha": 0.1, "gamma": 0.95, "epsilon": [1.0, 0.05]},
            "seed": 18_446_744_073_709_551_615u64,
            "negative": -3,
            "tiny": 1e-300,
            "code_version": "pretrain-v1",
            "unicode": "état ✓",
            "none": null,
        })),
        arrays,
    };
    let size = store.save(&stage).unwrap();
    let raw: u64 = stage.arrays.iter().map(|a| a.data.raw_bytes()).sum();
    assert_eq!(size.raw_bytes, raw);
    assert!(size.stored_bytes > 0);
    let back = store
        .load("pretrain", &stage.key)
        .unwrap()
        .expect("saved entry");
    assert_bit_exact(&stage, &back);
    // A fresh handle on the same directory reads the same.
    let again = PolicyStore::open(store.path())
        .unwrap()
        .load("pretrain", &stage.key)
        .unwrap()
        .unwrap();
    assert_bit_exact(&stage, &again);
}

#[test]
fn missing_key_is_none_and_entries_lists_saved_ones() {
    let (_dir, store) = store();
    assert!(store.load("pretrain", "abc123").unwrap().is_none());
    assert!(store.load("sampling", "abc123").unwrap().is_none());
    assert_eq!(store.entries().unwrap(), vec![]);

    store.save(&small_stage("bbb")).unwrap();
    store.save(&small_stage("aaa")).unwrap();
    let counts = Stage {
        kind: "sampling".into(),
        key: "aaa".into(),
        attributes: attrs(json!({"pretrain_key": "aaa", "episodes": 500000})),
        arrays: vec![
            u64_array("action_counts", &[4, 9], countlike(4, 9, 1.0, 1)),
            u64_array("state_counts", &[4, 300], countlike(4, 300, 0.5, 2)),
        ],
    };
    store.save(&counts).unwrap();
    assert_eq!(
        store.entries().unwrap(),
        vec![
            ("pretrain".to_string(), "aaa".to_string()),
            ("pretrain".to_string(), "bbb".to_string()),
            ("sampling".to_string(), "aaa".to_string()),
        ]
    );
    // Same key, other kind: separate entries.
    assert_bit_exact(&counts, &store.load("sampling", "aaa").unwrap().unwrap());
    assert_bit_exact(
        &small_stage("aaa"),
        &store.load("pretrain", "aaa").unwrap().unwrap(),
    );
    assert!(store.load("pretrain", "ccc").unwrap().is_none());
}

#[test]
fn saving_an_existing_key_keeps_the_first_entry() {
    let (_dir, store) = store();
    let first = small_stage("k1");
    store.save(&first).unwrap();
    let mut second = small_stage("k1");
    second.attributes.insert("other".into(), json!(true));
    store.save(&second).unwrap();
    assert_bit_exact(&first, &store.load("pretrain", "k1").unwrap().unwrap());
    assert_eq!(store.entries().unwrap().len(), 1);
}

#[test]
fn stage_with_no_arrays_round_trips() {
    let (_dir, store) = store();
    let stage = Stage {
        kind: "pretrain".into(),
        key: "e".into(),
        attributes: attrs(json!({"a": 1})),
        arrays: vec![],
    };
    let size = store.save(&stage).unwrap();
    assert_eq!((size.raw_bytes, size.stored_bytes), (0, 0));
    assert_eq!(store.load("pretrain", "e").unwrap().unwrap(), stage);
}

#[test]
fn invalid_stages_are_refused_and_nothing_is_written() {
    let (_dir, store) = store();
    let before = snapshot(store.path());
    let ok = small_stage("good");
    let cases: Vec<(Stage, &str)> = vec![
        (
            Stage {
                key: "../escape".into(),
                ..ok.clone()
            },
            "key",
        ),
        (
            Stage {
                key: "".into(),
                ..ok.clone()
            },
            "key",
        ),
        (
            Stage {
                kind: ".staging".into(),
                ..ok.clone()
            },
            "kind",
        ),
        (
            Stage {
                kind: "a/b".into(),
                ..ok.clone()
            },
            "kind",
        ),
        (
            Stage {
                arrays: vec![f32_array("q", &[2, 3], vec![0.0; 5])],
                ..ok.clone()
            },
            "does not match",
        ),
        (
            Stage {
                arrays: vec![
                    f32_array("q", &[1], vec![0.0]),
                    u64_array("q", &[1], vec![0]),
                ],
                ..ok.clone()
            },
            "twice",
        ),
        (
            Stage {
                arrays: vec![f32_array("zarr.json", &[1], vec![0.0])],
                ..ok.clone()
            },
            "array",
        ),
        (
            Stage {
                attributes: attrs(json!({ARRAYS_ATTRIBUTE: ["q"]})),
                ..ok.clone()
            },
            "reserved",
        ),
    ];
    for (stage, needle) in cases {
        let err = store.save(&stage).unwrap_err();
        assert!(matches!(err, StoreError::InvalidStage(_)), "{err}");
        assert!(
            err.to_string().contains(needle),
            "{err} should mention {needle}"
        );
    }
    assert!(store
        .load("pretrain", "../x")
        .unwrap_err()
        .to_string()
        .contains("key"));
    assert_eq!(before, snapshot(store.path()));
}

#[test]
fn saved_size_counts_element_bytes() {
    let (_dir, store) = store();
    let stage = Stage {
        kind: "sampling".into(),
        key: "s".into(),
        attributes: Default::default(),
        arrays: vec![
            u64_array("a", &[3, 5], vec![7; 15]),
            f32_array("b", &[4], vec![1.0; 4]),
        ],
    };
    let size = store.save(&stage).unwrap();
    assert_eq!(size.raw_bytes, 15 * 8 + 4 * 4);
    assert!(matches!(
        store.load("sampling", "s").unwrap().unwrap().arrays[0].data,
        ArrayData::U64(_)
    ));
}

#[test]
fn load_f32_into_reads_chunk_by_chunk_bit_exactly() {
    let (_dir, store) = store();
    let mut rng = Rng::new(7);
    // [1, 29127, 9] chunks: 3 × 2 chunks, the second of each row partial.
    let data: Vec<f32> = (0..3 * 40_000 * 9)
        .map(|_| f32::from_bits(rng.next_u64() as u32))
        .collect();
    let stage = Stage {
        kind: "pretrain".into(),
        key: "into".into(),
        attributes: attrs(json!({})),
        arrays: vec![
            f32_array("q", &[3, 40_000, 9], data.clone()),
            u64_array("counts", &[2], vec![1, 2]),
        ],
    };
    store.save(&stage).unwrap();
    let mut out = vec![0f32; data.len()];
    assert!(store
        .load_f32_into("pretrain", "into", "q", &[3, 40_000, 9], &mut out)
        .unwrap());
    assert!(out
        .iter()
        .zip(&data)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    // Absent entry: false, the output untouched.
    let mut untouched = vec![1.5f32; 4];
    assert!(!store
        .load_f32_into("pretrain", "absent", "q", &[4], &mut untouched)
        .unwrap());
    assert_eq!(untouched, vec![1.5; 4]);
    // Another shape, another type, a missing array: errors.
    let mut wrong = vec![0f32; data.len()];
    let err = store
        .load_f32_into("pretrain", "into", "q", &[3, 9, 40_000], &mut wrong)
        .unwrap_err();
    assert!(err.to_string().contains("expected float32"), "{err}");
    let mut two = vec![0f32; 2];
    assert!(store
        .load_f32_into("pretrain", "into", "counts", &[2], &mut two)
        .is_err());
    assert!(store
        .load_f32_into("pretrain", "into", "nope", &[2], &mut two)
        .unwrap_err()
        .to_string()
        .contains("no array nope"));
}
