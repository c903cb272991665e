//! Fit a 2×64 tanh MLP to y = sin(3x) with Adam, reusing one tape (no allocation per step).
//!
//! Run: `cargo run --release -p autodiff --example 02_mlp_regression`

use autodiff::{Activation, Adam, AdamConfig, Init, Mlp, MlpConfig, Tape, Tensor};
use rand::SeedableRng;

fn main() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let n = 256;
    let xs: Vec<f32> = (0..n)
        .map(|i| -1.0 + 2.0 * i as f32 / (n - 1) as f32)
        .collect();
    let ys: Vec<f32> = xs.iter().map(|x| (3.0 * x).sin()).collect();
    let x = Tensor::from_vec(xs, &[n, 1]).unwrap();
    let y = Tensor::from_vec(ys, &[n, 1]).unwrap();
    let config = MlpConfig {
        input_dim: 1,
        hidden_dim: 64,
        hidden_depth: 2,
        output_dim: 1,
        activation: Activation::Tanh,
        output_activation: Activation::Identity,
        init: Init::TorchDefault,
    };
    let mut net = Mlp::<f32>::new("trunk", config, &mut rng);
    let mut adam = Adam::new(net.params(), AdamConfig::with_lr(3e-3));
    let mut tape = Tape::new();
    for step in 0..=2000 {
        tape.reset();
        let pred = net.forward(&tape, tape.constant(&x));
        let loss = (pred - tape.constant(&y)).square().mean();
        loss.backward();
        tape.write_param_grads(net.params_mut());
        adam.step(net.params_mut()).unwrap();
        if step % 500 == 0 {
            println!("step {step:5}  mse {:.6}", loss.item());
        }
    }
}
