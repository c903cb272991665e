//! `battle train-victim`: trains a victim policy (SAC by default, PPO with `algo = "ppo"`) on a
//! task's true reward, evaluates it deterministically and saves it. The SAC run (warm start,
//! selection of the best agent, resumable checkpoints) is `sac_run`'s, the PPO run (resumable
//! checkpoints) `ppo_run`'s.

mod ppo_run;
mod sac_run;

use ppo_run::train_ppo;
pub use sac_run::CHECKPOINT_DIR;
use sac_run::train_sac;

use anyhow::{Context, Result, bail};
use envs::{Env as _, EnvOptions, RescaleAction};
use rl_core::{
    ActMode, PpoConfig, SacTrainConfig, WarmStartConfig, WarmStartReport, evaluate, save_agent,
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
    /// Which SAC section a run uses: `auto` (Sawyer tasks → `sac`, the others → `classic`),
    /// `sawyer` or `classic`.
    pub preset: SacPreset,
    /// SAC settings of the Sawyer victims, the paper's Table 5 (`num_train_steps` and `task` are
    /// taken from `steps` and `task`).
    pub sac: SacTrainConfig,
    /// SAC settings of the classic tasks (pendulum-sized: 2×64, batch 256, lr 1e-3, 1000 seed
    /// steps; omitted keys keep these values, not Table 5's).
    pub classic: ClassicSac,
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
    /// Stop training once a selection evaluation reaches this success rate (0: train all
    /// `steps`); `steps` is then the longest the run may train.
    pub stop_at_success: f64,
    /// Write a resumable checkpoint into `RUN_DIR/checkpoint` every this many online SAC steps
    /// (PPO: at the first iteration boundary past each multiple; 0: never; a signal writes one
    /// anyway); `battle train-victim --resume RUN_DIR` continues from the last one, to the result
    /// of an uninterrupted run.
    pub checkpoint_every: u64,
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
            preset: SacPreset::Auto,
            sac: SacTrainConfig::default(),
            classic: ClassicSac::default(),
            expert_warm_start: false,
            warm_start: WarmStartConfig::default(),
            select_every: 0,
            select_episodes: 10,
            stop_at_success: 0.0,
            checkpoint_every: 0,
            ppo: PpoConfig::default(),
        }
    }
}

/// Which SAC section `train-victim` uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SacPreset {
    /// `sawyer` for the Sawyer (Meta-World) tasks, `classic` for the others.
    #[default]
    Auto,
    /// The `sac` section (Table 5).
    Sawyer,
    /// The `classic` section.
    Classic,
}

/// The `classic` section: a [`SacTrainConfig`] whose omitted keys come from
/// [`SacTrainConfig::pendulum`] (the settings rl-core's pendulum learning test uses).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(transparent)]
pub struct ClassicSac(pub SacTrainConfig);

impl Default for ClassicSac {
    fn default() -> Self {
        let mut c = SacTrainConfig::pendulum(20_000);
        // The run's `steps` sets the length; the buffer keeps every step up to 10^6.
        c.replay_buffer_capacity = 1_000_000;
        ClassicSac(c)
    }
}

impl<'de> Deserialize<'de> for ClassicSac {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        crate::intention::preset::overlay(ClassicSac::default().0, d).map(ClassicSac)
    }
}

impl TrainVictimConfig {
    /// The SAC section this run uses (`preset` resolved for `task`).
    pub fn sac_section(&self) -> &SacTrainConfig {
        let sawyer = envs::Task::from_name(&self.task).is_some();
        match self.preset {
            SacPreset::Sawyer => &self.sac,
            SacPreset::Classic => &self.classic.0,
            SacPreset::Auto if sawyer => &self.sac,
            SacPreset::Auto => &self.classic.0,
        }
    }

    /// Checks the values (before anything is written): the task, the counts, the SAC section
    /// and that the run fits this machine's memory.
    pub fn validate(&self) -> Result<()> {
        let env = envs::make(&self.task, &EnvOptions::default())
            .with_context(|| format!("making task `{}`", self.task))?;
        crate::resources::ensure_eval_episodes("eval_episodes", self.eval_episodes)?;
        crate::resources::ensure_eval_episodes("select_episodes", self.select_episodes)?;
        if self.eval_episodes == 0 {
            bail!("`eval_episodes` must be at least 1");
        }
        if self.select_every > 0 && self.select_episodes == 0 {
            bail!("`select_episodes` must be at least 1 when `select_every` > 0");
        }
        if !(0.0..=1.0).contains(&self.stop_at_success) {
            bail!(
                "`stop_at_success` = {}: must be in [0, 1]",
                self.stop_at_success
            );
        }
        if self.stop_at_success > 0.0 && self.select_every == 0 {
            bail!("`stop_at_success` needs the selection (`select_every` > 0)");
        }
        // A section the run does not use must keep its defaults: a change there would do nothing.
        let uses_sawyer = std::ptr::eq(self.sac_section(), &self.sac);
        if uses_sawyer && self.classic != ClassicSac::default() {
            bail!(
                "task `{}` trains with the `sac` section (preset `{:?}`): the `classic.*` keys set would have no effect",
                self.task,
                self.preset
            );
        }
        if !uses_sawyer && self.sac != SacTrainConfig::default() {
            bail!(
                "task `{}` trains with the `classic` section (preset `{:?}`): set `classic.*` instead of `sac.*`, or preset = \"sawyer\"",
                self.task,
                self.preset
            );
        }
        let (od, ad) = (env.observation_dim(), env.action_dim());
        match self.algo {
            VictimAlgo::Sac => {
                let mut sac = self.sac_section().clone();
                sac.num_train_steps = self.steps;
                sac.validate().context("checking the SAC settings")?;
                crate::resources::ensure_fits(&[(
                    "SAC's replay buffer and batches",
                    sac.memory_bytes(od, ad),
                )])?;
            }
            VictimAlgo::Ppo => {
                self.ppo.validate().context("checking the PPO settings")?;
                crate::resources::ensure_fits(&[(
                    "PPO's rollout and batches",
                    self.ppo.memory_bytes(od, ad),
                )])?;
            }
        }
        Ok(())
    }
}

