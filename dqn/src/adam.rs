//! The optimiser step of SB3's `DQN.train`: `clip_grad_norm_` then
//! `torch.optim.Adam` with torch's defaults (β = (0.9, 0.999), eps 1e-8,
//! no weight decay, no AMSGrad), on parameter tensors this crate owns.
//!
//! Written out instead of `tch::nn::Adam` (libtorch's C++
//! `torch::optim::Adam`) because the update of the 2 × 1024 manipulation
//! network is bound by its GEMMs and every other pass over its 1.1 M
//! parameters shows (docs/dqn.md, *Speed*):
//! * gradients come from `torch.autograd.grad` (`Tensor::run_backward`):
//!   fresh tensors, so no `zero_grad` pass and no accumulation pass into
//!   old ones (PyTorch's `zero_grad(set_to_none=True)`, its default);
//! * Adam is PyTorch's single-tensor algorithm (`_single_tensor_adam`) in
//!   7 elementwise passes per tensor (C++ `torch::optim::Adam`: 8):
//!   `m ← lerp(m, g, 1 − β₁)`, `v ← lerp(v, g², 1 − β₂)` (= β₂·v +
//!   (1 − β₂)·g²), `θ ← θ − (α / (1 − β₁ᵗ)) · m / (√v / √(1 − β₂ᵗ) + eps)`,
//!   the scalars folded into the denominator. The same algorithm; the
//!   last bits of a value may round differently from PyTorch's.

use tch::Tensor;

/// β₁, β₂, eps: torch's defaults (SB3 passes no optimiser kwargs).
const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

/// Adam's state: the step count and the two moment estimates per tensor.
pub struct Adam {
    lr: f64,
    t: i32,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

impl Adam {
    /// A fresh optimiser (zero moments) for `params`.
    pub fn new(params: &[Tensor], lr: f64) -> Self {
        Adam {
            lr,
            t: 0,
            m: params.iter().map(Tensor::zeros_like).collect(),
            v: params.iter().map(Tensor::zeros_like).collect(),
        }
    }

    /// Steps taken.
    pub fn steps(&self) -> i32 {
        self.t
    }

    /// One Adam step of `params` (updated in place) along `grads`.
    pub fn step(&mut self, params: &mut [Tensor], grads: &[Tensor]) {
        self.t += 1;
        let bc1 = 1.0 - BETA1.powi(self.t);
        let bc2_sqrt = (1.0 - BETA2.powi(self.t)).sqrt();
        let step_size = self.lr / bc1;
        tch::no_grad(|| {
            for (((p, g), m), v) in params
                .iter_mut()
                .zip(grads)
                .zip(&mut self.m)
                .zip(&mut self.v)
            {
                let _ = m.lerp_(g, 1.0 - BETA1);
                let _ = v.lerp_(&g.square(), 1.0 - BETA2);
                // θ += m / d with d = −(√v / √bc₂ + eps) / step_size.
                let mut d = v.sqrt();
                let _ = d.g_mul_scalar_(-1.0 / (bc2_sqrt * step_size));
                let _ = d.g_add_scalar_(-EPS / step_size);
                let _ = p.addcdiv_(m, &d);
            }
        });
    }
}

/// `clip_grad_norm_`: scales `grads` in place so that their global L2 norm
/// is at most `max` (coefficient `max / (norm + 1e-6)`, applied only when
/// below 1, where PyTorch's multiplication by 1 changes nothing); returns
/// the norm before clipping.
pub fn clip_grad_norm(grads: &mut [Tensor], max: f64) -> f64 {
    tch::no_grad(|| {
        let norms: Vec<Tensor> = grads.iter().map(|g| g.norm()).collect();
        let total = f64::try_from(Tensor::stack(&norms, 0).norm()).expect("scalar norm");
        let coef = max / (total + 1e-6);
        if coef < 1.0 {
            for g in grads.iter_mut() {
                let _ = g.g_mul_scalar_(coef);
            }
        }
        total
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_matches_the_hand_computed_first_two_steps() {
        // One parameter θ = 1, gradients 0.5 then −1, α = 0.1.
        let mut p = [Tensor::from_slice(&[1f32])];
        let mut opt = Adam::new(&p, 0.1);
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        let (mut m, mut v, mut theta) = (0f64, 0f64, 1f64);
        for (t, g) in [0.5f64, -1.0].into_iter().enumerate() {
            opt.step(&mut p, &[Tensor::from_slice(&[g as f32])]);
            m = b1 * m + (1.0 - b1) * g;
            v = b2 * v + (1.0 - b2) * g * g;
            let t = t as i32 + 1;
            let mhat = m / (1.0 - b1.powi(t));
            let vhat_sqrt = v.sqrt() / (1.0 - b2.powi(t)).sqrt();
            theta -= 0.1 * mhat / (vhat_sqrt + eps);
            let got = f64::try_from(&p[0].view([])).unwrap();
            assert!((got - theta).abs() < 1e-6, "step {t}: {got} vs {theta}");
        }
        assert_eq!(opt.steps(), 2);
    }

    #[test]
    fn clipping_scales_to_the_global_norm_only_above_it() {
        // Global norm of (3, 4) and (12) is 13.
        let mut g = [
            Tensor::from_slice(&[3f32, 4.0]),
            Tensor::from_slice(&[12f32]),
        ];
        assert!((clip_grad_norm(&mut g, 26.0) - 13.0).abs() < 1e-5);
        assert_eq!(Vec::<f32>::try_from(&g[0]).unwrap(), [3.0, 4.0]);
        clip_grad_norm(&mut g, 6.5);
        let a = Vec::<f32>::try_from(&g[0]).unwrap();
        let b = Vec::<f32>::try_from(&g[1]).unwrap();
        let scale = 6.5 / (13.0 + 1e-6);
        for (x, w) in a.iter().chain(&b).zip([3.0, 4.0, 12.0]) {
            assert!((*x as f64 - w * scale).abs() < 1e-5, "{x} vs {}", w * scale);
        }
    }
}
