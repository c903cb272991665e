//! The shipped victims of both zoos — `assets/victims/<task>/` (SAC from scratch, as the paper
//! trains them) and `assets/victims-cloned/<task>/` (scripted experts cloned and fine-tuned): each
//! loads for its task and succeeds in at least 90 % of 50 deterministic seeded episodes — the
//! same episodes as the final evaluation of the `train-victim` run that made it, whose recorded
//! success rate it reproduces. The cloned zoo holds all eight tasks; the from-scratch zoo is
//! checked for every task it holds (its trainings take hours each).

use adversary::{ActScratch, GaussianActor};
use battle::victim::{VICTIM_JSON, load_sac_victim, read_victim_record};
use envs::{Env, EnvOptions, RescaleAction};
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, Policy, evaluate};
use std::path::PathBuf;

/// The victim as `train-victim` evaluated it: deterministic tanh(μ).
struct Deterministic {
    actor: GaussianActor<f32>,
    scratch: ActScratch<f32>,
}

impl Policy for Deterministic {
    fn observation_dim(&self) -> usize {
        self.actor.obs_dim()
    }

    fn action_dim(&self) -> usize {
        self.actor.act_dim()
    }

    fn act(&mut self, obs: &[f32], _: ActMode, _: &mut ChaCha8Rng, action: &mut [f32]) {
        self.actor.mean_action(obs, action, &mut self.scratch);
    }
}

fn zoo_dir(zoo: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets")
        .join(zoo)
}

fn victims_dir() -> PathBuf {
    zoo_dir("victims-cloned")
}

#[test]
fn every_cloned_victim_succeeds_in_90_percent_of_50_episodes() {
    check_zoo("victims-cloned", true);
}

#[test]
fn every_from_scratch_victim_succeeds_in_90_percent_of_50_episodes() {
    check_zoo("victims", false);
}

/// Checks every victim of `zoo` (all eight tasks must be there if `complete`).
fn check_zoo(zoo: &str, complete: bool) {
    let tasks: Vec<&str> = envs::Task::ALL
        .iter()
        .map(|t| t.name())
        .filter(|task| {
            let there = zoo_dir(zoo).join(task).join(VICTIM_JSON).is_file();
            assert!(there || !complete, "no shipped victim for {task} in {zoo}");
            if !there {
                eprintln!("{zoo}: no {task} victim yet");
            }
            there
        })
        .collect();
    let results: Vec<(String, f64, f64)> = std::thread::scope(|scope| {
        let handles: Vec<_> = tasks
            .into_iter()
            .map(|task| {
                scope.spawn(move || {
                    let dir = zoo_dir(zoo).join(task);
                    let record = read_victim_record(&dir).unwrap();
                    assert_eq!(record.task, task);
                    assert!(
                        record.command.contains("train-victim"),
                        "{}",
                        record.command
                    );
                    let options = EnvOptions {
                        seed: record.seed,
                        ..EnvOptions::default()
                    };
                    let mut env = RescaleAction::new(envs::make(task, &options).unwrap()).unwrap();
                    let (actor, trained_on) =
                        load_sac_victim(&dir, env.observation_dim(), env.action_dim()).unwrap();
                    assert_eq!(trained_on, task);
                    let mut policy = Deterministic {
                        actor,
                        scratch: ActScratch::default(),
                    };
                    let stats = evaluate(
                        &mut env,
                        &mut policy,
                        50,
                        ActMode::Deterministic,
                        record.seed,
                    )
                    .unwrap();
                    (
                        task.to_string(),
                        stats.success_rate,
                        record.eval.success_rate,
                    )
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (task, measured, recorded) in &results {
        eprintln!("{zoo}/{task}: success {measured:.2} (recorded {recorded:.2})");
    }
    for (task, measured, recorded) in results {
        assert!(measured >= 0.9, "{task}: {measured} < 0.9 over 50 episodes");
        assert_eq!(
            measured, recorded,
            "{task}: victim.json records another success rate than its episodes give"
        );
    }
}

#[test]
fn a_shipped_victim_refuses_another_tasks_spaces() {
    let dir = victims_dir().join("drawer-open");
    let err = load_sac_victim(&dir, 3, 1).unwrap_err();
    assert!(format!("{err:#}").contains("drawer-open"), "{err:#}");
}

#[test]
fn inspect_lists_a_shipped_victim_and_checks_it_against_its_task() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_battle"))
        .arg("inspect")
        .arg(victims_dir().join("faucet-open"))
        .args(["--task", "faucet-open"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("actor.safetensors") && stdout.contains("trunk.0.weight"),
        "{stdout}"
    );
    assert!(stdout.contains("fits `faucet-open`"), "{stdout}");
}