/// Resolves and checks the config ([`TrainVictimConfig::validate`]), and only then opens the
/// run dir: bad input leaves nothing on disk.
pub fn start(args: &crate::CommonArgs) -> Result<(TrainVictimConfig, crate::RunDir)> {
    let config: TrainVictimConfig = crate::resolve_config(args)?;
    config.validate()?;
    Ok(crate::start::<TrainVictimConfig>(args)?)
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
    /// The build, CPU, kernels and threads these numbers come from.
    pub provenance: crate::provenance::Provenance,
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
/// `command`; see [`crate::victim::export_victim`]). With `resume`, the run (SAC or PPO)
/// continues from the checkpoint in `run_dir/checkpoint` (see
/// [`TrainVictimConfig::checkpoint_every`]) to the result an uninterrupted run gives, bit for bit.
pub fn run(
    config: &TrainVictimConfig,
    run_dir: &Path,
    command: &str,
    resume: bool,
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
    let wall_s;
    let stats = match config.algo {
        VictimAlgo::Sac => {
            let mut env =
                RescaleAction::new(env).context("rescaling the action space to [-1, 1]")?;
            let trained = train_sac(config, &options, &mut env, run_dir, resume, start, command)?;
            let mut agent = trained.agent;
            (warm_start, selected_step, selection) =
                (trained.warm_start, trained.selected_step, trained.selection);
            let stats = evaluate(
                &mut env,
                &mut agent,
                config.eval_episodes,
                ActMode::Deterministic,
                eval_seed,
            )
            .context("evaluating the victim")?;
            wall_s = trained.wall_before + start.elapsed().as_secs_f64();
            save_agent(&agent, &checkpoint, &config.task).context("saving the victim")?;
            let record = crate::victim::VictimRecord {
                format: crate::victim::VICTIM_FORMAT.into(),
                algo: "sac".into(),
                task: config.task.clone(),
                obs_dim: env.observation_dim(),
                act_dim: env.action_dim(),
                log_std_bounds: agent.config().log_std_bounds,
                updates: agent.updates(),
                command: trained.command.clone(),
                config: toml::to_string(config).context("serialising the config")?,
                seed: config.seed,
                steps: trained.steps,
                wall_s,
                eval: EvalSummary::of(&stats),
                warm_start: warm_start.clone(),
                selected_step,
                selection: selection.clone(),
                steerability: Vec::new(),
                provenance: Some(crate::provenance::Provenance::current()),
            };
            crate::victim::export_victim(&agent, &checkpoint, &record)?;
            stats
        }
        VictimAlgo::Ppo => {
            let mut env = env;
            let trained = train_ppo(config, &mut *env, run_dir, resume, start, command)?;
            let mut agent = trained.agent;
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
            wall_s = trained.wall_before + start.elapsed().as_secs_f64();
            stats
        }
    };
    Ok(TrainVictimSummary {
        task: config.task.clone(),
        algo: config.algo,
        seed: config.seed,
        steps: selection.last().map_or(config.steps, |r| r.step),
        wall_s,
        eval: EvalSummary::of(&stats),
        checkpoint: checkpoint.display().to_string(),
        warm_start,
        selected_step,
        selection,
        provenance: crate::provenance::Provenance::current(),
    })
}

/// Opens an interrupted `train-victim` run for [`run`] with `resume`: reads its `config.toml`.
/// `None`: the run is finished (it has a `summary.json`).
pub fn resume(dir: &Path) -> Result<Option<(TrainVictimConfig, crate::RunDir)>> {
    let Some(config) = crate::run::read_interrupted_run::<TrainVictimConfig>(dir, "train-victim")?
    else {
        return Ok(None);
    };
    config
        .validate()
        .with_context(|| format!("checking the config of `{}`", dir.display()))?;
    Ok(Some((config, crate::RunDir::create(dir, false)?)))
}
