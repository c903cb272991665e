//! Decision Transformer training (kzl's `gym/experiment.py` recipe): batch construction against
//! hand-computed numbers, the dataset file's round trip and refusals, dropout, the Hugging Face
//! export, bit-identical resumption, and a learning test: a DT trained on a scripted
//! controller's `point-reach` episodes reaches that controller's return.

use std::path::Path;
use std::time::Instant;

use autodiff::{StateDict, Tape};
use envs::{EnvOptions, make};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::{
    ActMode, DecisionTransformer, DtBatch, DtBatcher, DtDataset, DtDropout, DtInputs,
    DtNormalization, DtTrainConfig, DtTrainer, DtTrajectory, PAD_ACTION, Policy, RlError,
    collect_trajectories, evaluate_dt,
};

/// Two trajectories (state_dim 2, act_dim 1) of 3 and 2 steps.
fn toy_dataset() -> DtDataset {
    let mut d = DtDataset::new(2, 1);
    d.push(DtTrajectory {
        observations: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        actions: vec![0.1, 0.2, 0.3],
        rewards: vec![1.0, 2.0, 4.0],
        terminal: true,
    })
    .unwrap();
    d.push(DtTrajectory {
        observations: vec![7.0, 8.0, 9.0, 10.0],
        actions: vec![-0.5, 0.5],
        rewards: vec![10.0, 20.0],
        terminal: false,
    })
    .unwrap();
    d.metadata.insert("task".into(), "toy".into());
    d
}

fn toy_config() -> DtTrainConfig {
    DtTrainConfig {
        context_len: 3,
        batch_size: 2,
        embed_dim: 8,
        n_layer: 1,
        scale: 10.0,
        max_ep_len: 2,
        ..DtTrainConfig::default()
    }
}

fn close(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
}

#[test]
fn batches_match_hand_computed_windows() {
    let data = toy_dataset();
    let batcher = DtBatcher::new(&data, &toy_config()).unwrap();
    // States (1,2) (3,4) (5,6) (7,8) (9,10): mean (5, 6), population std √8 (+1e-6).
    let std = 8f32.sqrt() + 1e-6;
    assert!(close(&batcher.state_mean, &[5.0, 6.0]));
    assert!(close(&batcher.state_std, &[std, std]));
    let n = |x: f32, m: f32| (x - m) / std;
    let mut batch = DtBatch::default();
    // Window 0: trajectory 0 from step 1 (2 steps left: one pad). Window 1: trajectory 1 from 0.
    batcher.fill_window(&data, 0, 1, 0, &mut batch);
    batcher.fill_window(&data, 1, 0, 1, &mut batch);
    batcher.finish_weights(1, &mut batch);
    let pad_state = [n(0.0, 5.0), n(0.0, 6.0)];
    let want_states = [
        pad_state[0],
        pad_state[1],
        n(3.0, 5.0),
        n(4.0, 6.0),
        n(5.0, 5.0),
        n(6.0, 6.0),
        pad_state[0],
        pad_state[1],
        n(7.0, 5.0),
        n(8.0, 6.0),
        n(9.0, 5.0),
        n(10.0, 6.0),
    ];
    assert!(close(&batch.states, &want_states), "{:?}", batch.states);
    assert_eq!(batch.actions, [PAD_ACTION, 0.2, 0.3, PAD_ACTION, -0.5, 0.5]);
    // RTG: suffix sums / scale 10: trajectory 0 from step 1 → 6, 4; trajectory 1 → 30, 20.
    assert!(close(&batch.returns_to_go, &[0.0, 0.6, 0.4, 0.0, 3.0, 2.0]));
    // Timesteps 1, 2 clamped below max_ep_len 2; padding 0.
    assert_eq!(batch.timesteps, [0, 1, 1, 0, 0, 1]);
    assert_eq!(batch.mask, [false, true, true, false, true, true]);
    // Four unmasked action entries: weight 1/4 each.
    assert_eq!(batch.loss_weights, [0.0, 0.25, 0.25, 0.0, 0.25, 0.25]);
    // A full window has no padding.
    batcher.fill_window(&data, 0, 0, 0, &mut batch);
    assert_eq!(&batch.mask[..3], &[true; 3]);
    assert!(close(&batch.returns_to_go[..3], &[0.7, 0.6, 0.4]));
}

