//! `PpoTrainer::save` / `load`: a PPO run saved between iterations — inside an episode, with both
//! normalisers on — and continued on a fresh environment ends with the agent, the episodes and
//! the update diagnostics of the uninterrupted run, bit for bit; a damaged or mismatched
//! checkpoint is refused.

use envs::{Env, EnvOptions, make};
use rl_core::{PpoConfig, PpoReport, PpoTrainer};
use std::path::Path;

/// 10 iterations of 96 steps on pendulum (200-step episodes: every boundary but a few falls
/// inside one).
const STEPS: usize = 960;

fn config() -> PpoConfig {
    PpoConfig {
        num_steps: 96,
        num_minibatches: 4,
        update_epochs: 2,
        ..PpoConfig::default()
    }
}

fn env() -> Box<dyn Env> {
    make("pendulum", &EnvOptions::default()).unwrap()
}

/// The agent's files and the report, without the wall time.
fn outcome(trainer: PpoTrainer, dir: &Path) -> (Vec<Vec<u8>>, PpoReport) {
    let (agent, mut report) = trainer.finish();
    agent.save(dir, "pendulum").unwrap();
    let mut names: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    report.wall_seconds = 0.0;
    (
        names.iter().map(|p| std::fs::read(p).unwrap()).collect(),
        report,
    )
}

#[test]
fn a_ppo_run_saved_between_iterations_continues_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let mut e = env();
    let mut full = PpoTrainer::new(e.as_ref(), &config(), STEPS, 7).unwrap();
    full.run_until(e.as_mut(), STEPS, &mut |_| {}).unwrap();
    let want = outcome(full, &tmp.path().join("full"));
    assert_eq!(want.1.iterations, 10);
    assert!(want.1.episodes.len() >= 4, "{:?}", want.1.episodes);

    // Saved after 3 iterations (288 steps: 88 into the second episode), then after 6 from the
    // loaded trainer; each time continued by a new trainer on a new environment.
    let ckpt = tmp.path().join("ckpt");
    let mut e = env();
    let mut t = PpoTrainer::new(e.as_ref(), &config(), STEPS, 7).unwrap();
    t.run_until(e.as_mut(), 288, &mut |_| {}).unwrap();
    assert_eq!(t.step(), 288);
    t.save(&ckpt).unwrap();
    drop((t, e));
    let mut e = env();
    let mut t = PpoTrainer::load(&ckpt, e.as_mut()).unwrap();
    assert_eq!(t.step(), 288);
    t.run_until(e.as_mut(), 576, &mut |_| {}).unwrap();
    t.save(&ckpt).unwrap();
    drop((t, e));
    let mut e = env();
    let mut t = PpoTrainer::load(&ckpt, e.as_mut()).unwrap();
    t.run_until(e.as_mut(), STEPS, &mut |_| {}).unwrap();
    let got = outcome(t, &tmp.path().join("cut"));
    assert!(got.0 == want.0, "the agents' files differ");
    assert_eq!(got.1, want.1);

    // A trainer saved before its first iteration starts like a fresh one.
    let mut e = env();
    let t = PpoTrainer::new(e.as_ref(), &config(), STEPS, 7).unwrap();
    t.save(tmp.path().join("fresh")).unwrap();
    let mut t = PpoTrainer::load(tmp.path().join("fresh"), e.as_mut()).unwrap();
    t.run_until(e.as_mut(), STEPS, &mut |_| {}).unwrap();
    let got = outcome(t, &tmp.path().join("fresh-out"));
    assert!(
        got.0 == want.0 && got.1 == want.1,
        "a run from a fresh save"
    );
}

#[test]
fn a_ppo_checkpoint_for_another_env_or_with_a_changed_episode_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let ckpt = tmp.path().join("ckpt");
    let mut e = env();
    let mut t = PpoTrainer::new(e.as_ref(), &config(), STEPS, 7).unwrap();
    t.run_until(e.as_mut(), 96, &mut |_| {}).unwrap();
    t.save(&ckpt).unwrap();

    // Another env's dimensions.
    let mut cartpole = make("cartpole-continuous", &EnvOptions::default()).unwrap();
    let err = PpoTrainer::load(&ckpt, cartpole.as_mut()).err().unwrap();
    assert!(err.to_string().contains("observations of 3"), "{err}");

    // An open episode that no longer replays to the stored observation.
    let json = ckpt.join(rl_core::PPO_TRAINER_JSON);
    let text = std::fs::read_to_string(&json).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let a = &mut v["episode_actions"][5];
    *a = serde_json::json!(-a.as_f64().unwrap() + 0.5);
    std::fs::write(&json, serde_json::to_string(&v).unwrap()).unwrap();
    let err = PpoTrainer::load(&ckpt, env().as_mut()).err().unwrap();
    assert!(err.to_string().contains("not deterministic"), "{err}");

    // The learner's tensors of another iteration than the loop state (a write cut between the
    // two files).
    let later = tmp.path().join("later");
    t.run_until(e.as_mut(), 192, &mut |_| {}).unwrap();
    t.save(&later).unwrap();
    std::fs::write(&json, &text).unwrap();
    std::fs::copy(
        later.join(rl_core::PPO_LEARNER_TENSORS),
        ckpt.join(rl_core::PPO_LEARNER_TENSORS),
    )
    .unwrap();
    let err = PpoTrainer::load(&ckpt, env().as_mut()).err().unwrap();
    assert!(
        err.to_string().contains("the checkpoint is damaged"),
        "{err}"
    );

    // A truncated file.
    std::fs::write(&json, &text[..text.len() / 2]).unwrap();
    assert!(PpoTrainer::load(&ckpt, env().as_mut()).is_err());
}
