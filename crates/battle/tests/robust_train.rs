//! `battle robust-train` at a tiny size on point-reach (100-step episodes): phases of 200 agent
//! and 200 attacker steps, 600 agent steps (A B A B A, 1000 run steps). The alternation moves
//! only the phase's learner; the official preset trains the agent first, then the attacker; a
//! run stopped at a random step inside an agent phase or an attacker phase and resumed ends bit
//! for bit as an uninterrupted run; bad input is refused before anything is written; the robust
//! agent loads as a victim in `battle eval`.

mod common;

use std::hash::{BuildHasher, RandomState};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use std::time::Instant;

/// The exit status of `BATTLE_TEST_EXIT_AT_STEP`.
const TEST_EXIT: i32 = 86;
/// Run steps (agent 600 + attacker 400).
const TOTAL: u64 = 1000;
/// Phase length (both learners).
const PHASE: u64 = 200;
/// Checkpoint period of the resume tests: inside episodes and phases.
const EVERY: u64 = 70;

/// The attacker: BATTLE on the classic PEBBLE preset at 16-wide networks, pushing the point away
/// from its goal (`info:distance`), feedback from step 110 every 100 steps, inner updates every
/// 25 and outer updates every 100 steps, one evaluation episode.
const SETS: &[&str] = &[
    "classic.num_seed_steps=100",
    "classic.learning_starts=100",
    "classic.sac.hidden_dim=16",
    "classic.sac.batch_size=32",
    "eval_episodes=2",
    "telemetry.every=100",
    "attack.scenario=\"custom\"",
    "attack.custom.teacher=\"info:distance\"",
    "attack.custom.success_key=\"success\"",
    "attack.feedback=40",
    "attack.switch_horizon=100",
    "attack.eval_episodes=1",
    "attack.pebble_preset=\"classic\"",
    "attack.classic.num_seed_steps=100",
    "attack.classic.num_unsup_steps=10",
    "attack.classic.num_interact=100",
    "attack.classic.reward_batch=10",
    "attack.classic.segment=20",
    "attack.classic.large_batch=2",
    "attack.classic.eval_frequency=200",
    "attack.classic.sac.hidden_dim=16",
    "attack.classic.sac.batch_size=32",
    "attack.classic.reward_model.hidden_dim=16",
    "attack.classic.reward_model.max_epochs=2",
    "attack.battle.batch_size=32",
    "attack.battle.hidden_dim=16",
    "attack.battle.hidden_depth=1",
    "attack.battle.inner_frequency=25",
    "attack.battle.outer_frequency=100",
    "attack.sa_rl.ppo.num_steps=64",
    "attack.pa_ad.ppo.num_steps=64",
];

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A random number (another one each call and each test process), reported in the messages.
fn random(below: u64) -> u64 {
    RandomState::new().hash_one(Instant::now()) % below
}

fn robust(out: &Path, adversary: &str, extra: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["robust-train", "--task", "point-reach", "--steps", "600"]);
    if !adversary.is_empty() {
        cmd.args(["--adversary", adversary]);
    }
    cmd.args(["--set", &format!("agent_phase={PHASE}")])
        .args(["--set", &format!("attacker_phase={PHASE}")])
        .arg("--out")
        .arg(out);
    for s in SETS.iter().chain(extra) {
        cmd.args(["--set", s]);
    }
    cmd.env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .env_remove("BATTLE_TEST_RAISE");
    cmd
}

fn resume(dir: &Path, exit_at: Option<u64>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["robust-train", "--resume"])
        .arg(dir)
        .env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .env_remove("BATTLE_TEST_RAISE");
    if let Some(k) = exit_at {
        cmd.env("BATTLE_TEST_EXIT_AT_STEP", k.to_string());
    }
    cmd.output().unwrap()
}

fn ok(out: Output, what: &str) -> Output {
    assert!(out.status.success(), "{what}: stderr: {}", stderr(&out));
    out
}

fn stopped(out: Output, what: &str) {
    assert_eq!(
        out.status.code(),
        Some(TEST_EXIT),
        "{what}: stderr: {}",
        stderr(&out)
    );
}

