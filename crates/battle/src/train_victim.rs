//! `battle train-victim`: trains a victim policy (SAC by default, PPO with `algo = "ppo"`) on a
//! task's true reward, evaluates it deterministically and saves it.

use anyhow::{Context, Result};
use envs::{Env as _, EnvOptions, RescaleAction};
use rl_core::{
    ActMode, PpoConfig, SacTrainConfig, SacTrainer, Stream, WarmStartConfig, WarmStartReport,
    derive_seed, evaluate, save_agent, train_ppo,
};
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
    /// Warm-start SAC from the task's scripted expert (Sawyer tasks only): noisy demonstrations,
    /// DAgger rounds of behaviour cloning and a critic warm-up before online SAC, all stored in
    /// the replay buffer (see `rl_core::WarmStartConfig`). Uniform seed steps are skipped then.
    pub expert_warm_start: bool,
    /// The warm start's settings (used when `expert_warm_start`).
    pub warm_start: WarmStartConfig,
    /// Keep the best agent: every this many online SAC steps (and before the first), evaluate
    /// the agent deterministically over `select_episodes` episodes (seeds of their own, never the
    /// final evaluation's) and keep it if its success rate (then mean return) is at least the
    /// best so far; the kept agent is the victim. 0: the final agent is the victim.
    pub select_every: u64,
    /// Episodes of each selection evaluation.
    pub select_episodes: usize,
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
            expert_warm_start: false,
            warm_start: WarmStartConfig::default(),
            select_every: 0,
            select_episodes: 10,
            ppo: PpoConfig::default(),
        }
    }
}

/// The deterministic evaluation written into `summary.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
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

impl EvalSummary {
    /// The summary of `stats`.
    pub fn of(stats: &rl_core::EvalStats) -> Self {
        EvalSummary {
            episodes: stats.episodes,
            return_mean: stats.return_mean,
            return_std: stats.return_std,
            success_rate: stats.success_rate,
        }
    }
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
    /// The expert warm start, when it ran.
    pub warm_start: Option<WarmStartReport>,
    /// The online step of the agent kept by the selection (`select_every > 0`).
    pub selected_step: Option<u64>,
    /// Every selection evaluation.
    pub selection: Vec<SelectionRecord>,
}

/// One selection evaluation of `train-victim` (`select_every`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SelectionRecord {
    /// Online SAC steps done.
    pub step: u64,
    /// Success rate over `select_episodes` deterministic episodes.
    pub success_rate: f64,
    /// Their mean return.
    pub return_mean: f64,
}

