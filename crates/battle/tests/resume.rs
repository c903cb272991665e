//! `battle attack --resume`: a run stopped at a random step (or SIGKILLed at a random moment) and
//! resumed from its checkpoint ends with the metrics, plots, saved models and summary of an
//! uninterrupted run, byte for byte (but `wall_s`); a finished run, a missing or corrupt
//! checkpoint and conflicting flags are handled with clear messages.

mod common;

use std::hash::{BuildHasher, RandomState};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const STEPS: u64 = 1600;
/// The exit status of `BATTLE_TEST_EXIT_AT_STEP` (battle::attack::TEST_EXIT_STATUS).
const TEST_EXIT: i32 = 86;
/// The exit status of a run stopped by a signal (battle::interrupt::INTERRUPTED_STATUS).
const INTERRUPTED: i32 = 75;

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A random number (another one each call and each test process), reported in the messages.
fn random(below: u64) -> u64 {
    RandomState::new().hash_one(Instant::now()) % below
}

/// `battle attack` at a tiny size: two feedback rounds, BATTLE's inner and outer updates, PPO
/// rollouts of 256 steps, an evaluation at 1000, checkpoints every 300 steps (inside the
/// 500-step episodes and the rollouts), telemetry rows every 200 (windows open at checkpoints).
fn attack(victim: &Path, out: &Path, method: &str) -> Command {
    let sets = common::TINY_SETS.iter().chain(&[
        "sa_rl.ppo.num_steps=256",
        "pa_ad.ppo.num_steps=256",
        "checkpoint.every=300",
        "telemetry.every=200",
    ]);
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["attack", "--task", "drawer-open", "--feedback", "20"])
        .args(["--steps", &STEPS.to_string(), "--method", method])
        .arg("--victim")
        .arg(victim)
        .arg("--out")
        .arg(out);
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd.env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .env_remove("BATTLE_TEST_RAISE");
    cmd
}

fn resume(dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["attack", "--resume"])
        .arg(dir)
        .env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .env_remove("BATTLE_TEST_RAISE")
        .output()
        .unwrap()
}

fn ok(out: Output, what: &str) -> Output {
    assert!(out.status.success(), "{what}: stderr: {}", stderr(&out));
    out
}

fn assert_same_run(expected: &Path, got: &Path, what: &str) {
    common::assert_same_run(expected, got, what, common::Allowed::default());
}

/// A temporary dir with a tiny drawer-open victim and an uninterrupted run of `method` in
/// `full/`: (dir, victim, full).
fn victim_and_full_run(method: &str) -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim");
    common::tiny_victim(&victim, "drawer-open");
    let full = dir.path().join("full");
    ok(attack(&victim, &full, method).output().unwrap(), "full run");
    (dir, victim, full)
}

/// An uninterrupted run, then one exited at a random step and resumed (twice for `twice`).
fn exit_and_resume_matches_an_uninterrupted_run(method: &str, twice: bool) {
    let (dir, victim, full) = victim_and_full_run(method);
    let cut = dir.path().join("cut");
    let first = 1 + random(STEPS - 1);
    let second = first + 1 + random(STEPS - first);
    let what = format!(
        "{method}, exit at {first}{}",
        if twice {
            format!(" and {second}")
        } else {
            String::new()
        }
    );
    let r = attack(&victim, &cut, method)
        .env("BATTLE_TEST_EXIT_AT_STEP", first.to_string())
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{what}: {}", stderr(&r));
    assert!(!cut.join("summary.json").exists());
    if twice && second < STEPS {
        let mut again = Command::new(env!("CARGO_BIN_EXE_battle"));
        let r = again
            .args(["attack", "--resume"])
            .arg(&cut)
            .env("BATTLE_TEST_EXIT_AT_STEP", second.to_string())
            .output()
            .unwrap();
        assert_eq!(r.status.code(), Some(TEST_EXIT), "{what}: {}", stderr(&r));
    }
    let r = ok(resume(&cut), &what);
    let checkpointed = first >= 300 || (twice && (300..STEPS).contains(&second));
    let expected = if checkpointed {
        "resuming from step"
    } else {
        "starting from step 0"
    };
    assert!(stderr(&r).contains(expected), "{what}: {}", stderr(&r));
    assert!(
        String::from_utf8_lossy(&r.stdout).starts_with("battle attack: task=drawer-open"),
        "{what}"
    );
    assert_same_run(&full, &cut, &what);
}

