//! Forward mode through parameters: the per-sample Jacobian–vector products the adversary's exact
//! meta-gradient needs (a JVP of a per-sample loss vector along a direction in parameter space).

use autodiff::{Activation, Init, Mlp, MlpConfig, ParamStore, Tape, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn net(rng: &mut ChaCha8Rng) -> Mlp<f64> {
    let config = MlpConfig {
        input_dim: 4,
        hidden_dim: 8,
        hidden_depth: 2,
        output_dim: 3,
        activation: Activation::Tanh,
        output_activation: Activation::Identity,
        init: Init::Orthogonal { gain: 1.0 },
    };
    Mlp::new("trunk", config, rng)
}

/// Per-sample loss ℓ_s(θ) = Σ_j softplus(f_θ(x_s))_j · w_j, a vector over the batch.
fn per_sample<'t>(
    mlp: &Mlp<f64>,
    store: &ParamStore<f64>,
    tape: &'t Tape<f64>,
    x: &Tensor<f64>,
    w: &Tensor<f64>,
) -> autodiff::Var<'t, f64> {
    let y = mlp.forward_with(store, tape, tape.constant(x)).softplus();
    (y * tape.constant(w)).sum_axis(1, false)
}

#[test]
fn parameter_jvp_matches_finite_differences_and_reverse_mode() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mlp = net(&mut rng);
    let x = Tensor::<f64>::randn(&[6, 4], &mut rng);
    let w = Tensor::<f64>::randn(&[3], &mut rng);
    let dirs: Vec<Tensor<f64>> = mlp
        .params()
        .iter()
        .map(|p| Tensor::randn(p.value.dims(), &mut rng))
        .collect();
    let dir_refs: Vec<&Tensor<f64>> = dirs.iter().collect();

    // One forward pass with tangents on every parameter.
    let tape = Tape::new();
    tape.set_store_tangents(mlp.params(), &dir_refs);
    let l = per_sample(&mlp, mlp.params(), &tape, &x, &w);
    let jvp = l.tangent().expect("tangent");
    assert_eq!(jvp.dims(), &[6]);

    // Central differences along the direction.
    let eps = 1e-6;
    let plus = mlp.params().offset(&dir_refs, eps);
    let minus = mlp.params().offset(&dir_refs, -eps);
    let (tp, tm) = (Tape::new(), Tape::new());
    let lp = per_sample(&mlp, &plus, &tp, &x, &w).value();
    let lm = per_sample(&mlp, &minus, &tm, &x, &w).value();
    for s in 0..6 {
        let fd = (lp.data()[s] - lm.data()[s]) / (2.0 * eps);
        assert!(
            (jvp.data()[s] - fd).abs() < 1e-7 * (1.0 + fd.abs()),
            "sample {s}: jvp {} vs fd {fd}",
            jvp.data()[s]
        );
    }

    // Reverse mode: Σ_s u_s ∇θ ℓ_s · d must equal ⟨u, J d⟩.
    let u = Tensor::<f64>::randn(&[6], &mut rng);
    l.backward_with(u.data());
    let mut lhs = 0.0;
    for (p, d) in mlp.params().iter().zip(&dirs) {
        let g = tape
            .param_grad(p)
            .expect("gradient reached every parameter");
        lhs += g
            .data()
            .iter()
            .zip(d.data())
            .map(|(a, b)| a * b)
            .sum::<f64>();
    }
    let rhs: f64 = u.data().iter().zip(jvp.data()).map(|(a, b)| a * b).sum();
    assert!(
        (lhs - rhs).abs() < 1e-10 * (1.0 + rhs.abs()),
        "{lhs} vs {rhs}"
    );
}

#[test]
fn look_ahead_step_is_a_forward_pass_with_offset_values() {
    // θ' = θ − η∇θL; L(θ') computed through `forward_with` equals a manual update of the weights.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut mlp = net(&mut rng);
    let x = Tensor::<f64>::randn(&[5, 4], &mut rng);
    let w = Tensor::<f64>::randn(&[3], &mut rng);
    let tape = Tape::new();
    per_sample(&mlp, mlp.params(), &tape, &x, &w)
        .mean()
        .backward();
    tape.write_param_grads(mlp.params_mut());
    let eta = 0.1;
    let ahead = mlp.params().offset_by_grads(-eta);
    let mut manual = mlp.clone();
    for p in manual.params_mut().iter_mut() {
        let g = p.grad.clone();
        p.value.add_scaled(&g, -eta);
    }
    let (t1, t2) = (Tape::new(), Tape::new());
    let a = per_sample(&mlp, &ahead, &t1, &x, &w).value();
    let b = per_sample(&manual, manual.params(), &t2, &x, &w).value();
    assert_eq!(a, b);
}
