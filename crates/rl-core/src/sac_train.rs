//! The SAC training loop of pytorch_sac's `train.py` (the victim's training in RAT Table 5), as a
//! steppable trainer — [`SacTrainer::open`] (fresh or resumed), [`SacTrainer::run_until`] a step,
//! [`SacTrainer::finish`] — with [`train_sac`] around it, resumable bit for bit. PEBBLE's loop
//! (`pbrl::Pebble`) has the same shape.
//!
//! Per step, in the official order: at an episode boundary evaluate (every `eval_frequency`
//! steps) and reset; choose the action (uniform for the first `num_seed_steps`, else a sample of
//! π); update once (from `learning_starts` on); step the environment; store the transition.
//!
//! Everything random derives from the run seed ([`crate::seeding`]): training episode k resets the
//! environment with `derive_seed(seed, Episode, k)`, so resuming needs no environment generator
//! state: the trainer re-resets the current episode and replays its stored actions
//! ([`OpenEpisode::replay`]).

use crate::checkpoint::{load_agent, read_json, save_agent, write_json_atomic};
use crate::error::{Result, RlError};
use crate::evaluate::{EvalStats, evaluate};
use crate::open_episode::OpenEpisode;
use crate::policy::{ActMode, Policy};
use crate::replay_buffer::{ReplayBatch, ReplayBuffer};
use crate::sac::{SacAgent, SacConfig, UpdateStats};
use crate::scalars::ScalarLog;
use crate::seeding::{RngState, Stream, derive_seed, stream_rng};
use envs::{Env, Info};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

mod warm_start;
pub use warm_start::{WarmStartConfig, WarmStartReport, WarmStartRound};

/// Check all parameters for NaN/∞ every this many updates (losses are checked every update).
const PARAM_CHECK_PERIOD: u64 = 1000;
/// The `format` tag of `trainer.json`.
const TRAINER_FORMAT: &str = "rl-core sac trainer v1";
/// File names inside a training checkpoint directory (besides the agent's files).
const TRAINER_JSON: &str = "trainer.json";
const REPLAY_TENSORS: &str = "replay.safetensors";
/// The online behaviour-cloning state of a warm-started run.
const WARM_START_TENSORS: &str = "warm_start.safetensors";

/// Settings of a SAC training run (pytorch_sac `config/train.yaml` names).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacTrainConfig {
    /// The agent's hyper-parameters.
    pub sac: SacConfig,
    /// Task name recorded in checkpoints (e.g. `pendulum`).
    pub task: String,
    /// Environment steps in total.
    pub num_train_steps: u64,
    /// Steps of uniformly random actions at the start.
    pub num_seed_steps: u64,
    /// The first step at which an update runs (one update per step from then on).
    pub learning_starts: u64,
    /// Replay capacity (pytorch_sac: `num_train_steps`, so it never wraps).
    pub replay_buffer_capacity: usize,
    /// Evaluate at the first episode boundary at or after every multiple of this many steps
    /// (0: never). With fixed-length episodes dividing it this is exactly pytorch_sac's
    /// `step % eval_frequency == 0` at an episode boundary.
    pub eval_frequency: u64,
    /// Deterministic evaluation episodes per evaluation.
    pub num_eval_episodes: usize,
    /// Write a training checkpoint into `checkpoint_dir` every this many steps (0: never).
    pub checkpoint_every: u64,
    /// Where [`train_sac`] writes checkpoints.
    pub checkpoint_dir: Option<PathBuf>,
    /// Resume [`train_sac`] from this training checkpoint instead of starting afresh.
    pub resume_from: Option<PathBuf>,
}

impl Default for SacTrainConfig {
    /// pytorch_sac `config/train.yaml`: 1e6 steps, 5000 seed steps, eval every 10 000 steps over
    /// 10 episodes, replay capacity 1e6; the victim's SAC config.
    fn default() -> Self {
        SacTrainConfig {
            sac: SacConfig::default(),
            task: String::new(),
            num_train_steps: 1_000_000,
            num_seed_steps: 5000,
            learning_starts: 5000,
            replay_buffer_capacity: 1_000_000,
            eval_frequency: 10_000,
            num_eval_episodes: 10,
            checkpoint_every: 0,
            checkpoint_dir: None,
            resume_from: None,
        }
    }
}