#[test]
fn windows_start_uniformly_over_all_steps() {
    // Trajectory choice ∝ length with a uniform start = a uniform draw over the N = 5 steps.
    let data = toy_dataset();
    let config = DtTrainConfig {
        batch_size: 5000,
        ..toy_config()
    };
    let batcher = DtBatcher::new(&data, &config).unwrap();
    let mut batch = DtBatch::default();
    batcher.sample(&data, &mut ChaCha8Rng::seed_from_u64(1), &mut batch);
    // The last unmasked RTG of each window identifies its start's trajectory: trajectory 0's
    // windows end at its last step (RTG 0.4), trajectory 1's at 2.0.
    let k = config.context_len;
    let from_first = (0..config.batch_size)
        .filter(|b| (batch.returns_to_go[b * k + k - 1] - 0.4).abs() < 1e-6)
        .count() as f64
        / config.batch_size as f64;
    assert!((from_first - 0.6).abs() < 0.03, "{from_first}");
}

#[test]
fn dataset_round_trips_and_refuses_inconsistent_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.safetensors");
    let data = toy_dataset();
    data.save(&path).unwrap();
    let back = DtDataset::load(&path).unwrap();
    assert_eq!(back, data);
    assert_eq!(back.returns(), [7.0, 30.0]);
    // Flip a terminal flag: the trajectory ends are then inconsistent.
    let (mut tensors, meta) = autodiff::load_safetensors::<f32>(&path).unwrap();
    for (name, t) in &mut tensors {
        if name == "terminals" {
            t.data_mut()[0] = 1.0;
        }
    }
    let refs: Vec<(&str, &autodiff::Tensor<f32>)> =
        tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let bad = dir.path().join("bad.safetensors");
    autodiff::save_safetensors(&bad, &refs, &meta).unwrap();
    let e = DtDataset::load(&bad).unwrap_err().to_string();
    assert!(e.contains("terminal"), "{e}");
    // Wrong recorded returns.
    let mut meta2 = meta.clone();
    meta2.insert("trajectory_returns".into(), "[7.0, 31.0]".into());
    let tensors = autodiff::load_safetensors::<f32>(&path).unwrap().0;
    let refs: Vec<(&str, &autodiff::Tensor<f32>)> =
        tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    autodiff::save_safetensors(&bad, &refs, &meta2).unwrap();
    let e = DtDataset::load(&bad).unwrap_err().to_string();
    assert!(e.contains("trajectory_returns"), "{e}");
    // Not a dataset at all.
    let mut meta3 = meta;
    meta3.remove("format");
    autodiff::save_safetensors(&bad, &refs, &meta3).unwrap();
    assert!(matches!(
        DtDataset::load(&bad),
        Err(RlError::CheckpointFormat { .. })
    ));
    assert!(DtDataset::load(&dir.path().join("missing")).is_err());
}

#[test]
fn bad_inputs_are_errors() {
    let mut d = DtDataset::new(2, 1);
    let short = DtTrajectory {
        observations: vec![1.0],
        actions: vec![0.0],
        rewards: vec![0.0],
        terminal: false,
    };
    assert!(matches!(d.push(short), Err(RlError::Dimension { .. })));
    let nan = DtTrajectory {
        observations: vec![1.0, f32::NAN],
        actions: vec![0.0],
        rewards: vec![0.0],
        terminal: false,
    };
    assert!(d.push(nan).is_err());
    assert!(d.save(&std::env::temp_dir().join("never-written")).is_err());
    assert!(DtBatcher::new(&d, &toy_config()).is_err());
    for (key, config) in [
        (
            "context_len",
            DtTrainConfig {
                context_len: 0,
                ..toy_config()
            },
        ),
        (
            "dropout",
            DtTrainConfig {
                dropout: 1.0,
                ..toy_config()
            },
        ),
        (
            "activation",
            DtTrainConfig {
                activation: "swish".into(),
                ..toy_config()
            },
        ),
        (
            "lr",
            DtTrainConfig {
                lr: f64::NAN,
                ..toy_config()
            },
        ),
        (
            "n_head",
            DtTrainConfig {
                n_head: 3,
                ..toy_config()
            },
        ),
    ] {
        match config.validate() {
            Err(RlError::Config { key: k, .. }) => assert_eq!(k, key),
            other => panic!("{key}: {other:?}"),
        }
    }
}

