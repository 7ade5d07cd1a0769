//! Helpers shared by the `store_*` tests: a small synthetic sweep whose unit
//! data is a pure function of (config, trial), and bit-level comparisons.
#![allow(dead_code)]

use std::path::Path;

use capfarm_results::{ConfigMeta, ResultsFile, SweepHeader, UnitRecord};
use rand_xoshiro::rand_core::{RngCore, SeedableRng};
use rand_xoshiro::SplitMix64;

pub const CAPS: [&str; 2] = ["c_fast", "c_open"];

/// A sweep of `configs` configurations (ids 0..configs).
pub fn header(configs: usize, trials: usize, episodes: usize, hash: &str) -> SweepHeader {
    SweepHeader {
        capfarm_version: "0.1.0-test".into(),
        grid: "test_grid".into(),
        grid_hash: hash.into(),
        grid_toml: format!("name = \"test_grid\"\ntrials = {trials}\n# hash {hash}\n"),
        capabilities: CAPS.iter().map(|s| s.to_string()).collect(),
        configs: (0..configs)
            .map(|id| ConfigMeta {
                id,
                task: "navigation".into(),
                algorithm: "q".into(),
                init_policy: ["11", "00", "random"][id % 3].into(),
                true_capabilities: vec![(id & 1) as u8, ((id >> 1) & 1) as u8],
                estimator: ["action", "state_policy", "policy"][id % 3].into(),
                exploration: ["rl", "rlc", "rlc_policy"][(id / 3) % 3].into(),
                params: Vec::new(),
            })
            .collect(),
        trials,
        episodes,
        intervals: 20,
    }
}

/// A unit's data, owned.
#[derive(Debug, Clone)]
pub struct Unit {
    pub config: usize,
    pub trial: usize,
    pub returns: Vec<f32>,
    pub steps: Vec<u32>,
    pub beliefs: Vec<f32>,
    pub metrics: [Vec<f32>; 4],
}

impl Unit {
    pub fn rec(&self) -> UnitRecord<'_> {
        UnitRecord {
            config: self.config,
            trial: self.trial,
            returns: &self.returns,
            steps: &self.steps,
            beliefs: &self.beliefs,
            accuracy: &self.metrics[0],
            precision: &self.metrics[1],
            recall: &self.metrics[2],
            hamming: &self.metrics[3],
        }
    }
}

/// The data of unit (config, trial): deterministic, with some units shorter
/// than `episodes` (to exercise padding), a signalling-NaN payload and -0.0
/// (to exercise bit-exactness).
pub fn unit(h: &SweepHeader, config: usize, trial: usize) -> Unit {
    let mut s = SplitMix64::seed_from_u64((config as u64) << 32 | trial as u64);
    let n = if (config + trial) % 4 == 3 {
        h.episodes - 1 - (trial % 5)
    } else {
        h.episodes
    };
    let mut returns: Vec<f32> = (0..n)
        .map(|i| (s.next_u64() % 2000) as f32 * 0.01 - 5.0 + (i % 7) as f32)
        .collect();
    let steps = (0..n).map(|_| (s.next_u64() % 300) as u32).collect();
    let mut beliefs: Vec<f32> = (0..n * CAPS.len())
        .map(|_| (s.next_u64() >> 40) as f32 / (1u64 << 24) as f32)
        .collect();
    if n > 2 {
        returns[1] =
            f32::from_bits(0x7fa0_0000 | (config as u32 & 0xff) << 8 | trial as u32 & 0xff);
        returns[2] = -0.0;
        beliefs[0] = f32::NAN;
    }
    let m = |s: &mut SplitMix64| -> Vec<f32> {
        (0..h.intervals)
            .map(|_| (s.next_u64() % 1001) as f32 / 1000.0)
            .collect()
    };
    let metrics = [m(&mut s), m(&mut s), m(&mut s), m(&mut s)];
    Unit {
        config,
        trial,
        returns,
        steps,
        beliefs,
        metrics,
    }
}

/// Every (config, trial) of the sweep.
pub fn all_units(h: &SweepHeader) -> Vec<(usize, usize)> {
    h.configs
        .iter()
        .flat_map(|c| (0..h.trials).map(move |t| (c.id, t)))
        .collect()
}

