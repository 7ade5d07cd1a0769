//! The measurement behind `net`'s first layer (docs/dqn.md): forward and
//! backward of the one-hot first layer at batch 2048, one thread, as a dense
//! one-hot product (`addmm`, what SB3 does) and as the gathered rows of
//! `W₀` (`index_select` + sum, what `capfarm-dqn` does).
//!
//!     cargo run -p capfarm-dqn --example first_layer
use capfarm_dqn::tch::{Kind, Tensor};
use std::time::Instant;

fn time(label: &str, mut f: impl FnMut()) {
    for _ in 0..5 {
        f();
    }
    let (t, mut n) = (Instant::now(), 0);
    while t.elapsed().as_secs_f64() < 2.0 {
        f();
        n += 1;
    }
    let us = t.elapsed().as_secs_f64() / n as f64 * 1e6;
    println!("{label:<40} {us:>9.1} µs");
}

fn main() {
    capfarm_dqn::tch::set_num_threads(1);
    let b = 2048i64;
    // (name, inputs, active per state, hidden)
    for (name, inputs, per, hidden) in [
        ("navigation", 300i64, 1i64, 64i64),
        ("manipulation", 24, 6, 1024),
    ] {
        let w = Tensor::randn(
            [inputs, hidden],
            (Kind::Float, capfarm_dqn::tch::Device::Cpu),
        )
        .set_requires_grad(true);
        let bias = Tensor::zeros([hidden], (Kind::Float, capfarm_dqn::tch::Device::Cpu))
            .set_requires_grad(true);
        let groups = inputs / per;
        let idx: Vec<i64> = (0..b * per)
            .map(|i| (i % per) * groups + (i * 7919) % groups)
            .collect();
        let idx = Tensor::from_slice(&idx);
        time(&format!("{name} dense one-hot addmm"), || {
            let x = Tensor::zeros([b, inputs], (Kind::Float, capfarm_dqn::tch::Device::Cpu));
            let rows = Tensor::arange(b, (Kind::Int64, capfarm_dqn::tch::Device::Cpu))
                .repeat_interleave_self_int(per, 0, None);
            let x = x.index_put(
                &[Some(rows), Some(idx.shallow_clone())],
                &Tensor::from(1f32),
                false,
            );
            let h = bias.addmm(&x, &w);
            h.sum(Kind::Float).backward();
        });
        time(&format!("{name} gathered rows"), || {
            let mut h = w.index_select(0, &idx);
            if per > 1 {
                h = h
                    .view([b, per, hidden])
                    .sum_dim_intlist(1, false, Kind::Float);
            }
            let h = h + &bias;
            h.sum(Kind::Float).backward();
        });
    }
}
