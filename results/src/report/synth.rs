//! Synthetic results files in the layout of `docs/results.md`, for tests,
//! examples and the benchmark (plausible learning curves, not a real
//! sweep). Chunking and compression as the store writes them: per-trial
//! rows, shuffle + deflate 4.

use hdf5::types::VarLenUnicode;
use hdf5::File;
use std::path::Path;

/// What to generate.
#[derive(Clone, Debug)]
pub struct SynthSpec {
    /// Trials per configuration.
    pub trials: usize,
    /// Episodes per trial.
    pub episodes: usize,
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
}

impl SynthSpec {
    /// The navigation_q grid: 3 init × 4 caps × 3 EST × 3 exploration =
    /// 108 configurations, with the given size.
    pub fn navigation(trials: usize, episodes: usize) -> Self {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect();
        Self {
            trials,
            episodes,
            capabilities: s(&["c_fast", "c_open"]),
            init_policies: s(&["11", "00", "random"]),
            estimators: s(&["action", "state_policy", "policy"]),
            explorations: s(&["rl", "rlc", "rlc_policy"]),
            undone_in_first: 0,
            seed: 1,
        }
    }
}

fn vlu(s: &str) -> hdf5::Result<VarLenUnicode> {
    s.parse::<VarLenUnicode>().map_err(|e| e.to_string().into())
}

fn put_str(loc: &hdf5::Location, name: &str, v: &str) -> hdf5::Result<()> {
    loc.new_attr::<VarLenUnicode>()
        .shape(())
        .create(name)?
        .write_scalar(&vlu(v)?)
}

/// Uniform noise in [-1, 1) from a counter (SplitMix64).
fn noise(seed: u64, a: u64, b: u64) -> f32 {
    let mut z =
        seed ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
}

/// Write a synthetic results file at `path`.
pub fn write(path: &Path, spec: &SynthSpec) -> hdf5::Result<()> {
    let f = File::create(path)?;
    put_str(&f, "capfarm_version", env!("CARGO_PKG_VERSION"))?;
    put_str(&f, "grid", "synthetic")?;
    put_str(&f, "grid_hash", "0000")?;
    put_str(&f, "grid_toml", "# synthetic\n")?;
    let caps: Vec<VarLenUnicode> = spec
        .capabilities
        .iter()
        .map(|c| vlu(c))
        .collect::<hdf5::Result<_>>()?;
    f.new_attr_builder()
        .with_data(caps.as_slice())
        .create("capabilities")?;
    f.create_group("configs")?;
    let n = spec.capabilities.len();
    let (t, e) = (spec.trials, spec.episodes);
    let mut id = 0u64;
    for init in &spec.init_policies {
        for mask in (0..1u32 << n).rev() {
            let bits: Vec<u8> = (0..n).map(|i| ((mask >> (n - 1 - i)) & 1) as u8).collect();
            for est in &spec.estimators {
                for (q, expl) in spec.explorations.iter().enumerate() {
                    let g = f.create_group(&format!("configs/{id:04}"))?;
                    for (k, v) in [
                        ("task", "navigation"),
                        ("algorithm", "q"),
                        ("init_policy", init),
                        ("estimator", est),
                        ("exploration", expl),
                    ] {
                        put_str(&g, k, v)?;
                    }
                    g.new_attr_builder()
                        .with_data(bits.as_slice())
                        .create("true_capabilities")?;
                    let undone = if id == 0 {
                        spec.undone_in_first.min(t)
                    } else {
                        0
                    };
                    let speed = 2.0 + q as f32 * 1.5 + if init == "random" { 0.5 } else { 0.0 };
                    let mut ret = vec![f32::NAN; t * e];
                    let mut steps = vec![0u32; t * e];
                    let mut bel = vec![f32::NAN; t * e * n];
                    let mut label = vec![f32::NAN; t * 20];
                    for tr in 0..t - undone {
                        for ep in 0..e {
                            let p = ep as f32 / e as f32;
                            let k = (-p * speed * 4.0).exp();
                            let z = noise(spec.seed, id * 1_000_003 + tr as u64, ep as u64);
                            ret[tr * e + ep] = 30.0 - 180.0 * k + 15.0 * z;
                            steps[tr * e + ep] = (20.0 + 150.0 * k + 8.0 * z).max(1.0) as u32;
                            for (c, &b) in bits.iter().enumerate() {
                                let prior = 0.86f32;
                                let target = b as f32;
                                let v =
                                    target + (prior - target) * (-p * speed * 6.0).exp() + 0.02 * z;
                                bel[(tr * e + ep) * n + c] = v.clamp(0.0, 1.0);
                            }
                        }
                        for i in 0..20 {
                            let p = i as f32 / 20.0;
                            let z = noise(spec.seed ^ 7, id * 1_000_003 + tr as u64, i as u64);
                            label[tr * 20 + i] =
                                (1.0 - 0.4 * (-p * speed * 6.0).exp() + 0.03 * z).clamp(0.0, 1.0);
                        }
                    }
                    let ce = e.min(16_384);
                    let cb = e.min((16_384 / n).max(1));
                    g.new_dataset::<f32>()
                        .shape([t, e])
                        .chunk([1, ce])
                        .shuffle()
                        .deflate(4)
                        .create("return")?
                        .write_raw(&ret)?;
                    g.new_dataset::<u32>()
                        .shape([t, e])
                        .chunk([1, ce])
                        .shuffle()
                        .deflate(4)
                        .create("steps")?
                        .write_raw(&steps)?;
                    g.new_dataset::<f32>()
                        .shape([t, e, n])
                        .chunk([1, cb, n])
                        .shuffle()
                        .deflate(4)
                        .create("belief")?
                        .write_raw(&bel)?;
                    for (j, m) in ["accuracy", "precision", "recall", "hamming"]
                        .iter()
                        .enumerate()
                    {
                        let v: Vec<f32> = label
                            .iter()
                            .map(|x| {
                                if j == 3 {
                                    (1.0 - x) / 2.0
                                } else {
                                    (x + 0.02 * j as f32).min(1.0)
                                }
                            })
                            .collect();
                        g.new_dataset::<f32>()
                            .shape([t, 20])
                            .create(*m)?
                            .write_raw(&v)?;
                    }
                    let eps: Vec<u32> = (0..t)
                        .map(|tr| if tr < t - undone { e as u32 } else { 0 })
                        .collect();
                    g.new_dataset::<u32>()
                        .shape([t])
                        .create("episodes")?
                        .write_raw(&eps)?;
                    let done: Vec<u8> = (0..t).map(|tr| u8::from(tr < t - undone)).collect();
                    g.new_dataset::<u8>()
                        .shape([t])
                        .create("done")?
                        .write_raw(&done)?;
                    id += 1;
                }
            }
        }
    }
    Ok(())
}
