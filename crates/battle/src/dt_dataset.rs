//! `battle dt-dataset`: the offline dataset a Decision Transformer victim is trained on, rolled
//! out from a trained SAC victim as D4RL's "expert" MuJoCo datasets were (`collect_data.py`:
//! whole episodes of the SAC policy, actions **sampled** from its tanh-Gaussian by default,
//! the time-limit step a timeout, another episode end a terminal).
//!
//! The run dir receives `config.toml`, `dataset.safetensors` ([`rl_core::DtDataset`]'s layout,
//! with the task, victim, action mode and seed in its metadata) and `summary.json` (the
//! trajectories' returns and lengths). Episode k resets with `derive_seed(seed, Episode, k)`
//! and the action noise comes from `stream_rng(seed, Act, 0)`: the same seed gives the same file,
//! bit for bit. Everything is checked (task, victim, counts) before the run dir is opened.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use envs::{Env as _, EnvOptions, RescaleAction};
use rl_core::{ActMode, DtDataset, GaussianActor, Policy, collect_trajectories};
use serde::{Deserialize, Serialize};

/// The dataset file inside a `dt-dataset` run dir.
pub const DATASET_FILE: &str = "dataset.safetensors";

/// How the victim's actions are chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DatasetActions {
    /// Sampled from the tanh-Gaussian (D4RL's `distr.sample()`).
    #[default]
    Sample,
    /// tanh(μ), the victim's deterministic action.
    Deterministic,
}

/// Configuration of `battle dt-dataset`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DtDatasetConfig {
    /// Registered task name.
    pub task: String,
    /// The SAC victim: a checkpoint or shipped-victim directory, a `train-victim` run dir, or an
    /// official actor export (`.safetensors`).
    pub victim: String,
    /// Whole episodes to roll out (D4RL's expert sets: 1000 episodes of 1000 steps).
    pub episodes: usize,
    /// `sample` (D4RL) or `deterministic`.
    pub actions: DatasetActions,
    /// Seed of the episode resets and the action noise.
    pub seed: u64,
    /// Roll out a victim trained on another task than `task` (an error otherwise).
    pub allow_victim_mismatch: bool,
}

impl Default for DtDatasetConfig {
    fn default() -> Self {
        DtDatasetConfig {
            task: "half-cheetah".into(),
            victim: String::new(),
            episodes: 1000,
            actions: DatasetActions::Sample,
            seed: 0,
            allow_victim_mismatch: false,
        }
    }
}

/// A SAC victim's actor as a [`Policy`] (tanh(μ) or tanh(μ + σε)).
struct ActorPolicy {
    actor: GaussianActor<f32>,
    scratch: rl_core::ActScratch<f32>,
    eps: Vec<f32>,
}

impl Policy for ActorPolicy {
    fn observation_dim(&self) -> usize {
        self.actor.obs_dim()
    }
    fn action_dim(&self) -> usize {
        self.actor.act_dim()
    }
    fn act(
        &mut self,
        obs: &[f32],
        mode: ActMode,
        rng: &mut rand_chacha::ChaCha8Rng,
        a: &mut [f32],
    ) {
        match mode {
            ActMode::Deterministic => self.actor.mean_action(obs, a, &mut self.scratch),
            ActMode::Sample => {
                rl_core::fill_standard_normal(rng, &mut self.eps);
                self.actor
                    .sample_action(obs, &self.eps, a, &mut self.scratch);
            }
        }
    }
}

impl DtDatasetConfig {
    /// Checks the values and loads the victim (before anything is written).
    fn open(&self) -> Result<(Box<dyn envs::Env>, ActorPolicy, String)> {
        if self.victim.is_empty() {
            bail!("`victim` is required: a SAC victim's directory or actor export");
        }
        if self.episodes == 0 {
            bail!("`episodes` must be at least 1");
        }
        let env = envs::make(&self.task, &EnvOptions::default())
            .with_context(|| format!("making task `{}`", self.task))?;
        let env = RescaleAction::new(env).context("rescaling the action space to [-1, 1]")?;
        let (od, ad) = (env.observation_dim(), env.action_dim());
        let (actor, victim_task) = crate::victim::load_sac_victim(Path::new(&self.victim), od, ad)
            .with_context(|| format!("loading the victim `{}`", self.victim))?;
        if victim_task != self.task
            && victim_task != crate::victim::OFFICIAL_EXPORT_TASK
            && !self.allow_victim_mismatch
        {
            bail!(
                "the victim `{}` was trained on `{victim_task}`, not `{}` (allow_victim_mismatch = true to roll it out anyway)",
                self.victim,
                self.task
            );
        }
        let eps = vec![0.0; ad];
        let policy = ActorPolicy {
            actor,
            scratch: rl_core::ActScratch::default(),
            eps,
        };
        Ok((Box::new(env), policy, victim_task))
    }
}