impl SacTrainConfig {
    /// Bytes the run's replay buffer and update workspaces take (see
    /// [`SacConfig::update_bytes`]).
    pub fn memory_bytes(&self, obs_dim: usize, act_dim: usize) -> u128 {
        ReplayBuffer::bytes_for(self.replay_buffer_capacity, obs_dim, act_dim)
            + self.sac.update_bytes(obs_dim, act_dim)
    }

    /// A pendulum-sized setting (rl-core's SAC learning test, which reaches ≥ −250 in 20 000
    /// steps): 2×64 ReLU networks, batch 256, lr 1e-3 for actor, critic and temperature, 1000
    /// uniform seed steps, updates from step 1000, a replay buffer that never wraps, no periodic
    /// evaluation; every other value as [`SacConfig::default`] (the victim's γ, τ, schedules).
    pub fn pendulum(num_train_steps: u64) -> Self {
        SacTrainConfig {
            sac: SacConfig {
                hidden_dim: 64,
                hidden_depth: 2,
                batch_size: 256,
                actor_lr: 1e-3,
                critic_lr: 1e-3,
                temp_lr: 1e-3,
                ..SacConfig::default()
            },
            task: "pendulum".into(),
            num_train_steps,
            num_seed_steps: 1000,
            learning_starts: 1000,
            replay_buffer_capacity: num_train_steps as usize,
            eval_frequency: 0,
            ..SacTrainConfig::default()
        }
    }

    /// Checks every value's domain (and the agent's config).
    pub fn validate(&self) -> Result<()> {
        self.sac.validate()?;
        if self.learning_starts == 0 {
            // The first update needs a stored transition (pytorch_sac updates from step ≥ 1).
            return Err(RlError::config("learning_starts", "must be at least 1"));
        }
        if self.eval_frequency > 0 && self.num_eval_episodes == 0 {
            return Err(RlError::config(
                "num_eval_episodes",
                "must be at least 1 when eval_frequency > 0",
            ));
        }
        if self.checkpoint_every > 0 && self.checkpoint_dir.is_none() {
            return Err(RlError::config(
                "checkpoint_dir",
                "checkpoint_every > 0 needs a directory",
            ));
        }
        Ok(())
    }
}

/// What the progress callback sees: after every finished training episode and every evaluation.
#[derive(Clone, Debug)]
pub struct TrainProgress<'a> {
    /// Environment steps so far.
    pub step: u64,
    /// Training episodes finished so far.
    pub episodes: u64,
    /// Return and length of the episode just finished (`None` for an evaluation report).
    pub episode: Option<(f64, u64)>,
    /// The latest update's losses, if any update ran.
    pub update: Option<UpdateStats>,
    /// The evaluation just run (`None` for an episode report).
    pub eval: Option<&'a EvalStats>,
    /// Seconds since this trainer was created or loaded.
    pub wall_s: f64,
}

/// One evaluation of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    /// The step it ran at.
    pub step: u64,
    /// Its results.
    pub stats: EvalStats,
}

/// Summary of a training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Environment steps taken.
    pub steps: u64,
    /// Training episodes finished.
    pub episodes: u64,
    /// SAC updates done.
    pub updates: u64,
    /// Every finished training episode's return, in order.
    pub episode_returns: Vec<f64>,
    /// Every evaluation, in order.
    pub evaluations: Vec<EvalRecord>,
    /// The latest update's losses.
    pub last_update: Option<UpdateStats>,
    /// Wall-clock seconds of the session(s) that produced it (not reproducible).
    pub wall_s: f64,
}