/// Trains, evaluates and saves a victim into `run_dir/victim`: the full checkpoint (`agent.*`)
/// and, for SAC, the shipped form beside it (`actor.safetensors` + `victim.json`, recording
/// `command`; see [`crate::victim::export_victim`]).
pub fn run(
    config: &TrainVictimConfig,
    run_dir: &Path,
    command: &str,
) -> Result<TrainVictimSummary> {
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
    let mut warm_start = None;
    let mut selected_step = None;
    let mut selection = Vec::new();
    let stats = match config.algo {
        VictimAlgo::Sac => {
            let mut env =
                RescaleAction::new(env).context("rescaling the action space to [-1, 1]")?;
            let mut sac = config.sac.clone();
            sac.num_train_steps = config.steps;
            sac.task.clone_from(&config.task);
            if config.expert_warm_start {
                // The cloned policy collects the data from the first step (no uniform actions).
                sac.num_seed_steps = 0;
                sac.learning_starts = 1;
            }
            let mut trainer = SacTrainer::open(&env, &sac, config.seed).context("building SAC")?;
            if config.expert_warm_start && trainer.is_fresh() {
                let task = envs::Task::from_name(&config.task).with_context(|| {
                    format!(
                        "expert_warm_start needs a scripted expert: `{}` is not a Sawyer task",
                        config.task
                    )
                })?;
                let mut policy = envs::metaworld::expert_policy(task);
                let mut expert = |obs: &[f32]| policy(obs).to_vec();
                let report = trainer
                    .warm_start(&mut env, &mut expert, &config.warm_start, &mut |r| {
                        eprintln!(
                            "train-victim: warm start round {} success {:.2} return {:.1} bc_loss {:.4} labels {}",
                            r.round, r.success_rate, r.return_mean, r.bc_loss, r.labels
                        );
                    })
                    .context("warm-starting SAC from the expert")?;
                warm_start = Some(report);
            }
            let mut last = 0;
            let mut log = |p: &rl_core::TrainProgress| {
                if p.step >= last + 5000 {
                    last = p.step;
                    eprintln!(
                        "train-victim: step {} episodes {} ({:.0} s)",
                        p.step, p.episodes, p.wall_s
                    );
                }
                if let Some(e) = p.eval {
                    eprintln!(
                        "train-victim: step {} eval success {:.2} return {:.1}",
                        p.step, e.success_rate, e.return_mean
                    );
                }
            };
            let mut agent = if config.select_every == 0 {
                trainer
                    .run_until(&mut env, config.steps, &mut log)
                    .context("training SAC")?;
                trainer.finish().0
            } else {
                // Selection episodes run on an env of their own, so the trainer's stays in step.
                let selection_env = envs::make(&config.task, &options)
                    .with_context(|| format!("making task `{}`", config.task))?;
                let mut selection_env = RescaleAction::new(selection_env)
                    .context("rescaling the action space to [-1, 1]")?;
                let best_dir = run_dir.join("selection-best");
                let mut best: Option<(f64, f64)> = None;
                loop {
                    let step = trainer.step();
                    let s = evaluate(
                        &mut selection_env,
                        trainer.agent_mut(),
                        config.select_episodes,
                        ActMode::Deterministic,
                        derive_seed(config.seed, Stream::Demo, u64::MAX - step),
                    )
                    .context("evaluating for the selection")?;
                    let score = (s.success_rate, s.return_mean);
                    let kept = best.is_none_or(|b| score >= b);
                    if kept {
                        best = Some(score);
                        selected_step = Some(step);
                        save_agent(trainer.agent(), &best_dir, &config.task)
                            .context("saving the selected agent")?;
                    }
                    eprintln!(
                        "train-victim: step {step} selection success {:.2} return {:.1}{}",
                        s.success_rate,
                        s.return_mean,
                        if kept { " (kept)" } else { "" }
                    );
                    selection.push(SelectionRecord {
                        step,
                        success_rate: s.success_rate,
                        return_mean: s.return_mean,
                    });
                    if step >= config.steps {
                        break;
                    }
                    let next = (step + config.select_every).min(config.steps);
                    trainer
                        .run_until(&mut env, next, &mut log)
                        .context("training SAC")?;
                }
                let agent = rl_core::load_agent(&best_dir, env.observation_dim(), env.action_dim())
                    .context("loading the selected agent")?;
                std::fs::remove_dir_all(&best_dir)
                    .with_context(|| format!("removing `{}`", best_dir.display()))?;
                agent
            };
            let stats = evaluate(
                &mut env,
                &mut agent,
                config.eval_episodes,
                ActMode::Deterministic,
                eval_seed,
            )
            .context("evaluating the victim")?;
            save_agent(&agent, &checkpoint, &config.task).context("saving the victim")?;
            let record = crate::victim::VictimRecord {
                format: crate::victim::VICTIM_FORMAT.into(),
                algo: "sac".into(),
                task: config.task.clone(),
                obs_dim: env.observation_dim(),
                act_dim: env.action_dim(),
                log_std_bounds: agent.config().log_std_bounds,
                updates: agent.updates(),
                command: command.into(),
                config: toml::to_string(config).context("serialising the config")?,
                seed: config.seed,
                steps: config.steps,
                wall_s: start.elapsed().as_secs_f64(),
                eval: EvalSummary::of(&stats),
                warm_start: warm_start.clone(),
                selected_step,
                selection: selection.clone(),
            };
            crate::victim::export_victim(&agent, &checkpoint, &record)?;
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
        eval: EvalSummary::of(&stats),
        checkpoint: checkpoint.display().to_string(),
        warm_start,
        selected_step,
        selection,
    })
}