#[test]
fn battle_resumed_after_an_exit_at_a_random_step_matches_an_uninterrupted_run() {
    exit_and_resume_matches_an_uninterrupted_run("battle", true);
}

#[test]
fn sa_rl_resumed_after_an_exit_at_a_random_step_matches_an_uninterrupted_run() {
    exit_and_resume_matches_an_uninterrupted_run("sa-rl", false);
}

#[test]
fn pa_ad_resumed_after_an_exit_at_a_random_step_matches_an_uninterrupted_run() {
    exit_and_resume_matches_an_uninterrupted_run("pa-ad", false);
}

#[test]
fn random_resumed_after_an_exit_at_a_random_step_matches_an_uninterrupted_run() {
    exit_and_resume_matches_an_uninterrupted_run("random", false);
}

/// The cloned drawer-open victim users attack (3×256, 39-D observations).
fn shipped_victim() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/victims-cloned/drawer-open")
}

/// With a shipped victim, a run stopped right after each of its checkpoints (steps 300 … 1500,
/// inside and at the end of the 500-step episodes) and resumed matches the uninterrupted run.
fn resume_at_every_checkpoint_with_the_shipped_victim(method: &str) {
    let dir = tempfile::tempdir().unwrap();
    let victim = shipped_victim();
    let full = dir.path().join("full");
    ok(attack(&victim, &full, method).output().unwrap(), "full run");
    for k in (300..STEPS).step_by(300) {
        let cut = dir.path().join(format!("cut-{k}"));
        let r = attack(&victim, &cut, method)
            .env("BATTLE_TEST_EXIT_AT_STEP", k.to_string())
            .output()
            .unwrap();
        let what = format!("{method}, shipped victim, exit after the checkpoint at {k}");
        assert_eq!(r.status.code(), Some(TEST_EXIT), "{what}: {}", stderr(&r));
        let r = ok(resume(&cut), &what);
        assert!(
            stderr(&r).contains(&format!("resuming from step {k}")),
            "{what}: {}",
            stderr(&r)
        );
        assert_same_run(&full, &cut, &what);
    }
}

#[test]
fn battle_resumed_at_every_checkpoint_with_a_shipped_victim_matches_an_uninterrupted_run() {
    resume_at_every_checkpoint_with_the_shipped_victim("battle");
}

#[test]
fn pa_ad_resumed_at_every_checkpoint_with_a_shipped_victim_matches_an_uninterrupted_run() {
    resume_at_every_checkpoint_with_the_shipped_victim("pa-ad");
}

#[test]
fn sa_rl_resumed_at_every_checkpoint_with_a_shipped_victim_matches_an_uninterrupted_run() {
    resume_at_every_checkpoint_with_the_shipped_victim("sa-rl");
}

#[test]
fn a_sigkill_at_a_random_moment_then_resume_matches_an_uninterrupted_run() {
    sigkill_then_resume(None, "sa-rl");
}

#[test]
fn a_sigkill_with_a_shipped_victim_then_resume_matches_an_uninterrupted_run() {
    sigkill_then_resume(Some(shipped_victim()), "battle");
}

/// A run SIGKILLed at a random moment (`victim`: a tiny one when `None`), then resumed.
fn sigkill_then_resume(victim: Option<PathBuf>, method: &str) {
    let dir = tempfile::tempdir().unwrap();
    let victim = victim.unwrap_or_else(|| {
        let v = dir.path().join("victim");
        common::tiny_victim(&v, "drawer-open");
        v
    });
    let full = dir.path().join("full");
    let t0 = Instant::now();
    ok(attack(&victim, &full, method).output().unwrap(), "full run");
    let wall = t0.elapsed();
    let cut = dir.path().join("cut");
    let mut child = attack(&victim, &cut, method)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Once the run dir is set up, a random moment within the length of a whole run.
    while !cut.join("config.toml").exists() && child.try_wait().unwrap().is_none() {
        std::thread::sleep(Duration::from_millis(2));
    }
    let delay = wall.mul_f64(random(1000) as f64 / 1000.0);
    std::thread::sleep(delay);
    let killed = child.try_wait().unwrap().is_none();
    child.kill().unwrap(); // SIGKILL: no cleanup of any kind
    child.wait().unwrap();
    let what = format!("{method}: SIGKILL after {delay:?} (still running: {killed})");
    ok(resume(&cut), &what);
    assert_same_run(&full, &cut, &what);
}

