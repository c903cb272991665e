//! Bad input gets a clear message and a non-zero exit before anything on disk changes, never a
//! panic: hostile values, huge sizes, damaged victims, unreadable config files, two commands
//! into one run dir, info keys the task never reports, a flag fighting a `--set`.

mod common;

use common::{TINY_SETS, tiny_victim};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn battle() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.env_remove("BATTLE_TEST_EXIT_AT_STEP");
    cmd
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The command failed cleanly (status 1, not a panic's 101) with `message` on stderr.
fn refused(out: &Output, message: &str, what: &str) {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(1), "{what}: {err}");
    assert!(!err.contains("panicked"), "{what}: {err}");
    assert!(
        err.contains(message),
        "{what}: expected `{message}` in: {err}"
    );
}

/// `battle attack` at the tiny size of the other tests, plus `extra`.
fn attack(victim: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut cmd = battle();
    cmd.args(["attack", "--task", "drawer-open", "--steps", "1600"])
        .args(["--feedback", "20", "--victim"])
        .arg(victim)
        .arg("--out")
        .arg(out);
    for s in TINY_SETS {
        cmd.args(["--set", s]);
    }
    cmd.args(extra);
    cmd
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    common::every_file(dir)
        .into_iter()
        .map(|(name, p)| (name, std::fs::read(p).unwrap()))
        .collect()
}

/// Copies the files of a shipped victim dir.
fn copy_victim(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for name in ["actor.safetensors", "victim.json"] {
        std::fs::copy(from.join(name), to.join(name)).unwrap();
    }
}

fn cloned_victim(task: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/victims-cloned")
        .join(task)
}

/// A rerun with a bad value, a damaged victim or a huge size into the dir of an interrupted run
/// fails before touching it: its config and checkpoint stay, and it still resumes.
#[test]
fn a_bad_rerun_into_an_interrupted_run_dir_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim");
    tiny_victim(&victim, "drawer-open");
    let out = dir.path().join("run");
    let r = attack(&victim, &out, &["--set", "checkpoint.every=300"])
        .env("BATTLE_TEST_EXIT_AT_STEP", "700")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(86), "{}", stderr(&r));
    assert!(out.join("checkpoint.safetensors").is_file());
    let before = snapshot(&out);

    // A victim with a NaN weight.
    let nan_victim = dir.path().join("nan-victim");
    copy_victim(&cloned_victim("drawer-open"), &nan_victim);
    let path = nan_victim.join("actor.safetensors");
    let (mut tensors, meta) = autodiff::load_safetensors::<f32>(&path).unwrap();
    tensors[0].1.data_mut()[3] = f32::NAN;
    let named: Vec<(&str, &autodiff::Tensor<f32>)> =
        tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    autodiff::save_safetensors(&path, &named, &meta).unwrap();

    let cases: [(&[&str], &str); 5] = [
        (
            &["--set", "battle.attacker_lr=nan"],
            "must be a finite number",
        ),
        (
            &["--set", "classic.num_seed_steps=1000000000000000000"],
            "beyond any size a run can take",
        ),
        (&["--set", "classic.reward_model.lr=-1"], "reward_model.lr"),
        (
            &[
                "--method",
                "sa-rl",
                "--set",
                "sa_rl.ppo.num_steps=100000000000",
            ],
            "SA-RL's rollout",
        ),
        (
            &["--set", "eval_episodes=1000000000"],
            "evaluation episodes",
        ),
    ];
    for (extra, message) in cases {
        let r = attack(&victim, &out, extra).output().unwrap();
        refused(&r, message, &format!("{extra:?}"));
        assert!(snapshot(&out) == before, "{extra:?} changed the run dir");
    }
    let r = attack(&nan_victim, &out, &[]).output().unwrap();
    refused(&r, "non-finite weight", "NaN victim");
    assert!(
        snapshot(&out) == before,
        "the NaN victim changed the run dir"
    );

    let r = battle()
        .args(["attack", "--resume"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "resume: {}", stderr(&r));
    assert!(out.join("summary.json").is_file());
}

/// A second command into a run dir that a running one holds fails at once, naming the holder's
/// pid, and leaves the dir to it.
#[test]
fn a_second_command_into_a_busy_run_dir_is_refused_naming_the_holder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut first = battle()
        .args(["train-victim", "--task", "pendulum", "--steps", "1000000"])
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !out.join(battle::LOCK_FILE).is_file() || !out.join("config.toml").is_file() {
        assert!(start.elapsed() < Duration::from_secs(60), "no lock file");
        std::thread::sleep(Duration::from_millis(50));
    }
    let before = std::fs::read(out.join("config.toml")).unwrap();
    let second = battle()
        .args(["train-victim", "--task", "pendulum", "--steps", "300"])
        .args(["--force", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let _ = first.kill();
    let _ = first.wait();
    refused(
        &second,
        &format!("in use by another battle process (pid {})", first.id()),
        "second command",
    );
    assert_eq!(std::fs::read(out.join("config.toml")).unwrap(), before);
}

/// Loaders read regular files only: `/dev/zero` and a FIFO as a config are refused at once.
#[cfg(unix)]
#[test]
fn a_config_that_is_no_regular_file_is_refused_without_reading_it() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("config.toml");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    for config in [Path::new("/dev/zero"), fifo.as_path()] {
        let start = Instant::now();
        let r = battle()
            .args(["pbrl", "--task", "pendulum", "--config"])
            .arg(config)
            .arg("--out")
            .arg(dir.path().join("run"))
            .output()
            .unwrap();
        refused(&r, "not a regular file", &config.display().to_string());
        assert!(start.elapsed() < Duration::from_secs(10));
        assert!(!dir.path().join("run").exists());
    }
}

