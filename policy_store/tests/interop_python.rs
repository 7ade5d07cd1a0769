//! Interoperability: the store opens in another Zarr v3 reader,
//! zarr-python, which reads every array bit for bit and every attribute.
//!
//! Needs `python3` with zarr-python 3 (`pip install 'zarr>=3'`); set
//! `CAPFARM_PYTHON` to use another interpreter. Fails, with that hint, if
//! it is missing.

mod common;

use std::fs;
use std::path::Path;
use std::process::Command;

use capfarm_policy_store::{ArrayData, PolicyStore, Stage};
use common::*;
use serde_json::{json, Value};

fn python() -> String {
    std::env::var("CAPFARM_PYTHON").unwrap_or_else(|_| "python3".into())
}

fn require_zarr_python() {
    let out = Command::new(python())
        .args(["-c", "import zarr, numpy; print(zarr.__version__)"])
        .output();
    let hint = "this test needs zarr-python 3: install it with `pip install 'zarr>=3'` \
                (or set CAPFARM_PYTHON to a python that has it)";
    match out {
        Err(e) => panic!("cannot run {}: {e}; {hint}", python()),
        Ok(o) if !o.status.success() => {
            panic!(
                "{} cannot import zarr: {}; {hint}",
                python(),
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
                    .trim()
            )
        }
        Ok(o) => {
            let v = String::from_utf8_lossy(&o.stdout).trim().to_string();
            let major: u32 = v
                .split('.')
                .next()
                .and_then(|m| m.parse().ok())
                .unwrap_or(0);
            assert!(major >= 3, "zarr-python {v} reads Zarr v2 only; {hint}");
        }
    }
}

fn write_raw(path: &Path, data: &ArrayData) {
    let bytes: Vec<u8> = match data {
        ArrayData::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        ArrayData::U64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
    };
    fs::write(path, bytes).unwrap();
}

#[test]
fn zarr_python_reads_the_store() {
    require_zarr_python();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("policies.zarr");
    let store = PolicyStore::open(&root).unwrap();
    let mut rng = Rng::new(5);
    let stages = [
        Stage {
            kind: "pretrain".into(),
            key: "3f2a9c01d4e5b6a7".into(),
            attributes: attrs(
                json!({"task": "navigation", "map": "configs/maps/navigation.toml",
                "params": {"episodes": 800000, "alpha": 0.1, "gamma": 0.95}, "seed": 2024,
                "code_version": "pretrain-1"}),
            ),
            arrays: vec![
                // Several chunks, the last one partial.
                f32_array("q", &[5, 60_000, 9], qlike(5, 5000, 12, 9, 0.6, 1)),
                f32_array(
                    "special",
                    &[2, 4],
                    vec![
                        0.0,
                        -0.0,
                        f32::INFINITY,
                        f32::NEG_INFINITY,
                        f32::from_bits(0x7fc0_0001),
                        f32::MAX,
                        f32::MIN_POSITIVE / 8.0,
                        1.5,
                    ],
                ),
                f32_array("scalar", &[], vec![3.25]),
                u64_array("env_steps", &[1], vec![rng.next_u64()]),
            ],
        },
        Stage {
            kind: "sampling".into(),
            key: "3f2a9c01d4e5b6a7".into(),
            attributes: attrs(
                json!({"pretrain_key": "3f2a9c01d4e5b6a7", "episodes": 500000, "tau": 0.01}),
            ),
            arrays: vec![
                u64_array("action_counts", &[4, 9], countlike(4, 9, 1.0, 2)),
                u64_array("state_counts", &[4, 300_000], countlike(4, 300_000, 0.3, 3)),
                u64_array("extremes", &[3], vec![0, u64::MAX, 1 << 63]),
                u64_array("empty", &[0, 9], vec![]),
            ],
        },
        Stage {
            kind: "sampling".into(),
            key: "00aa".into(),
            attributes: attrs(json!({"note": "état ✓", "none": null, "list": [1, 2.5, "x"]})),
            arrays: vec![u64_array("state_counts", &[2, 3], vec![1, 2, 3, 4, 5, 6])],
        },
    ];
    // A killed saver's leftover: other readers must not trip on it.
    fs::create_dir_all(root.join(".staging/pretrain-dead-1-0-0/q/c/0")).unwrap();
    fs::write(
        root.join(".staging/pretrain-dead-1-0-0/q/c/0/0"),
        b"partial",
    )
    .unwrap();

    let mut entries = Vec::new();
    for (i, s) in stages.iter().enumerate() {
        store.save(s).unwrap();
        let mut arrays = Vec::new();
        for (j, a) in s.arrays.iter().enumerate() {
            let raw = dir.path().join(format!("{i}_{j}.raw"));
            write_raw(&raw, &a.data);
            arrays.push(json!({"name": a.name, "shape": a.shape, "raw": raw,
                "dtype": match a.data { ArrayData::F32(_) => "float32", ArrayData::U64(_) => "uint64" }}));
        }
        entries.push(json!({"kind": s.kind, "key": s.key, "attributes": Value::Object(s.attributes.clone()), "arrays": arrays}));
    }
    let manifest = dir.path().join("manifest.json");
    fs::write(
        &manifest,
        serde_json::to_vec_pretty(&json!({"store": root, "entries": entries})).unwrap(),
    )
    .unwrap();

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_with_zarr_python.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(&manifest)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(
        out.status.success(),
        "zarr-python could not read the store:\n{text}"
    );
    let n: usize = stages.iter().map(|s| s.arrays.len()).sum();
    assert!(
        text.contains(&format!("zarr-python: {n} arrays ok")),
        "{text}"
    );
}