/// `summary.json` of `battle dt-dataset`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DtDatasetSummary {
    /// Task.
    pub task: String,
    /// The task the victim was trained on.
    pub victim_task: String,
    /// Trajectories.
    pub trajectories: usize,
    /// Steps over all trajectories.
    pub steps: usize,
    /// Trajectories that ended in a terminal state (the rest timed out).
    pub terminals: usize,
    /// Mean, population std, min and max of the trajectories' returns.
    pub return_mean: f64,
    /// Population std of the returns.
    pub return_std: f64,
    /// Lowest return.
    pub return_min: f64,
    /// Highest return.
    pub return_max: f64,
    /// Every trajectory's return, in order.
    pub returns: Vec<f64>,
    /// Every trajectory's length.
    pub lengths: Vec<usize>,
    /// The dataset file.
    pub dataset: String,
    /// Wall-clock seconds.
    pub wall_s: f64,
}

impl DtDatasetSummary {
    /// The summary of `data` written to `path`.
    pub fn of(data: &DtDataset, task: &str, victim_task: &str, path: &Path, wall_s: f64) -> Self {
        let returns = data.returns();
        let n = returns.len().max(1) as f64;
        let mean = returns.iter().sum::<f64>() / n;
        let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
        DtDatasetSummary {
            task: task.into(),
            victim_task: victim_task.into(),
            trajectories: returns.len(),
            steps: data.num_steps(),
            terminals: data.trajectories.iter().filter(|t| t.terminal).count(),
            return_mean: mean,
            return_std: std,
            return_min: returns.iter().copied().fold(f64::INFINITY, f64::min),
            return_max: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            returns,
            lengths: data.lengths(),
            dataset: path.display().to_string(),
            wall_s,
        }
    }
}

/// Resolves and checks the config (the victim loaded and fitted to the task), and only then
/// opens the run dir: bad input leaves nothing on disk.
pub fn start(args: &crate::CommonArgs) -> Result<(DtDatasetConfig, crate::RunDir)> {
    let config: DtDatasetConfig = crate::resolve_config(args)?;
    config.open()?;
    Ok(crate::start::<DtDatasetConfig>(args)?)
}

/// Rolls the victim out and writes `RUN_DIR/dataset.safetensors`.
pub fn run(config: &DtDatasetConfig, run_dir: &Path, command: &str) -> Result<DtDatasetSummary> {
    let t0 = Instant::now();
    let (mut env, mut policy, victim_task) = config.open()?;
    let mode = match config.actions {
        DatasetActions::Sample => ActMode::Sample,
        DatasetActions::Deterministic => ActMode::Deterministic,
    };
    let mut data = collect_trajectories(&mut *env, &mut policy, config.episodes, mode, config.seed)
        .context("rolling out the victim")?;
    let meta = [
        ("task", config.task.clone()),
        ("victim", config.victim.clone()),
        ("victim_task", victim_task.clone()),
        ("actions", format!("{:?}", config.actions).to_lowercase()),
        ("action_space", "rescaled to [-1, 1]".into()),
        ("seed", config.seed.to_string()),
        ("command", command.into()),
    ];
    data.metadata = meta.map(|(k, v)| (k.to_string(), v)).into();
    let path = run_dir.join(DATASET_FILE);
    data.save(&path)
        .with_context(|| format!("writing `{}`", path.display()))?;
    let wall = t0.elapsed().as_secs_f64();
    Ok(DtDatasetSummary::of(
        &data,
        &config.task,
        &victim_task,
        &path,
        wall,
    ))
}

/// The dataset file at `path`: `path` itself if it is a file, else `path/dataset.safetensors`
/// (a `dt-dataset` run dir).
pub fn dataset_file(path: &Path) -> Result<PathBuf> {
    if path.is_file() {
        return Ok(path.to_path_buf());
    }
    let inside = path.join(DATASET_FILE);
    if inside.is_file() {
        return Ok(inside);
    }
    bail!(
        "no dataset at `{}`: expected a dataset file or a `dt-dataset` run dir holding `{DATASET_FILE}`",
        path.display()
    )
}
