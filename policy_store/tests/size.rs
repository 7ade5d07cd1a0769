//! Raw vs stored size for Q-table-like and count-like data. Run with
//! `cargo test -p capfarm-policy-store --test size -- --nocapture` to see
//! the figures. The asserted property: compressible data is stored in
//! fewer bytes than raw.

mod common;

use capfarm_policy_store::{PolicyStore, SavedSize, Stage};
use common::*;
use serde_json::json;

fn report(what: &str, s: SavedSize) {
    println!(
        "size: {what:<58} raw {:>11} B  stored {:>11} B  saved {:5.1} %",
        s.raw_bytes,
        s.stored_bytes,
        s.percent_saved()
    );
}

fn save(
    store: &PolicyStore,
    key: &str,
    arrays: Vec<capfarm_policy_store::NamedArray>,
) -> SavedSize {
    let stage = Stage {
        kind: "pretrain".into(),
        key: key.into(),
        attributes: attrs(json!({"test": key})),
        arrays,
    };
    let size = store.save(&stage).unwrap();
    let back = store.load("pretrain", key).unwrap().unwrap();
    assert_bit_exact(&stage, &back);
    size
}

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data")
            .join(name),
    )
    .unwrap()
}

#[test]
fn real_navigation_tables_compress() {
    let dir = tempfile::tempdir().unwrap();
    let store = PolicyStore::open(&dir.path().join("policies.zarr")).unwrap();
    let q: Vec<f32> = fixture("navigation_q_5x300x9.f32le")
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let u = |name| -> Vec<u64> {
        fixture(name)
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap()))
            .collect()
    };
    let s = save(&store, "realq", vec![f32_array("q", &[5, 300, 9], q)]);
    report("real navigation q f32 [5, 300, 9] (800k episodes)", s);
    assert!(s.stored_bytes < s.raw_bytes, "{s:?}");
    let s = save(
        &store,
        "realcounts",
        vec![
            u64_array(
                "action_counts",
                &[4, 9],
                u("navigation_action_counts_4x9.u64le"),
            ),
            u64_array(
                "state_counts",
                &[4, 300],
                u("navigation_state_counts_4x300.u64le"),
            ),
        ],
    );
    report("real action_counts [4, 9] + state_counts [4, 300] u64", s);
    assert!(s.stored_bytes < s.raw_bytes, "{s:?}");
}

#[test]
fn small_map_tables_compress() {
    let dir = tempfile::tempdir().unwrap();
    let store = PolicyStore::open(&dir.path().join("policies.zarr")).unwrap();
    // 5 policies (2^2 + 1) × (25 cells × 12 headings) × 9 actions.
    for visited in [1.0, 0.9] {
        let q = qlike(5, 25, 12, 9, visited, 11);
        let s = save(
            &store,
            &format!("small{}", (visited * 100.0) as u32),
            vec![f32_array("q", &[5, 300, 9], q)],
        );
        report(
            &format!("q f32 [5, 300, 9], {:.0} % states visited", visited * 100.0),
            s,
        );
        assert!(s.stored_bytes < s.raw_bytes, "{s:?}");
    }
    // Sampling counts [K, A] and [K, S].
    let s = save(
        &store,
        "counts",
        vec![
            u64_array("action_counts", &[4, 9], countlike(4, 9, 1.0, 3)),
            u64_array("state_counts", &[4, 300], countlike(4, 300, 0.3, 4)),
        ],
    );
    report("action_counts u64 [4, 9] + state_counts u64 [4, 300]", s);
    assert!(s.stored_bytes < s.raw_bytes, "{s:?}");
    // An all-zero table: the extreme of compressible.
    let s = save(
        &store,
        "zeros",
        vec![f32_array("q", &[5, 300, 9], vec![0.0; 13500])],
    );
    report("q f32 [5, 300, 9], all zero", s);
    assert!(s.stored_bytes * 10 < s.raw_bytes, "{s:?}");
}

#[test]
fn large_map_tables_compress() {
    let dir = tempfile::tempdir().unwrap();
    let store = PolicyStore::open(&dir.path().join("policies.zarr")).unwrap();
    // 4 policies × (140 000 cells × 12 headings) × 9 actions: 242 MB raw.
    let (p, cells) = (4usize, 140_000usize);
    let s_len = (cells * 12) as u64;
    for visited in [1.0, 0.3] {
        let t = std::time::Instant::now();
        let q = qlike(p, cells, 12, 9, visited, 5);
        let s = save(
            &store,
            &format!("large{}", (visited * 100.0) as u32),
            vec![f32_array("q", &[p as u64, s_len, 9], q)],
        );
        report(
            &format!(
                "q f32 [4, {s_len}, 9], {:.0} % states visited",
                visited * 100.0
            ),
            s,
        );
        println!(
            "size: (generate + save + load + compare: {:.1} s)",
            t.elapsed().as_secs_f64()
        );
        assert!(s.stored_bytes < s.raw_bytes, "{s:?}");
    }
    let s = save(
        &store,
        "large_counts",
        vec![u64_array(
            "state_counts",
            &[4, s_len],
            countlike(4, s_len as usize, 0.3, 9),
        )],
    );
    report(&format!("state_counts u64 [4, {s_len}], 30 % non-zero"), s);
    assert!(s.stored_bytes < s.raw_bytes, "{s:?}");
}