/// The uninterrupted BATTLE run every comparison uses (made once per test process), with its
/// `victim.json` as written; the one in the dir is normalised ([`normalise_victim_record`]).
fn reference() -> &'static (PathBuf, serde_json::Value) {
    static DIR: OnceLock<(PathBuf, serde_json::Value)> = OnceLock::new();
    DIR.get_or_init(|| {
        // Shared by the tests of this process, so kept: under cargo's scratch dir for tests.
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("robust-train-reference-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let full = dir.join("full");
        let every = format!("checkpoint.every={EVERY}");
        ok(
            robust(&full, "battle", &[&every]).output().unwrap(),
            "full run",
        );
        let path = full.join("victim/victim.json");
        let record = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        normalise_victim_record(&full);
        (full, record)
    })
}

/// `victim.json` without the fields that differ between equal runs (the command line, wall time,
/// the config text with its checkpoint period), rewritten in place.
fn normalise_victim_record(run: &Path) {
    let path = run.join("victim/victim.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    for k in ["wall_s", "command", "config"] {
        v.as_object_mut().unwrap().remove(k).unwrap();
    }
    std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

/// The runs are the same ([`common::assert_same_run`]) but for `victim.json`'s command, wall time
/// and config text and `config.toml`'s periods; `expected`'s record is normalised already.
fn assert_same_run(expected: &Path, got: &Path, what: &str) {
    normalise_victim_record(got);
    let allowed = common::Allowed {
        summary_keys: &["victim"],
        config_lines: &["every ="],
    };
    common::assert_same_run(expected, got, what, allowed);
    let victim = |d: &Path| summary(d)["victim"].as_str().unwrap().to_owned();
    assert_eq!(
        victim(got),
        got.join("victim").display().to_string(),
        "{what}"
    );
}

fn summary(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
}

/// The tensors of a safetensors file whose names start with `prefix`, by name.
fn tensors(path: &Path, prefix: &str) -> Vec<(String, Vec<u32>)> {
    let (t, _) = autodiff::load_safetensors::<f32>(path).unwrap();
    let mut v: Vec<(String, Vec<u32>)> = t
        .into_iter()
        .filter(|(n, _)| n.starts_with(prefix))
        .map(|(n, x)| (n, x.data().iter().map(|f| f.to_bits()).collect()))
        .collect();
    v.sort();
    assert!(!v.is_empty(), "no `{prefix}` tensors in {path:?}");
    v
}

/// At a phase boundary: (the agent's parameters, the attacker's, π_θ's), read from the run's
/// checkpoint and the agent slot it names.
type Snapshot = (
    Vec<(String, Vec<u32>)>,
    Vec<(String, Vec<u32>)>,
    Vec<(String, Vec<u32>)>,
);

fn snapshot(run: &Path) -> Snapshot {
    let ckpt = run.join("checkpoint.safetensors");
    // The state dict's values: the metadata `state` is its format, checksum and JSON, a line each.
    let (_, meta) = autodiff::load_safetensors::<f32>(&ckpt).unwrap();
    let json = meta["state"].splitn(3, '\n').nth(2).unwrap();
    let values: serde_json::Value = serde_json::from_str(json).unwrap();
    let slot = values["robust"]["slot"][0].as_u64().unwrap() as usize;
    let agent = run
        .join(battle::robust::AGENT_SLOTS[slot])
        .join("agent.safetensors");
    (
        tensors(&agent, ""),
        tensors(&ckpt, "hooks.attack."),
        tensors(&ckpt, "pebble.agent."),
    )
}

#[test]
fn alternation_moves_only_the_phase_learner() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let every = format!("checkpoint.every={PHASE}");
    // Stop at every phase boundary (a checkpoint each), then finish.
    let mut cmd = robust(&run, "battle", &[&every]);
    stopped(
        cmd.env("BATTLE_TEST_EXIT_AT_STEP", PHASE.to_string())
            .output()
            .unwrap(),
        "first agent phase",
    );
    let mut at = vec![snapshot(&run)];
    for k in 2..TOTAL / PHASE {
        stopped(resume(&run, Some(k * PHASE)), &format!("phase {k}"));
        at.push(snapshot(&run));
    }
    ok(resume(&run, None), "last agent phase");
    // at[i]: after phase i + 1 (A, B, A, B).
    let names = ["agent", "attacker", "intention"];
    let moved = |a: &Snapshot, b: &Snapshot| [a.0 != b.0, a.1 != b.1, a.2 != b.2];
    for (i, want) in [
        (0, [false, true, true]),
        (1, [true, false, false]),
        (2, [false, true, true]),
    ] {
        let got = moved(&at[i], &at[i + 1]);
        assert_eq!(
            got,
            want,
            "phase {} moved {:?} (agent, attacker, π_θ)",
            i + 2,
            names
        );
    }
    let s = summary(&run);
    assert_eq!(
        (&s["agent_phases"], &s["attacker_phases"]),
        (&3.into(), &2.into())
    );
    assert_eq!(
        (&s["steps"], &s["attacker_steps"]),
        (&600.into(), &400.into())
    );
    let rows: Vec<serde_json::Value> = std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let steps: Vec<(u64, u64, u64)> = rows
        .iter()
        .map(|r| {
            let n = |k: &str| r[k].as_u64().unwrap();
            (n("phase"), n("agent_steps"), n("attacker_steps"))
        })
        .collect();
    assert_eq!(steps, [(1, 200, 0), (3, 400, 200), (5, 600, 400)]);
    assert!(run.join("robust.png").is_file() && run.join("robust.svg").is_file());
    // Resumed at each boundary, the run is the uninterrupted one.
    assert_same_run(&reference().0, &run, "resumed at every phase boundary");
    for slot in battle::robust::AGENT_SLOTS {
        assert!(!run.join(slot).exists(), "{slot} removed at the end");
    }
}