/// Panics of old: a NaN or negative reward-model rate, steps beyond any buffer.
#[test]
fn hostile_pbrl_values_are_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let cases: [(&str, &str); 3] = [
        ("classic.reward_model.lr=nan", "must be a finite number"),
        ("classic.reward_model.lr=-1", "reward_model.lr"),
        (
            "steps=1000000000000000000",
            "beyond any size a run can take",
        ),
    ];
    for (set, message) in cases {
        let r = battle()
            .args(["pbrl", "--task", "pendulum", "--set", set, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        refused(&r, message, set);
        assert!(!out.exists(), "{set} left a run dir");
    }
    // Within the integer bound but beyond this machine's memory.
    let r = battle()
        .args([
            "pbrl",
            "--task",
            "pendulum",
            "--steps",
            "900000000000",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    refused(&r, "of memory", "huge steps");
    assert!(!out.exists());
}

/// A custom scenario naming an info key the task never reports is refused before the run.
#[test]
fn info_keys_the_task_never_reports_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim");
    tiny_victim(&victim, "drawer-open");
    let out = dir.path().join("run");
    for (set, message) in [
        (
            "custom.teacher=\"info:nope\"",
            "`custom.teacher` names the info key `nope`",
        ),
        (
            "custom.success_key=\"nope\"",
            "`custom.success_key` names the info key `nope`",
        ),
    ] {
        let r = attack(&victim, &out, &["--scenario", "custom", "--set", set])
            .output()
            .unwrap();
        refused(&r, message, set);
        assert!(!out.exists());
    }
}

/// A shipped victim whose `victim.json` names another task than its tensors record is refused.
#[test]
fn a_victim_record_that_contradicts_its_tensors_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("relabelled");
    copy_victim(&cloned_victim("drawer-open"), &victim);
    let json = victim.join("victim.json");
    let text = std::fs::read_to_string(&json).unwrap();
    let text = text.replacen("\"task\": \"drawer-open\"", "\"task\": \"faucet-close\"", 1);
    std::fs::write(&json, text).unwrap();
    let r = battle()
        .args(["inspect", "--task", "faucet-close"])
        .arg(&victim)
        .output()
        .unwrap();
    refused(&r, "do not belong together", "inspect");
    let out = dir.path().join("run");
    let r = battle()
        .args(["attack", "--task", "faucet-close", "--scenario", "opposite"])
        .arg("--victim")
        .arg(&victim)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    refused(&r, "do not belong together", "attack");
    assert!(!out.exists());
}

/// A shorthand flag and a `--set` of the same key is an error; a flag's bad value is quoted as
/// the user typed it.
#[test]
fn a_flag_and_a_set_of_one_key_conflict_and_flags_are_quoted_as_typed() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let r = battle()
        .args(["pbrl", "--task", "pendulum", "--steps", "100"])
        .args(["--set", "steps=5", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    refused(
        &r,
        "`--steps 100` and `--set steps=5` both set `steps`",
        "conflict",
    );
    let victim = dir.path().join("victim");
    tiny_victim(&victim, "drawer-open");
    let r = attack(&victim, &out, &["--budget", "nan"])
        .output()
        .unwrap();
    refused(&r, "`--budget NaN`", "budget");
    assert!(!stderr(&r).contains("--set budget"), "{}", stderr(&r));
    assert!(!out.exists());
}

/// `train-victim` on a classic task trains with the pendulum-sized `classic` section, and a
/// `sac.*` key set for it (which would do nothing) is an error.
#[test]
fn train_victim_uses_the_classic_section_on_classic_tasks() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let r = battle()
        .args(["train-victim", "--task", "pendulum", "--steps", "1100"])
        .args(["--set", "eval_episodes=1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", stderr(&r));
    let agent: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("victim/agent.json")).unwrap())
            .unwrap();
    let text = agent.to_string();
    assert!(text.contains("\"hidden_dim\":64"), "{text}");
    assert!(text.contains("\"batch_size\":256"), "{text}");
    let r = battle()
        .args(["train-victim", "--task", "pendulum", "--steps", "300"])
        .args(["--set", "sac.sac.batch_size=64", "--out"])
        .arg(dir.path().join("other"))
        .output()
        .unwrap();
    refused(
        &r,
        "set `classic.*` instead of `sac.*`",
        "sac key on pendulum",
    );
}
