//! Synthetic results files for tests, examples and the benchmark
//! (plausible learning curves, not a real sweep), written through the
//! store ([`ResultsStore`]), so their layout, chunking and codec are the
//! store's.

use crate::store::{ConfigMeta, ResultsStore, StoreError, SweepHeader, UnitRecord};
use std::path::Path;

/// What to generate.
#[derive(Clone, Debug)]
pub struct SynthSpec {
    /// Trials per configuration.
    pub trials: usize,
    /// Episodes per trial.
    pub episodes: usize,
    /// Learning intervals per trial.
    pub intervals: usize,
    /// Capability names.
    pub capabilities: Vec<String>,
    /// Initial policies.
    pub init_policies: Vec<String>,
    /// Estimators.
    pub estimators: Vec<String>,
    /// Explorations.
    pub explorations: Vec<String>,
    /// Trials left not done in the first configuration (an interrupted
    /// sweep); 0 for a complete one.
    pub undone_in_first: usize,
    /// Seed of the noise.
    pub seed: u64,
    /// Extra axes (docs/grids.md): `(dotted key, values)`, varying slower
    /// than the thesis axes (`id = variant × thesis configurations +
    /// thesis id`); variant `v` adds `10 v` to every return. Empty for
    /// the thesis grids.
    pub axes: Vec<(String, Vec<String>)>,
}

impl SynthSpec {
    /// The navigation_q grid: 3 init × 4 caps × 3 EST × 3 exploration =
    /// 108 configurations, with the given size.
    pub fn navigation(trials: usize, episodes: usize) -> Self {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect();
        Self {
            trials,
            episodes,
            intervals: 20,
            capabilities: s(&["c_fast", "c_open"]),
            init_policies: s(&["11", "00", "random"]),
            estimators: s(&["action", "state_policy", "policy"]),
            explorations: s(&["rl", "rlc", "rlc_policy"]),
            undone_in_first: 0,
            seed: 1,
            axes: Vec::new(),
        }
    }
}

/// Uniform noise in [-1, 1) from a counter (SplitMix64).
fn noise(seed: u64, a: u64, b: u64) -> f32 {
    let z = crate::stats::mix64(
        seed ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xD1B5_4A32_D192_ED03),
    );
    (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
}

/// The configurations of `spec`, in id order: initial policy × true
/// capabilities (all combinations, `11…1` first) × estimator × exploration.
fn configs(spec: &SynthSpec) -> Vec<ConfigMeta> {
    let n = spec.capabilities.len();
    let mut out = Vec::new();
    for params in variants(spec) {
        thesis_configs(spec, n, &params, &mut out);
    }
    out
}

/// Every combination of the extra axes' values, the last axis fastest
/// (one empty combination without axes).
fn variants(spec: &SynthSpec) -> Vec<Vec<(String, String)>> {
    let mut out: Vec<Vec<(String, String)>> = vec![Vec::new()];
    for (key, values) in &spec.axes {
        out = out
            .into_iter()
            .flat_map(|p| {
                values.iter().map(move |v| {
                    let mut p = p.clone();
                    p.push((key.clone(), v.clone()));
                    p
                })
            })
            .collect();
    }
    out
}

fn thesis_configs(
    spec: &SynthSpec,
    n: usize,
    params: &[(String, String)],
    out: &mut Vec<ConfigMeta>,
) {
    for init in &spec.init_policies {
        for mask in (0..1u32 << n).rev() {
            let bits: Vec<u8> = (0..n).map(|i| ((mask >> (n - 1 - i)) & 1) as u8).collect();
            for est in &spec.estimators {
                for expl in &spec.explorations {
                    out.push(ConfigMeta {
                        id: out.len(),
                        task: "navigation".into(),
                        algorithm: "q".into(),
                        init_policy: init.clone(),
                        true_capabilities: bits.clone(),
                        estimator: est.clone(),
                        exploration: expl.clone(),
                        params: params.to_vec(),
                    });
                }
            }
        }
    }
}

/// Write a synthetic results file at `path` (replacing a capfarm results
/// file there).
pub fn write(path: &Path, spec: &SynthSpec) -> Result<(), StoreError> {
    let header = SweepHeader {
        capfarm_version: env!("CARGO_PKG_VERSION").into(),
        grid: "synthetic".into(),
        grid_hash: "0000".into(),
        grid_toml: "# synthetic\n".into(),
        capabilities: spec.capabilities.clone(),
        configs: configs(spec),
        trials: spec.trials,
        episodes: spec.episodes,
        intervals: spec.intervals,
    };
    let mut store = ResultsStore::open(path, &header, true)?;
    let n = spec.capabilities.len();
    let (t, e, k) = (spec.trials, spec.episodes, spec.intervals);
    let per_variant = header.configs.len() / variants(spec).len();
    for c in &header.configs {
        let variant = (c.id / per_variant) as f32;
        let id = c.id as u64;
        let q = spec
            .explorations
            .iter()
            .position(|x| *x == c.exploration)
            .unwrap_or(0);
        let undone = if id == 0 {
            spec.undone_in_first.min(t)
        } else {
            0
        };
        let speed = 2.0 + q as f32 * 1.5 + if c.init_policy == "random" { 0.5 } else { 0.0 };
        let mut units = Vec::new();
        for tr in 0..t - undone {
            let mut ret = vec![0f32; e];
            let mut steps = vec![0u32; e];
            let mut bel = vec![0f32; e * n];
            for ep in 0..e {
                let p = ep as f32 / e as f32;
                let kk = (-p * speed * 4.0).exp();
                let z = noise(spec.seed, id * 1_000_003 + tr as u64, ep as u64);
                ret[ep] = 30.0 - 180.0 * kk + 15.0 * z + 10.0 * variant;
                steps[ep] = (20.0 + 150.0 * kk + 8.0 * z).max(1.0) as u32;
                for (ci, &b) in c.true_capabilities.iter().enumerate() {
                    let prior = 0.86f32;
                    let target = b as f32;
                    let v = target + (prior - target) * (-p * speed * 6.0).exp() + 0.02 * z;
                    bel[ep * n + ci] = v.clamp(0.0, 1.0);
                }
            }
            let label: Vec<f32> = (0..k)
                .map(|i| {
                    let p = i as f32 / k as f32;
                    let z = noise(spec.seed ^ 7, id * 1_000_003 + tr as u64, i as u64);
                    (1.0 - 0.4 * (-p * speed * 6.0).exp() + 0.03 * z).clamp(0.0, 1.0)
                })
                .collect();
            let m = |j: usize| -> Vec<f32> {
                label
                    .iter()
                    .map(|x| {
                        if j == 3 {
                            (1.0 - x) / 2.0
                        } else {
                            (x + 0.02 * j as f32).min(1.0)
                        }
                    })
                    .collect()
            };
            units.push((tr, ret, steps, bel, [m(0), m(1), m(2), m(3)]));
        }
        let recs: Vec<UnitRecord<'_>> = units
            .iter()
            .map(|(tr, ret, steps, bel, m)| UnitRecord {
                config: c.id,
                trial: *tr,
                returns: ret,
                steps,
                beliefs: bel,
                accuracy: &m[0],
                precision: &m[1],
                recall: &m[2],
                hamming: &m[3],
            })
            .collect();
        store.write_units(&recs)?;
    }
    store.finish()
}
