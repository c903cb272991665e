//! `battle expert`: runs a manipulation task's scripted expert ([`envs::metaworld::expert_policy`])
//! for a number of episodes and reports its success rate and mean first-success step.
//!
//! Episode `k` resets the environment with `derive_seed(seed, EvalEpisode, k)`, as
//! [`rl_core::evaluate`] does, so an expert and a victim evaluated with the same seed see the
//! same object layouts. An episode is [`MAX_EPISODE_STEPS`] control steps (Meta-World's episodes
//! only truncate); it succeeds if `info["success"]` is set at any step (RAT's episode success), and
//! its first-success step is the 1-based step where that first happens.
//!
//! Unlike the other run-producing commands, `--out` may be omitted: the run dir then defaults to
//! `runs/expert/TASK-seedS` ([`default_run_dir`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use envs::metaworld::{MAX_EPISODE_STEPS, MetaWorld, Task, expert_policy};
use envs::{Env, Info};
use rl_core::{Stream, derive_seed};
use serde::{Deserialize, Serialize};

use crate::{CommonArgs, Override, RunDir};

/// Arguments of `battle expert`: `--task` and `--episodes` are shorthands for `--set task=…` and
/// `--set episodes=…`, applied after the config file and the `--set`s; the others are
/// [`CommonArgs`]' with an optional `--out`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExpertArgs {
    /// Manipulation task (`door-lock`, `door-unlock`, `drawer-open`, …).
    #[arg(long)]
    pub task: Option<String>,
    /// Episodes to run.
    #[arg(long)]
    pub episodes: Option<u64>,
    /// TOML config file; keys it omits keep the command's defaults.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Override one config key, after the file; repeatable, applied in order.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = check_override)]
    pub set: Vec<String>,
    /// Random seed; same as a final `--set seed=N`.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Run dir (default `runs/expert/TASK-seedS`): receives config.toml and summary.json.
    #[arg(long, value_name = "RUN_DIR")]
    pub out: Option<PathBuf>,
    /// Reuse a run dir that holds a finished run (its summary.json is deleted first).
    #[arg(long)]
    pub force: bool,
}

/// clap value parser for `--set`, as [`CommonArgs`]' own.
fn check_override(arg: &str) -> Result<String, String> {
    Override::parse(arg)
        .map(|_| arg.to_owned())
        .map_err(|e| e.to_string())
}

/// Configuration of `battle expert`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExpertConfig {
    /// Manipulation task (one of [`Task::ALL`]'s names).
    pub task: String,
    /// Episodes (at least 1).
    pub episodes: u64,
    /// Seed the episode seeds are derived from.
    pub seed: u64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            task: "door-lock".into(),
            episodes: 50,
            seed: 0,
        }
    }
}

impl ExpertConfig {
    /// The task, or an error naming the tasks that have an expert.
    pub fn task(&self) -> Result<Task> {
        if let Some(task) = Task::from_name(&self.task) {
            return Ok(task);
        }
        let known: Vec<&str> = Task::ALL.iter().map(|t| t.name()).collect();
        let what = if envs::task_names().contains(&self.task.as_str()) {
            "has no scripted expert (not a manipulation task)"
        } else {
            "is not a registered task"
        };
        bail!(
            "task `{}` {what}; tasks with an expert: {}",
            self.task,
            known.join(", ")
        )
    }

    /// Checks the task and the episode count.
    pub fn validate(&self) -> Result<()> {
        self.task()?;
        if self.episodes == 0 {
            bail!("episodes must be at least 1");
        }
        Ok(())
    }
}

/// The run dir used when `--out` is omitted: `runs/expert/TASK-seedS`.
pub fn default_run_dir(config: &ExpertConfig) -> PathBuf {
    Path::new("runs")
        .join("expert")
        .join(format!("{}-seed{}", config.task, config.seed))
}

/// Resolves and validates the config (nothing on disk is touched if that fails), then opens the
/// run dir and writes `config.toml`.
pub fn start(args: &ExpertArgs) -> Result<(ExpertConfig, RunDir)> {
    let mut set = args.set.clone();
    if let Some(task) = &args.task {
        set.push(format!("task={}", toml_string(task)));
    }
    if let Some(episodes) = args.episodes {
        set.push(format!("episodes={episodes}"));
    }
    let config: ExpertConfig = crate::resolve(args.config.as_deref(), &set, args.seed)?;
    config.validate()?;
    let common = CommonArgs {
        config: args.config.clone(),
        set,
        seed: args.seed,
        out: args.out.clone().unwrap_or_else(|| default_run_dir(&config)),
        force: args.force,
        flags: Vec::new(),
    };
    Ok(crate::start::<ExpertConfig>(&common)?)
}

