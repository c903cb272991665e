//! `battle train-victim`: trains a victim policy (SAC by default, PPO with `algo = "ppo"`) on a
//! task's true reward, evaluates it deterministically and saves it.

use anyhow::{Context, Result, bail};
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
    /// (0: never); `battle train-victim --resume RUN_DIR` continues from the last one, to the
    /// result of an uninterrupted run.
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
/// `command`; see [`crate::victim::export_victim`]). With `resume`, a SAC run continues from the
/// checkpoint in `run_dir/checkpoint` (see [`TrainVictimConfig::checkpoint_every`]) to the result
/// an uninterrupted run gives, bit for bit.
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
    let mut wall_s = 0.0;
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
    if wall_s == 0.0 {
        wall_s = start.elapsed().as_secs_f64();
    }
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

/// The `format` tag of `train-victim.json`.
const STATE_FORMAT: &str = "battle train-victim state v1";
/// The checkpoint directory of a `train-victim` run (the SAC trainer's files, `best/`, and
/// `train-victim.json`, written last).
pub const CHECKPOINT_DIR: &str = "checkpoint";
/// The loop state of a `train-victim` run beside the trainer's (`checkpoint/train-victim.json`).
const STATE_JSON: &str = "train-victim.json";
/// The selection's best agent, inside the checkpoint.
const BEST_DIR: &str = "best";

/// What `train-victim` keeps between checkpoints, besides the SAC trainer.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct LoopState {
    format: String,
    /// Online steps of the trainer checkpoint this state belongs to.
    step: u64,
    /// The best selection score so far (success rate, then mean return).
    best: Option<(f64, f64)>,
    selected_step: Option<u64>,
    selection: Vec<SelectionRecord>,
    warm_start: Option<WarmStartReport>,
    /// Wall-clock seconds of the run up to the checkpoint.
    wall_s: f64,
    /// The command that started the run (a resumed run records it, not `--resume`).
    command: String,
}

/// A trained SAC victim, before its final evaluation.
struct Trained {
    agent: rl_core::SacAgent,
    warm_start: Option<WarmStartReport>,
    selected_step: Option<u64>,
    selection: Vec<SelectionRecord>,
    /// Online steps trained (fewer than `steps` after an early stop).
    steps: u64,
    /// Wall-clock seconds before this process (a resumed run's earlier part).
    wall_before: f64,
    /// The command that started the run.
    command: String,
}

