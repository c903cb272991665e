//! Helpers shared by the `battle` CLI tests.
// Each test binary uses a part of these helpers.
#![allow(dead_code)]

use std::process::{Command, Output};

/// `--set`s of a tiny `battle attack`: the classic PEBBLE preset at 16-wide networks, feedback
/// rounds at steps 500 and 900 (10 queries each), BATTLE's inner and outer updates, an
/// evaluation at step 1000 and one evaluation episode.
pub const TINY_SETS: &[&str] = &[
    "pebble_preset=\"classic\"",
    "classic.num_seed_steps=200",
    "classic.num_unsup_steps=300",
    "classic.num_interact=400",
    "classic.reward_batch=10",
    "classic.segment=20",
    "classic.large_batch=2",
    "classic.eval_frequency=1000",
    "classic.sac.hidden_dim=16",
    "classic.sac.batch_size=32",
    "classic.reward_model.hidden_dim=16",
    "classic.reward_model.max_epochs=2",
    "battle.batch_size=64",
    "battle.hidden_dim=16",
    "battle.hidden_depth=1",
    "battle.outer_frequency=500",
    "eval_episodes=1",
    "switch_horizon=500",
];

/// A barely trained SAC victim (16-wide networks, 250 steps) of `task` in the run dir `run`.
pub fn tiny_victim(run: &std::path::Path, task: &str) {
    // The Sawyer tasks train with the `sac` section, the classic ones with `classic`.
    let section = if envs::Task::from_name(task).is_some() {
        "sac"
    } else {
        "classic"
    };
    let sets = [
        "num_seed_steps=200",
        "learning_starts=200",
        "sac.hidden_dim=16",
        "sac.batch_size=32",
        "eval_frequency=0",
    ];
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["train-victim", "--task", task, "--steps", "250"])
        .arg("--out")
        .arg(run)
        .args(["--set", "eval_episodes=1"]);
    for s in sets {
        cmd.args(["--set", &format!("{section}.{s}")]);
    }
    let trained = cmd.output().unwrap();
    assert!(
        trained.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&trained.stderr)
    );
}

/// `battle attack` with small networks and a schedule that reaches two feedback rounds and
/// BATTLE's inner and outer updates within 1600 steps.
pub fn attack_tiny(victim: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> Output {
    let sets = TINY_SETS;
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["attack", "--steps", "1600", "--feedback", "20"]);
    if !extra.contains(&"--task") {
        cmd.args(["--task", "drawer-open"]);
    }
    if !extra.contains(&"--victim") {
        cmd.arg("--victim").arg(victim);
    }
    cmd.arg("--out").arg(out);
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd.args(extra).output().unwrap()
}