#[test]
fn dropout_is_seeded_and_off_at_rate_zero() {
    let data = toy_dataset();
    let config = toy_config();
    let model = DecisionTransformer::<f32>::new(
        config.model_config(2, 1).unwrap(),
        &mut ChaCha8Rng::seed_from_u64(3),
    );
    let batcher = DtBatcher::new(&data, &config).unwrap();
    let mut batch = DtBatch::default();
    batcher.sample(&data, &mut ChaCha8Rng::seed_from_u64(4), &mut batch);
    let run = |dropout: Option<DtDropout<f32>>| -> Vec<u32> {
        let tape = Tape::new();
        let inputs = DtInputs {
            states: tape.constant_slice(&batch.states, &[2, 3, 2]),
            actions: tape.constant_slice(&batch.actions, &[2, 3, 1]),
            returns_to_go: tape.constant_slice(&batch.returns_to_go, &[2, 3, 1]),
            timesteps: &batch.timesteps,
            attention_mask: Some(&batch.mask),
        };
        let out = match dropout {
            Some(mut d) => model.forward_train(model.params(), &tape, &inputs, &mut d),
            None => model.forward(&tape, &inputs),
        };
        out.unwrap()
            .actions
            .data()
            .iter()
            .map(|v| v.to_bits())
            .collect()
    };
    let rng = || ChaCha8Rng::seed_from_u64(9);
    let eval = run(None);
    assert_eq!(
        run(Some(DtDropout::new(0.0, 0.0, 0.0, rng()).unwrap())),
        eval
    );
    let a = run(Some(DtDropout::new(0.1, 0.1, 0.1, rng()).unwrap()));
    assert_eq!(a, run(Some(DtDropout::new(0.1, 0.1, 0.1, rng()).unwrap())));
    assert_ne!(a, eval);
    assert!(DtDropout::<f32>::new(0.1, 1.0, 0.1, rng()).is_err());
}

/// Bits of every parameter.
fn param_bits(model: &DecisionTransformer<f32>) -> Vec<u32> {
    model
        .params()
        .iter()
        .flat_map(|p| {
            p.value
                .data()
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn resumed_training_is_bit_identical_and_the_export_loads_unchanged() {
    let data = toy_dataset();
    let config = DtTrainConfig {
        warmup_steps: 3,
        lr: 1e-3,
        ..toy_config()
    };
    let mut full = DtTrainer::new(&config, &data, 5).unwrap();
    let losses: Vec<u32> = (0..6)
        .map(|_| full.train_step(&data).unwrap().to_bits())
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("state.safetensors");
    let mut first = DtTrainer::new(&config, &data, 5).unwrap();
    let mut cut: Vec<u32> = (0..3)
        .map(|_| first.train_step(&data).unwrap().to_bits())
        .collect();
    let mut state = StateDict::new();
    first.save_state(&mut state, "dt.").unwrap();
    state.save(&path).unwrap();
    drop(first);
    let mut resumed = DtTrainer::new(&config, &data, 5).unwrap();
    resumed
        .load_state(&mut StateDict::load(&path).unwrap(), "dt.")
        .unwrap();
    assert_eq!(resumed.step(), 3);
    cut.extend((0..3).map(|_| resumed.train_step(&data).unwrap().to_bits()));
    assert_eq!(cut, losses);
    assert_eq!(param_bits(resumed.model()), param_bits(full.model()));
    // The Hugging Face layout: from_pretrained gives the same parameters back.
    let hf = dir.path().join("hf");
    full.model().save_pretrained(&hf, [0.1, 0.1, 0.1]).unwrap();
    let back = DecisionTransformer::<f32>::from_pretrained(&hf).unwrap();
    assert_eq!(param_bits(&back), param_bits(full.model()));
    assert_eq!(back.config(), full.model().config());
    let (tensors, meta) = autodiff::load_safetensors::<f32>(hf.join("model.safetensors")).unwrap();
    assert_eq!(meta.get("format").map(String::as_str), Some("pt"));
    assert!(tensors.iter().any(|(n, _)| n == "encoder.wte.weight"));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(hf.join("config.json")).unwrap()).unwrap();
    assert_eq!(json["model_type"], "decision_transformer");
    assert_eq!(json["max_length"], 3);
    assert_eq!(json["resid_pdrop"], 0.1);
    // Every key is one transformers' own save_pretrained writes (the fixture's config.json).
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/decision_transformer_tiny/config.json");
    let theirs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture).unwrap()).unwrap();
    for key in json.as_object().unwrap().keys() {
        assert!(
            key == "max_length" || theirs.get(key).is_some(),
            "`{key}` is not a DecisionTransformerConfig key"
        );
    }
}

