//! The Decision Transformer against Hugging Face `transformers`: checkpoints written by
//! `save_pretrained` load unchanged and reproduce `DecisionTransformerModel`'s outputs
//! (`tests/fixtures/make_dt_fixture.py` writes the fixtures); the whole model's gradients and
//! tangents against finite differences; the loader's and the inputs' typed errors.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use autodiff::check::{check_gradients, check_jvp};
use autodiff::{Float, Tape, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::{
    DecisionTransformer, DtActivation, DtConfig, DtContext, DtInputs, DtScratch, RlError,
    SAFETENSORS_FILE,
};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The tensors of a fixture's `cases.safetensors` by name.
fn cases<T: Float>(dir: &Path) -> HashMap<String, Tensor<T>> {
    let (tensors, _) = autodiff::load_safetensors::<T>(dir.join("cases.safetensors")).unwrap();
    tensors.into_iter().collect()
}

/// Max |ours − theirs| over the unmasked steps of outputs `[B, K, d]`.
fn max_err_unmasked<T: Float>(ours: &Tensor<T>, theirs: &Tensor<T>, mask: &[bool]) -> f64 {
    assert_eq!(ours.dims(), theirs.dims());
    let d = ours.dims()[2];
    let mut worst = 0f64;
    for (step, &valid) in mask.iter().enumerate() {
        for i in step * d..(step + 1) * d {
            assert!(
                ours.data()[i].is_finite(),
                "non-finite output at step {step}"
            );
            if valid {
                worst = worst.max((ours.data()[i].to_f64() - theirs.data()[i].to_f64()).abs());
            }
        }
    }
    worst
}

/// Runs every case of a fixture through the batched forward pass and the batch-1 path and
/// returns the largest error against transformers' outputs in `T`'s precision.
fn compare<T: Float>(dir: &str, names: &[&str], suffix: &str) -> f64 {
    let dir = fixture(dir);
    let model = DecisionTransformer::<T>::from_pretrained(&dir).unwrap();
    let c = cases::<T>(&dir);
    let mut worst = 0f64;
    let mut scratch = DtScratch::default();
    for name in names {
        let get = |k: &str| &c[&format!("{name}.{k}")];
        let steps: Vec<usize> = get("timesteps")
            .data()
            .iter()
            .map(|t| t.to_f64() as usize)
            .collect();
        let mask: Vec<bool> = get("attention_mask")
            .data()
            .iter()
            .map(|&m| m != T::ZERO)
            .collect();
        let tape = Tape::new();
        let out = model
            .forward(
                &tape,
                &DtInputs {
                    states: tape.constant(get("states")),
                    actions: tape.constant(get("actions")),
                    returns_to_go: tape.constant(get("returns_to_go")),
                    timesteps: &steps,
                    attention_mask: Some(&mask),
                },
            )
            .unwrap();
        for (ours, key) in [
            (out.actions, "action_preds"),
            (out.states, "state_preds"),
            (out.returns, "return_preds"),
        ] {
            let e = max_err_unmasked(&ours.value(), get(&format!("{key}_{suffix}")), &mask);
            eprintln!("{dir:?} {name} {key} ({suffix}): max abs error {e:e}");
            worst = worst.max(e);
        }
        // The batch-1 path on each context without its padding.
        let [b, k, sd] = get("states").dims()[..] else {
            unreachable!()
        };
        let ad = model.config().act_dim;
        let want = get(&format!("action_preds_{suffix}"));
        for e in 0..b {
            let first = (0..k).find(|&t| mask[e * k + t]).unwrap();
            let rows = e * k + first..(e + 1) * k;
            let mut action = vec![T::ZERO; ad];
            model
                .predict_action_into(
                    &get("states").data()[rows.start * sd..rows.end * sd],
                    &get("actions").data()[rows.start * ad..rows.end * ad],
                    &get("returns_to_go").data()[rows.clone()],
                    &steps[rows.clone()],
                    &mut action,
                    &mut scratch,
                )
                .unwrap();
            let last = &want.data()[(rows.end - 1) * ad..rows.end * ad];
            for (a, w) in action.iter().zip(last) {
                worst = worst.max((a.to_f64() - w.to_f64()).abs());
            }
        }
    }
    worst
}

#[test]
fn paper_config_matches_transformers() {
    let names = ["full", "padded", "short"];
    let e32 = compare::<f32>("decision_transformer", &names, "f32");
    assert!(e32 < 1e-5, "f32: max abs error {e32:e}");
    let e64 = compare::<f64>("decision_transformer", &names, "f64");
    assert!(e64 < 1e-10, "f64: max abs error {e64:e}");
}

#[test]
fn two_heads_gelu_and_layer_scaling_match_transformers() {
    let dir = fixture("decision_transformer_tiny");
    let config = DtConfig::from_file(&dir.join("config.json")).unwrap();
    assert_eq!(
        (config.n_head, config.activation),
        (2, DtActivation::GeluTanh)
    );
    assert!(config.scale_attn_by_inverse_layer_idx && !config.action_tanh);
    let e32 = compare::<f32>("decision_transformer_tiny", &["padded"], "f32");
    assert!(e32 < 1e-5, "f32: max abs error {e32:e}");
    let e64 = compare::<f64>("decision_transformer_tiny", &["padded"], "f64");
    assert!(e64 < 1e-10, "f64: max abs error {e64:e}");
}

fn tiny_config() -> DtConfig {
    DtConfig {
        state_dim: 3,
        act_dim: 2,
        hidden_size: 8,
        n_layer: 2,
        n_head: 2,
        n_inner: 12,
        max_ep_len: 10,
        n_positions: 4,
        activation: DtActivation::GeluTanh,
        action_tanh: true,
        layer_norm_epsilon: 1e-5,
        scale_attn_weights: true,
        scale_attn_by_inverse_layer_idx: false,
        context_len: 3,
    }
}

/// A tiny model with parameters large enough that attention is far from uniform.
fn tiny_model(rng: &mut ChaCha8Rng) -> DecisionTransformer<f64> {
    let mut model = DecisionTransformer::<f64>::new(tiny_config(), rng);
    for p in model.params_mut().iter_mut() {
        let noise = Tensor::<f64>::randn(p.value.dims(), rng);
        p.value.add_scaled(&noise, 0.4);
    }
    model
}

const STEPS: [usize; 6] = [0, 0, 4, 5, 6, 7];
const MASK: [bool; 6] = [false, true, true, true, true, true];

/// Σ of weighted outputs of the tiny model on a batch of two contexts of 3 steps (one padded).
fn weighted_outputs<'t>(
    model: &DecisionTransformer<f64>,
    params: &autodiff::ParamStore<f64>,
    tape: &'t Tape<f64>,
    v: &[autodiff::Var<'t, f64>],
) -> autodiff::Var<'t, f64> {
    let out = model
        .forward_with(
            params,
            tape,
            &DtInputs {
                states: v[0],
                actions: v[1],
                returns_to_go: v[2],
                timesteps: &STEPS,
                attention_mask: Some(&MASK),
            },
        )
        .unwrap();
    let w = |dims: &[usize], seed: u64| {
        tape.constant(&Tensor::randn(dims, &mut ChaCha8Rng::seed_from_u64(seed)))
    };
    (out.actions * w(&[2, 3, 2], 1)).sum()
        + (out.states * w(&[2, 3, 3], 2)).sum()
        + (out.returns * w(&[2, 3, 1], 3)).sum()
}

