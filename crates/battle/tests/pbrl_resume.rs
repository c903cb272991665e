//! `battle pbrl --resume`: a run stopped at a step (`BATTLE_TEST_EXIT_AT_STEP`) and resumed from
//! its checkpoint ends with the metrics, saved models, reward trace and summary of an
//! uninterrupted run, byte for byte (but `wall_s` and the run dir's paths); a `file:` teacher's
//! pending file gets each query once, under the run's id; finished runs, missing checkpoints and
//! conflicting flags are handled with clear messages.

mod common;

use std::collections::HashSet;
use std::hash::{BuildHasher, RandomState};
use std::path::Path;
use std::process::{Command, Output};
use std::time::Instant;

const STEPS: u64 = 1500;
/// The exit status of `BATTLE_TEST_EXIT_AT_STEP` (battle::attack::TEST_EXIT_STATUS).
const TEST_EXIT: i32 = 86;

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A random number (another one each call and each test process), reported in the messages.
fn random(below: u64) -> u64 {
    RandomState::new().hash_one(Instant::now()) % below
}

/// `battle pbrl` on pendulum at a tiny size: rounds of 10 queries at steps 400, 700 and 1000,
/// evaluations at 1000 and 1500, 200-step episodes, checkpoints every 300 steps (inside
/// episodes, and before the round and evaluation at 1000), telemetry rows every 200.
fn pbrl(out: &Path, teacher: &str) -> Command {
    let sets = [
        "classic.num_seed_steps=200",
        "classic.num_unsup_steps=200",
        "classic.num_interact=300",
        "classic.reward_batch=10",
        "classic.large_batch=3",
        "classic.reset_update=5",
        "classic.eval_frequency=1000",
        "classic.sac.hidden_dim=32",
        "classic.sac.batch_size=64",
        "classic.reward_model.hidden_dim=16",
        "classic.reward_model.max_epochs=20",
        "eval_episodes=2",
        "checkpoint.every=300",
        "telemetry.every=200",
    ];
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["pbrl", "--task", "pendulum", "--feedback", "30"])
        .args(["--steps", &STEPS.to_string(), "--seed", "0"])
        .args(["--teacher", teacher, "--out"])
        .arg(out);
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd.env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .env_remove("BATTLE_TEST_RAISE");
    cmd
}

fn resume(dir: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["pbrl", "--resume"])
        .arg(dir)
        .env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .env_remove("BATTLE_TEST_RAISE");
    cmd
}

fn ok(out: Output, what: &str) -> Output {
    assert!(out.status.success(), "{what}: stderr: {}", stderr(&out));
    out
}

fn exits_at(mut cmd: Command, step: u64, what: &str) {
    let r = cmd
        .env("BATTLE_TEST_EXIT_AT_STEP", step.to_string())
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{what}: {}", stderr(&r));
}

/// A `file:` teacher's path differs between the two runs of a comparison.
const ALLOWED: common::Allowed<'static> = common::Allowed {
    summary_keys: &["teacher"],
    config_lines: &["teacher = "],
};

fn assert_same_run(expected: &Path, got: &Path, what: &str) {
    common::assert_same_run(expected, got, what, ALLOWED);
}

/// Exits at `cuts` in turn (the first from a fresh run, the others from resumes), resumes to
/// the end and compares with `full`.
fn cut_and_resume(full: &Path, cut: &Path, cuts: &[u64]) {
    let what = format!("exits at {cuts:?}");
    for (i, &step) in cuts.iter().enumerate() {
        let cmd = if i == 0 {
            pbrl(cut, "scripted")
        } else {
            resume(cut)
        };
        exits_at(cmd, step, &what);
        assert!(!cut.join("summary.json").exists(), "{what}");
    }
    let r = ok(resume(cut).output().unwrap(), &what);
    let expected = if cuts.iter().any(|&s| s >= 300) {
        "resuming from step"
    } else {
        "starting from step 0"
    };
    assert!(stderr(&r).contains(expected), "{what}: {}", stderr(&r));
    assert!(
        String::from_utf8_lossy(&r.stdout).starts_with("battle pbrl: task=pendulum"),
        "{what}"
    );
    assert_same_run(full, cut, &what);
}