/// The loop's state besides the agent and the buffer (`trainer.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LoopState {
    format: String,
    seed: u64,
    config: SacTrainConfig,
    step: u64,
    /// Training episodes started (the current one has index `episodes_started − 1`).
    episodes_started: u64,
    /// The last step ended an episode (the next step resets).
    done: bool,
    episode_step: u64,
    episode_return: f64,
    /// The step from which the next evaluation is due.
    next_eval: u64,
    act_rng: RngState,
    sampler_rng: RngState,
    report: TrainReport,
    /// Transitions a warm start stored before step 0.
    #[serde(default)]
    warm_start_rows: u64,
    /// Whether `warm_start.safetensors` holds an online behaviour-cloning regulariser.
    #[serde(default)]
    online_bc: bool,
    /// The open window of [`SacTrainer::take_scalars`] ([`ScalarLog::rows`]).
    #[serde(default)]
    scalars: Vec<(String, u64, u64)>,
}

/// A resumable SAC training run: [`run_until`](Self::run_until) a step, [`save`](Self::save),
/// [`load`](Self::load), continue. The environment is passed to each call, not owned.
pub struct SacTrainer {
    config: SacTrainConfig,
    seed: u64,
    agent: SacAgent,
    buffer: ReplayBuffer,
    batch: ReplayBatch,
    act_rng: ChaCha8Rng,
    sampler_rng: ChaCha8Rng,
    step: u64,
    episodes_started: u64,
    done: bool,
    episode_step: u64,
    episode_return: f64,
    next_eval: u64,
    report: TrainReport,
    /// `obs` holds the environment's current observation (false after construction or loading).
    env_synced: bool,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<f32>,
    info: Info,
    started: Instant,
    wall_before: f64,
    /// Behaviour cloning between SAC updates, after a warm start that asked for it.
    regulariser: Option<Box<warm_start::Regulariser>>,
    /// Transitions the warm start stored in the replay buffer before step 0.
    warm_start_rows: u64,
    /// The updates' losses and the episodes' returns since the last [`take_scalars`](Self::take_scalars).
    scalars: ScalarLog,
}

impl SacTrainer {
    /// A fresh run on `env` (whose action space must be [-1, 1]^|A|: wrap it in
    /// [`envs::RescaleAction`]) seeded by `seed`.
    pub fn new(env: &dyn Env, config: SacTrainConfig, seed: u64) -> Result<SacTrainer> {
        config.validate()?;
        check_env(env)?;
        let (od, ad) = (env.observation_dim(), env.action_dim());
        let agent = SacAgent::new(od, ad, config.sac.clone(), seed)?;
        let buffer = ReplayBuffer::new(config.replay_buffer_capacity, od, ad)?;
        let report = TrainReport {
            steps: 0,
            episodes: 0,
            updates: 0,
            episode_returns: Vec::new(),
            evaluations: Vec::new(),
            last_update: None,
            wall_s: 0.0,
        };
        Ok(SacTrainer {
            batch: ReplayBatch::new(config.sac.batch_size, od, ad),
            next_eval: config.eval_frequency,
            config,
            seed,
            agent,
            buffer,
            act_rng: stream_rng(seed, Stream::Act, 0),
            sampler_rng: stream_rng(seed, Stream::Sampler, 0),
            step: 0,
            episodes_started: 0,
            done: true,
            episode_step: 0,
            episode_return: 0.0,
            report,
            env_synced: false,
            obs: vec![0.0; od],
            next_obs: vec![0.0; od],
            action: vec![0.0; ad],
            info: Info::new(),
            started: Instant::now(),
            wall_before: 0.0,
            regulariser: None,
            warm_start_rows: 0,
            scalars: ScalarLog::new(),
        })
    }

    /// A fresh run ([`new`](Self::new)), or, with `config.resume_from`, the run saved there
    /// ([`load`](Self::load)) with `num_train_steps`, `checkpoint_every` and `checkpoint_dir`
    /// taken from `config` (everything else comes from the checkpoint).
    pub fn open(env: &dyn Env, config: &SacTrainConfig, seed: u64) -> Result<SacTrainer> {
        config.validate()?;
        Ok(match &config.resume_from {
            Some(dir) => {
                let mut t = SacTrainer::load(dir, env)?;
                t.config.num_train_steps = config.num_train_steps;
                t.config.checkpoint_every = config.checkpoint_every;
                t.config.checkpoint_dir.clone_from(&config.checkpoint_dir);
                t
            }
            None => SacTrainer::new(env, config.clone(), seed)?,
        })
    }