fn tiny_inputs(rng: &mut ChaCha8Rng) -> Vec<Tensor<f64>> {
    vec![
        Tensor::randn(&[2, 3, 3], rng),
        Tensor::randn(&[2, 3, 2], rng),
        Tensor::randn(&[2, 3, 1], rng),
    ]
}

#[test]
fn model_vjp_and_jvp_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let model = tiny_model(&mut rng);
    let inputs = tiny_inputs(&mut rng);
    check_gradients(
        |t, v| weighted_outputs(&model, model.params(), t, v),
        &inputs,
        1e-6,
    )
    .assert_within(1e-6, "DT input gradients");
    let tangents = tiny_inputs(&mut rng);
    let (fd, dot) = check_jvp(
        |t, v| weighted_outputs(&model, model.params(), t, v),
        &inputs,
        &tangents,
        1e-6,
        &mut rng,
    );
    fd.assert_within(1e-6, "DT input tangents vs finite differences");
    dot.assert_within(1e-10, "DT input tangents vs gradients");
}

#[test]
fn parameter_gradients_and_tangents_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let model = tiny_model(&mut rng);
    let inputs = tiny_inputs(&mut rng);
    let store = model.params();
    let value = |params: &autodiff::ParamStore<f64>| {
        let tape = Tape::new();
        let v: Vec<_> = inputs.iter().map(|t| tape.constant(t)).collect();
        weighted_outputs(&model, params, &tape, &v).item()
    };
    // Gradient and tangent along one random direction v of all parameters.
    let dirs: Vec<Tensor<f64>> = store
        .iter()
        .map(|p| Tensor::randn(p.value.dims(), &mut rng))
        .collect();
    let refs: Vec<&Tensor<f64>> = dirs.iter().collect();
    let tape = Tape::new();
    tape.set_store_tangents(store, &refs);
    let v: Vec<_> = inputs.iter().map(|t| tape.constant(t)).collect();
    let y = weighted_outputs(&model, store, &tape, &v);
    let jvp = y.tangent().unwrap().item();
    y.backward();
    let mut grad_dot = 0.0;
    let mut reached = 0;
    for (p, d) in store.iter().zip(&dirs) {
        if let Some(g) = tape.param_grad(p) {
            reached += 1;
            grad_dot += g
                .data()
                .iter()
                .zip(d.data())
                .map(|(a, b)| a * b)
                .sum::<f64>();
        }
    }
    // Every parameter but wpe's unused rows takes part (wpe itself is reached through row 0).
    assert_eq!(reached, store.len());
    let eps = 1e-6;
    let numeric =
        (value(&store.offset(&refs, eps)) - value(&store.offset(&refs, -eps))) / (2.0 * eps);
    let tol = 1e-6 * numeric.abs().max(1.0);
    assert!(
        (jvp - numeric).abs() < tol,
        "tangent {jvp} vs finite difference {numeric}"
    );
    assert!(
        (grad_dot - numeric).abs() < tol,
        "⟨gradient, v⟩ {grad_dot} vs {numeric}"
    );
}

