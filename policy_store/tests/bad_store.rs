//! Corrupt, foreign and damaged stores: one clear error, nothing modified.

mod common;

use std::fs;
use std::path::Path;

use capfarm_policy_store::{PolicyStore, StoreError};
use common::*;

/// Opens `path`, expects `NotAStore` mentioning `needle`, and checks that
/// nothing under `path` changed.
fn refused(path: &Path, needle: &str) -> String {
    let before = snapshot(path);
    let err = PolicyStore::open(path).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, StoreError::NotAStore { .. }), "{msg}");
    assert!(
        msg.contains(&path.display().to_string()),
        "{msg} should name the path"
    );
    assert!(msg.contains(needle), "{msg} should mention {needle:?}");
    assert!(!msg.contains('\n'), "one line: {msg}");
    assert_eq!(before, snapshot(path), "{} was modified", path.display());
    msg
}

#[test]
fn random_bytes_in_root_zarr_json() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("policies.zarr");
    PolicyStore::open(&root)
        .unwrap()
        .save(&small_stage("k"))
        .unwrap();
    let mut rng = Rng::new(99);
    let junk: Vec<u8> = (0..257).map(|_| rng.next_u64() as u8).collect();
    fs::write(root.join("zarr.json"), &junk).unwrap();
    let msg = refused(&root, "zarr.json is not valid JSON");
    println!("{msg}");
    // Truncated JSON and an empty file too.
    fs::write(root.join("zarr.json"), br#"{"zarr_format": 3, "node_ty"#).unwrap();
    refused(&root, "not valid JSON");
    fs::write(root.join("zarr.json"), b"").unwrap();
    refused(&root, "not valid JSON");
}

#[test]
fn directory_that_is_not_a_zarr_store() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("photos");
    fs::create_dir_all(root.join("2024")).unwrap();
    fs::write(root.join("notes.txt"), "my notes").unwrap();
    fs::write(root.join("2024/a.jpg"), [0xff, 0xd8, 0xff]).unwrap();
    println!("{}", refused(&root, "no zarr.json"));
}

#[test]
fn a_file_is_not_a_store() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("policies.zarr");
    fs::write(&file, "hello").unwrap();
    println!("{}", refused(&file, "file"));
}

