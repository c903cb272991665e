//! Runs the built `battle` binary: help, version, and bad arguments.

use std::process::{Command, Output};

fn battle(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(args)
        .output()
        .expect("the battle binary runs")
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn help_lists_commands_and_conventions() {
    let out = battle(&["--help"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("Usage: battle"), "{text}");
    assert!(text.contains("version"), "{text}");
    assert!(text.contains("--set KEY=VALUE"), "{text}");
}

#[test]
fn version_prints_one_line_with_version_and_target() {
    let out = battle(&["version"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert_eq!(text.lines().count(), 1, "{text}");
    let line = text.lines().last().unwrap();
    assert!(
        line.starts_with(&format!("battle {} (target ", env!("CARGO_PKG_VERSION"))),
        "{line}"
    );
    assert!(line.contains("rustc "), "{line}");
}

#[test]
fn version_flag_prints_the_version() {
    let out = battle(&["--version"]);
    assert!(out.status.success());
    assert_eq!(
        stdout(&out).trim(),
        format!("battle {}", env!("CARGO_PKG_VERSION"))
    );
}

#[test]
fn unknown_flag_fails_naming_the_flag() {
    let out = battle(&["version", "--bogus-flag"]);
    assert_eq!(out.status.code(), Some(2), "clap usage errors exit 2");
    assert!(stderr(&out).contains("--bogus-flag"), "{}", stderr(&out));
    assert!(stdout(&out).is_empty());
}

#[test]
fn unknown_subcommand_fails_naming_it() {
    let out = battle(&["frobnicate"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("frobnicate"), "{}", stderr(&out));
}

#[test]
fn missing_subcommand_fails_with_usage() {
    let out = battle(&[]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("Usage: battle"), "{}", stderr(&out));
}

#[test]
fn train_victim_runs_end_to_end_and_writes_its_run_dir() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let result = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args([
            "train-victim",
            "--task",
            "pendulum",
            "--steps",
            "300",
            "--seed",
            "3",
            "--out",
        ])
        .arg(&out)
        .args([
            "--set",
            "sac.num_seed_steps=200",
            "--set",
            "sac.learning_starts=200",
            "--set",
            "eval_episodes=2",
        ])
        .args([
            "--set",
            "sac.sac.hidden_dim=32",
            "--set",
            "sac.sac.batch_size=64",
            "--set",
            "sac.eval_frequency=0",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(
        result.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&result.stderr)
    );
    let last = stdout.lines().last().unwrap();
    assert!(
        last.starts_with("battle train-victim: task=pendulum"),
        "{last}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["task"], "pendulum");
    assert_eq!(summary["algo"], "sac");
    assert_eq!(summary["steps"], 300);
    assert_eq!(summary["eval"]["episodes"], 2);
    assert!(summary["eval"]["return_mean"].as_f64().unwrap() < 0.0);
    assert!(out.join("config.toml").exists());
    assert!(out.join("victim").join("agent.safetensors").exists());
}

#[test]
fn train_victim_refuses_an_unknown_task_and_a_bad_key() {
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_battle"))
            .args(["train-victim", "--out"])
            .arg(dir.path().join("r"))
            .args(extra)
            .output()
            .unwrap()
    };
    let r = run(&["--task", "no-such-task", "--steps", "10"]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("no-such-task"));
    let r = run(&["--set", "sac.sac.no_such_key=1"]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("no_such_key"));
}
