//! Every primitive op checked in f64: reverse-mode gradients against central differences, and
//! forward-mode tangents against central differences and against reverse mode (dot-product test).

use autodiff::check::{check_gradients, check_jvp};
use autodiff::{Activation, Tape, Tensor, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const EPS: f64 = 1e-6;
const TOL: f64 = 1e-6;

type OpFn = dyn for<'t> Fn(&'t Tape<f64>, &[Var<'t, f64>]) -> Var<'t, f64>;

/// Checks `f` both ways: the weighted sum Σ w·f(x) for reverse mode, f itself for forward mode.
fn check(name: &str, f: &OpFn, inputs: &[Tensor<f64>]) {
    let mut rng = ChaCha8Rng::seed_from_u64(name.len() as u64 * 7919);
    let out_dims = {
        let tape = Tape::new();
        let vars: Vec<_> = inputs.iter().map(|t| tape.constant(t)).collect();
        f(&tape, &vars).dims()
    };
    let w = Tensor::<f64>::randn(&out_dims, &mut rng);
    let report = check_gradients(
        |tape, v| {
            let y = f(tape, v);
            (y * tape.constant(&w)).sum()
        },
        inputs,
        EPS,
    );
    report.assert_within(TOL, &format!("{name}: gradient"));
    let tangents: Vec<_> = inputs
        .iter()
        .map(|t| Tensor::<f64>::randn(t.dims(), &mut rng))
        .collect();
    let (fd, dot) = check_jvp(|tape, v| f(tape, v), inputs, &tangents, EPS, &mut rng);
    fd.assert_within(TOL, &format!("{name}: jvp vs finite differences"));
    dot.assert_within(1e-10, &format!("{name}: jvp vs vjp"));
}

fn rng() -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(42)
}

/// Standard normals pushed at least `gap` away from zero (to avoid kinks of relu, abs, ...).
fn away_from_zero(dims: &[usize], gap: f64, r: &mut ChaCha8Rng) -> Tensor<f64> {
    let mut t = Tensor::<f64>::randn(dims, r);
    t.data_mut().iter_mut().for_each(|v| *v += gap * v.signum());
    t
}

fn positive(dims: &[usize], r: &mut ChaCha8Rng) -> Tensor<f64> {
    Tensor::uniform(dims, 0.5, 2.0, r)
}

#[test]
fn unary_ops() {
    let mut r = rng();
    let x = away_from_zero(&[3, 4], 0.1, &mut r);
    let p = positive(&[3, 4], &mut r);
    let wide = Tensor::<f64>::from_vec(vec![-40.0, -3.0, -0.5, 0.7, 2.5, 35.0], &[6]).unwrap();
    check("exp", &|_, v| v[0].exp(), std::slice::from_ref(&x));
    check("log", &|_, v| v[0].log(), std::slice::from_ref(&p));
    check("log1p", &|_, v| v[0].log1p(), std::slice::from_ref(&p));
    check("sqrt", &|_, v| v[0].sqrt(), std::slice::from_ref(&p));
    check("square", &|_, v| v[0].square(), std::slice::from_ref(&x));
    check("powf", &|_, v| v[0].powf(2.5), std::slice::from_ref(&p));
    check("powf_int", &|_, v| v[0].powf(3.0), std::slice::from_ref(&x));
    check("tanh", &|_, v| v[0].tanh(), std::slice::from_ref(&x));
    check("relu", &|_, v| v[0].relu(), std::slice::from_ref(&x));
    check(
        "leaky_relu",
        &|_, v| v[0].leaky_relu(0.01),
        std::slice::from_ref(&x),
    );
    check(
        "sigmoid",
        &|_, v| v[0].sigmoid(),
        std::slice::from_ref(&wide),
    );
    check(
        "softplus",
        &|_, v| v[0].softplus(),
        std::slice::from_ref(&wide),
    );
    check("abs", &|_, v| v[0].abs(), std::slice::from_ref(&x));
    check(
        "clamp",
        &|_, v| v[0].clamp(-0.75, 0.6),
        std::slice::from_ref(&away_from_zero(&[20], 0.0, &mut r)),
    );
    check(
        "gelu_tanh",
        &|_, v| v[0].gelu_tanh(),
        std::slice::from_ref(&away_from_zero(&[4, 5], 0.0, &mut r)),
    );
    check("neg", &|_, v| -v[0], std::slice::from_ref(&x));
    check(
        "affine",
        &|_, v| v[0].affine(-1.5, 0.3) + 2.0,
        std::slice::from_ref(&x),
    );
    check("scalar_div", &|_, v| 2.0 / v[0], std::slice::from_ref(&p));
}

#[test]
fn unary_values() {
    let tape = Tape::<f64>::new();
    let x = tape.constant(&Tensor::from_vec(vec![-1000.0, -1.0, 0.0, 1.0, 1000.0], &[5]).unwrap());
    let sp = x.softplus().value();
    assert_eq!(sp.data()[0], 0.0);
    assert!((sp.data()[2] - 2f64.ln()).abs() < 1e-15);
    assert_eq!(sp.data()[4], 1000.0);
    let sg = x.sigmoid().value();
    assert_eq!(sg.data()[0], 0.0);
    assert_eq!(sg.data()[4], 1.0);
    assert!((sg.data()[3] - 1.0 / (1.0 + (-1f64).exp())).abs() < 1e-15);
    assert_eq!(
        x.clamp(-2.0, 0.5).value().data(),
        &[-2.0, -1.0, 0.0, 0.5, 0.5]
    );
    assert_eq!(
        x.leaky_relu(0.1).value().data(),
        &[-100.0, -0.1, 0.0, 1.0, 1000.0]
    );
}

#[test]
fn binary_ops_and_broadcasting() {
    let mut r = rng();
    let a = Tensor::<f64>::randn(&[3, 4], &mut r);
    let b = Tensor::<f64>::randn(&[3, 4], &mut r);
    let row = Tensor::<f64>::randn(&[4], &mut r);
    let col = Tensor::<f64>::randn(&[3, 1], &mut r);
    let pos = positive(&[3, 4], &mut r);
    let pos_col = positive(&[3, 1], &mut r);
    let s = Tensor::<f64>::scalar(0.7);
    let cube = Tensor::<f64>::randn(&[2, 3, 4], &mut r);
    fn add<'t>(_: &'t Tape<f64>, v: &[Var<'t, f64>]) -> Var<'t, f64> {
        v[0] + v[1]
    }
    fn sub<'t>(_: &'t Tape<f64>, v: &[Var<'t, f64>]) -> Var<'t, f64> {
        v[0] - v[1]
    }
    fn mul<'t>(_: &'t Tape<f64>, v: &[Var<'t, f64>]) -> Var<'t, f64> {
        v[0] * v[1]
    }
    let ops: [(&str, &OpFn); 3] = [("add", &add), ("sub", &sub), ("mul", &mul)];
    for (name, f) in ops {
        check(name, f, &[a.clone(), b.clone()]);
        check(&format!("{name}_row"), f, &[a.clone(), row.clone()]);
        check(&format!("{name}_row_lhs"), f, &[row.clone(), a.clone()]);
        check(&format!("{name}_col"), f, &[a.clone(), col.clone()]);
        check(&format!("{name}_outer"), f, &[col.clone(), row.clone()]);
        check(&format!("{name}_scalar"), f, &[a.clone(), s.clone()]);
        check(&format!("{name}_rank3"), f, &[cube.clone(), col.clone()]);
    }
    check("div", &|_, v| v[0] / v[1], &[a.clone(), pos.clone()]);
    check(
        "div_col",
        &|_, v| v[0] / v[1],
        &[a.clone(), pos_col.clone()],
    );
    // Keep the operands of min/max apart so no tie sits within the finite-difference step.
    let mut b_far = a.clone();
    b_far
        .data_mut()
        .iter_mut()
        .enumerate()
        .for_each(|(i, v)| *v += if i % 2 == 0 { 0.5 } else { -0.5 });
    check(
        "minimum",
        &|_, v| v[0].minimum(v[1]),
        &[a.clone(), b_far.clone()],
    );
    check(
        "maximum",
        &|_, v| v[0].maximum(v[1]),
        &[a.clone(), b_far.clone()],
    );
    check(
        "maximum_row",
        &|_, v| v[0].maximum(v[1]),
        &[
            Tensor::from_vec(vec![-2.0, 2.0, -2.0, 2.0], &[1, 4]).unwrap(),
            Tensor::zeros(&[3, 1]),
        ],
    );
}

#[test]
fn ties_split_the_gradient() {
    let tape = Tape::<f64>::new();
    let a = tape.variable(&Tensor::from_vec(vec![1.0, 2.0], &[2]).unwrap());
    let b = tape.variable(&Tensor::from_vec(vec![1.0, 3.0], &[2]).unwrap());
    a.maximum(b).sum().backward();
    assert_eq!(a.grad().unwrap().data(), &[0.5, 0.0]);
    assert_eq!(b.grad().unwrap().data(), &[0.5, 1.0]);
}

#[test]
fn matmul_variants() {
    let mut r = rng();
    let a = Tensor::<f64>::randn(&[3, 4], &mut r);
    let b = Tensor::<f64>::randn(&[4, 5], &mut r);
    check("matmul", &|_, v| v[0].matmul(v[1]), &[a.clone(), b.clone()]);
    let at = Tensor::<f64>::randn(&[4, 3], &mut r);
    let bt = Tensor::<f64>::randn(&[5, 4], &mut r);
    check(
        "matmul_ta",
        &|_, v| v[0].matmul_t(v[1], true, false),
        &[at.clone(), b.clone()],
    );
    check(
        "matmul_tb",
        &|_, v| v[0].matmul_t(v[1], false, true),
        &[a.clone(), bt.clone()],
    );
    check(
        "matmul_tab",
        &|_, v| v[0].matmul_t(v[1], true, true),
        &[at, bt],
    );
    let ba = Tensor::<f64>::randn(&[2, 3, 4], &mut r);
    let bb = Tensor::<f64>::randn(&[2, 4, 5], &mut r);
    check("bmm", &|_, v| v[0].matmul(v[1]), &[ba.clone(), bb]);
    check(
        "bmm_shared_rhs",
        &|_, v| v[0].matmul(v[1]),
        &[ba.clone(), b.clone()],
    );
    check(
        "bmm_shared_lhs",
        &|_, v| v[0].matmul(v[1]),
        &[a.clone(), Tensor::randn(&[2, 4, 5], &mut r)],
    );
    // A large product (goes through faer's blocked kernels) against a naive loop.
    let (m, k, n) = (70, 90, 65);
    let x = Tensor::<f64>::randn(&[m, k], &mut r);
    let y = Tensor::<f64>::randn(&[k, n], &mut r);
    let tape = Tape::new();
    let z = tape.constant(&x).matmul(tape.constant(&y)).value();
    for i in 0..m {
        for j in 0..n {
            let e: f64 = (0..k)
                .map(|l| x.data()[i * k + l] * y.data()[l * n + j])
                .sum();
            assert!((z.data()[i * n + j] - e).abs() < 1e-10);
        }
    }
}

#[test]
fn linear_layer() {
    let mut r = rng();
    let x = Tensor::<f64>::randn(&[6, 5], &mut r);
    let w = Tensor::<f64>::randn(&[3, 5], &mut r);
    let b = Tensor::<f64>::randn(&[3], &mut r);
    for act in [
        Activation::Identity,
        Activation::Relu,
        Activation::LeakyRelu(0.2),
        Activation::Tanh,
        Activation::Sigmoid,
    ] {
        let name = format!("linear_{act:?}");
        check(
            &name,
            &move |_, v| v[0].linear(v[1], Some(v[2]), act),
            &[x.clone(), w.clone(), b.clone()],
        );
        check(
            &format!("{name}_nobias"),
            &move |_, v| v[0].linear(v[1], None, act),
            &[x.clone(), w.clone()],
        );
        // Batch 1 and 2 take the matrix-vector path.
        check(
            &format!("{name}_b1"),
            &move |_, v| v[0].linear(v[1], Some(v[2]), act),
            &[Tensor::randn(&[1, 5], &mut r), w.clone(), b.clone()],
        );
    }
    check(
        "linear_rank3",
        &|_, v| v[0].linear(v[1], Some(v[2]), Activation::Tanh),
        &[Tensor::randn(&[2, 4, 5], &mut r), w.clone(), b.clone()],
    );
    // Value against the definition.
    let tape = Tape::new();
    let y = tape
        .constant(&x)
        .linear(
            tape.constant(&w),
            Some(tape.constant(&b)),
            Activation::Identity,
        )
        .value();
    for i in 0..6 {
        for o in 0..3 {
            let e: f64 = b.data()[o]
                + (0..5)
                    .map(|k| x.data()[i * 5 + k] * w.data()[o * 5 + k])
                    .sum::<f64>();
            assert!((y.data()[i * 3 + o] - e).abs() < 1e-12);
        }
    }
}

#[test]
fn reductions() {
    let mut r = rng();
    let x = Tensor::<f64>::randn(&[2, 3, 4], &mut r);
    check("sum", &|_, v| v[0].sum(), std::slice::from_ref(&x));
    check("mean", &|_, v| v[0].mean(), std::slice::from_ref(&x));
    for axis in 0..3 {
        for keep in [false, true] {
            check(
                &format!("sum_axis{axis}_{keep}"),
                &move |_, v| v[0].sum_axis(axis, keep),
                std::slice::from_ref(&x),
            );
            check(
                &format!("mean_axis{axis}_{keep}"),
                &move |_, v| v[0].mean_axis(axis, keep),
                std::slice::from_ref(&x),
            );
            check(
                &format!("max_axis{axis}_{keep}"),
                &move |_, v| v[0].max_axis(axis, keep),
                std::slice::from_ref(&x),
            );
            check(
                &format!("lse_axis{axis}_{keep}"),
                &move |_, v| v[0].logsumexp(axis, keep),
                std::slice::from_ref(&x),
            );
        }
        check(
            &format!("log_softmax{axis}"),
            &move |_, v| v[0].log_softmax(axis),
            std::slice::from_ref(&x),
        );
        check(
            &format!("softmax{axis}"),
            &move |_, v| v[0].softmax(axis),
            std::slice::from_ref(&x),
        );
    }
    check("max", &|_, v| v[0].max(), std::slice::from_ref(&x));
    // Values.
    let tape = Tape::<f64>::new();
    let t = tape
        .constant(&Tensor::from_vec(vec![1.0, 2.0, 3.0, 1000.0, 1000.0, -5.0], &[2, 3]).unwrap());
    let lse = t.logsumexp(1, false).value();
    assert!((lse.data()[0] - (1f64.exp() + 2f64.exp() + 3f64.exp()).ln()).abs() < 1e-12);
    assert!(
        (lse.data()[1] - (1000.0 + 2f64.ln())).abs() < 1e-9,
        "logsumexp must not overflow"
    );
    let sm = t.softmax(1).sum_axis(1, false).value();
    assert!(sm.data().iter().all(|s| (s - 1.0).abs() < 1e-12));
    assert_eq!(t.max_axis(0, false).value().data(), &[1000.0, 1000.0, 3.0]);
    assert_eq!(t.max().item(), 1000.0);
    assert_eq!(t.sum_axis(0, true).dims(), vec![1, 3]);
}

#[test]
fn layout_ops() {
    let mut r = rng();
    let a = Tensor::<f64>::randn(&[3, 2], &mut r);
    let b = Tensor::<f64>::randn(&[3, 4], &mut r);
    let c = Tensor::<f64>::randn(&[3, 1], &mut r);
    check(
        "concat",
        &|t, v| t.concat(&[v[0], v[1], v[2]]),
        &[a.clone(), b.clone(), c.clone()],
    );
    check(
        "concat_rank3",
        &|t, v| t.concat(&[v[0], v[1]]),
        &[
            Tensor::randn(&[2, 3, 2], &mut r),
            Tensor::randn(&[2, 3, 3], &mut r),
        ],
    );
    check(
        "slice_last",
        &|_, v| v[0].slice_last(1, 2),
        std::slice::from_ref(&b),
    );
    check(
        "split_last",
        &|t, v| {
            let parts = v[0].split_last(&[1, 3]);
            t.concat(&[parts[1], parts[0].square()])
        },
        std::slice::from_ref(&b),
    );
    check(
        "gather_rows",
        &|_, v| v[0].gather_rows(&[2, 0, 2, 1]),
        std::slice::from_ref(&b),
    );
    check(
        "gather_rows_rank3",
        &|_, v| v[0].gather_rows(&[1, 1, 0]),
        &[Tensor::randn(&[2, 3, 2], &mut r)],
    );
    check(
        "reshape",
        &|_, v| v[0].reshape(&[2, 6]).sum_axis(0, false),
        std::slice::from_ref(&b),
    );
    let tape = Tape::<f64>::new();
    let x = tape.constant(&Tensor::from_vec((0..6).map(f64::from).collect(), &[2, 3]).unwrap());
    let y = tape.constant(&Tensor::from_vec(vec![10.0, 11.0], &[2, 1]).unwrap());
    assert_eq!(
        tape.concat(&[x, y]).value().data(),
        &[0.0, 1.0, 2.0, 10.0, 3.0, 4.0, 5.0, 11.0]
    );
    assert_eq!(x.slice_last(1, 2).value().data(), &[1.0, 2.0, 4.0, 5.0]);
    assert_eq!(
        x.gather_rows(&[1, 1]).value().data(),
        &[3.0, 4.0, 5.0, 3.0, 4.0, 5.0]
    );
}

#[test]
fn transformer_ops() {
    let mut r = rng();
    let x = Tensor::<f64>::randn(&[2, 3, 5], &mut r);
    let w = Tensor::<f64>::uniform(&[5], 0.5, 1.5, &mut r);
    let b = Tensor::<f64>::randn(&[5], &mut r);
    check(
        "layer_norm",
        &|_, v| v[0].layer_norm(v[1], v[2], 1e-5),
        &[x.clone(), w, b],
    );
    // A causal mask shared by the batch, and a per-element mask with a fully masked row.
    let causal = Tensor::<f64>::from_vec(
        (0..16)
            .map(|k| f64::from(u8::from(k % 4 <= k / 4)))
            .collect(),
        &[4, 4],
    )
    .unwrap();
    let mut padded = Tensor::<f64>::ones(&[2, 4, 4]);
    padded.data_mut()[..4].fill(0.0);
    padded.data_mut()[16 + 1] = 0.0;
    let scores = Tensor::<f64>::randn(&[2, 4, 4], &mut r);
    for (name, mask) in [
        ("masked_softmax_causal", causal),
        ("masked_softmax", padded),
    ] {
        check(
            name,
            &move |t, v| v[0].masked_softmax(t.constant(&mask)),
            std::slice::from_ref(&scores),
        );
    }
}

#[test]
fn transformer_op_values() {
    let tape = Tape::<f64>::new();
    let x = tape.constant(&Tensor::from_vec(vec![1.0, 2.0, 3.0, 6.0, -4.0, 0.0], &[2, 3]).unwrap());
    let w = tape.constant(&Tensor::from_vec(vec![1.0, 2.0, 0.5], &[3]).unwrap());
    let b = tape.constant(&Tensor::from_vec(vec![0.0, 1.0, -1.0], &[3]).unwrap());
    let y = x.layer_norm(w, b, 0.0).value();
    // Row 0: mean 2, biased variance 2/3, so x̂ = (−1, 0, 1)·√1.5.
    let s = 1.5f64.sqrt();
    for (got, want) in y.data()[..3].iter().zip([-s, 1.0, 0.5 * s - 1.0]) {
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    }
    let row1: f64 = y.data()[3..]
        .iter()
        .zip([1.0, 2.0, 0.5])
        .zip([0.0, 1.0, -1.0])
        .map(|((v, w), b)| (v - b) / w)
        .sum();
    assert!(
        row1.abs() < 1e-12,
        "normalised row sums to zero, got {row1}"
    );

    let scores =
        tape.constant(&Tensor::from_vec(vec![1.0, 1e30, 2.0, 0.5, 3.0, -7.0], &[2, 3]).unwrap());
    let mask =
        tape.constant(&Tensor::from_vec(vec![1.0, 0.0, 1.0, 0.0, 0.0, 0.0], &[2, 3]).unwrap());
    let p = scores.masked_softmax(mask).value();
    let e = 1.0 / (1.0 + 1f64.exp());
    assert_eq!(
        p.data()[1],
        0.0,
        "a masked entry is exactly zero, however large its score"
    );
    assert!((p.data()[0] - e).abs() < 1e-15 && (p.data()[2] - (1.0 - e)).abs() < 1e-15);
    assert_eq!(&p.data()[3..], &[0.0; 3], "a fully masked row is zero");

    let g = tape
        .constant(&Tensor::from_vec(vec![-3.0, -0.5, 0.0, 0.5, 3.0], &[5]).unwrap())
        .gelu_tanh()
        .value();
    // torch.nn.functional.gelu(x, approximate="tanh") at these points.
    let torch = [-0.0036373920, -0.1542859, 0.0, 0.3457141, 2.9963627];
    for (got, want) in g.data().iter().zip(torch) {
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }
}

#[test]
fn composite_expression() {
    // A Gaussian log-density with a learned mean and log-std: a composite of many primitives.
    let mut r = rng();
    let x = Tensor::<f64>::randn(&[5, 3], &mut r);
    let mu = Tensor::<f64>::randn(&[5, 3], &mut r);
    let log_std = Tensor::<f64>::uniform(&[3], -1.0, 0.5, &mut r);
    check(
        "gaussian_logp",
        &|_, v| {
            let z = (v[0] - v[1]) / v[2].exp();
            (z.square().scale(-0.5) - v[2]).sum_axis(1, false)
                - 0.5 * (2.0 * std::f64::consts::PI).ln() * 3.0
        },
        &[x, mu, log_std],
    );
}

#[test]
fn detach_and_no_grad_stop_gradients() {
    let tape = Tape::<f64>::new();
    let x = tape.variable(&Tensor::from_vec(vec![2.0], &[1]).unwrap());
    let y = x.square() + x.square().detach();
    y.sum().backward();
    assert_eq!(x.grad().unwrap().data(), &[4.0]);
    let z = tape.no_grad(|| x.square());
    assert!(!z.requires_grad());
    z.sum().backward();
    assert_eq!(x.grad(), None);
}

#[test]
fn reused_input_accumulates_and_backward_restarts() {
    let tape = Tape::<f64>::new();
    let x = tape.variable(&Tensor::from_vec(vec![3.0], &[1]).unwrap());
    let y = (x * x * x).sum(); // 3x²
    y.backward();
    assert_eq!(x.grad().unwrap().data(), &[27.0]);
    y.backward(); // a second sweep starts from zero, it does not double
    assert_eq!(x.grad().unwrap().data(), &[27.0]);
}

#[test]
fn computed_constants_hold_their_values_and_stop_gradients() {
    let tape = Tape::<f64>::new();
    let x = tape.variable(&Tensor::from_vec(vec![0.5, 2.0, -3.0, 1.5], &[2, 2]).unwrap());
    let mask = tape.constant_map(x, |v| if v > 1.0 { 1.0 } else { 0.0 });
    let index = tape.constant_fn(&[2, 2], |i| i as f64);
    assert_eq!(mask.dims(), vec![2, 2]);
    assert_eq!(&*mask.data(), &[0.0, 1.0, 0.0, 1.0]);
    assert_eq!(&*index.data(), &[0.0, 1.0, 2.0, 3.0]);
    // y = Σ x ⊙ m(x) ⊙ (1 + idx): the constants are factors, so ∂y/∂x = m ⊙ (1 + idx).
    (x * mask * (index + 1.0)).sum().backward();
    assert_eq!(x.grad().unwrap().data(), &[0.0, 2.0, 0.0, 4.0]);
    // Forward mode: no tangent reaches a computed constant.
    let tape = Tape::<f64>::new();
    let x = tape.variable_with_tangent(
        &Tensor::from_vec(vec![2.0, 0.0], &[2]).unwrap(),
        &Tensor::from_vec(vec![1.0, 1.0], &[2]).unwrap(),
    );
    let m = tape.constant_map(x, |v| v * v);
    assert!(m.tangent().is_none() && !m.requires_grad());
    assert_eq!(&*m.data(), &[4.0, 0.0]);
}
