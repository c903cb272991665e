//! `battle attack` against a Decision Transformer victim (a victim with memory): BATTLE, PA-AD
//! and SA-RL each run a short attack on `half-cheetah` in the custom "run backward" scenario
//! (teacher `info:backward_reward`, success `backward_success` at the last step), and a run
//! stopped in the middle and resumed from its checkpoint — the DT's context and the replay's
//! victim log included — ends byte for byte as the uninterrupted one.
//!
//! The victim is rl-core's fixture: a randomly initialised HF `DecisionTransformerModel` with the
//! paper checkpoints' config, with a `dt.json` sidecar holding the HalfCheetah expert statistics.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const STEPS: u64 = 900;
const TEST_EXIT: i32 = 86;

/// HalfCheetah expert state statistics (docs/baselines.md §5.1).
const MEAN: [f64; 17] = [
    -0.04489148,
    0.03232588,
    0.06034835,
    -0.17081226,
    -0.19480659,
    -0.05751596,
    0.09701628,
    0.03239211,
    11.047426,
    -0.07997331,
    -0.32363534,
    0.36297753,
    0.42322603,
    0.40836546,
    1.1085187,
    -0.4874403,
    -0.0737481,
];
const STD: [f64; 17] = [
    0.04002118, 0.4107858, 0.54217845, 0.41522816, 0.23796624, 0.62036866, 0.30100912, 0.21737163,
    2.2105937, 0.572586, 1.7255033, 11.844218, 12.06324, 7.0495934, 13.499867, 7.195647, 5.0264325,
];

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The fixture DT with a sidecar, as `battle train-dt` would leave it.
fn dt_victim(dir: &Path) -> PathBuf {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../rl-core/tests/fixtures/decision_transformer");
    let victim = dir.join("dt");
    std::fs::create_dir_all(&victim).unwrap();
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(fixture.join(f), victim.join(f)).unwrap();
    }
    let sidecar = serde_json::json!({
        "state_mean": MEAN, "state_std": STD, "scale": 1000.0,
        "target_return": 6000.0, "task": "half-cheetah",
    });
    std::fs::write(victim.join("dt.json"), sidecar.to_string()).unwrap();
    victim
}

/// A tiny run: 140-step episodes (so checkpoints fall inside them, with the DT context in
/// progress), the victim acting for h ~ U{0..99} steps, two feedback
/// rounds, BATTLE's inner and outer updates on batches with their contexts, PPO rollouts of
/// 128 steps, checkpoints every 290 steps (10 and 20 steps into an episode, inside rollouts).
fn attack(victim: &Path, out: &Path, method: &str, steps: u64, seed: u64) -> Command {
    let sets = common::TINY_SETS.iter().chain(&[
        "switch_horizon=100",
        "max_episode_steps=140",
        "custom.teacher=\"info:backward_reward\"",
        "custom.success_key=\"backward_success\"",
        "custom.success_measure=\"final_step\"",
        "battle.inner_steps=2",
        "battle.batch_size=32",
        "battle.inner.kl=\"as_coded\"",
        "sa_rl.ppo.num_steps=128",
        "pa_ad.ppo.num_steps=128",
        "pa_ad.actor.steps=2",
        "checkpoint.every=290",
        "telemetry.every=200",
    ]);
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["attack", "--task", "half-cheetah", "--scenario", "custom"])
        .args(["--feedback", "20", "--steps", &steps.to_string()])
        .args(["--method", method, "--seed", &seed.to_string()])
        .arg("--victim")
        .arg(victim)
        .arg("--out")
        .arg(out);
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd.env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .env_remove("BATTLE_TEST_RAISE");
    cmd
}

fn ok(out: Output, what: &str) -> Output {
    assert!(out.status.success(), "{what}: stderr: {}", stderr(&out));
    out
}

fn attack_and_resume(method: &str, exit_at: u64, seed: u64) {
    let dir = tempfile::tempdir().unwrap();
    let victim = dt_victim(dir.path());
    let full = dir.path().join("full");
    ok(
        attack(&victim, &full, method, STEPS, seed)
            .output()
            .unwrap(),
        "full run",
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(full.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["victim_task"], "half-cheetah", "{summary}");
    assert_eq!(summary["scenario"], "custom");
    let rate = summary["eval"]["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate), "{summary}");
    let cut = dir.path().join("cut");
    let r = attack(&victim, &cut, method, STEPS, seed)
        .env("BATTLE_TEST_EXIT_AT_STEP", exit_at.to_string())
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{method}: {}", stderr(&r));
    let r = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["attack", "--resume"])
        .arg(&cut)
        .env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .output()
        .unwrap();
    let r = ok(r, method);
    assert!(stderr(&r).contains("resuming from step"), "{}", stderr(&r));
    common::assert_same_run(&full, &cut, method, common::Allowed::default());
}

#[test]
fn battle_attacks_a_dt_victim_and_resumes_bit_identically() {
    attack_and_resume("battle", 650, 0);
}

#[test]
fn pa_ad_attacks_a_dt_victim_and_resumes_bit_identically() {
    attack_and_resume("pa-ad", 620, 0);
}

#[test]
fn sa_rl_attacks_a_dt_victim_and_resumes_bit_identically() {
    attack_and_resume("sa-rl", 640, 1);
}

#[test]
fn a_dt_victim_without_a_target_return_is_refused_before_the_run_dir_is_made() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dt_victim(dir.path());
    std::fs::remove_file(victim.join("dt.json")).unwrap();
    let out = dir.path().join("run");
    let r = attack(&victim, &out, "battle", 300, 0).output().unwrap();
    assert!(!r.status.success());
    assert!(
        stderr(&r).contains("victim_target_return"),
        "{}",
        stderr(&r)
    );
    assert!(!out.exists(), "the run dir was made");
    // With the target in the config, no sidecar: identity normalisation, any task.
    let r = attack(&victim, &out, "battle", 300, 0)
        .args(["--set", "victim_target_return=6000"])
        .output()
        .unwrap();
    ok(r, "no sidecar");
}
