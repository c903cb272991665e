//! Helpers shared by the `battle` CLI tests.
// Each test binary uses a part of these helpers.
#![allow(dead_code)]

pub mod label;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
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

/// Every file under `dir`, recursively, by relative path.
pub fn every_file(dir: &Path) -> BTreeMap<PathBuf, PathBuf> {
    let mut out = BTreeMap::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf(), p);
            }
        }
    }
    out
}

/// Every file of a run dir but the lock file, which holds the pid of the process that last ran
/// in the dir.
pub fn run_files(dir: &Path) -> BTreeMap<PathBuf, PathBuf> {
    let mut files = every_file(dir);
    files.retain(|name, _| name.file_name().is_none_or(|n| n != battle::LOCK_FILE));
    files
}

/// What may differ between two equal runs besides wall-clock time.
#[derive(Clone, Copy, Default)]
pub struct Allowed<'a> {
    /// Keys of `summary.json` left out (`wall_s` always is).
    pub summary_keys: &'a [&'a str],
    /// Lines of `config.toml` starting with one of these are left out.
    pub config_lines: &'a [&'a str],
}

/// The two run dirs hold the same files with the same content: safetensors by names, shapes,
/// bits and metadata (their metadata maps are written in hash order); `summary.json` but
/// `wall_s`, the allowed keys and each run dir's own path; the telemetry rows and TensorBoard
/// events but their wall-clock columns; `config.toml` but the allowed lines; everything else
/// byte for byte. The run's checkpoint must be gone.
pub fn assert_same_run(expected: &Path, got: &Path, what: &str, allowed: Allowed<'_>) {
    use battle::telemetry::{
        EVENTS_FILE, SCALARS_JSONL, WALL_CLOCK_KEYS, is_wall_clock, read_events,
    };
    let (a, b) = (run_files(expected), run_files(got));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "{what}: files"
    );
    for (name, pa) in &a {
        let pb = &b[name];
        let ext = name.extension().and_then(|e| e.to_str());
        if ext == Some("safetensors") {
            let (ta, ma) = autodiff::load_safetensors::<f64>(pa).unwrap();
            let (tb, mb) = autodiff::load_safetensors::<f64>(pb).unwrap();
            assert_eq!(ma, mb, "{what}: metadata of {name:?}");
            assert_eq!(ta.len(), tb.len(), "{what}: tensors of {name:?}");
            for ((na, xa), (nb, xb)) in ta.iter().zip(&tb) {
                assert_eq!((na, xa.dims()), (nb, xb.dims()), "{what}: {name:?}");
                let bits = |t: &autodiff::Tensor<f64>| -> Vec<u64> {
                    t.data().iter().map(|v| v.to_bits()).collect()
                };
                assert!(bits(xa) == bits(xb), "{what}: {name:?} tensor {na} differs");
            }
        } else if name.as_os_str() == "summary.json" {
            let read = |p: &Path, dir: &Path| {
                let text = std::fs::read_to_string(p).unwrap();
                let text = text.replace(&dir.display().to_string(), "RUN_DIR");
                let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
                let o = v.as_object_mut().unwrap();
                o.remove("wall_s").unwrap();
                for k in allowed.summary_keys {
                    o.remove(*k).unwrap();
                }
                v
            };
            assert_eq!(read(pa, expected), read(pb, got), "{what}: summary.json");
        } else if name.as_os_str() == "config.toml" {
            let read = |p: &Path| -> Vec<String> {
                let text = std::fs::read_to_string(p).unwrap();
                text.lines()
                    .filter(|l| !allowed.config_lines.iter().any(|s| l.starts_with(s)))
                    .map(str::to_owned)
                    .collect()
            };
            assert_eq!(read(pa), read(pb), "{what}: config.toml");
        } else if name.as_os_str() == SCALARS_JSONL {
            let read = |p: &Path| -> Vec<serde_json::Value> {
                let text = std::fs::read_to_string(p).unwrap();
                text.lines()
                    .map(|l| {
                        let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                        let row = v.as_object_mut().unwrap();
                        for k in WALL_CLOCK_KEYS {
                            row.remove(k).unwrap();
                        }
                        row.retain(|k, _| !is_wall_clock(k));
                        v
                    })
                    .collect()
            };
            let (ra, rb) = (read(pa), read(pb));
            assert!(!ra.is_empty(), "{what}: no telemetry rows");
            assert_eq!(ra, rb, "{what}: {SCALARS_JSONL}");
        } else if name.as_os_str() == EVENTS_FILE {
            let read = |p: &Path| {
                read_events(p)
                    .unwrap()
                    .into_iter()
                    .map(|mut e| {
                        e.wall_time = 0.0;
                        e.values.retain(|(n, _)| !is_wall_clock(n));
                        e
                    })
                    .collect::<Vec<_>>()
            };
            assert_eq!(read(pa), read(pb), "{what}: {EVENTS_FILE}");
        } else {
            let same = std::fs::read(pa).unwrap() == std::fs::read(pb).unwrap();
            assert!(same, "{what}: {name:?} differs");
        }
    }
    assert!(
        !got.join("checkpoint.safetensors").exists(),
        "{what}: removed at the end"
    );
}