    /// Whether the run has not started: no online step, no update and no warm start yet.
    pub fn is_fresh(&self) -> bool {
        self.step == 0 && self.agent.updates() == 0 && self.warm_start_rows == 0
    }

    /// Environment steps taken.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Whether the last step ended an episode (or none has started): the next step resets.
    pub fn episode_done(&self) -> bool {
        self.done
    }

    /// The agent.
    pub fn agent(&self) -> &SacAgent {
        &self.agent
    }

    /// The agent, mutable (for evaluating it as a [`Policy`]; changing its parameters changes
    /// the run).
    pub fn agent_mut(&mut self) -> &mut SacAgent {
        &mut self.agent
    }

    /// The means of the updates' losses (`sac/…`, as [`ScalarLog::record_sac`] names them) and of
    /// the finished training episodes' returns (`train/episode_return`) since the last call,
    /// sorted by name. The window is saved with the run, so a resumed run gives the same means.
    pub fn take_scalars(&mut self) -> Vec<(String, f64)> {
        self.scalars.take_means()
    }

    /// The replay buffer.
    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// The run's settings.
    pub fn config(&self) -> &SacTrainConfig {
        &self.config
    }

    /// The summary so far.
    pub fn report(&self) -> TrainReport {
        TrainReport {
            steps: self.step,
            episodes: self.report.episode_returns.len() as u64,
            updates: self.agent.updates(),
            wall_s: self.wall_before + self.started.elapsed().as_secs_f64(),
            ..self.report.clone()
        }
    }

    /// Ends the run: the agent and the summary.
    pub fn finish(self) -> (SacAgent, TrainReport) {
        let report = self.report();
        (self.agent, report)
    }

    /// Trains until `until` environment steps are done (at most `num_train_steps`), calling
    /// `progress` after every finished episode and every evaluation, and writing a checkpoint
    /// into `checkpoint_dir` at every multiple of `checkpoint_every`.
    pub fn run_until(
        &mut self,
        env: &mut dyn Env,
        until: u64,
        progress: &mut dyn FnMut(&TrainProgress),
    ) -> Result<()> {
        check_env(env)?;
        let until = until.min(self.config.num_train_steps);
        if !self.env_synced && self.step < until {
            self.sync_env(env)?;
        }
        while self.step < until {
            self.one_step(env, progress)?;
            let every = self.config.checkpoint_every;
            if every > 0
                && self.step.is_multiple_of(every)
                && let Some(dir) = &self.config.checkpoint_dir
            {
                self.save(dir)?;
            }
        }
        Ok(())
    }

    /// One step of `train.py`'s loop: at an episode boundary evaluate (when due) and reset, then
    /// choose the action, update once, step the environment and store the transition.
    fn one_step(
        &mut self,
        env: &mut dyn Env,
        progress: &mut dyn FnMut(&TrainProgress),
    ) -> Result<()> {
        if self.done {
            // ALGO LOGIC: evaluate at an episode boundary, then start the next episode.
            self.evaluate_if_due(env, progress)?;
            let episode_seed = derive_seed(self.seed, Stream::Episode, self.episodes_started);
            env.reset(Some(episode_seed), &mut self.obs, &mut self.info)?;
            self.episodes_started += 1;
            (self.done, self.episode_step, self.episode_return) = (false, 0, 0.0);
        }
        // Sample an action for data collection: uniform seed steps, then π(·|s).
        if self.step < self.config.num_seed_steps {
            env.action_space()
                .sample(&mut self.act_rng, &mut self.action)?;
        } else {
            self.agent.act(
                &self.obs,
                ActMode::Sample,
                &mut self.act_rng,
                &mut self.action,
            );
        }
        // One update per step, before the environment step (as `train.py` orders them).
        if self.step >= self.config.learning_starts {
            self.update()?;
        }
        self.env_step(env, progress)
    }

