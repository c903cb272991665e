//! Derivative checkers: reverse-mode gradients and forward-mode tangents against central finite
//! differences, and the two modes against each other (⟨u, J·v⟩ = ⟨Jᵀ·u, v⟩). Run them in `f64`.

use crate::tape::{Tape, Var};
use crate::tensor::Tensor;
use rand::Rng;

/// The worst disagreement found by a check.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckReport {
    /// The largest |analytic − numeric| / max(1, |analytic|, |numeric|).
    pub max_error: f64,
    /// Where it occurred (input and element, or "dot product").
    pub worst: String,
}

impl CheckReport {
    fn new() -> Self {
        CheckReport {
            max_error: 0.0,
            worst: String::new(),
        }
    }

    fn record(&mut self, analytic: f64, numeric: f64, place: impl FnOnce() -> String) {
        let scale = 1f64.max(analytic.abs()).max(numeric.abs());
        let e = (analytic - numeric).abs() / scale;
        if e > self.max_error || e.is_nan() {
            self.max_error = if e.is_nan() { f64::INFINITY } else { e };
            self.worst = format!("{} (analytic {analytic:e}, numeric {numeric:e})", place());
        }
    }

    /// Panics with the details unless the error is within `tol`.
    #[track_caller]
    pub fn assert_within(&self, tol: f64, what: &str) {
        assert!(
            self.max_error <= tol,
            "{what}: error {:e} > {tol:e} at {}",
            self.max_error,
            self.worst
        );
    }
}

fn eval_scalar<F>(f: &F, inputs: &[Tensor<f64>]) -> f64
where
    F: for<'t> Fn(&'t Tape<f64>, &[Var<'t, f64>]) -> Var<'t, f64>,
{
    let tape = Tape::new();
    let vars: Vec<_> = tape.no_grad(|| inputs.iter().map(|t| tape.constant(t)).collect());
    f(&tape, &vars).item()
}

fn eval_tensor<F>(f: &F, inputs: &[Tensor<f64>]) -> Tensor<f64>
where
    F: for<'t> Fn(&'t Tape<f64>, &[Var<'t, f64>]) -> Var<'t, f64>,
{
    let tape = Tape::new();
    let vars: Vec<_> = tape.no_grad(|| inputs.iter().map(|t| tape.constant(t)).collect());
    f(&tape, &vars).value()
}

/// Reverse-mode gradients of the scalar `f(inputs)` against central differences with step `eps`.
pub fn check_gradients<F>(f: F, inputs: &[Tensor<f64>], eps: f64) -> CheckReport
where
    F: for<'t> Fn(&'t Tape<f64>, &[Var<'t, f64>]) -> Var<'t, f64>,
{
    let tape = Tape::new();
    let vars: Vec<_> = inputs.iter().map(|t| tape.variable(t)).collect();
    let y = f(&tape, &vars);
    y.backward();
    let grads: Vec<Tensor<f64>> = vars
        .iter()
        .zip(inputs)
        .map(|(v, t)| v.grad().unwrap_or_else(|| Tensor::zeros(t.dims())))
        .collect();
    let mut report = CheckReport::new();
    let mut probe = inputs.to_vec();
    for (k, input) in inputs.iter().enumerate() {
        for e in 0..input.numel() {
            let orig = input.data()[e];
            probe[k].data_mut()[e] = orig + eps;
            let up = eval_scalar(&f, &probe);
            probe[k].data_mut()[e] = orig - eps;
            let down = eval_scalar(&f, &probe);
            probe[k].data_mut()[e] = orig;
            let numeric = (up - down) / (2.0 * eps);
            report.record(grads[k].data()[e], numeric, || {
                format!("input {k}, element {e}")
            });
        }
    }
    report
}

/// Forward-mode tangents of `f(inputs)` (any shape) along `tangents`, against central
/// differences; and the dot-product test ⟨u, J·v⟩ = ⟨Jᵀ·u, v⟩ with a random cotangent u.
/// Returns (finite-difference report, dot-product report).
pub fn check_jvp<F, R>(
    f: F,
    inputs: &[Tensor<f64>],
    tangents: &[Tensor<f64>],
    eps: f64,
    rng: &mut R,
) -> (CheckReport, CheckReport)
where
    F: for<'t> Fn(&'t Tape<f64>, &[Var<'t, f64>]) -> Var<'t, f64>,
    R: Rng + ?Sized,
{
    assert_eq!(
        inputs.len(),
        tangents.len(),
        "check_jvp: one tangent per input"
    );
    let tape = Tape::new();
    let vars: Vec<_> = inputs
        .iter()
        .zip(tangents)
        .map(|(x, t)| tape.variable_with_tangent(x, t))
        .collect();
    let y = f(&tape, &vars);
    let jv = y
        .tangent()
        .unwrap_or_else(|| Tensor::zeros(y.shape().dims()));
    // Reverse mode on the same tape with a random cotangent.
    let u = Tensor::<f64>::randn(y.shape().dims(), rng);
    y.backward_with(u.data());
    let jtu: Vec<Tensor<f64>> = vars
        .iter()
        .zip(inputs)
        .map(|(v, t)| v.grad().unwrap_or_else(|| Tensor::zeros(t.dims())))
        .collect();

    let step = |s: f64| -> Vec<Tensor<f64>> {
        inputs
            .iter()
            .zip(tangents)
            .map(|(x, t)| {
                let mut p = x.clone();
                p.add_scaled(t, s);
                p
            })
            .collect()
    };
    let up = eval_tensor(&f, &step(eps));
    let down = eval_tensor(&f, &step(-eps));
    let mut fd = CheckReport::new();
    for e in 0..jv.numel() {
        let numeric = (up.data()[e] - down.data()[e]) / (2.0 * eps);
        fd.record(jv.data()[e], numeric, || format!("output element {e}"));
    }
    let lhs: f64 = u.data().iter().zip(jv.data()).map(|(a, b)| a * b).sum();
    let rhs: f64 = jtu
        .iter()
        .zip(tangents)
        .map(|(g, t)| {
            g.data()
                .iter()
                .zip(t.data())
                .map(|(a, b)| a * b)
                .sum::<f64>()
        })
        .sum();
    let mut dot = CheckReport::new();
    dot.record(lhs, rhs, || "⟨u, Jv⟩ vs ⟨Jᵀu, v⟩".to_string());
    (fd, dot)
}