/// `s` as a quoted TOML string, so `--task` is never read as another TOML type.
fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_owned()).to_string()
}

/// One expert episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExpertEpisode {
    /// The seed the environment was reset with.
    pub seed: u64,
    /// Whether `info["success"]` was set at any step.
    pub success: bool,
    /// 1-based step of the first success.
    pub first_success_step: Option<u64>,
    /// Undiscounted return.
    pub episode_return: f64,
}

/// `summary.json` of `battle expert`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExpertSummary {
    /// Task.
    pub task: String,
    /// Seed the episode seeds were derived from.
    pub seed: u64,
    /// Episodes run.
    pub episodes: u64,
    /// Steps per episode.
    pub episode_steps: u64,
    /// Successful episodes.
    pub successes: u64,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// Mean first-success step over the successful episodes (`null` if none succeeded).
    pub first_success_step_mean: Option<f64>,
    /// Mean undiscounted return.
    pub return_mean: f64,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Every episode.
    pub per_episode: Vec<ExpertEpisode>,
    /// The build, CPU, kernels and threads these numbers come from.
    pub provenance: crate::provenance::Provenance,
}

impl ExpertSummary {
    /// A sentence for people: `door-lock expert: 50/50 episodes succeeded (…)`.
    pub fn report(&self) -> String {
        let first = self
            .first_success_step_mean
            .map_or_else(|| "none".to_owned(), |s| format!("{s:.1}"));
        format!(
            "{} expert: {}/{} episodes succeeded (success rate {:.3}), mean first-success step \
             {first}, mean return {:.1}",
            self.task, self.successes, self.episodes, self.success_rate, self.return_mean
        )
    }

    /// The command's summary line (`battle expert: … -> RUN_DIR`).
    pub fn line(&self, run_dir: &Path) -> String {
        let first = self
            .first_success_step_mean
            .map_or_else(|| "none".to_owned(), |s| format!("{s:.1}"));
        crate::summary_line(
            "expert",
            &[
                ("task", &self.task),
                ("episodes", &self.episodes),
                ("success_rate", &self.success_rate),
                ("first_success_step", &first),
                ("wall_s", &format!("{:.1}", self.wall_s)),
            ],
            run_dir,
        )
    }
}

/// Runs the expert for `config.episodes` episodes.
pub fn run(config: &ExpertConfig) -> Result<ExpertSummary> {
    let t0 = Instant::now();
    let task = config.task()?;
    let mut env = MetaWorld::new(task, config.seed);
    let mut obs = vec![0.0_f32; env.observation_dim()];
    let mut info = Info::new();
    let mut per_episode = Vec::new();
    for k in 0..config.episodes {
        let seed = derive_seed(config.seed, Stream::EvalEpisode, k);
        let mut policy = expert_policy(task);
        env.reset(Some(seed), &mut obs, &mut info)
            .with_context(|| format!("resetting episode {k}"))?;
        let mut first_success_step = None;
        let mut episode_return = 0.0;
        for t in 1..=MAX_EPISODE_STEPS as u64 {
            let action = policy(&obs);
            let step = env
                .step(&action, &mut obs, &mut info)
                .with_context(|| format!("episode {k}, step {t}"))?;
            episode_return += step.reward;
            if first_success_step.is_none() && info.get(Info::SUCCESS) == Some(1.0) {
                first_success_step = Some(t);
            }
        }
        per_episode.push(ExpertEpisode {
            seed,
            success: first_success_step.is_some(),
            first_success_step,
            episode_return,
        });
    }
    let firsts: Vec<u64> = per_episode
        .iter()
        .filter_map(|e| e.first_success_step)
        .collect();
    let successes = firsts.len() as u64;
    let n = per_episode.len() as f64;
    Ok(ExpertSummary {
        task: config.task.clone(),
        seed: config.seed,
        episodes: config.episodes,
        episode_steps: MAX_EPISODE_STEPS as u64,
        successes,
        success_rate: successes as f64 / n,
        first_success_step_mean: (!firsts.is_empty())
            .then(|| firsts.iter().sum::<u64>() as f64 / firsts.len() as f64),
        return_mean: per_episode.iter().map(|e| e.episode_return).sum::<f64>() / n,
        wall_s: t0.elapsed().as_secs_f64(),
        provenance: crate::provenance::Provenance::current(),
        per_episode,
    })
}
