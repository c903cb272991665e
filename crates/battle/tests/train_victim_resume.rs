//! `battle train-victim --resume`: a victim training stopped after a checkpoint (inside an
//! episode, between selections) and resumed — once or twice, with and without the expert warm
//! start, SAC or PPO — ends with the victim, the selection history and the evaluation of an
//! uninterrupted run, bit for bit.

use std::path::Path;
use std::process::{Command, Output};

const TEST_EXIT: i32 = 86;

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A small drawer-open victim training: 2600 steps, selection every 1000, checkpoints every 700.
fn train(out: &Path, warm_start: bool) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .args(["train-victim", "--task", "drawer-open", "--steps", "2600"])
        .arg("--out")
        .arg(out);
    let mut sets = vec![
        "sac.num_seed_steps=500",
        "sac.learning_starts=500",
        "sac.sac.hidden_dim=32",
        "sac.sac.batch_size=64",
        "sac.eval_frequency=0",
        "select_every=1000",
        "select_episodes=2",
        "checkpoint_every=700",
        "eval_episodes=3",
    ];
    if warm_start {
        sets.extend([
            "expert_warm_start=true",
            "warm_start.dagger_rounds=1",
            "warm_start.bc_updates=50",
            "warm_start.critic_updates=50",
        ]);
    }
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd
}

fn resume(dir: &Path, exit_at: Option<u64>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["train-victim", "--resume"]).arg(dir);
    match exit_at {
        Some(k) => cmd.env("BATTLE_TEST_EXIT_AT_STEP", k.to_string()),
        None => cmd.env_remove("BATTLE_TEST_EXIT_AT_STEP"),
    };
    cmd.output().unwrap()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The two runs' victims are the same: actor tensors by bits, `victim.json` and `summary.json`
/// but the wall time and the paths.
fn assert_same_victim(full: &Path, cut: &Path, what: &str) {
    let tensors = |d: &Path| {
        let (t, meta) =
            autodiff::load_safetensors::<f32>(d.join("victim/actor.safetensors")).unwrap();
        let bits: Vec<(String, Vec<u32>)> = t
            .into_iter()
            .map(|(n, x)| (n, x.data().iter().map(|v| v.to_bits()).collect()))
            .collect();
        (bits, meta)
    };
    assert!(tensors(full) == tensors(cut), "{what}: actor differs");
    let strip = |mut v: serde_json::Value, keys: &[&str]| {
        for k in keys {
            v.as_object_mut().unwrap().remove(*k);
        }
        v
    };
    let record = |d: &Path| strip(json(&d.join("victim/victim.json")), &["wall_s", "command"]);
    assert_eq!(record(full), record(cut), "{what}: victim.json");
    let summary = |d: &Path| strip(json(&d.join("summary.json")), &["wall_s", "checkpoint"]);
    assert_eq!(summary(full), summary(cut), "{what}: summary.json");
}

fn stop_and_resume_matches(warm_start: bool) {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    let r = train(&full, warm_start).output().unwrap();
    assert!(r.status.success(), "{}", stderr(&r));
    let what = if warm_start {
        "warm start"
    } else {
        "from scratch"
    };
    // Once: stopped after the checkpoint at 700 (inside the second episode).
    let once = dir.path().join("once");
    let r = train(&once, warm_start)
        .env("BATTLE_TEST_EXIT_AT_STEP", "700")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{what}: {}", stderr(&r));
    assert!(!once.join("summary.json").exists());
    let r = resume(&once, None);
    assert!(r.status.success(), "{what}: {}", stderr(&r));
    assert!(
        stderr(&r).contains("resuming from step 700"),
        "{}",
        stderr(&r)
    );
    assert_same_victim(&full, &once, what);
    // Twice: at 700, then at 1400 from the resumed run.
    let twice = dir.path().join("twice");
    let r = train(&twice, warm_start)
        .env("BATTLE_TEST_EXIT_AT_STEP", "700")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{what}: {}", stderr(&r));
    let r = resume(&twice, Some(1400));
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{what}: {}", stderr(&r));
    let r = resume(&twice, None);
    assert!(r.status.success(), "{what}: {}", stderr(&r));
    assert!(
        stderr(&r).contains("resuming from step 1400"),
        "{}",
        stderr(&r)
    );
    assert_same_victim(&full, &twice, what);
    // A finished run is left alone.
    let summary = std::fs::read(twice.join("summary.json")).unwrap();
    let r = resume(&twice, None);
    assert!(r.status.success() && stderr(&r).contains("holds a finished run"));
    assert_eq!(std::fs::read(twice.join("summary.json")).unwrap(), summary);
}