/// `point-reach`'s proportional-derivative controller a = clip(3·(g − p) − v).
struct PdController;

impl Policy for PdController {
    fn observation_dim(&self) -> usize {
        6
    }
    fn action_dim(&self) -> usize {
        2
    }
    fn act(&mut self, obs: &[f32], _: ActMode, _: &mut ChaCha8Rng, action: &mut [f32]) {
        for i in 0..2 {
            action[i] = (3.0 * obs[4 + i] - obs[2 + i]).clamp(-1.0, 1.0);
        }
    }
}

/// A small DT (embed 32, 1 layer, K 5, batch 32, lr 1e-3 with 100 warm-up updates; the rest
/// of the recipe as is) trained for 300 updates on 20 episodes of the PD controller reaches a
/// mean return within 3 of the controller's (≈ −6; random actions ≈ −80) over 10 episodes
/// conditioned on the dataset's best return: judged on the mean over three training seeds.
#[test]
fn dt_imitates_a_scripted_controller_on_point_reach() {
    let runs: Vec<(f64, f64)> = (0..3).map(imitation_return).collect();
    let data_mean = runs[0].1;
    let mean = runs.iter().map(|r| r.0).sum::<f64>() / runs.len() as f64;
    assert!(
        mean > data_mean - 3.0,
        "DT returns {runs:?} (mean {mean:.2}) vs the data's {data_mean:.2}"
    );
}

/// The DT's mean return after training with `seed`, and the data's mean return.
fn imitation_return(seed: u64) -> (f64, f64) {
    let t0 = Instant::now();
    let mut env = make("point-reach", &EnvOptions::default()).unwrap();
    let data =
        collect_trajectories(&mut *env, &mut PdController, 20, ActMode::Deterministic, 0).unwrap();
    let returns = data.returns();
    let data_mean = returns.iter().sum::<f64>() / returns.len() as f64;
    let best = returns.iter().copied().fold(f64::MIN, f64::max);
    let config = DtTrainConfig {
        context_len: 5,
        batch_size: 32,
        embed_dim: 32,
        n_layer: 1,
        lr: 1e-3,
        warmup_steps: 100,
        max_ep_len: 100,
        scale: 10.0,
        steps: 300,
        ..DtTrainConfig::default()
    };
    let mut trainer = DtTrainer::new(&config, &data, seed).unwrap();
    let mut loss = f32::NAN;
    for _ in 0..config.steps {
        loss = trainer.train_step(&data).unwrap();
    }
    let norm = DtNormalization {
        state_mean: trainer.batcher().state_mean.clone(),
        state_std: trainer.batcher().state_std.clone(),
        scale: config.scale,
    };
    let stats = evaluate_dt(trainer.model(), &mut *env, &norm, best, 10, 1).unwrap();
    eprintln!(
        "seed {seed}: data mean {data_mean:.2}, DT {:.2} ± {:.2}, final loss {loss:.4}, {:.1} s",
        stats.return_mean,
        stats.return_std,
        t0.elapsed().as_secs_f64()
    );
    (stats.return_mean, data_mean)
}