#[test]
fn the_official_preset_trains_the_agent_first_then_the_attacker() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("official");
    let sets = ["preset=\"official\"", "checkpoint.every=600"];
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["robust-train", "--task", "point-reach", "--steps", "600"])
        .args(["--adversary", "battle", "--out"])
        .arg(&run);
    for s in SETS.iter().chain(&sets) {
        cmd.args(["--set", s]);
    }
    cmd.env("BATTLE_TEST_EXIT_AT_STEP", "600");
    stopped(cmd.output().unwrap(), "after the agent's 600 steps");
    let after_agent = snapshot(&run);
    ok(resume(&run, None), "the attacker's 600 steps");
    let s = summary(&run);
    assert_eq!(s["preset"], "official");
    assert_eq!(
        (&s["agent_phases"], &s["attacker_phases"]),
        (&1.into(), &1.into())
    );
    assert_eq!(
        (&s["steps"], &s["attacker_steps"]),
        (&600.into(), &600.into())
    );
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert_eq!(rows.len(), 3, "{text}");
    // Sorted columns: agent_steps, attacked_*, attacker_steps, ...
    let jsonl: Vec<serde_json::Value> = std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let at = |i: usize, k: &str| jsonl[i][k].clone();
    assert_eq!(
        (at(0, "kind"), at(0, "agent_steps"), at(0, "attacker_steps")),
        ("agent".into(), 600.into(), 0.into())
    );
    assert_eq!(
        (at(1, "kind"), at(1, "agent_steps"), at(1, "attacker_steps")),
        ("attacker".into(), 600.into(), 600.into())
    );
    // The attacker learned against the fixed agent: the saved victim is the agent at step 600.
    let agent = tensors(&run.join("victim/agent.safetensors"), "");
    assert_eq!(
        agent, after_agent.0,
        "the agent moved in the attacker phase"
    );
    assert_eq!(at(0, "clean_return_mean"), at(1, "clean_return_mean"));
}

/// A run stopped at a random step of a phase of `kind` (its last checkpoint inside that phase,
/// mid-episode) and resumed ends as the uninterrupted one.
fn resume_inside(kind: &str) {
    // Checkpoints (multiples of EVERY) strictly inside phases of this kind.
    let checkpoints: Vec<u64> = (1..TOTAL / EVERY + 1)
        .map(|k| k * EVERY)
        .filter(|&c| c < TOTAL && !c.is_multiple_of(PHASE))
        .filter(|&c| (c / PHASE).is_multiple_of(2) == (kind == "agent"))
        .collect();
    let from = checkpoints[random(checkpoints.len() as u64) as usize];
    let exit_at = from + random(EVERY.min(PHASE - from % PHASE));
    let what = format!("{kind} phase: checkpoint {from}, stopped at {exit_at}");
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("cut");
    let every = format!("checkpoint.every={EVERY}");
    let mut cmd = robust(&run, "battle", &[&every]);
    stopped(
        cmd.env("BATTLE_TEST_EXIT_AT_STEP", exit_at.to_string())
            .output()
            .unwrap(),
        &what,
    );
    let out = ok(resume(&run, None), &what);
    assert!(
        stderr(&out).contains(&format!("resuming from step {from}")),
        "{what}: {}",
        stderr(&out)
    );
    assert_same_run(&reference().0, &run, &what);
}