/// A signal at a random step (not only at a checkpoint: the piece ends there) stops the training
/// with its checkpoint written and exit status 75; resumed, it ends with the uninterrupted victim.
#[test]
fn a_victim_training_stopped_by_a_signal_at_a_random_step_resumes_to_the_same_victim() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    let r = train(&full, false).output().unwrap();
    assert!(r.status.success(), "{}", stderr(&r));
    let seed =
        std::hash::BuildHasher::hash_one(&std::hash::RandomState::new(), std::time::Instant::now());
    let k = 1 + seed % 2598;
    let signal = ["TERM", "USR1", "INT"][(seed / 2598 % 3) as usize];
    let what = format!("SIG{signal} at step {k}");
    let cut = dir.path().join("cut");
    let r = train(&cut, false)
        .env("BATTLE_TEST_RAISE", format!("{signal}@{k}"))
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(75), "{what}: {}", stderr(&r));
    let message = format!("train-victim: stopped by SIG{signal} at step {k}; checkpoint written");
    assert!(stderr(&r).contains(&message), "{what}: {}", stderr(&r));
    assert!(!cut.join("summary.json").exists(), "{what}");
    let r = resume(&cut, None);
    assert!(r.status.success(), "{what}: {}", stderr(&r));
    let from = format!("resuming from step {k}");
    assert!(stderr(&r).contains(&from), "{what}: {}", stderr(&r));
    assert_same_victim(&full, &cut, &what);
}

#[test]
fn a_victim_training_from_scratch_resumed_matches_an_uninterrupted_one() {
    stop_and_resume_matches(false);
}

#[test]
fn a_warm_started_victim_training_resumed_matches_an_uninterrupted_one() {
    stop_and_resume_matches(true);
}

/// A small PPO victim training on pendulum (200-step episodes): 8 iterations of 256 steps,
/// checkpoints every 600 steps, i.e. at the iteration boundaries 768, 1280 and 1792.
fn train_ppo(out: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .args(["train-victim", "--task", "pendulum", "--steps", "2048"])
        .arg("--out")
        .arg(out);
    for s in [
        "algo=\"ppo\"",
        "ppo.num_steps=256",
        "checkpoint_every=600",
        "eval_episodes=2",
    ] {
        cmd.args(["--set", s]);
    }
    cmd
}

/// The two PPO runs' victims are the same: every file of `victim/` by bytes, and `summary.json`
/// but the wall time and the paths.
fn assert_same_ppo_victim(full: &Path, cut: &Path, what: &str) {
    let files = |d: &Path| {
        let mut files: Vec<_> = std::fs::read_dir(d.join("victim"))
            .unwrap()
            .map(|e| {
                let p = e.unwrap().path();
                (
                    p.file_name().unwrap().to_owned(),
                    std::fs::read(&p).unwrap(),
                )
            })
            .collect();
        files.sort();
        files
    };
    assert!(
        files(full) == files(cut),
        "{what}: the victims' files differ"
    );
    let summary = |d: &Path| {
        let mut v = json(&d.join("summary.json"));
        for k in ["wall_s", "checkpoint"] {
            v.as_object_mut().unwrap().remove(k);
        }
        v
    };
    assert_eq!(summary(full), summary(cut), "{what}: summary.json");
}

/// PPO's training stopped at its checkpoints (once, then again from the resumed run) and by a
/// signal at a random step (it stops at the next iteration, its checkpoint written, status 75)
/// ends, resumed, with the victim and evaluation of an uninterrupted run, bit for bit.
#[test]
fn a_ppo_victim_training_stopped_and_resumed_matches_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    let r = train_ppo(&full).output().unwrap();
    assert!(r.status.success(), "{}", stderr(&r));

    let twice = dir.path().join("twice");
    let r = train_ppo(&twice)
        .env("BATTLE_TEST_EXIT_AT_STEP", "700")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{}", stderr(&r));
    assert!(!twice.join("summary.json").exists());
    let r = resume(&twice, Some(1000));
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("resuming from step 768"),
        "{}",
        stderr(&r)
    );
    let r = resume(&twice, None);
    assert!(r.status.success(), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("resuming from step 1280"),
        "{}",
        stderr(&r)
    );
    assert_same_ppo_victim(&full, &twice, "stopped twice");

    let seed =
        std::hash::BuildHasher::hash_one(&std::hash::RandomState::new(), std::time::Instant::now());
    let k = 1 + seed % 1791;
    let signal = ["TERM", "USR1", "INT"][(seed / 1791 % 3) as usize];
    let what = format!("SIG{signal} at step {k}");
    let at = k.next_multiple_of(256);
    let cut = dir.path().join("cut");
    let r = train_ppo(&cut)
        .env("BATTLE_TEST_RAISE", format!("{signal}@{k}"))
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(75), "{what}: {}", stderr(&r));
    let message = format!("train-victim: stopped by SIG{signal} at step {at}; checkpoint written");
    assert!(stderr(&r).contains(&message), "{what}: {}", stderr(&r));
    assert!(!cut.join("summary.json").exists(), "{what}");
    let r = resume(&cut, None);
    assert!(r.status.success(), "{what}: {}", stderr(&r));
    let from = format!("resuming from step {at}");
    assert!(stderr(&r).contains(&from), "{what}: {}", stderr(&r));
    assert_same_ppo_victim(&full, &cut, &what);
}
