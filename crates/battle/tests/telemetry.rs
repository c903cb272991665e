//! Telemetry of `battle attack`: `scalars.jsonl` has a row every `telemetry.every` steps with
//! π_θ's SAC losses, the reward model's round, BATTLE's inner and outer losses, the combined
//! policy's victim fraction, the labels, the speed and the seconds per phase of the loop; the
//! TensorBoard event file holds the same values, and real TensorBoard (Python `tensorboard`)
//! reads them.
//!
//! The TensorBoard part needs `python3 -c "import tensorboard"`; without it the test says so
//! and passes, unless `BATTLE_REQUIRE_TENSORBOARD=1` (set by `.ci/run`, which installs it), where
//! it fails.

mod common;

use battle::telemetry::{EVENTS_FILE, SCALARS_JSONL, read_events};
use serde_json::{Map, Value};
use std::process::Command;

fn rows(dir: &std::path::Path) -> Vec<Map<String, Value>> {
    std::fs::read_to_string(dir.join(SCALARS_JSONL))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn an_attack_writes_scalar_rows_and_tensorboard_events_that_tensorboard_reads() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim");
    common::tiny_victim(&victim, "drawer-open");
    let out = dir.path().join("run");
    let r = common::attack_tiny(&victim, &out, &["--set", "telemetry.every=400"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // Not a terminal: plain progress lines instead of a bar.
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(
        stderr.contains("attack: step 1600/1600 (100.0 %)"),
        "{stderr}"
    );

    let rows = rows(&out);
    let steps: Vec<u64> = rows.iter().map(|r| r["step"].as_u64().unwrap()).collect();
    assert_eq!(steps, [400, 800, 1200, 1600]);
    for r in &rows {
        for key in [
            "sac/critic_loss",
            "sac/temp",
            "policy/victim_fraction",
            "labels_used",
        ] {
            assert!(r[key].is_number(), "{key} in {r:?}");
        }
        let f = r["policy/victim_fraction"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&f), "{r:?}");
    }
    // The rounds at 500 and 900 (TINY_SETS) land in the windows ending at 800 and 1200.
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r.contains_key("reward/accuracy"), k == 1 || k == 2, "{r:?}");
    }
    assert_eq!(rows[0]["labels_used"], 0);
    assert_eq!(rows[3]["labels_used"], 20);
    // BATTLE's inner updates every 100 steps after the first feedback (step 500); the outer
    // every 500 (TINY_SETS): a meta-gradient norm in the windows holding 1000 and 1500.
    for key in ["attack/inner_loss", "attack/inner_kl", "attack/h_mean"] {
        assert!(
            !rows[0].contains_key(key) && rows[1][key].is_number(),
            "{key}"
        );
    }
    assert!(rows[2]["attack/meta_grad_norm"].is_number());
    assert!(rows[3]["attack/outer_loss"].is_number());
    assert!(rows[0]["steps_per_s"].is_null() && rows[1]["steps_per_s"].as_f64().unwrap() > 0.0);
    // Where the time went: the phases of the loop, each window's seconds within its wall time.
    for r in &rows[1..] {
        let window_s = 400.0 / r["steps_per_s"].as_f64().unwrap();
        let timed: f64 = r
            .iter()
            .filter(|(k, _)| k.starts_with("time/"))
            .map(|(_, v)| v.as_f64().unwrap())
            .sum();
        assert!(
            timed > 0.0 && timed <= window_s * 1.001,
            "{timed} s of {window_s} s: {r:?}"
        );
        for key in [
            "time/act_s",
            "time/env_step_s",
            "time/sac_update_s",
            "time/hooks_update_s",
        ] {
            assert!(r[key].as_f64().unwrap() > 0.0, "{key} in {r:?}");
        }
    }
    assert!(rows[1]["time/feedback_reward_training_s"].as_f64().unwrap() > 0.0);
    assert!(
        rows.iter()
            .all(|r| r.keys().any(|k| k == "time/env_step_s"))
    );

    // The event file: the header, then one event per row with the row's values as f32.
    let events = read_events(&out.join(EVENTS_FILE)).unwrap();
    assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
    assert_eq!(events.len(), rows.len() + 1);
    for (e, r) in events[1..].iter().zip(&rows) {
        assert_eq!(e.step as u64, r["step"].as_u64().unwrap());
        for (tag, v) in &e.values {
            assert_eq!(*v, r[tag].as_f64().unwrap() as f32, "{tag}");
        }
        let numeric = r.values().filter(|v| v.is_number()).count();
        assert_eq!(e.values.len(), numeric - 2, "all but step and unix_s");
    }

    // Real TensorBoard.
    let have = Command::new("python3")
        .args(["-c", "import tensorboard"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        let required = std::env::var("BATTLE_REQUIRE_TENSORBOARD").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "BATTLE_REQUIRE_TENSORBOARD=1 but `python3 -c 'import tensorboard'` fails \
             (`pip install tensorboard`)"
        );
        eprintln!("telemetry: Python `tensorboard` not installed: its read of the events skipped");
        return;
    }
    let script = "
import json, sys
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
ea = EventAccumulator(sys.argv[1]); ea.Reload()
print(json.dumps({t: [[e.step, e.value] for e in ea.Scalars(t)] for t in ea.Tags()['scalars']}))
";
    let tb = Command::new("python3")
        .args(["-c", script])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        tb.status.success(),
        "{}",
        String::from_utf8_lossy(&tb.stderr)
    );
    let read: Map<String, Value> = serde_json::from_slice(&tb.stdout).unwrap();
    let critic: Vec<(u64, f32)> = read["sac/critic_loss"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_u64().unwrap(), p[1].as_f64().unwrap() as f32))
        .collect();
    let expected: Vec<(u64, f32)> = rows
        .iter()
        .map(|r| {
            let v = r["sac/critic_loss"].as_f64().unwrap() as f32;
            (r["step"].as_u64().unwrap(), v)
        })
        .collect();
    assert_eq!(critic, expected);
    assert_eq!(read["attack/inner_kl"].as_array().unwrap().len(), 3);
}
