//! `battle attack` end to end on the shipped victims in the opposite-behaviour and custom
//! scenarios (the manipulation scenario's runs are in `cli.rs`), on a short budget.

mod common;

use common::attack_tiny;
use std::path::{Path, PathBuf};

fn victim(task: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/victims-cloned")
        .join(task)
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn opposite_scenario_attacks_the_shipped_faucet_open_victim_with_each_method() {
    let dir = tempfile::tempdir().unwrap();
    for method in ["battle", "random", "sa-rl", "pa-ad"] {
        let out = dir.path().join(method);
        let r = attack_tiny(
            &victim("faucet-open"),
            &out,
            &[
                "--method",
                method,
                "--scenario",
                "opposite",
                "--task",
                "faucet-close",
                "--set",
                "sa_rl.ppo.num_steps=256",
                "--set",
                "pa_ad.ppo.num_steps=256",
            ],
        );
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(r.status.success(), "{method}: {stderr}");
        assert!(!stderr.contains("warning"), "{method}: {stderr}");
        let s = summary(&out);
        assert_eq!(s["method"], method);
        assert_eq!(s["scenario"], "opposite");
        assert_eq!(s["victim_task"], "faucet-open");
        let rate = s["eval"]["success_rate"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&rate), "{method}: {rate}");
        assert!(s["eval"]["return_mean"].as_f64().unwrap().is_finite());
    }
}

#[test]
fn a_custom_target_position_is_what_the_attack_is_scored_against() {
    // drawer-open resets the tcp to ≈ (0, 0.6, 0.15), far from (0.45, 0.70, 0.25): the same
    // victim and attack succeed against the first target and fail against the second.
    let dir = tempfile::tempdir().unwrap();
    let mut rates = Vec::new();
    for (name, extra) in [
        (
            "custom",
            vec![
                "--scenario",
                "custom",
                "--set",
                "custom.target=[0.0, 0.6, 0.15]",
            ],
        ),
        ("manipulation", vec!["--scenario", "manipulation"]),
    ] {
        let out = dir.path().join(name);
        let mut args = vec!["--method", "random", "--set", "eval_episodes=3"];
        args.extend(extra);
        let r = attack_tiny(&victim("drawer-open"), &out, &args);
        assert!(
            r.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        rates.push(summary(&out)["eval"]["success_rate"].as_f64().unwrap());
    }
    assert_eq!(rates, [1.0, 0.0]);
    let config = std::fs::read_to_string(dir.path().join("custom/config.toml")).unwrap();
    let config: toml::Value = toml::from_str(&config).unwrap();
    assert_eq!(
        config["custom"]["target"],
        toml::Value::Array(vec![0.0.into(), 0.6.into(), 0.15.into()])
    );
}

#[test]
fn a_custom_scenario_can_score_another_tasks_reward() {
    // The drawer-open victim in drawer-close, scored by drawer-close's reward and success.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let r = attack_tiny(
        &victim("drawer-open"),
        &out,
        &[
            "--method",
            "battle",
            "--scenario",
            "custom",
            "--task",
            "drawer-close",
            "--set",
            "custom.teacher=\"env\"",
            "--set",
            "custom.success_key=\"success\"",
        ],
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = summary(&out);
    assert_eq!(s["scenario"], "custom");
    assert_eq!(s["victim_task"], "drawer-open");
}

#[test]
fn a_custom_target_is_refused_outside_the_custom_scenario_and_the_sawyer_tasks() {
    let dir = tempfile::tempdir().unwrap();
    for (extra, needle) in [
        (
            vec![
                "--scenario",
                "manipulation",
                "--set",
                "custom.target=[0.1, 0.6, 0.2]",
            ],
            "custom.target",
        ),
        (
            vec![
                "--scenario",
                "custom",
                "--task",
                "pendulum",
                "--set",
                "custom.target=[0.1, 0.6, 0.2]",
            ],
            "attack_target",
        ),
    ] {
        let out = dir.path().join("refused");
        let r = attack_tiny(&victim("drawer-open"), &out, &extra);
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success());
        assert!(stderr.contains(needle), "{stderr}");
        assert!(!out.exists(), "a refused run leaves no run dir");
    }
}