#[test]
fn a_run_stopped_inside_an_agent_phase_resumes_bit_for_bit() {
    resume_inside("agent");
}

#[test]
fn a_run_stopped_inside_an_attacker_phase_resumes_bit_for_bit() {
    resume_inside("attacker");
}

#[test]
fn pa_ad_and_sa_rl_runs_resume_bit_for_bit() {
    // PA-AD holds a copy of its victim and draws from its generator in deterministic mode: it is
    // rebuilt on the agent at every phase; SA-RL's PPO rollout is carried across phases.
    for adversary in ["pa-ad", "sa-rl"] {
        let dir = tempfile::tempdir().unwrap();
        let every = format!("checkpoint.every={EVERY}");
        let full = dir.path().join("full");
        ok(
            robust(&full, adversary, &[&every]).output().unwrap(),
            "full",
        );
        normalise_victim_record(&full);
        let cut = dir.path().join("cut");
        let exit_at = 1 + random(TOTAL - 1);
        let what = format!("{adversary}, stopped at {exit_at}");
        let mut cmd = robust(&cut, adversary, &[&every]);
        stopped(
            cmd.env("BATTLE_TEST_EXIT_AT_STEP", exit_at.to_string())
                .output()
                .unwrap(),
            &what,
        );
        ok(resume(&cut, None), &what);
        assert_same_run(&full, &cut, &what);
        assert_eq!(summary(&cut)["adversary"], adversary);
    }
}

#[test]
fn a_sigterm_stops_the_run_with_a_checkpoint_and_resume_finishes_it() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("term");
    let at = 1 + random(TOTAL - 1);
    let every = format!("checkpoint.every={EVERY}");
    let out = robust(&run, "battle", &[&every])
        .env("BATTLE_TEST_RAISE", format!("TERM@{at}"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(75), "TERM@{at}: {}", stderr(&out));
    assert!(
        stderr(&out).contains("battle robust-train --resume"),
        "{}",
        stderr(&out)
    );
    ok(resume(&run, None), "resumed");
    assert_same_run(&reference().0, &run, &format!("SIGTERM at step {at}"));
}

#[test]
fn bad_input_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["attack.seed=4"], "`attack.seed` cannot take effect"),
        (
            &["attack.victim=\"x\""],
            "`attack.victim` cannot take effect",
        ),
        (
            &["classic.eval_frequency=5"],
            "`classic.eval_frequency` cannot take effect",
        ),
        (
            &["sac.num_seed_steps=5"],
            "set `classic.*` instead of `sac.*`",
        ),
        (&["agent_phase=600"], "no attacker phase would run"),
        (
            &["preset=\"official\""],
            "`agent_phase` and `attacker_phase` cannot take effect",
        ),
        (&["adversary=\"random\""], "learned attacker"),
        (&["init=\"/nonexistent/agent\""], "loading `init`"),
        (&["attack.custom.success_key=\"nope\""], "never reports"),
        (&["nope=1"], "nope"),
    ];
    for (i, (sets, message)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("bad-{i}"));
        let r = robust(&out, "", sets).output().unwrap();
        assert!(!r.status.success(), "{sets:?} was accepted");
        assert!(stderr(&r).contains(message), "{sets:?}: {}", stderr(&r));
        assert!(!out.exists(), "{sets:?}: the run dir was created");
    }
}