#[test]
fn batch1_path_equals_the_batched_pass_on_a_padded_context() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let model = tiny_model(&mut rng);
    let inputs = tiny_inputs(&mut rng);
    let tape = Tape::new();
    let out = model
        .forward(
            &tape,
            &DtInputs {
                states: tape.constant(&inputs[0]),
                actions: tape.constant(&inputs[1]),
                returns_to_go: tape.constant(&inputs[2]),
                timesteps: &STEPS,
                attention_mask: Some(&MASK),
            },
        )
        .unwrap()
        .actions
        .value();
    let mut scratch = DtScratch::default();
    let mut action = [0.0; 2];
    // Element 1 (unpadded, 3 steps), then element 0 without its padded first step.
    for (e, first) in [(1, 0), (0, 1)] {
        let rows = e * 3 + first..e * 3 + 3;
        model
            .predict_action_into(
                &inputs[0].data()[rows.start * 3..rows.end * 3],
                &inputs[1].data()[rows.start * 2..rows.end * 2],
                &inputs[2].data()[rows.clone()],
                &STEPS[rows.clone()],
                &mut action,
                &mut scratch,
            )
            .unwrap();
        let want = &out.data()[(rows.end - 1) * 2..rows.end * 2];
        for (a, w) in action.iter().zip(want) {
            assert!((a - w).abs() < 1e-12, "element {e}: {a} vs {w}");
        }
    }
}

#[test]
fn loader_errors_name_the_cause() {
    let src = fixture("decision_transformer");
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(src.join("config.json"), dir.path().join("config.json")).unwrap();
    // A checkpoint without encoder.wpe.weight is refused (HF would initialise it at random).
    let (tensors, _) = autodiff::load_safetensors::<f32>(src.join(SAFETENSORS_FILE)).unwrap();
    let kept: Vec<(&str, &Tensor<f32>)> = tensors
        .iter()
        .filter(|(n, _)| n != "encoder.wpe.weight")
        .map(|(n, t)| (n.as_str(), t))
        .collect();
    let weights = dir.path().join(SAFETENSORS_FILE);
    autodiff::save_safetensors(&weights, &kept, &Default::default()).unwrap();
    let e = DecisionTransformer::<f32>::from_pretrained(dir.path()).unwrap_err();
    assert!(matches!(e, RlError::Checkpoint { .. }), "{e:?}");
    assert!(e.to_string().contains("encoder.wpe.weight"), "{e}");
    // A pickle checkpoint is refused with the conversion.
    std::fs::remove_file(&weights).unwrap();
    let pickle = dir.path().join(rl_core::PICKLE_FILE);
    std::fs::write(&pickle, b"PK\x03\x04 a torch.save zip archive").unwrap();
    let e = DecisionTransformer::<f32>::from_pretrained(dir.path()).unwrap_err();
    assert!(matches!(e, RlError::PickleCheckpoint { .. }), "{e:?}");
    assert!(e.to_string().contains("safe_serialization=True"), "{e}");
    let renamed = dir.path().join("weights.safetensors");
    std::fs::rename(&pickle, &renamed).unwrap();
    let e = DecisionTransformer::<f32>::load(dir.path().join("config.json"), &renamed).unwrap_err();
    assert!(
        matches!(e, RlError::PickleCheckpoint { .. }),
        "by content: {e:?}"
    );
    // A bad key of config.json.
    std::fs::write(
        dir.path().join("config.json"),
        r#"{"hidden_size": 128, "n_head": 5}"#,
    )
    .unwrap();
    let e = DecisionTransformer::<f32>::load(dir.path().join("config.json"), &renamed).unwrap_err();
    assert!(
        matches!(&e, RlError::ModelConfig { key, .. } if key == "n_head"),
        "{e:?}"
    );
}

