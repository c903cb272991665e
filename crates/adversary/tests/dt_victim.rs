//! The Decision Transformer victim (a victim with memory) against the inference loop of
//! docs/baselines.md §5.3, and the gradient of the inner loss through it against finite
//! differences. The model is rl-core's fixture: a randomly initialised HF
//! `DecisionTransformerModel` with the paper checkpoints' config (state 17, action 6, K = 20).

use adversary::{
    ActScratch, DtVictim, DtVictimConfig, EpisodeHistory, HistoryBatch, KlForm, Victim,
    kl_per_sample,
};
use autodiff::check::check_gradients;
use autodiff::{Float, Tape, Tensor};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rl_core::{DecisionTransformer, DtContext, DtScratch};
use std::path::PathBuf;

const SD: usize = 17;
const AD: usize = 6;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../rl-core/tests/fixtures/decision_transformer")
}

fn config(rng: &mut ChaCha8Rng) -> DtVictimConfig {
    DtVictimConfig {
        state_mean: Some((0..SD).map(|_| rng.random_range(-0.5..0.5)).collect()),
        state_std: Some((0..SD).map(|_| rng.random_range(0.5..3.0)).collect()),
        scale: 1000.0,
        target_return: 6000.0,
        context_len: 20,
    }
}

fn victim<T: Float>(c: &DtVictimConfig) -> DtVictim<T> {
    DtVictim::new(
        DecisionTransformer::<T>::from_pretrained(fixture()).unwrap(),
        c,
    )
    .unwrap()
}

fn normalise(c: &DtVictimConfig, s: &[f32]) -> Vec<f32> {
    let (m, sd) = (
        c.state_mean.as_ref().unwrap(),
        c.state_std.as_ref().unwrap(),
    );
    s.iter()
        .enumerate()
        .map(|(i, &x)| ((x as f64 - m[i]) / sd[i]) as f32)
        .collect()
}

#[test]
fn the_victim_acts_as_the_inference_loop_on_perturbed_observations() {
    // §5.3 by hand (DtContext, normalised *perturbed* states, R̂ decremented by the true reward
    // over the scale, left padding while t < K, the oldest step dropped after) against the
    // victim driven by an EpisodeHistory, over 45 steps (two windows) and a second episode.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let c = config(&mut rng);
    let v = victim::<f32>(&c);
    let model = v.model().clone();
    let (mut ctx, mut scratch) = (DtContext::new(&model, 20), DtScratch::default());
    let mut history = EpisodeHistory::new(v.memory(), SD, AD);
    assert_eq!(v.memory(), 19);
    let mut act_scratch = ActScratch::default();
    let mut batch = HistoryBatch::<f32>::empty();
    for episode in 0..2 {
        history.reset();
        let len = if episode == 0 { 45 } else { 5 };
        let mut seen: Vec<f32> = (0..SD).map(|_| rng.random_range(-2.0..2.0)).collect();
        ctx.reset(&normalise(&c, &seen), (6000.0 / 1000.0) as f32)
            .unwrap();
        for t in 0..len {
            let (mut want, mut got) = ([0.0f32; AD], [0.0f32; AD]);
            ctx.act(&model, &mut want, &mut scratch).unwrap();
            v.act_in(&history, &seen, &mut got, &mut act_scratch);
            for (a, b) in want.iter().zip(&got) {
                assert!(
                    (a - b).abs() < 2e-5,
                    "episode {episode} step {t}: {want:?} vs {got:?}"
                );
            }
            // The batched Gaussian view: tanh(μ) is the same action, log σ = 0.
            batch.set_episode(&history);
            let tape = Tape::new();
            let (mu, log_std) = v.gaussian_in(&tape, tape.constant_slice(&seen, &[1, SD]), &batch);
            for (a, b) in mu.tanh().data().iter().zip(&got) {
                assert!((a - b).abs() < 2e-5, "batched, step {t}: {a} vs {b}");
            }
            assert!(log_std.data().iter().all(|&l| l == 0.0));
            let reward: f64 = rng.random_range(-1.0..5.0);
            let next: Vec<f32> = (0..SD).map(|_| rng.random_range(-2.0..2.0)).collect();
            let delta: Vec<f32> = (0..SD).map(|_| rng.random_range(-0.1..0.1)).collect();
            history.push(&seen, &got, reward);
            seen = next.iter().zip(&delta).map(|(s, d)| s + d).collect();
            ctx.advance(&got, (reward / 1000.0) as f32, &normalise(&c, &seen))
                .unwrap();
        }
        assert_eq!(history.len(), (len as usize).min(19));
    }
}