/// A signal raised at a random step (any step: not only where `checkpoint.every` falls) stops
/// the run there with its checkpoint written and exit status 75; the resumed run continues from
/// that very step to the uninterrupted run's result.
fn signal_at_a_random_step_then_resume(method: &str, signal: &str) {
    let (dir, victim, full) = victim_and_full_run(method);
    let cut = dir.path().join("cut");
    let k = 1 + random(STEPS - 1);
    let what = format!("{method}: SIG{signal} at step {k}");
    let r = attack(&victim, &cut, method)
        .env("BATTLE_TEST_RAISE", format!("{signal}@{k}"))
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(INTERRUPTED), "{what}: {}", stderr(&r));
    let message = format!("stopped by SIG{signal} at step {k}; checkpoint written");
    assert!(stderr(&r).contains(&message), "{what}: {}", stderr(&r));
    assert!(cut.join("checkpoint.safetensors").is_file(), "{what}");
    assert!(!cut.join("summary.json").exists(), "{what}");
    let r = ok(resume(&cut), &what);
    let from = format!("resuming from step {k}");
    assert!(stderr(&r).contains(&from), "{what}: {}", stderr(&r));
    assert_same_run(&full, &cut, &what);
}

#[test]
fn battle_stopped_by_sigterm_at_a_random_step_resumes_to_the_uninterrupted_run() {
    signal_at_a_random_step_then_resume("battle", "TERM");
}

#[test]
fn pa_ad_stopped_by_sigusr1_at_a_random_step_resumes_to_the_uninterrupted_run() {
    signal_at_a_random_step_then_resume("pa-ad", "USR1");
}

/// A SIGTERM from another process at a random moment: the run stops at its next piece with
/// status 75 (or, if it was already past its last step, finishes), and resuming it gives the
/// uninterrupted run.
#[test]
fn an_external_sigterm_at_a_random_moment_then_resume_matches_an_uninterrupted_run() {
    external_sigterm_then_resume(random(800) as f64 / 1000.0);
}

/// The same with the SIGTERM sent the moment the run dir's `config.toml` appears, before the loop
/// starts: the handlers are installed before anything is written, so it still stops at a checkpoint.
#[test]
fn a_sigterm_as_the_run_dir_appears_then_resume_matches_an_uninterrupted_run() {
    external_sigterm_then_resume(0.0);
}

/// Sends SIGTERM `fraction` of an uninterrupted run's wall time after its `config.toml` appears.
fn external_sigterm_then_resume(fraction: f64) {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim");
    common::tiny_victim(&victim, "drawer-open");
    let full = dir.path().join("full");
    let t0 = Instant::now();
    ok(
        attack(&victim, &full, "sa-rl").output().unwrap(),
        "full run",
    );
    let wall = t0.elapsed();
    let cut = dir.path().join("cut");
    let child = attack(&victim, &cut, "sa-rl")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    while !cut.join("config.toml").exists() {
        std::thread::sleep(Duration::from_millis(2));
    }
    let delay = wall.mul_f64(fraction);
    std::thread::sleep(delay);
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let r = child.wait_with_output().unwrap();
    let what = format!("SIGTERM after {delay:?} (sent: {})", kill.success());
    match r.status.code() {
        Some(INTERRUPTED) => {
            assert!(
                stderr(&r).contains("stopped by SIGTERM"),
                "{what}: {}",
                stderr(&r)
            );
            ok(resume(&cut), &what);
        }
        Some(0) => assert!(cut.join("summary.json").is_file(), "{what}"),
        other => panic!("{what}: exit status {other:?}: {}", stderr(&r)),
    }
    assert_same_run(&full, &cut, &what);
}