#[test]
fn pbrl_resumed_after_exits_matches_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    ok(pbrl(&full, "scripted").output().unwrap(), "full run");
    // Before any checkpoint; at a checkpoint inside an episode; after the checkpoint at 900,
    // past the evaluation and round of step 1000 (they are done again); at the last step; twice.
    // And at random steps, once and twice (1 ≤ first < second < STEPS).
    let first = 1 + random(STEPS - 2);
    let second = first + 1 + random(STEPS - 1 - first);
    for (k, cuts) in [
        vec![150],
        vec![300],
        vec![1100],
        vec![STEPS - 1],
        vec![450, 1001],
        vec![first],
        vec![first, second],
    ]
    .into_iter()
    .enumerate()
    {
        cut_and_resume(&full, &dir.path().join(format!("cut{k}")), &cuts);
    }
}

/// (run_id, query_id) of every line of a pending file, and the lines with the run id removed.
fn pending(path: &Path) -> (Vec<(String, u64)>, Vec<String>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut keys = Vec::new();
    let mut lines = Vec::new();
    for l in text.lines() {
        let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
        let run = v["run_id"]
            .as_str()
            .expect("every pending line has a run_id");
        keys.push((run.to_owned(), v["query_id"].as_u64().unwrap()));
        v.as_object_mut().unwrap().remove("run_id");
        lines.push(v.to_string());
    }
    (keys, lines)
}

/// SIGINT (Ctrl-C) at a random step: the checkpoint is written there, the exit status is 75, and
/// the resumed run is the uninterrupted one.
#[test]
fn pbrl_stopped_by_sigint_at_a_random_step_resumes_to_the_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    ok(pbrl(&full, "scripted").output().unwrap(), "full run");
    let cut = dir.path().join("cut");
    let k = 1 + random(STEPS - 1);
    let what = format!("SIGINT at step {k}");
    let r = pbrl(&cut, "scripted")
        .env("BATTLE_TEST_RAISE", format!("INT@{k}"))
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(75), "{what}: {}", stderr(&r));
    assert!(
        stderr(&r).contains(&format!("pbrl: stopped by SIGINT at step {k}")),
        "{what}: {}",
        stderr(&r)
    );
    let r = ok(resume(&cut).output().unwrap(), &what);
    assert!(
        stderr(&r).contains(&format!("resuming from step {k}")),
        "{what}: {}",
        stderr(&r)
    );
    assert_same_run(&full, &cut, &what);
}

#[test]
fn pbrl_with_a_file_teacher_resumes_without_listing_a_query_twice() {
    let dir = tempfile::tempdir().unwrap();
    // Labels in the original format (no run_id) for the first round's queries 0..5.
    let labels: String = (0..5)
        .map(|i| format!("{{\"query_id\": {i}, \"label\": {}}}\n", i % 2))
        .collect();
    let (full_labels, cut_labels) = (dir.path().join("full.jsonl"), dir.path().join("cut.jsonl"));
    std::fs::write(&full_labels, &labels).unwrap();
    std::fs::write(&cut_labels, &labels).unwrap();
    let full = dir.path().join("full");
    let spec = format!("file:{}", full_labels.display());
    ok(pbrl(&full, &spec).output().unwrap(), "full run");
    // The cut run names its labels file relative to its working directory; `config.toml`
    // stores it absolute, so it resumes from anywhere.
    let cut = dir.path().join("cut");
    let mut cmd = pbrl(&cut, "file:cut.jsonl");
    cmd.current_dir(dir.path());
    exits_at(cmd, 1100, "file teacher");
    let config = std::fs::read_to_string(cut.join("config.toml")).unwrap();
    let stored = format!("teacher = {:?}", format!("file:{}", cut_labels.display()));
    assert!(config.contains(&stored), "{stored} not in:\n{config}");
    let r = ok(
        resume(&cut).current_dir("/").output().unwrap(),
        "resume from another directory",
    );
    assert!(
        stderr(&r).contains("resuming from step 900"),
        "{}",
        stderr(&r)
    );
    assert_same_run(&full, &cut, "file teacher");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cut.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["label_counts"]["asked"], 30);
    assert_eq!(summary["labels_used"], 5, "the five labels were used");
    // Each pending file lists the 25 unanswered queries once, under its own run's id (the
    // queries of the round at 1000 were asked before the exit and again after the resume).
    let (full_keys, full_lines) = pending(&pbrl::pending_path(&full_labels));
    let (cut_keys, cut_lines) = pending(&pbrl::pending_path(&cut_labels));
    assert_eq!(cut_keys.len(), 25, "{cut_keys:?}");
    assert_eq!(
        cut_keys.iter().collect::<HashSet<_>>().len(),
        25,
        "no query listed twice"
    );
    assert!(cut_keys.iter().all(|(r, _)| *r == pbrl::run_id(&cut, 0)));
    assert!(full_keys.iter().all(|(r, _)| *r == pbrl::run_id(&full, 0)));
    assert_ne!(pbrl::run_id(&cut, 0), pbrl::run_id(&full, 0));
    assert_eq!(cut_lines, full_lines, "the same queries, ids and segments");
    let ids: Vec<u64> = cut_keys.iter().map(|k| k.1).collect();
    assert_eq!(ids, (5..30).collect::<Vec<u64>>());
}

