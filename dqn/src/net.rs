//! The Q-network: an MLP over one-hot features (SB3's `QNetwork`: Linear
//! layers, ReLU between them, none after the last), and its flat weights.
//!
//! **Flat layout** (what pre-training returns, the Zarr store keeps and
//! shared memory holds): for each layer, input to output, the weight matrix
//! `W` as `[in][out]` row-major `f32`, then the bias `b` as `[out]`; so the
//! layer computes `x·W + b`. [`NetShape::n_params`] values in all. In
//! memory a net whose first layer is a dense product keeps each `W`
//! transposed, `[out][in]` as `nn.Linear` does, because MKL runs the
//! update's GEMMs faster in that layout (docs/dqn.md); [`to_tensors`] and
//! [`to_flat`] convert, so the flat layout never changes.
//!
//! **First layer.** The input is one-hot (a few active features, e.g. 1 of
//! |S| for navigation, 6 of 24 for manipulation), so `x·W₀` is the sum of
//! the rows of `W₀` at the active features: `index_select` of those rows
//! and a sum, the same numbers as the dense product without building the
//! dense input (measured in docs/dqn.md). Its backward is an `index_add`
//! into `W₀`'s gradient, as the dense product's would be with zeros
//! elsewhere.
//!
//! **Initialisation** is torch's `nn.Linear` default (what SB3 gets):
//! `W` and `b` uniform in `±1/√in`, drawn here from our own generator so the
//! same seed gives the same bits on every machine.

use crate::params::{NetShape, Precision};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use tch::{Kind, Tensor};

/// Fresh weights of `shape` in the flat layout, deterministic in `seed`.
pub fn init_weights(shape: &NetShape, seed: u64) -> Vec<f32> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut w = Vec::with_capacity(shape.n_params());
    for (inputs, outputs) in shape.layers() {
        let bound = 1.0 / (inputs as f64).sqrt();
        for _ in 0..inputs * outputs + outputs {
            w.push((rng.random_range(-bound..bound)) as f32);
        }
    }
    w
}

/// Whether a net with `inputs` features, `per_state` of them active, takes
/// its first layer as a dense one-hot product (else a gather of `W₀`'s
/// rows), see [`DENSE_BELOW`]. It also picks the tensors' layout: a dense
/// net keeps every `W` as `[out, in]` (`nn.Linear`'s; MKL's GEMMs of the
/// update run faster so, docs/dqn.md), a gathered one as `[in, out]` (rows
/// of `W₀` are the gathered unit).
pub fn dense_first(inputs: usize, per_state: usize) -> bool {
    inputs as i64 <= DENSE_BELOW * per_state as i64
}

/// The flat weights as tensors `[W₀, b₀, W₁, b₁, …]` (copies), each `W` in
/// the layout [`dense_first`] picks.
pub fn to_tensors(shape: &NetShape, flat: &[f32], per_state: usize) -> Vec<Tensor> {
    assert_eq!(
        flat.len(),
        shape.n_params(),
        "weights do not match the network's shape"
    );
    let transposed = dense_first(shape.inputs, per_state);
    let mut out = Vec::new();
    let mut at = 0;
    for (i, o) in shape.layers() {
        let w = Tensor::from_slice(&flat[at..at + i * o]).view([i as i64, o as i64]);
        out.push(if transposed {
            w.t_copy().contiguous()
        } else {
            w
        });
        at += i * o;
        out.push(Tensor::from_slice(&flat[at..at + o]));
        at += o;
    }
    out
}

/// The tensors of [`to_tensors`] back in the flat layout.
pub fn to_flat(params: &[Tensor], shape: &NetShape, per_state: usize) -> Vec<f32> {
    let transposed = dense_first(shape.inputs, per_state);
    let mut out = Vec::new();
    for p in params {
        let p = p.detach();
        let p = if transposed && p.dim() == 2 {
            p.t_copy()
        } else {
            p
        };
        let p = p.contiguous().view([-1]);
        out.extend(Vec::<f32>::try_from(&p).expect("f32 weights"));
    }
    out
}

/// The first layer is a dense one-hot product when `inputs ≤ DENSE_BELOW ×
/// active features per state`, else a gather of `W₀`'s rows (measured:
/// manipulation's 24 inputs with 6 active ran 0.7× plain PyTorch's dense
/// product when gathered, docs/dqn.md).
pub const DENSE_BELOW: i64 = 32;