#[test]
fn the_context_changes_the_action_and_the_first_step_has_none() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let c = config(&mut rng);
    let v = victim::<f32>(&c);
    let s: Vec<f32> = (0..SD).map(|_| rng.random_range(-1.0..1.0)).collect();
    let (mut a0, mut a1, mut a2) = ([0.0f32; AD], [0.0f32; AD], [0.0f32; AD]);
    let mut scratch = ActScratch::default();
    let empty = EpisodeHistory::new(19, SD, AD);
    v.act(&s, &mut a0, &mut scratch);
    v.act_in(&empty, &s, &mut a1, &mut scratch);
    assert_eq!(a0, a1);
    let mut h = EpisodeHistory::new(19, SD, AD);
    h.push(&s, &a0, 100.0);
    v.act_in(&h, &s, &mut a2, &mut scratch);
    assert_ne!(a1, a2, "one step of context left the action unchanged");
}

#[test]
fn the_inner_loss_gradient_through_the_dt_matches_finite_differences() {
    // d/ds̃ of Σ_i KL(π_ν(s̃_i | context_i) ‖ π_θ) for both KL forms, in f64, for two samples
    // with contexts of 3 and 19 steps (the rest of the context is a constant).
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let c = config(&mut rng);
    let v = victim::<f64>(&c);
    let mut batch = HistoryBatch::<f64>::empty();
    batch.resize(2, 19, SD, AD);
    for (r, len) in [(0usize, 3usize), (1, 19)] {
        let mut h = EpisodeHistory::new(19, SD, AD);
        for _ in 0..len + 4 {
            let s: Vec<f32> = (0..SD).map(|_| rng.random_range(-1.0..1.0)).collect();
            let a: Vec<f32> = (0..AD).map(|_| rng.random_range(-1.0..1.0)).collect();
            h.push(&s, &a, rng.random_range(0.0..3.0));
        }
        if len < 19 {
            // A context cut short: only the last `len` steps of a fresh episode.
            h.reset();
            for _ in 0..len {
                let s: Vec<f32> = (0..SD).map(|_| rng.random_range(-1.0..1.0)).collect();
                h.push(&s, &[0.3; AD], 1.0);
            }
        }
        let mut one = HistoryBatch::<f64>::empty();
        one.set_episode(&h);
        let w = 19;
        batch.obs[r * w * SD..(r + 1) * w * SD].copy_from_slice(&one.obs);
        batch.actions[r * w * AD..(r + 1) * w * AD].copy_from_slice(&one.actions);
        batch.returns[r * (w + 1)..(r + 1) * (w + 1)].copy_from_slice(&one.returns);
        batch.timesteps[r * (w + 1)..(r + 1) * (w + 1)].copy_from_slice(&one.timesteps);
        batch.lens[r] = one.lens[0];
    }
    assert_eq!(batch.lens, vec![3, 19]);
    let obs = Tensor::<f64>::uniform(&[2, SD], -1.0, 1.0, &mut rng);
    let mu2 = Tensor::<f64>::uniform(&[2, AD], -0.8, 0.8, &mut rng);
    let ls2 = Tensor::<f64>::uniform(&[2, AD], -1.0, 0.0, &mut rng);
    for form in [KlForm::AsCoded, KlForm::Gaussian] {
        let (v, batch, mu2, ls2) = (&v, &batch, &mu2, &ls2);
        check_gradients(
            move |t, x| {
                let victim = v.gaussian_in(t, x[0], batch);
                kl_per_sample(form, victim, (t.constant(mu2), t.constant(ls2))).sum()
            },
            std::slice::from_ref(&obs),
            1e-6,
        )
        .assert_within(1e-6, &format!("{form:?}"));
    }
}

#[test]
fn bad_victim_configs_are_refused() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let model = DecisionTransformer::<f32>::from_pretrained(fixture()).unwrap();
    let good = config(&mut rng);
    let cases = [
        DtVictimConfig {
            state_mean: Some(vec![0.0; 3]),
            ..good.clone()
        },
        DtVictimConfig {
            state_std: Some(vec![0.0; SD]),
            ..good.clone()
        },
        DtVictimConfig {
            scale: 0.0,
            ..good.clone()
        },
        DtVictimConfig {
            target_return: f64::NAN,
            ..good.clone()
        },
        DtVictimConfig {
            context_len: 0,
            ..good.clone()
        },
    ];
    for c in cases {
        assert!(DtVictim::new(model.clone(), &c).is_err(), "{c:?}");
    }
    assert!(DtVictim::new(model, &good).is_ok());
}