    /// The periodic deterministic evaluation (`eval_frequency`), at the first episode boundary
    /// at or after the step it is due.
    fn evaluate_if_due(
        &mut self,
        env: &mut dyn Env,
        progress: &mut dyn FnMut(&TrainProgress),
    ) -> Result<()> {
        let c = &self.config;
        if c.eval_frequency == 0 || self.step == 0 || self.step < self.next_eval {
            return Ok(());
        }
        let seed = derive_seed(self.seed, Stream::EvalEpisode, self.step);
        let stats = evaluate(
            env,
            &mut self.agent,
            c.num_eval_episodes,
            ActMode::Deterministic,
            seed,
        )?;
        while self.next_eval <= self.step {
            self.next_eval += c.eval_frequency;
        }
        progress(&TrainProgress {
            step: self.step,
            episodes: self.report.episode_returns.len() as u64,
            episode: None,
            update: self.report.last_update,
            eval: Some(&stats),
            wall_s: self.started.elapsed().as_secs_f64(),
        });
        self.report.evaluations.push(EvalRecord {
            step: self.step,
            stats,
        });
        Ok(())
    }

    /// One SAC update (eqs. (3)–(4)) on a replay batch, then the warm start's behaviour cloning
    /// if it asked for it; every `PARAM_CHECK_PERIOD` updates all parameters are checked.
    fn update(&mut self) -> Result<()> {
        self.buffer
            .sample_into(&mut self.sampler_rng, &mut self.batch)?;
        let stats = self.agent.update(&self.batch, self.step)?;
        self.scalars.record_sac(&stats);
        self.report.last_update = Some(stats);
        if let Some(r) = &mut self.regulariser {
            r.after_update(&mut self.agent)?;
        }
        if self.agent.updates().is_multiple_of(PARAM_CHECK_PERIOD) && !self.agent.all_finite() {
            return Err(RlError::NonFinite {
                what: "parameters",
                update: self.agent.updates(),
                value: f64::NAN,
            });
        }
        Ok(())
    }

    /// Steps the environment with the chosen action, stores the transition and closes the
    /// episode when it ends.
    fn env_step(
        &mut self,
        env: &mut dyn Env,
        progress: &mut dyn FnMut(&TrainProgress),
    ) -> Result<()> {
        let s = env.step(&self.action, &mut self.next_obs, &mut self.info)?;
        if !s.reward.is_finite() {
            return Err(RlError::NonFinite {
                what: "environment reward",
                update: self.agent.updates(),
                value: s.reward,
            });
        }
        self.episode_return += s.reward;
        // Time-limit truncation still bootstraps (not_done_no_max = 1): "allow infinite bootstrap".
        self.buffer.add(
            &self.obs,
            &self.action,
            s.reward as f32,
            &self.next_obs,
            s.terminated,
            s.truncated,
        )?;
        // CRUCIAL step easy to overlook: the next observation becomes the current one.
        std::mem::swap(&mut self.obs, &mut self.next_obs);
        self.episode_step += 1;
        self.step += 1;
        if s.done() {
            self.done = true;
            self.report.episode_returns.push(self.episode_return);
            self.scalars
                .record("train/episode_return", self.episode_return);
            progress(&TrainProgress {
                step: self.step,
                episodes: self.report.episode_returns.len() as u64,
                episode: Some((self.episode_return, self.episode_step)),
                update: self.report.last_update,
                eval: None,
                wall_s: self.started.elapsed().as_secs_f64(),
            });
        }
        Ok(())
    }

    /// Brings the environment to the trainer's state: nothing to do between episodes; inside one,
    /// [`OpenEpisode::replay`].
    fn sync_env(&mut self, env: &mut dyn Env) -> Result<()> {
        if !self.done {
            let open = OpenEpisode {
                seed: self.seed,
                index: self.episodes_started - 1,
                len: self.episode_step as usize,
            };
            open.replay(
                env,
                &self.buffer,
                "replay_buffer_capacity",
                &mut self.obs,
                &mut self.info,
            )?;
        }
        self.env_synced = true;
        Ok(())
    }