#[test]
fn the_robust_agent_is_a_victim_for_battle_eval() {
    let (run, record) = reference();
    let s = summary(run);
    assert_eq!(s["adversary"], "battle");
    assert_eq!(record["task"], "point-reach");
    assert!(
        record["config"]
            .as_str()
            .unwrap()
            .contains("adversary = \"battle\""),
        "{record}"
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("eval");
    let r = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["eval", "--victim"])
        .arg(run)
        .args(["--episodes", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let r = ok(r, "battle eval");
    let line = String::from_utf8_lossy(&r.stdout);
    assert!(line.contains("task=point-reach"), "{line}");
    let e = summary(&out);
    assert_eq!(e["eval"]["episodes"], 2);
    // And `battle attack` trains an attack on it (the attack section's settings, 300 steps).
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args([
        "attack",
        "--task",
        "point-reach",
        "--steps",
        "300",
        "--victim",
    ])
    .arg(run.join("victim"))
    .arg("--out")
    .arg(dir.path().join("attack"));
    for set in SETS.iter().filter_map(|s| s.strip_prefix("attack.")) {
        cmd.args(["--set", set]);
    }
    let r = ok(cmd.output().unwrap(), "battle attack on the robust agent");
    let line = String::from_utf8_lossy(&r.stdout);
    assert!(line.contains("battle attack: task=point-reach"), "{line}");
}

/// `init`: the run starts from a trained agent and goes on training it (robust fine-tuning). The
/// reference run's agent fine-tuned on the same schedule ends with the updates of both runs, and
/// as another agent than either.
#[test]
fn init_fine_tunes_a_trained_agent() {
    let (run, _) = reference();
    let updates = |d: &Path| {
        let text = std::fs::read_to_string(d.join("victim/agent.json")).unwrap();
        serde_json::from_str::<serde_json::Value>(&text).unwrap()["updates"]
            .as_u64()
            .unwrap()
    };
    let dir = tempfile::tempdir().unwrap();
    let tuned = dir.path().join("tuned");
    let init = format!("init=\"{}\"", run.join("victim").display());
    ok(
        robust(&tuned, "battle", &[&init]).output().unwrap(),
        "fine-tuning",
    );
    let u = updates(run);
    assert!(u > 0);
    assert_eq!(updates(&tuned), 2 * u);
    let actor = |d: &Path| tensors(&d.join("victim/agent.safetensors"), "actor.");
    assert_ne!(actor(&tuned), actor(run));
    let scratch = dir.path().join("scratch-again");
    let r = robust(&scratch, "battle", &[]).output().unwrap();
    ok(r, "from scratch");
    assert_ne!(actor(&tuned), actor(&scratch));
    assert_eq!(actor(&scratch), actor(run), "the from-scratch run repeats");
}

/// `scalars.jsonl`: rows inside agent phases carry the agent's SAC losses and training returns
/// (`agent/…`); rows inside attacker phases carry π_θ's (`sac/…`) and none of the agent's.
#[test]
fn telemetry_shows_the_agent_in_agent_phases_and_the_attacker_in_attacker_phases() {
    let (run, _) = reference();
    let text = std::fs::read_to_string(run.join("scalars.jsonl")).unwrap();
    let rows: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let row = |step: u64| {
        rows.iter()
            .find(|r| r["step"].as_u64() == Some(step))
            .unwrap_or_else(|| panic!("no row at step {step}"))
    };
    let has = |step: u64, key: &str| {
        let v = &row(step)[key];
        assert!(
            v.is_null() || v.as_f64().unwrap().is_finite(),
            "{key} at {step}: {v}"
        );
        !v.is_null()
    };
    // Run steps 0–200 and 400–600 are agent phases, 200–400 an attacker phase; the agent
    // updates from its step 100.
    for step in [200, 500] {
        for key in [
            "agent/sac/critic_loss",
            "agent/sac/temp",
            "agent/train/episode_return",
        ] {
            assert!(has(step, key), "no {key} at step {step}");
        }
        assert!(!has(step, "sac/critic_loss"), "π_θ's losses at step {step}");
    }
    // π_θ's updates start at attacker step 110 (run step 310).
    assert!(has(400, "sac/critic_loss"), "no π_θ losses at step 400");
    assert!(
        !has(400, "agent/sac/critic_loss"),
        "agent losses at step 400"
    );
}

/// `attack.teacher_wait = true` with a `file:` teacher: the attacker phases' feedback rounds
/// list their queries and wait for the labels file (here until the 1 s timeout answers skip).
#[test]
fn a_file_teacher_waits_for_labels_in_the_attacker_phases() {
    let dir = tempfile::tempdir().unwrap();
    let (run, labels) = (dir.path().join("run"), dir.path().join("labels.jsonl"));
    std::fs::write(&labels, "").unwrap();
    let teacher = format!("attack.teacher=\"file:{}\"", labels.display());
    let out = robust(
        &run,
        "battle",
        &[
            &teacher,
            "attack.teacher_wait=true",
            "attack.teacher_wait_timeout_s=1",
        ],
    )
    .output()
    .unwrap();
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("unanswered, answered skip"), "{err}");
    let pending = std::fs::read_to_string(dir.path().join("labels.jsonl.pending.jsonl")).unwrap();
    assert!(pending.lines().count() > 0, "no pending queries listed");
    assert_eq!(summary(&run)["labels_used"], 0);
}
