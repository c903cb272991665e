//! Helpers shared by the `battle` CLI tests.

use std::process::{Command, Output};

/// `battle attack` with small networks and a schedule that reaches two feedback rounds and
/// BATTLE's inner and outer updates within 1600 steps.
pub fn attack_tiny(victim: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> Output {
    let sets = [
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
