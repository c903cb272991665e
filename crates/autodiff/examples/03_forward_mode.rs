//! Forward mode: the directional derivative of a per-sample loss vector along a direction in
//! parameter space, for every sample at once — the primitive behind BATTLE's exact meta-gradient
//! f(s) = g · ∇θ ℓ_s(θ) — checked against reverse mode sample by sample.
//!
//! Run: `cargo run --release -p autodiff --example 03_forward_mode`

use autodiff::{Mlp, MlpConfig, Tape, Tensor};
use rand::SeedableRng;

fn main() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let net = Mlp::<f64>::new("trunk", MlpConfig::relu(4, 32, 2, 2), &mut rng);
    let x = Tensor::<f64>::randn(&[5, 4], &mut rng);
    let g: Vec<Tensor<f64>> = net
        .params()
        .iter()
        .map(|p| Tensor::randn(p.value.dims(), &mut rng))
        .collect();
    let g_refs: Vec<&Tensor<f64>> = g.iter().collect();

    // One pass: tangents on the parameters give g · ∇θ ℓ_s for all s.
    let tape = Tape::new();
    tape.set_store_tangents(net.params(), &g_refs);
    let loss_per_sample = net
        .forward(&tape, tape.constant(&x))
        .square()
        .sum_axis(1, false);
    let f = loss_per_sample.tangent().unwrap();

    // Reverse mode, one sample at a time.
    for s in 0..5 {
        let tape = Tape::new();
        let l = net
            .forward(&tape, tape.constant(&x))
            .square()
            .sum_axis(1, false);
        let mut onehot = vec![0.0; 5];
        onehot[s] = 1.0;
        l.backward_with(&onehot);
        let dot: f64 = net
            .params()
            .iter()
            .zip(&g)
            .map(|(p, d)| {
                let grad = tape.param_grad(p).unwrap();
                grad.data()
                    .iter()
                    .zip(d.data())
                    .map(|(a, b)| a * b)
                    .sum::<f64>()
            })
            .sum();
        println!(
            "sample {s}: forward mode {:+.9}  reverse mode {dot:+.9}",
            f.data()[s]
        );
        assert!((f.data()[s] - dot).abs() < 1e-9 * (1.0 + dot.abs()));
    }
}