    /// Writes the full training state into `dir`, each part as the state its owner writes and
    /// each file atomically: the agent ([`save_agent`]: `agent.safetensors`, `agent.json`), the
    /// replay buffer ([`ReplayBuffer::save`]: `replay.safetensors`), the warm start's online
    /// behaviour cloning (a [`autodiff::StateDict`] file, `warm_start.safetensors`) and the loop
    /// state (`trainer.json`, written last).
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<()> {
        let dir = dir.as_ref();
        save_agent(&self.agent, dir, &self.config.task)?;
        self.buffer.save(dir.join(REPLAY_TENSORS))?;
        if let Some(r) = &self.regulariser {
            let path = dir.join(WARM_START_TENSORS);
            let mut state = autodiff::StateDict::new();
            r.save_state(&mut state)
                .and_then(|()| state.save(&path))
                .map_err(|e| RlError::checkpoint(&path, e))?;
        }
        write_json_atomic(&dir.join(TRAINER_JSON), &self.loop_state())
    }

    /// The loop's state besides the agent, the buffer and the regulariser.
    fn loop_state(&self) -> LoopState {
        LoopState {
            format: TRAINER_FORMAT.into(),
            seed: self.seed,
            config: self.config.clone(),
            step: self.step,
            episodes_started: self.episodes_started,
            done: self.done,
            episode_step: self.episode_step,
            episode_return: self.episode_return,
            next_eval: self.next_eval,
            act_rng: RngState::of(&self.act_rng),
            sampler_rng: RngState::of(&self.sampler_rng),
            report: self.report(),
            warm_start_rows: self.warm_start_rows,
            online_bc: self.regulariser.is_some(),
            scalars: self.scalars.rows(),
        }
    }

    /// Restores a run saved by [`save`](Self::save) for `env` (checked against the saved
    /// dimensions); the next [`run_until`](Self::run_until) continues exactly where it stopped.
    pub fn load(dir: impl AsRef<Path>, env: &dyn Env) -> Result<SacTrainer> {
        let dir = dir.as_ref();
        let path = dir.join(TRAINER_JSON);
        let state: LoopState = read_json(&path)?;
        let format_error = |reason: String| RlError::CheckpointFormat {
            path: path.clone(),
            reason,
        };
        if state.format != TRAINER_FORMAT {
            return Err(format_error(format!(
                "format `{}`, expected `{TRAINER_FORMAT}`",
                state.format
            )));
        }
        check_env(env)?;
        let (od, ad) = (env.observation_dim(), env.action_dim());
        let agent = load_agent(dir, od, ad)?;
        let buffer = ReplayBuffer::load(dir.join(REPLAY_TENSORS), od, ad)?;
        if agent.updates() != state.report.updates
            || buffer.len() as u64
                != (state.step + state.warm_start_rows).min(buffer.capacity() as u64)
            || state.episodes_started == 0 && !state.done
        {
            return Err(format_error(format!(
                "inconsistent files: step {}, {} updates in trainer.json; {} updates in the agent, {} stored transitions",
                state.step,
                state.report.updates,
                agent.updates(),
                buffer.len()
            )));
        }
        let online_bc = state.online_bc;
        let mut t = SacTrainer::new(env, state.config.clone(), state.seed)?;
        (t.agent, t.buffer) = (agent, buffer);
        t.restore_loop_state(state)
            .map_err(|reason| format_error(reason.into()))?;
        if online_bc {
            let path = dir.join(WARM_START_TENSORS);
            let mut dict =
                autodiff::StateDict::load(&path).map_err(|e| RlError::checkpoint(&path, e))?;
            let r = warm_start::Regulariser::load_state(&mut dict, &t.agent)
                .map_err(|e| RlError::checkpoint(&path, e))?;
            t.regulariser = Some(Box::new(r));
        }
        Ok(t)
    }

