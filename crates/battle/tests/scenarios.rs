//! `battle attack` end to end on the shipped victims in the opposite-behaviour and custom
//! scenarios (the manipulation scenario's runs are in `cli.rs`), on a short budget.

mod common;

use common::attack_tiny;
use std::path::{Path, PathBuf};
use std::process::Command;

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

/// `intention = "scripted"` (the perfect-intention attack) runs BATTLE against the scripted
/// target-reaching controller on the shipped drawer-open victim: π_θ's steps after the switch
/// are the controller's, so the run differs from the learned-intention one with the same seed,
/// and the summary says which intention it was; it is refused for a method without an intention,
/// a task without a scripted controller and a custom scenario without a target.
#[test]
fn the_perfect_intention_attack_runs_against_a_scripted_controller() {
    let dir = tempfile::tempdir().unwrap();
    let mut summaries = Vec::new();
    for intention in ["scripted", "learned"] {
        let out = dir.path().join(intention);
        let r = attack_tiny(
            &victim("drawer-open"),
            &out,
            &["--set", &format!("intention=\"{intention}\"")],
        );
        assert!(
            r.status.success(),
            "{intention}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        let s = summary(&out);
        assert_eq!(s["intention"], intention);
        summaries.push(s);
    }
    // The teacher's return of the attacked victim's episodes differs: another intention acted.
    assert_ne!(summaries[0]["eval"], summaries[1]["eval"]);
    let refusals: [(&[&str], &str); 3] = [
        (&["--method", "sa-rl"], "is BATTLE's"),
        (
            &["--task", "pendulum", "--scenario", "custom"],
            "needs a Sawyer task",
        ),
        (&["--scenario", "custom"], "needs `custom.target`"),
    ];
    for (extra, message) in refusals {
        let out = dir.path().join("refused");
        let mut args = vec!["--set", "intention=\"scripted\""];
        args.extend_from_slice(extra);
        let r = attack_tiny(&victim("drawer-open"), &out, &args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{extra:?}: {err}");
        assert!(err.contains(message), "{extra:?}: {err}");
        assert!(!out.exists());
    }
}

/// `battle steer` measures a victim at each budget (ε = 0 is the victim unattacked), writes its
/// summary, and with `--record` puts the results into a copy of the shipped victim's
/// `victim.json` — which then still loads and evaluates as before.
#[test]
fn steer_measures_a_victim_and_records_it_in_victim_json() {
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("drawer-open");
    std::fs::create_dir_all(&copy).unwrap();
    for f in ["actor.safetensors", "victim.json"] {
        std::fs::copy(victim("drawer-open").join(f), copy.join(f)).unwrap();
    }
    let out = dir.path().join("steer");
    let run = |budgets: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_battle"))
            .args(["steer", "--victim"])
            .arg(&copy)
            .args(["--scenario", "manipulation", "--budgets", budgets])
            .args([
                "--episodes",
                "2",
                "--pgd-steps",
                "3",
                "--restarts",
                "2",
                "--record",
            ])
            .args(["--force", "--out"])
            .arg(&out)
            .output()
            .unwrap()
    };
    let r = run("0,0.3");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = summary(&out);
    let records = s["records"].as_array().unwrap();
    assert_eq!(records.len(), 2);
    for r in records {
        assert_eq!(r["diagnostic"], "oracle");
        assert_eq!(r["episodes"], 2);
        let closest: Vec<f64> = r["closest"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(closest.len(), 2);
        assert!(closest[0] <= closest[1] && closest[0] > 0.0);
    }
    // The unattacked victim never comes within 0.08 m of the target; the oracle brings it closer.
    let median = |r: &serde_json::Value| r["closest"][0].as_f64().unwrap();
    assert_eq!(records[0]["success_rate"], 0.0);
    assert!(median(&records[1]) < median(&records[0]), "{records:?}");
    // Recorded, and a second run at one of the budgets replaces that budget's record only.
    let r = run("0.3");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let before = battle::victim::read_victim_record(&victim("drawer-open")).unwrap();
    let record = battle::victim::read_victim_record(&copy).unwrap();
    let at = |b: f64| -> Vec<usize> {
        record
            .steerability
            .iter()
            .filter(|r| r.budget == b && r.scenario == "manipulation")
            .map(|r| r.episodes)
            .collect()
    };
    assert_eq!(at(0.3), [2], "one record at 0.3");
    assert_eq!(at(0.0), [2], "ours replaced the shipped record at 0");
    let kept = before
        .steerability
        .iter()
        .filter(|r| r.budget != 0.0 && r.budget != 0.3)
        .count();
    assert_eq!(record.steerability.len(), kept + 2);
    battle::victim::load_sac_victim(&copy, 39, 4).unwrap();
}

#[test]
fn a_locomotion_victim_is_attacked_to_run_backward_with_each_method() {
    // A barely trained cheetah, attacked in the custom "run backward" scenario (docs/envs.md §6):
    // the teacher scores −x_velocity, success is a mean backward speed of 1 m/s over the episode.
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("cheetah");
    common::tiny_victim(&victim, "half-cheetah");
    for method in ["battle", "sa-rl", "pa-ad"] {
        let out = dir.path().join(method);
        let r = attack_tiny(
            &victim,
            &out,
            &[
                "--method",
                method,
                "--scenario",
                "custom",
                "--task",
                "half-cheetah",
                "--set",
                "custom.teacher=\"info:backward_reward\"",
                "--set",
                "custom.success_key=\"backward_success\"",
                "--set",
                "custom.success_measure=\"final_step\"",
                // Feedback from step 1100: segments come from finished (1000-step) episodes.
                "--set",
                "classic.num_seed_steps=1000",
                "--set",
                "classic.num_unsup_steps=100",
                "--set",
                "sa_rl.ppo.num_steps=256",
                "--set",
                "pa_ad.ppo.num_steps=256",
            ],
        );
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(r.status.success(), "{method}: {stderr}");
        let s = summary(&out);
        assert_eq!(s["method"], method);
        assert_eq!(s["scenario"], "custom");
        assert_eq!(s["victim_task"], "half-cheetah");
        let rate = s["eval"]["success_rate"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&rate), "{method}: {rate}");
        assert!(s["eval"]["return_mean"].as_f64().unwrap().is_finite());
    }
    // The attacked cheetah is drawn by the tracking camera.
    let gif = dir.path().join("attacked.gif");
    let r = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["render", "--steps", "20", "--every", "10", "--attack"])
        .arg(dir.path().join("battle"))
        .arg("--out")
        .arg(&gif)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let line = String::from_utf8_lossy(&r.stdout).to_string();
    assert!(
        line.contains("task=half-cheetah policy=attacked seed=0 steps=20 frames=3 "),
        "{line}"
    );
}