/// `Q(s, ·)` of a batch: `active` holds the `batch × per_state` active
/// feature indices (row-major), the result is `[batch, actions]` in fp32.
pub fn forward(params: &[Tensor], active: &Tensor, per_state: i64, precision: Precision) -> Tensor {
    // `W₀` is `[in, out]` or `[out, in]` ([`dense_first`]); `b₀` says which
    // side is `out` (a square `W₀` has `inputs = out` either way).
    let (w0, out0) = (params[0].size(), params[1].size()[0]);
    let inputs = if w0[1] == out0 { w0[0] } else { w0[1] };
    let dense = dense_first(inputs as usize, per_state as usize);
    let mut h =
        if dense {
            // Few inputs, several active (manipulation: 24, 6): the dense
            // one-hot product is one small GEMM, cheaper than gathering and
            // summing `per_state` rows of `W₀` per sample.
            let batch = active.size()[0] / per_state;
            let x = Tensor::zeros([batch, inputs], (Kind::Float, params[0].device()))
                .scatter_value(1, &active.view([batch, per_state]), 1.0);
            x.linear(&params[0], Some(&params[1]))
        } else {
            let rows = params[0].index_select(0, active);
            let rows = if per_state > 1 {
                rows.view([-1, per_state, rows.size()[1]])
                    .sum_dim_intlist(1, false, Kind::Float)
            } else {
                rows
            };
            rows + &params[1]
        };
    for layer in params[2..].chunks(2) {
        h = h.relu();
        h = match (precision, dense) {
            (Precision::F32, true) => h.linear(&layer[0], Some(&layer[1])),
            (Precision::F32, false) => layer[1].addmm(&h, &layer[0]),
            // Autocast's recipe for a Linear layer: bf16 operands, fp32
            // master weights (gradients flow back through the casts).
            (Precision::Bf16, true) => {
                h.to_kind(Kind::BFloat16)
                    .linear::<Tensor>(&layer[0].to_kind(Kind::BFloat16), None)
                    .to_kind(Kind::Float)
                    + &layer[1]
            }
            (Precision::Bf16, false) => {
                h.to_kind(Kind::BFloat16)
                    .matmul(&layer[0].to_kind(Kind::BFloat16))
                    .to_kind(Kind::Float)
                    + &layer[1]
            }
        };
    }
    h
}

/// Active feature indices of `states` as one `i64` tensor, with the number
/// per state (the same for every state of a task, checked).
pub fn active_features(
    features: impl Fn(usize, &mut Vec<u32>),
    states: impl IntoIterator<Item = usize>,
    scratch: &mut Vec<u32>,
    out: &mut Vec<i64>,
) -> i64 {
    out.clear();
    let mut per_state = None;
    for s in states {
        features(s, scratch);
        match per_state {
            None => per_state = Some(scratch.len()),
            Some(n) => assert_eq!(
                n,
                scratch.len(),
                "every state must have the same number of active features"
            ),
        }
        out.extend(scratch.iter().map(|&f| f as i64));
    }
    per_state.unwrap_or(0) as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape() -> NetShape {
        NetShape {
            inputs: 5,
            hidden: vec![3],
            outputs: 2,
        }
    }

    #[test]
    fn flat_weights_round_trip_and_init_is_seeded() {
        let s = shape();
        let w = init_weights(&s, 7);
        assert_eq!(w.len(), s.n_params());
        assert_eq!(w, init_weights(&s, 7));
        assert_ne!(w, init_weights(&s, 8));
        // Layer 0: |w| < 1/√5; layer 1: |w| < 1/√3.
        assert!(w[..18].iter().all(|x| x.abs() < 1.0 / 5f32.sqrt()));
        assert!(w[18..].iter().all(|x| x.abs() < 1.0 / 3f32.sqrt()));
        for per_state in [1, 2] {
            // 5 inputs: dense (`[out, in]`) with any number active.
            assert_eq!(to_flat(&to_tensors(&s, &w, per_state), &s, per_state), w);
        }
        let big = NetShape {
            inputs: 100,
            ..s.clone()
        };
        let wb = init_weights(&big, 7);
        assert_eq!(to_flat(&to_tensors(&big, &wb, 1), &big, 1), wb);
    }

    #[test]
    fn gathered_first_layer_equals_the_dense_one_hot_product() {
        let s = shape();
        let w = init_weights(&s, 3);
        let p = to_tensors(&s, &w, 2);
        // Two states with two active features each: {0, 3} and {1, 4}.
        let active = Tensor::from_slice(&[0i64, 3, 1, 4]);
        let q = forward(&p, &active, 2, Precision::F32);
        let dense = Tensor::from_slice(&[1f32, 0., 0., 1., 0., 0., 1., 0., 0., 1.]).view([2, 5]);
        // Dense: `W` as `[out, in]`, `x·Wᵀ + b`.
        let want = dense
            .linear(&p[0], Some(&p[1]))
            .relu()
            .linear(&p[2], Some(&p[3]));
        assert_eq!(q.size(), [2, 2]);
        let diff = f64::try_from((q - want).abs().max()).unwrap();
        assert!(diff < 1e-6, "{diff}");
        // 100 inputs, one active: the gathered path.
        let s = NetShape {
            inputs: 100,
            hidden: vec![3],
            outputs: 2,
        };
        let p = to_tensors(&s, &init_weights(&s, 4), 1);
        let q = forward(&p, &Tensor::from_slice(&[7i64, 42]), 1, Precision::F32);
        let mut dense = vec![0f32; 200];
        dense[7] = 1.0;
        dense[100 + 42] = 1.0;
        let dense = Tensor::from_slice(&dense).view([2, 100]);
        let want = p[3].addmm(&p[1].addmm(&dense, &p[0]).relu(), &p[2]);
        let diff = f64::try_from((q - want).abs().max()).unwrap();
        assert!(diff < 1e-6, "{diff}");
    }
}