#[test]
fn pbrl_resume_of_finished_unknown_and_checkpointless_runs_and_conflicting_flags() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    ok(pbrl(&full, "scripted").output().unwrap(), "full run");
    // A finished run: nothing to do, said so, exit 0, nothing touched.
    let summary = std::fs::read(full.join("summary.json")).unwrap();
    let r = ok(resume(&full).output().unwrap(), "finished");
    assert!(
        stderr(&r).contains("holds a finished run"),
        "{}",
        stderr(&r)
    );
    assert_eq!(std::fs::read(full.join("summary.json")).unwrap(), summary);
    // No checkpoint at all: from step 0, to the same result.
    let cut = dir.path().join("cut");
    exits_at(pbrl(&cut, "scripted"), 700, "no checkpoint");
    std::fs::remove_file(cut.join("checkpoint.safetensors")).unwrap();
    let r = ok(resume(&cut).output().unwrap(), "no checkpoint");
    assert!(
        stderr(&r).contains("starting from step 0"),
        "{}",
        stderr(&r)
    );
    assert_same_run(&full, &cut, "no checkpoint");
    // A corrupt checkpoint is an error naming the file.
    let bad = dir.path().join("bad");
    exits_at(pbrl(&bad, "scripted"), 700, "corrupt");
    let checkpoint = bad.join("checkpoint.safetensors");
    let mut bytes = std::fs::read(&checkpoint).unwrap();
    let at = bytes.len() - 100;
    bytes[at] ^= 0x40;
    std::fs::write(&checkpoint, &bytes).unwrap();
    let r = resume(&bad).output().unwrap();
    assert_eq!(r.status.code(), Some(1), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("checkpoint.safetensors"),
        "{}",
        stderr(&r)
    );
    // A fresh run into a dir holding a stale checkpoint removes it first.
    exits_at(pbrl(&bad, "scripted"), 100, "stale checkpoint");
    assert!(!checkpoint.exists());
    // --resume takes no other flag; a dir that is not a pbrl run dir is refused.
    let r = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["pbrl", "--resume"])
        .arg(&cut)
        .args(["--steps", "3"])
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("'--resume <RUN_DIR>' cannot be used with '--steps <STEPS>'"),
        "{}",
        stderr(&r)
    );
    let r = resume(&dir.path().join("nope")).output().unwrap();
    assert_eq!(r.status.code(), Some(1));
    assert!(stderr(&r).contains("no such run dir"), "{}", stderr(&r));
    let other = dir.path().join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("config.toml"), "method = \"battle\"\n").unwrap();
    let r = resume(&other).output().unwrap();
    assert_eq!(r.status.code(), Some(1));
    assert!(
        stderr(&r).contains("parsing the pbrl run's config"),
        "{}",
        stderr(&r)
    );
    let r = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["pbrl", "--task", "pendulum"])
        .output()
        .unwrap();
    assert_eq!(
        r.status.code(),
        Some(2),
        "without --resume, --out is required"
    );
    assert!(stderr(&r).contains("--out <RUN_DIR>"), "{}", stderr(&r));
}