/// Online SAC (after an optional expert warm start) with the selection of the best agent and
/// periodic checkpoints; with `resume`, from the run's checkpoint.
fn train_sac(
    config: &TrainVictimConfig,
    options: &EnvOptions,
    env: &mut dyn envs::Env,
    run_dir: &Path,
    resume: bool,
    start: Instant,
    command: &str,
) -> Result<Trained> {
    let ckpt = run_dir.join(CHECKPOINT_DIR);
    let state_path = ckpt.join(STATE_JSON);
    let saved: Option<LoopState> = if resume && state_path.is_file() {
        let bytes = autodiff::read_text_file(&state_path)
            .with_context(|| format!("reading `{}`", state_path.display()))?;
        let state: LoopState = serde_json::from_str(&bytes)
            .with_context(|| format!("parsing `{}`", state_path.display()))?;
        if state.format != STATE_FORMAT {
            bail!(
                "`{}`: format `{}`, expected `{STATE_FORMAT}`",
                state_path.display(),
                state.format
            );
        }
        Some(state)
    } else {
        None
    };
    let mut sac = config.sac_section().clone();
    sac.num_train_steps = config.steps;
    sac.task.clone_from(&config.task);
    sac.checkpoint_every = 0;
    if config.expert_warm_start {
        // The cloned policy collects the data from the first step (no uniform actions).
        sac.num_seed_steps = 0;
        sac.learning_starts = 1;
    }
    sac.resume_from = saved.as_ref().map(|_| ckpt.clone());
    let mut trainer = SacTrainer::open(&*env, &sac, config.seed).context(if saved.is_some() {
        "loading the SAC checkpoint"
    } else {
        "building SAC"
    })?;
    let best_dir = run_dir.join("selection-best");
    let command = saved.as_ref().map_or(command, |s| &s.command).to_owned();
    let (mut best, mut selected_step, mut selection, mut warm_start, wall_before) = match &saved {
        Some(s) => {
            if trainer.step() != s.step {
                bail!(
                    "`{}` belongs to step {}, the trainer's checkpoint to step {}: the checkpoint is damaged",
                    state_path.display(),
                    s.step,
                    trainer.step()
                );
            }
            if s.best.is_some() {
                copy_agent_files(&ckpt.join(BEST_DIR), &best_dir)
                    .context("restoring the selection's best agent")?;
            }
            eprintln!("train-victim: resuming from step {}", s.step);
            (
                s.best,
                s.selected_step,
                s.selection.clone(),
                s.warm_start.clone(),
                s.wall_s,
            )
        }
        None => (None, None, Vec::new(), None, 0.0),
    };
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
            .warm_start(env, &mut expert, &config.warm_start, &mut |r| {
                eprintln!(
                    "train-victim: warm start round {} success {:.2} return {:.1} bc_loss {:.4} labels {}",
                    r.round, r.success_rate, r.return_mean, r.bc_loss, r.labels
                );
            })
            .context("warm-starting SAC from the expert")?;
        warm_start = Some(report);
    }
    let mut last = trainer.step();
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
    // Selection episodes run on an env of their own, so the trainer's stays in step.
    let selection_env = envs::make(&config.task, options)
        .with_context(|| format!("making task `{}`", config.task))?;
    let mut selection_env =
        RescaleAction::new(selection_env).context("rescaling the action space to [-1, 1]")?;
    let exit_at: Option<u64> = std::env::var(crate::attack::TEST_EXIT_VAR)
        .ok()
        .and_then(|v| v.parse().ok());
    // The selection and checkpoint at the resumed step were done before the checkpoint.
    let mut done_here = saved.as_ref().map(|s| s.step);
    loop {
        let step = trainer.step();
        let mut stop = step >= config.steps;
        if done_here != Some(step) {
            if config.select_every > 0 && (step.is_multiple_of(config.select_every) || stop) {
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
                    "train-victim: step {step} selection success {:.2} return {:.1}{} ({:.0} s)",
                    s.success_rate,
                    s.return_mean,
                    if kept { " (kept)" } else { "" },
                    wall_before + start.elapsed().as_secs_f64()
                );
                selection.push(SelectionRecord {
                    step,
                    success_rate: s.success_rate,
                    return_mean: s.return_mean,
                });
                stop |= config.stop_at_success > 0.0 && s.success_rate >= config.stop_at_success;
            }
            if !stop && config.checkpoint_every > 0 && step.is_multiple_of(config.checkpoint_every)
            {
                trainer.save(&ckpt).context("writing the SAC checkpoint")?;
                if best.is_some() {
                    copy_agent_files(&best_dir, &ckpt.join(BEST_DIR))
                        .context("checkpointing the selection's best agent")?;
                }
                let state = LoopState {
                    format: STATE_FORMAT.into(),
                    step,
                    best,
                    selected_step,
                    selection: selection.clone(),
                    warm_start: warm_start.clone(),
                    wall_s: wall_before + start.elapsed().as_secs_f64(),
                    command: command.clone(),
                };
                let json = serde_json::to_vec_pretty(&state).context("serialising the state")?;
                crate::write_atomic_in(&ckpt, STATE_JSON, |w| w.write_all(&json))
                    .context("writing the train-victim checkpoint state")?;
                if exit_at.is_some_and(|k| step >= k) {
                    return Err(crate::step_loop::TestExit {
                        command: "train-victim",
                        step,
                    }
                    .into());
                }
            }
        }
        done_here = None;
        if stop {
            break;
        }
        let next = [config.select_every, config.checkpoint_every]
            .into_iter()
            .filter(|&k| k > 0)
            .map(|k| (step / k + 1) * k)
            .min()
            .unwrap_or(config.steps)
            .min(config.steps);
        trainer
            .run_until(env, next, &mut log)
            .context("training SAC")?;
    }
    let steps = trainer.step();
    let agent = if config.select_every == 0 {
        trainer.finish().0
    } else {
        let agent = rl_core::load_agent(&best_dir, env.observation_dim(), env.action_dim())
            .context("loading the selected agent")?;
        std::fs::remove_dir_all(&best_dir)
            .with_context(|| format!("removing `{}`", best_dir.display()))?;
        agent
    };
    Ok(Trained {
        agent,
        warm_start,
        selected_step,
        selection,
        steps,
        wall_before,
        command,
    })
}

/// Copies a saved agent's files (`save_agent`'s, flat) from `from` into `to`, each atomically
/// (written beside, then renamed).
fn copy_agent_files(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("creating `{}`", to.display()))?;
    let entries =
        std::fs::read_dir(from).with_context(|| format!("listing `{}`", from.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("listing `{}`", from.display()))?;
        if !entry.file_type()?.is_file() {
            continue;
        }
        let name = entry.file_name();
        let tmp = to.join(format!(".{}.copy.tmp", name.to_string_lossy()));
        std::fs::copy(entry.path(), &tmp)
            .with_context(|| format!("copying `{}`", entry.path().display()))?;
        std::fs::rename(&tmp, to.join(&name))
            .with_context(|| format!("renaming `{}`", tmp.display()))?;
    }
    Ok(())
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