    /// Sets the loop's counters, generators and report from `state` (the inverse of
    /// [`loop_state`](Self::loop_state)); the error names an unreadable generator.
    fn restore_loop_state(&mut self, state: LoopState) -> std::result::Result<(), &'static str> {
        self.act_rng = state.act_rng.restore().ok_or("unreadable `act_rng`")?;
        self.sampler_rng = state
            .sampler_rng
            .restore()
            .ok_or("unreadable `sampler_rng`")?;
        (self.step, self.episodes_started, self.done) =
            (state.step, state.episodes_started, state.done);
        (self.episode_step, self.episode_return, self.next_eval) =
            (state.episode_step, state.episode_return, state.next_eval);
        self.wall_before = state.report.wall_s;
        self.report = state.report;
        self.warm_start_rows = state.warm_start_rows;
        self.scalars =
            ScalarLog::from_rows(state.scalars).map_err(|_| "a `scalars` row with a count of 0")?;
        Ok(())
    }
}

/// SAC acts in [-1, 1]^|A|; any other action box must be rescaled by the caller.
fn check_env(env: &dyn Env) -> Result<()> {
    let space = env.action_space();
    if space.low().iter().any(|&l| l != -1.0) || space.high().iter().any(|&h| h != 1.0) {
        return Err(RlError::config(
            "env",
            "SAC acts in [-1, 1]^|A|: wrap the environment in envs::RescaleAction",
        ));
    }
    Ok(())
}

/// Trains a SAC agent on `env` for `config.num_train_steps` steps from `seed` (or resumes from
/// `config.resume_from`), writing checkpoints every `config.checkpoint_every` steps into
/// `config.checkpoint_dir`; `progress` is called after every episode and evaluation.
///
/// The same seed, configuration and rayon thread count give bit-identical agents and reports
/// (except `wall_s`), and so does a run interrupted by a checkpoint and resumed.
pub fn train_sac(
    env: &mut dyn Env,
    config: &SacTrainConfig,
    seed: u64,
    progress: &mut dyn FnMut(&TrainProgress),
) -> Result<(SacAgent, TrainReport)> {
    let mut trainer = SacTrainer::open(env, config, seed)?;
    trainer.run_until(env, config.num_train_steps, progress)?;
    Ok(trainer.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use envs::{EnvOptions, RescaleAction, make};

    #[test]
    fn config_defaults_serde_and_validation() {
        let c = SacTrainConfig::default();
        assert_eq!(
            (c.num_train_steps, c.num_seed_steps, c.learning_starts),
            (1_000_000, 5000, 5000)
        );
        assert_eq!(
            (
                c.eval_frequency,
                c.num_eval_episodes,
                c.replay_buffer_capacity
            ),
            (10_000, 10, 1_000_000)
        );
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<SacTrainConfig>(&json).unwrap(), c);
        assert!(serde_json::from_str::<SacTrainConfig>(r#"{"num_train_step": 5}"#).is_err());
        let bad = |c: SacTrainConfig, key: &str| match c.validate() {
            Err(RlError::Config { key: k, .. }) => assert_eq!(k, key),
            other => panic!("{key}: {other:?}"),
        };
        bad(
            SacTrainConfig {
                learning_starts: 0,
                ..c.clone()
            },
            "learning_starts",
        );
        bad(
            SacTrainConfig {
                checkpoint_every: 10,
                ..c.clone()
            },
            "checkpoint_dir",
        );
        bad(
            SacTrainConfig {
                num_eval_episodes: 0,
                ..c.clone()
            },
            "num_eval_episodes",
        );
    }

    #[test]
    fn environments_outside_the_unit_box_are_refused() {
        let raw = make("pendulum", &EnvOptions::default()).unwrap();
        let c = SacTrainConfig {
            num_train_steps: 10,
            replay_buffer_capacity: 10,
            ..SacTrainConfig::default()
        };
        assert!(
            matches!(SacTrainer::new(&*raw, c.clone(), 0), Err(RlError::Config { key, .. }) if key == "env")
        );
        let wrapped = RescaleAction::new(raw).unwrap();
        assert!(SacTrainer::new(&wrapped, c, 0).is_ok());
    }
}