#[test]
fn finished_corrupt_and_missing_checkpoints_and_conflicting_flags() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim");
    common::tiny_victim(&victim, "drawer-open");
    let full = dir.path().join("full");
    ok(
        attack(&victim, &full, "battle").output().unwrap(),
        "full run",
    );
    // A finished run: nothing to do, said so, exit 0, nothing touched.
    let summary = std::fs::read(full.join("summary.json")).unwrap();
    let r = ok(resume(&full), "finished");
    assert!(
        stderr(&r).contains("holds a finished run"),
        "{}",
        stderr(&r)
    );
    assert_eq!(std::fs::read(full.join("summary.json")).unwrap(), summary);
    // A corrupt checkpoint: an error naming the file, nothing finished.
    let cut = dir.path().join("cut");
    let r = attack(&victim, &cut, "battle")
        .env("BATTLE_TEST_EXIT_AT_STEP", "700")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{}", stderr(&r));
    let checkpoint = cut.join("checkpoint.safetensors");
    let good = std::fs::read(&checkpoint).unwrap();
    let mut bad = good.clone();
    let at = bad.len() - 100;
    bad[at] ^= 0x40;
    std::fs::write(&checkpoint, &bad).unwrap();
    let r = resume(&cut);
    assert_eq!(r.status.code(), Some(1), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("checkpoint.safetensors") && stderr(&r).contains("checksum"),
        "{}",
        stderr(&r)
    );
    assert!(!cut.join("summary.json").exists());
    std::fs::write(&checkpoint, &good[..good.len() / 3]).unwrap();
    let r = resume(&cut);
    assert_eq!(r.status.code(), Some(1), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("checkpoint.safetensors"),
        "{}",
        stderr(&r)
    );
    // No checkpoint at all: from step 0, to the same result.
    std::fs::remove_file(&checkpoint).unwrap();
    let r = ok(resume(&cut), "no checkpoint");
    assert!(
        stderr(&r).contains("starting from step 0"),
        "{}",
        stderr(&r)
    );
    assert_same_run(&full, &cut, "no checkpoint");
    // A fresh run into a dir holding a stale checkpoint removes it first.
    let stale = dir.path().join("stale");
    let r = attack(&victim, &stale, "random")
        .env("BATTLE_TEST_EXIT_AT_STEP", "400")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{}", stderr(&r));
    assert!(stale.join("checkpoint.safetensors").exists());
    let r = attack(&victim, &stale, "battle")
        .env("BATTLE_TEST_EXIT_AT_STEP", "100")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{}", stderr(&r));
    assert!(!stale.join("checkpoint.safetensors").exists());
    // --resume takes no other flag; a dir that is not a run dir is refused.
    let r = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["attack", "--resume"])
        .arg(&cut)
        .args(["--seed", "3"])
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("'--resume <RUN_DIR>' cannot be used with '--seed <N>'"),
        "{}",
        stderr(&r)
    );
    let r = resume(&victim.join("nope"));
    assert_eq!(r.status.code(), Some(1));
    assert!(stderr(&r).contains("no such run dir"), "{}", stderr(&r));
    let r = resume(&victim); // a finished train-victim run
    assert_eq!(r.status.code(), Some(1));
    assert!(
        stderr(&r).contains("parsing the attack run's config"),
        "{}",
        stderr(&r)
    );
    let r = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["attack", "--method", "battle"])
        .output()
        .unwrap();
    assert_eq!(
        r.status.code(),
        Some(2),
        "without --resume, --out is required"
    );
    assert!(stderr(&r).contains("--out <RUN_DIR>"), "{}", stderr(&r));
}

/// A run started with a relative `--victim` stores it absolute, so it resumes from another
/// working directory.
#[test]
fn a_relative_victim_path_resumes_from_another_directory() {
    let dir = tempfile::tempdir().unwrap();
    common::tiny_victim(&dir.path().join("victim"), "drawer-open");
    let cut = dir.path().join("cut");
    let r = attack(Path::new("victim"), &cut, "sa-rl")
        .current_dir(dir.path())
        .env("BATTLE_TEST_EXIT_AT_STEP", "400")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(TEST_EXIT), "{}", stderr(&r));
    let config = std::fs::read_to_string(cut.join("config.toml")).unwrap();
    let stored = format!(
        "victim = {:?}",
        dir.path().join("victim").display().to_string()
    );
    assert!(config.contains(&stored), "{stored} not in:\n{config}");
    let elsewhere = tempfile::tempdir().unwrap();
    let r = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["attack", "--resume"])
        .arg(&cut)
        .current_dir(elsewhere.path())
        .env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .output()
        .unwrap();
    let r = ok(r, "resume from another directory");
    assert!(
        stderr(&r).contains("resuming from step 300"),
        "{}",
        stderr(&r)
    );
    assert!(cut.join("summary.json").is_file());
}
