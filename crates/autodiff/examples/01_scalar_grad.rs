//! Gradients of a scalar expression, f(x, y) = x²·y + eʸ/x, checked against calculus.
//!
//! Run: `cargo run --release -p autodiff --example 01_scalar_grad`

use autodiff::{Tape, Tensor};

fn main() {
    let tape = Tape::<f64>::new();
    let x = tape.variable(&Tensor::scalar(3.0));
    let y = tape.variable(&Tensor::scalar(-2.0));
    // f = x²y + exp(y) / x
    let f = x.square() * y + y.exp() / x;
    f.backward();
    let (gx, gy) = (x.grad().unwrap().item(), y.grad().unwrap().item());
    // ∂f/∂x = 2xy − e^y/x², ∂f/∂y = x² + e^y/x
    let (ex, ey) = (
        2.0 * 3.0 * -2.0 - (-2f64).exp() / 9.0,
        9.0 + (-2f64).exp() / 3.0,
    );
    println!("f = {:.6}", f.item());
    println!("df/dx = {gx:.6} (calculus: {ex:.6})");
    println!("df/dy = {gy:.6} (calculus: {ey:.6})");
    assert!((gx - ex).abs() < 1e-12 && (gy - ey).abs() < 1e-12);
}