#[test]
fn bad_inputs_are_errors() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let model = tiny_model(&mut rng);
    let inputs = tiny_inputs(&mut rng);
    let tape = Tape::new();
    let run = |steps: &[usize], mask: Option<&[bool]>, actions: &Tensor<f64>| {
        model
            .forward(
                &tape,
                &DtInputs {
                    states: tape.constant(&inputs[0]),
                    actions: tape.constant(actions),
                    returns_to_go: tape.constant(&inputs[2]),
                    timesteps: steps,
                    attention_mask: mask,
                },
            )
            .err()
    };
    assert!(run(&STEPS, None, &inputs[1]).is_none());
    let late = [0, 1, 2, 3, 4, 10];
    assert!(matches!(
        run(&late, None, &inputs[1]),
        Some(RlError::ModelInput {
            what: "timesteps",
            ..
        })
    ));
    assert!(matches!(
        run(&STEPS[..5], None, &inputs[1]),
        Some(RlError::Dimension {
            what: "timesteps",
            ..
        })
    ));
    assert!(matches!(
        run(&STEPS, Some(&MASK[..2]), &inputs[1]),
        Some(RlError::Dimension { .. })
    ));
    let wide = Tensor::<f64>::zeros(&[2, 3, 4]);
    assert!(matches!(
        run(&STEPS, None, &wide),
        Some(RlError::ModelInput {
            what: "actions",
            ..
        })
    ));
    let mut a = [0.0; 2];
    let e = model.predict_action_into(
        &[0.0; 3],
        &[0.0; 2],
        &[0.0],
        &[0],
        &mut a,
        &mut DtScratch::default(),
    );
    assert!(e.is_ok());
    let e = model.predict_action_into(
        &[0.0; 4],
        &[0.0; 2],
        &[0.0],
        &[0],
        &mut a,
        &mut DtScratch::default(),
    );
    assert!(matches!(e, Err(RlError::Dimension { what: "states", .. })));
}

#[test]
fn rolling_context_equals_the_padded_window_of_the_inference_loop() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let model = tiny_model(&mut rng);
    let (k, sd, ad): (usize, usize, usize) = (3, 3, 2);
    let states = Tensor::<f64>::randn(&[7, sd], &mut rng);
    let rewards = [0.3, -0.1, 0.7, 0.2, 0.05, 0.4];
    let mut ctx = DtContext::new(&model, k);
    ctx.reset(states.row(0), 1.5).unwrap();
    let (mut taken, mut rtg) = (Vec::new(), vec![1.5]);
    let mut scratch = DtScratch::default();
    let mut action = [0.0; 2];
    for t in 0..6usize {
        ctx.act(&model, &mut action, &mut scratch).unwrap();
        // The window of docs/baselines.md §5.3: the last K steps, left-padded with zeros.
        let first = (t + 1).saturating_sub(k);
        let (pad, n) = (k - (t + 1 - first), t + 1 - first);
        let mut s = vec![0.0; k * sd];
        let mut a = vec![0.0; k * ad];
        let mut r = vec![0.0; k];
        let mut steps = vec![0; k];
        let mut mask = vec![false; k];
        for j in 0..n {
            let (step, slot) = (first + j, pad + j);
            s[slot * sd..(slot + 1) * sd].copy_from_slice(states.row(step));
            if step < t {
                a[slot * ad..(slot + 1) * ad].copy_from_slice(&taken[step * ad..(step + 1) * ad]);
            }
            r[slot] = rtg[step];
            steps[slot] = step;
            mask[slot] = true;
        }
        let tape = Tape::new();
        let out = model
            .forward(
                &tape,
                &DtInputs {
                    states: tape.constant(&Tensor::from_vec(s, &[1, k, sd]).unwrap()),
                    actions: tape.constant(&Tensor::from_vec(a, &[1, k, ad]).unwrap()),
                    returns_to_go: tape.constant(&Tensor::from_vec(r, &[1, k, 1]).unwrap()),
                    timesteps: &steps,
                    attention_mask: Some(&mask),
                },
            )
            .unwrap()
            .actions
            .value();
        for (x, y) in action.iter().zip(&out.data()[(k - 1) * ad..]) {
            assert!((x - y).abs() < 1e-12, "step {t}: {x} vs {y}");
        }
        assert_eq!(ctx.len(), n);
        taken.extend_from_slice(&action);
        rtg.push(rtg[t] - rewards[t]);
        ctx.advance(&action, rewards[t], states.row(t + 1)).unwrap();
    }
    assert!(matches!(
        ctx.advance(&[0.0; 3], 0.0, states.row(0)),
        Err(RlError::Dimension { what: "action", .. })
    ));
}