#[test]
fn zarr_store_that_is_not_capfarms() {
    let dir = tempfile::tempdir().unwrap();
    // A Zarr v3 group of another program.
    let other = dir.path().join("other.zarr");
    fs::create_dir_all(other.join("images")).unwrap();
    fs::write(
        other.join("zarr.json"),
        r#"{"zarr_format":3,"node_type":"group","attributes":{"creator":"napari"}}"#,
    )
    .unwrap();
    fs::write(
        other.join("images/zarr.json"),
        r#"{"zarr_format":3,"node_type":"group"}"#,
    )
    .unwrap();
    println!("{}", refused(&other, "another program's store"));
    // A Zarr v3 array at the root.
    let arr = dir.path().join("array.zarr");
    fs::create_dir_all(&arr).unwrap();
    fs::write(
        arr.join("zarr.json"),
        r#"{"zarr_format":3,"node_type":"array","shape":[2],"data_type":"float32","chunk_grid":{"name":"regular","configuration":{"chunk_shape":[2]}},"chunk_key_encoding":{"name":"default"},"fill_value":0.0,"codecs":[{"name":"bytes"}]}"#,
    )
    .unwrap();
    println!("{}", refused(&arr, "not a group"));
    // A Zarr v2 hierarchy (.zgroup, no zarr.json).
    let v2 = dir.path().join("v2.zarr");
    fs::create_dir_all(&v2).unwrap();
    fs::write(v2.join(".zgroup"), r#"{"zarr_format":2}"#).unwrap();
    println!("{}", refused(&v2, "Zarr v2"));
    // JSON, but not Zarr metadata.
    let js = dir.path().join("json.zarr");
    fs::create_dir_all(&js).unwrap();
    fs::write(js.join("zarr.json"), "[1, 2, 3]").unwrap();
    println!("{}", refused(&js, "not Zarr v3 metadata"));
    let v2j = dir.path().join("v2json.zarr");
    fs::create_dir_all(&v2j).unwrap();
    fs::write(
        v2j.join("zarr.json"),
        r#"{"zarr_format":2,"node_type":"group"}"#,
    )
    .unwrap();
    println!("{}", refused(&v2j, "zarr_format 2"));
}

#[test]
fn newer_layout_version_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("p.zarr");
    fs::create_dir_all(&root).unwrap();
    fs::write(
        root.join("zarr.json"),
        r#"{"zarr_format":3,"node_type":"group","attributes":{"capfarm_policy_store":2}}"#,
    )
    .unwrap();
    let before = snapshot(&root);
    let err = PolicyStore::open(&root).unwrap_err();
    assert!(
        matches!(err, StoreError::UnsupportedVersion { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("version 2"), "{err}");
    assert_eq!(before, snapshot(&root));
}

#[test]
fn absent_or_empty_directory_becomes_a_store() {
    let dir = tempfile::tempdir().unwrap();
    let nested = dir.path().join("a/b/policies.zarr");
    PolicyStore::open(&nested).unwrap();
    assert!(nested.join("zarr.json").is_file());
    let empty = dir.path().join("empty");
    fs::create_dir(&empty).unwrap();
    let store = PolicyStore::open(&empty).unwrap();
    store.save(&small_stage("x")).unwrap();
    // Reopening is idempotent and keeps the entries.
    let store = PolicyStore::open(&empty).unwrap();
    assert_eq!(
        store.entries().unwrap(),
        vec![("pretrain".to_string(), "x".to_string())]
    );
}

/// Saves a stage with a multi-chunk array, damages it with `damage`, and
/// expects `DamagedEntry` mentioning `needle`; then a save replaces it.
fn damaged(needle: &str, damage: impl Fn(&Path)) {
    let dir = tempfile::tempdir().unwrap();
    let store = PolicyStore::open(&dir.path().join("p.zarr")).unwrap();
    let mut stage = small_stage("d1");
    stage.arrays.push(f32_array(
        "big",
        &[1, 60_000, 9],
        qlike(1, 5000, 12, 9, 0.5, 2),
    ));
    store.save(&stage).unwrap();
    store.save(&small_stage("other")).unwrap();
    let entry = store.entry_path("pretrain", "d1");
    damage(&entry);
    let err = store.load("pretrain", "d1").unwrap_err();
    let msg = err.to_string();
    println!("{msg}");
    assert!(err.is_damaged_entry(), "{msg}");
    assert!(
        msg.contains("pretrain/d1") && msg.contains(&entry.display().to_string()),
        "{msg}"
    );
    assert!(msg.contains(needle), "{msg} should mention {needle:?}");
    // verify_f32 finds it too, before anything is loaded, in one of the
    // float arrays (q or big).
    let shape = [1, 60_000, 9];
    let verdicts: Vec<_> = [("q", &[5u64, 300, 9][..]), ("big", &shape[..])]
        .into_iter()
        .map(|(name, shape)| store.verify_f32("pretrain", "d1", name, shape))
        .collect();
    assert!(
        verdicts
            .iter()
            .any(|v| v.as_ref().is_err_and(|e| e.is_damaged_entry())),
        "{verdicts:?}"
    );
    assert!(!store
        .verify_f32("pretrain", "absent", "big", &shape)
        .unwrap());
    // Other entries are unaffected; the store still opens; entries() works.
    assert_bit_exact(
        &small_stage("other"),
        &store.load("pretrain", "other").unwrap().unwrap(),
    );
    let first_handle = store;
    let store = PolicyStore::open(first_handle.path()).unwrap();
    assert!(store
        .entries()
        .unwrap()
        .contains(&("pretrain".to_string(), "other".to_string())));
    // Saving again replaces the damaged entry.
    store.save(&stage).unwrap();
    assert!(store.verify_f32("pretrain", "d1", "big", &shape).unwrap());
    assert_bit_exact(&stage, &store.load("pretrain", "d1").unwrap().unwrap());
    assert_bit_exact(
        &stage,
        &first_handle.load("pretrain", "d1").unwrap().unwrap(),
    );
    assert_eq!(store.entries().unwrap().len(), 2);
    // Nothing is left behind in the staging directory.
    assert!(!store.path().join(".staging").exists());
}

#[test]
fn damaged_entry_missing_chunk() {
    damaged("chunk", |e| fs::remove_file(e.join("big/c/0/1/0")).unwrap());
}

#[test]
fn damaged_entry_flipped_byte_in_chunk() {
    damaged("big", |e| {
        let f = e.join("big/c/0/0/0");
        let mut b = fs::read(&f).unwrap();
        let mid = b.len() / 2;
        b[mid] ^= 0x40;
        fs::write(&f, b).unwrap();
    });
}

#[test]
fn damaged_entry_truncated_chunk() {
    damaged("big", |e| {
        let f = e.join("big/c/0/1/0");
        let b = fs::read(&f).unwrap();
        fs::write(&f, &b[..b.len() / 3]).unwrap();
    });
}

#[test]
fn damaged_entry_missing_array_metadata() {
    damaged("array q", |e| {
        fs::remove_file(e.join("q/zarr.json")).unwrap()
    });
}

#[test]
fn damaged_entry_garbage_group_metadata() {
    damaged("zarr.json", |e| {
        fs::write(e.join("zarr.json"), [0u8, 159, 146, 150]).unwrap()
    });
}

#[test]
fn damaged_entry_without_array_list() {
    damaged("capfarm_arrays", |e| {
        fs::write(
            e.join("zarr.json"),
            r#"{"zarr_format":3,"node_type":"group","attributes":{"task":"x"}}"#,
        )
        .unwrap()
    });
}

#[test]
fn damaged_entry_that_is_a_file() {
    damaged("not a directory", |e| {
        fs::remove_dir_all(e).unwrap();
        fs::write(e, "x").unwrap();
    });
}
