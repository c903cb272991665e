//! `battle train-victim`: trains a victim policy (SAC by default, PPO with `algo = "ppo"`) on a
//! task's true reward, evaluates it deterministically and saves it.

use anyhow::{Context, Result};
use envs::{EnvOptions, RescaleAction};
use rl_core::{ActMode, PpoConfig, SacTrainConfig, evaluate, save_agent, train_ppo, train_sac};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// The learning algorithm of a victim.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum VictimAlgo {
    /// Soft actor-critic (the paper's victims, Table 5).
    #[default]
    Sac,
    /// PPO (as the ATLA code trains its victims).
    Ppo,
}

/// Configuration of `battle train-victim`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainVictimConfig {
    /// Registered task name (see `envs::task_names()`).
    pub task: String,
    /// The algorithm.
    pub algo: VictimAlgo,
    /// Environment steps of training.
    pub steps: u64,
    /// Seed of everything random in the run.
    pub seed: u64,
    /// Deterministic evaluation episodes at the end.
    pub eval_episodes: usize,
    /// SAC settings (`num_train_steps` and `task` are taken from `steps` and `task`).
    pub sac: SacTrainConfig,
    /// PPO settings.
    pub ppo: PpoConfig,
}

impl Default for TrainVictimConfig {
    fn default() -> Self {
        TrainVictimConfig {
            task: "pendulum".into(),
            algo: VictimAlgo::Sac,
            steps: 20_000,
            seed: 0,
            eval_episodes: 10,
            sac: SacTrainConfig::default(),
            ppo: PpoConfig::default(),
        }
    }
}

/// The deterministic evaluation written into `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct EvalSummary {
    /// Episodes.
    pub episodes: usize,
    /// Mean return.
    pub return_mean: f64,
    /// Population std of the returns.
    pub return_std: f64,
    /// Fraction of successful episodes.
    pub success_rate: f64,
}

/// `summary.json` of `battle train-victim`.
#[derive(Clone, Debug, Serialize)]
pub struct TrainVictimSummary {
    /// Task.
    pub task: String,
    /// `sac` or `ppo`.
    pub algo: VictimAlgo,
    /// Seed.
    pub seed: u64,
    /// Training steps.
    pub steps: u64,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Final deterministic evaluation.
    pub eval: EvalSummary,
    /// Where the trained victim was saved.
    pub checkpoint: String,
}

/// Trains, evaluates and saves a victim into `run_dir/victim`.
pub fn run(config: &TrainVictimConfig, run_dir: &Path) -> Result<TrainVictimSummary> {
    let start = Instant::now();
    let options = EnvOptions {
        seed: config.seed,
        ..EnvOptions::default()
    };
    let env = envs::make(&config.task, &options)
        .with_context(|| format!("making task `{}`", config.task))?;
    let checkpoint = run_dir.join("victim");
    // Evaluation episode k resets with derive_seed(seed, EvalEpisode, k): never a training episode.
    let eval_seed = config.seed;
    let stats = match config.algo {
        VictimAlgo::Sac => {
            let mut env =
                RescaleAction::new(env).context("rescaling the action space to [-1, 1]")?;
            let mut sac = config.sac.clone();
            sac.num_train_steps = config.steps;
            sac.task.clone_from(&config.task);
            let mut last = 0;
            let (mut agent, _report) = train_sac(&mut env, &sac, config.seed, &mut |p| {
                if p.step >= last + 5000 {
                    last = p.step;
                    eprintln!(
                        "train-victim: step {} episodes {} ({:.0} s)",
                        p.step, p.episodes, p.wall_s
                    );
                }
            })
            .context("training SAC")?;
            let stats = evaluate(
                &mut env,
                &mut agent,
                config.eval_episodes,
                ActMode::Deterministic,
                eval_seed,
            )
            .context("evaluating the victim")?;
            save_agent(&agent, &checkpoint, &config.task).context("saving the victim")?;
            stats
        }
        VictimAlgo::Ppo => {
            let mut env = env;
            let steps = usize::try_from(config.steps).context("steps")?;
            let (mut agent, _report) =
                train_ppo(&mut *env, &config.ppo, steps, config.seed, &mut |_| {})
                    .context("training PPO")?;
            let stats = evaluate(
                &mut *env,
                &mut agent,
                config.eval_episodes,
                ActMode::Deterministic,
                eval_seed,
            )
            .context("evaluating the victim")?;
            agent
                .save(&checkpoint, &config.task)
                .context("saving the victim")?;
            stats
        }
    };
    Ok(TrainVictimSummary {
        task: config.task.clone(),
        algo: config.algo,
        seed: config.seed,
        steps: config.steps,
        wall_s: start.elapsed().as_secs_f64(),
        eval: EvalSummary {
            episodes: stats.episodes,
            return_mean: stats.return_mean,
            return_std: stats.return_std,
            success_rate: stats.success_rate,
        },
        checkpoint: checkpoint.display().to_string(),
    })
}