/// A deterministic shuffle.
pub fn shuffled<T>(mut v: Vec<T>, seed: u64) -> Vec<T> {
    let mut s = SplitMix64::seed_from_u64(seed);
    for i in (1..v.len()).rev() {
        let j = (s.next_u64() % (i as u64 + 1)) as usize;
        v.swap(i, j);
    }
    v
}

pub const NAN_BITS: u32 = 0x7fc0_0000; // f32::NAN, the store's fill and padding

/// The row of `name` that unit `u` must leave in the file, as bits.
pub fn expected_row(h: &SweepHeader, u: &Unit, name: &str) -> Vec<u32> {
    let pad = |v: &[f32], len: usize| {
        let mut r: Vec<u32> = v.iter().map(|x| x.to_bits()).collect();
        r.resize(len, NAN_BITS);
        r
    };
    match name {
        "return" => pad(&u.returns, h.episodes),
        "steps" => {
            let mut r = u.steps.clone();
            r.resize(h.episodes, 0);
            r
        }
        "belief" => pad(&u.beliefs, h.episodes * CAPS.len()),
        "accuracy" => pad(&u.metrics[0], h.intervals),
        "precision" => pad(&u.metrics[1], h.intervals),
        "recall" => pad(&u.metrics[2], h.intervals),
        "hamming" => pad(&u.metrics[3], h.intervals),
        "episodes" => vec![u.returns.len() as u32],
        "done" => vec![1],
        _ => unreachable!("{name}"),
    }
}

/// The row an undone trial holds.
pub fn empty_row(h: &SweepHeader, name: &str) -> Vec<u32> {
    match name {
        "return" => vec![NAN_BITS; h.episodes],
        "belief" => vec![NAN_BITS; h.episodes * CAPS.len()],
        "steps" => vec![0; h.episodes],
        "episodes" | "done" => vec![0],
        _ => vec![NAN_BITS; h.intervals],
    }
}

/// Checks the file at `path`: it opens, its header is `h`, every trial with
/// `done` = 1 holds exactly its unit's data and every other trial is
/// untouched (NaN / 0). Returns the number of done trials.
pub fn check_file(path: &Path, h: &SweepHeader) -> usize {
    let f =
        ResultsFile::open(path).unwrap_or_else(|e| panic!("{} does not open: {e}", path.display()));
    assert_eq!(f.header(), h, "header read back differs");
    let mut done_count = 0;
    for c in &h.configs {
        let done = f.done(c.id).unwrap();
        assert_eq!(done.len(), h.trials);
        for name in capfarm_results::store::DATASETS {
            let d = f.dataset_bits(c.id, name).unwrap();
            let row_len = d.values.len() / h.trials;
            for (t, &dn) in done.iter().enumerate() {
                let got = &d.values[t * row_len..(t + 1) * row_len];
                let want = if dn == 1 {
                    expected_row(h, &unit(h, c.id, t), name)
                } else {
                    assert_eq!(dn, 0, "done flag not 0/1");
                    empty_row(h, name)
                };
                assert!(
                    got == want.as_slice(),
                    "/configs/{:04}/{name} trial {t} (done={dn}) differs from the expected data",
                    c.id
                );
            }
        }
        done_count += done.iter().filter(|&&d| d == 1).count();
    }
    done_count
}

/// Asserts that two results files hold bit-identical datasets and headers.
pub fn assert_identical(a: &Path, b: &Path) {
    let fa = ResultsFile::open(a).unwrap();
    let fb = ResultsFile::open(b).unwrap();
    assert_eq!(fa.header(), fb.header());
    for c in &fa.header().configs {
        for name in capfarm_results::store::DATASETS {
            let da = fa.dataset_bits(c.id, name).unwrap();
            let db = fb.dataset_bits(c.id, name).unwrap();
            assert_eq!(da.shape, db.shape, "/configs/{:04}/{name} shape", c.id);
            assert!(
                da.values == db.values,
                "/configs/{:04}/{name} differs",
                c.id
            );
        }
    }
}
