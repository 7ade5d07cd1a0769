//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use capfarm_policy_store::{ArrayData, NamedArray, Stage};
use rand_xoshiro::rand_core::{RngCore, SeedableRng};
use rand_xoshiro::SplitMix64;
use serde_json::{json, Map, Value};

/// A tiny deterministic generator for test data (SplitMix64).
pub struct Rng(SplitMix64);
impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(SplitMix64::seed_from_u64(seed))
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Q-table-like data `[P, S, A]` with `S = cells · headings` on a square-ish
/// grid of `cells`: a state the agent visited holds the discounted return
/// of walking to the goal (step reward −1, goal +10, γ = 0.95) from its
/// cell, shifted per action by 0–2 extra steps and per policy, with a
/// relative noise of 1e-3 (Q-learning never fully converges); a state never
/// visited (probability `1 − visited`) holds exact zeros, as Q-learning
/// leaves it.
pub fn qlike(
    p: usize,
    cells: usize,
    headings: usize,
    actions: usize,
    visited: f64,
    seed: u64,
) -> Vec<f32> {
    let side = (cells as f64).sqrt().ceil() as usize;
    let (gamma, step, goal) = (0.95f64, -1.0f64, 10.0f64);
    let value = |n: f64| gamma.powf(n) * goal + step * (1.0 - gamma.powf(n)) / (1.0 - gamma);
    let mut rng = Rng::new(seed);
    let mut out = Vec::with_capacity(p * cells * headings * actions);
    for pi in 0..p {
        let (gx, gy) = (side - 1 - pi % 2, side - 1 - pi / 2 % 2);
        for c in 0..cells {
            let (x, y) = (c % side, c / side);
            let d = (x.abs_diff(gx) + y.abs_diff(gy)) as f64;
            for h in 0..headings {
                let seen = rng.unit() < visited;
                for a in 0..actions {
                    if seen {
                        let extra = ((a + h) % 3) as f64 + 0.1 * pi as f64;
                        let noise = 1.0 + 1e-3 * (rng.unit() - 0.5);
                        out.push((value(d + extra) * noise) as f32);
                    } else {
                        out.push(0.0);
                    }
                }
            }
        }
    }
    out
}

/// Sampling-count-like data `[K, n]`: most entries 0, the rest small counts.
pub fn countlike(k: usize, n: usize, nonzero: f64, seed: u64) -> Vec<u64> {
    let mut rng = Rng::new(seed);
    (0..k * n)
        .map(|_| {
            if rng.unit() < nonzero {
                1 + (rng.next_u64() % 5000)
            } else {
                0
            }
        })
        .collect()
}

pub fn f32_array(name: &str, shape: &[u64], data: Vec<f32>) -> NamedArray {
    NamedArray {
        name: name.into(),
        shape: shape.to_vec(),
        data: ArrayData::F32(data),
    }
}

pub fn u64_array(name: &str, shape: &[u64], data: Vec<u64>) -> NamedArray {
    NamedArray {
        name: name.into(),
        shape: shape.to_vec(),
        data: ArrayData::U64(data),
    }
}

pub fn attrs(v: Value) -> Map<String, Value> {
    v.as_object().expect("object").clone()
}

/// A small pre-training stage with a few arrays.
pub fn small_stage(key: &str) -> Stage {
    let mut rng = Rng::new(7);
    Stage {
        kind: "pretrain".into(),
        key: key.into(),
        attributes: attrs(
            json!({"task": "navigation", "map": "maps/small.txt", "seed": 2024,
                                  "alpha": 0.1, "gamma": 0.95, "code_version": "pretrain-1"}),
        ),
        arrays: vec![
            f32_array("q", &[5, 300, 9], qlike(5, 25, 12, 9, 0.9, 1)),
            u64_array("env_steps", &[1], vec![rng.next_u64()]),
        ],
    }
}

/// Every file and directory under `dir`, with file contents: to check that
/// nothing was modified.
pub fn snapshot(dir: &Path) -> BTreeMap<String, Option<Vec<u8>>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<String, Option<Vec<u8>>>) {
        for e in fs::read_dir(dir).unwrap() {
            let e = e.unwrap();
            let rel = e.path().strip_prefix(root).unwrap().display().to_string();
            if e.file_type().unwrap().is_dir() {
                out.insert(rel, None);
                walk(root, &e.path(), out);
            } else {
                out.insert(rel, Some(fs::read(e.path()).unwrap()));
            }
        }
    }
    let mut out = BTreeMap::new();
    if dir.is_file() {
        out.insert(String::new(), Some(fs::read(dir).unwrap()));
    } else {
        walk(dir, dir, &mut out);
    }
    out
}

/// Bitwise equality of two stages' arrays (NaN-safe).
pub fn assert_bit_exact(a: &Stage, b: &Stage) {
    assert_eq!(a.kind, b.kind);
    assert_eq!(a.key, b.key);
    assert_eq!(a.attributes, b.attributes);
    assert_eq!(a.arrays.len(), b.arrays.len());
    for (x, y) in a.arrays.iter().zip(&b.arrays) {
        assert_eq!(x.name, y.name);
        assert_eq!(x.shape, y.shape, "shape of {}", x.name);
        match (&x.data, &y.data) {
            (ArrayData::F32(u), ArrayData::F32(v)) => {
                assert_eq!(u.len(), v.len());
                assert!(
                    u.iter().zip(v).all(|(p, q)| p.to_bits() == q.to_bits()),
                    "{} differs",
                    x.name
                );
            }
            (ArrayData::U64(u), ArrayData::U64(v)) => assert_eq!(u, v, "{} differs", x.name),
            _ => panic!("{}: data type differs", x.name),
        }
    }
}
