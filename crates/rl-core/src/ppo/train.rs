//! [`train_ppo`]: CleanRL's env loop around a [`PpoLearner`], with the observation and reward
//! normalisers, as the steppable [`PpoTrainer`].

use std::path::Path;
use std::time::Instant;

use envs::{BoxSpace, Env, Info, RunningMeanStd, RunningMeanStdState};
use serde::{Deserialize, Serialize};

use rand_chacha::ChaCha8Rng;

use super::{NORM_EPS, PpoAgent, PpoConfig, PpoLearner, PpoStats};
use crate::checkpoint::{read_json, write_json_atomic};
use crate::error::RlError;
use crate::rollout_buffer::{RolloutBuffer, StepEnd};
use crate::seeding::{RngState, Stream, derive_seed, stream_rng};

// TRY NOT TO MODIFY: observation and reward normalisation of the env loop.

/// Running z-score of observations, `clip((o − μ)/√(σ² + ε), ±obs_clip)`, updated with every
/// observation the env returns before normalising it (Gymnasium `NormalizeObservation`, ATLA
/// `ZFilter`).
fn observe(
    rms: &mut Option<RunningMeanStd>,
    clip: f64,
    raw: &[f32],
    out: &mut [f32],
) -> Result<(), RlError> {
    out.copy_from_slice(raw);
    if let Some(rms) = rms {
        rms.update(raw)?;
        rms.normalize(out, NORM_EPS, Some(clip))?;
    }
    Ok(())
}

/// Reward scaling by the running std of the discounted return G ← γG + r (ATLA `RewardFilter`
/// "returns", CleanRL `NormalizeReward`; G restarts at every episode end), then clipping to
/// ±`reward_clip`; what [`train_ppo`] applies, public for custom rollout loops.
#[derive(Clone, Debug)]
pub struct RewardScaler {
    rms: Option<RunningMeanStd>,
    ret: f64,
    gamma: f64,
    clip: Option<f64>,
    frozen: bool,
}

impl RewardScaler {
    /// The scaler of `config` (`norm_reward`, `gamma`, `reward_clip`), with no statistics yet
    /// (Gymnasium's prior: σ² = 1 weighted 1e-4).
    pub fn new(config: &PpoConfig) -> Result<Self, RlError> {
        let rms = if config.norm_reward {
            Some(RunningMeanStd::with_prior(
                1,
                RunningMeanStd::GYMNASIUM_PRIOR_COUNT,
            )?)
        } else {
            None
        };
        Ok(RewardScaler {
            rms,
            ret: 0.0,
            gamma: config.gamma,
            clip: config.reward_clip,
            frozen: false,
        })
    }

    /// Stops (or resumes) updating the return statistics, e.g. while an adversary probes a
    /// fixed victim (docs/baselines.md §1.2).
    pub fn set_frozen(&mut self, frozen: bool) {
        self.frozen = frozen;
    }

    /// The running statistics of the discounted return (`None` without `norm_reward`).
    pub fn return_stats(&self) -> Option<&RunningMeanStd> {
        self.rms.as_ref()
    }

    /// The scaled, clipped reward of one step; `done` ends the episode's return.
    pub fn scale(&mut self, reward: f64, done: bool) -> Result<f32, RlError> {
        let mut r = reward;
        if let Some(rms) = &mut self.rms {
            self.ret = self.ret * self.gamma + reward;
            if !self.frozen {
                rms.update(&[self.ret as f32])?;
            }
            r /= (rms.var()[0] + NORM_EPS).sqrt();
            if done {
                self.ret = 0.0;
            }
        }
        if let Some(c) = self.clip {
            r = r.clamp(-c, c);
        }
        Ok(r as f32)
    }
}

/// One finished training episode (raw, unscaled env rewards).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoEpisode {
    /// Env steps taken in the run when the episode ended.
    pub global_step: usize,
    /// Undiscounted sum of raw rewards.
    pub episode_return: f64,
    /// Steps in the episode.
    pub length: usize,
    /// The env's `success` info at the last step, if it reports one.
    pub success: Option<bool>,
}

/// What [`train_ppo`] reports after each iteration (rollout + update).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoProgress {
    /// Iteration, from 1.
    pub iteration: usize,
    /// Iterations of the run.
    pub num_iterations: usize,
    /// Env steps so far.
    pub global_step: usize,
    /// Episodes finished during this iteration's rollout.
    pub episodes: usize,
    /// Mean raw return of those episodes.
    pub mean_return: Option<f64>,
    /// Mean length of those episodes.
    pub mean_length: Option<f64>,
    /// Fraction of those episodes whose last step reported success (if the env reports it).
    pub success_rate: Option<f64>,
    /// Diagnostics of this iteration's update.
    pub stats: PpoStats,
    /// Env steps per second of wall time since the start.
    pub steps_per_second: f64,
}

/// The summary of a [`train_ppo`] run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoReport {
    /// Env steps taken (`iterations × num_steps`).
    pub global_steps: usize,
    /// Iterations run.
    pub iterations: usize,
    /// Every finished training episode, in order.
    pub episodes: Vec<PpoEpisode>,
    /// Diagnostics of the last update.
    pub final_stats: PpoStats,
    /// Wall time of the run (s).
    pub wall_seconds: f64,
}

/// Trains a PPO agent on `env` for ⌈total_steps / num_steps⌉ iterations, CleanRL's loop with
/// one env: collect `num_steps` transitions with the current policy, compute GAE, run
/// [`PpoLearner::update`], report. Training episode k resets the env with
/// `derive_seed(seed, Episode, k)`; networks, actions and shuffles come from the run's
/// [`Stream`]s, so the same seed and the same rayon thread count give the same numbers.
///
/// Observations are normalised (if `norm_obs`) with statistics updated online; the returned
/// agent keeps the final statistics frozen. Truncations are bootstrapped from V(s_final) under
/// [`GaeBootstrap::Correct`](crate::GaeBootstrap::Correct).
///
/// Fails on an invalid config or `total_steps = 0` ([`RlError::Config`]), an env error
/// ([`RlError::Env`]) or a non-finite reward, loss or parameter ([`RlError::NonFinite`]).
pub fn train_ppo(
    env: &mut dyn Env,
    config: &PpoConfig,
    total_steps: usize,
    seed: u64,
    progress: &mut dyn FnMut(&PpoProgress),
) -> Result<(PpoAgent, PpoReport), RlError> {
    let mut trainer = PpoTrainer::new(env, config, total_steps, seed)?;
    trainer.run_until(env, total_steps, progress)?;
    Ok(trainer.finish())
}

/// [`train_ppo`] as a steppable trainer, the shape of [`crate::SacTrainer`]: [`new`](Self::new),
/// [`run_until`](Self::run_until) a step (in whole iterations), [`finish`](Self::finish), and
/// between iterations [`save`](Self::save) and [`load`](Self::load), which continues bit for
/// bit (the open episode is replayed from its reset seed and its stored actions, as
/// [`crate::OpenEpisode`] does for SAC).
pub struct PpoTrainer {
    config: PpoConfig,
    seed: u64,
    learner: PpoLearner,
    action_space: BoxSpace,
    buffer: RolloutBuffer,
    obs_rms: Option<RunningMeanStd>,
    reward_scaler: RewardScaler,
    rng: ChaCha8Rng,
    num_iterations: usize,
    iteration: usize,
    /// The environment has been reset for the first episode.
    started: bool,
    raw: Vec<f32>,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<f32>,
    env_action: Vec<f32>,
    info: Info,
    episodes: Vec<PpoEpisode>,
    ep_return: f64,
    ep_len: usize,
    /// The env actions of the open episode (`ep_len × act_dim`), for [`PpoTrainer::load`].
    episode_actions: Vec<f32>,
    global_step: usize,
    final_stats: PpoStats,
    start: Instant,
}

/// The `format` tag of a PPO training checkpoint.
const TRAINER_FORMAT: &str = "battle ppo trainer v1";
/// File names inside a PPO training checkpoint directory: the learner's tensors, Adam moments
/// and shuffle generator ([`PpoLearner::save_state`]), and the loop's state (written last).
pub const PPO_LEARNER_TENSORS: &str = "ppo-learner.safetensors";
/// See [`PPO_LEARNER_TENSORS`].
pub const PPO_TRAINER_JSON: &str = "ppo-trainer.json";

/// The loop's state in `ppo-trainer.json`. The last update's diagnostics are not kept: a
/// checkpoint is only written with iterations left, and the next one replaces them.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrainerState {
    format: String,
    seed: u64,
    config: PpoConfig,
    obs_dim: usize,
    act_dim: usize,
    num_iterations: usize,
    iteration: usize,
    started: bool,
    global_step: usize,
    /// The learner's update counter, checked against its tensors' file (written first).
    learner_updates: usize,
    act_rng: RngState,
    obs_rms: Option<RunningMeanStdState>,
    return_rms: Option<RunningMeanStdState>,
    /// The reward scaler's discounted return G of the open episode.
    return_g: f64,
    /// The env's last raw observation and its normalised form (the policy's next input).
    raw: Vec<f32>,
    obs: Vec<f32>,
    episode_actions: Vec<f32>,
    episodes: Vec<PpoEpisode>,
    ep_return: f64,
    ep_len: usize,
}

impl PpoTrainer {
    /// A fresh run of ⌈total_steps / num_steps⌉ iterations on environments shaped as `env`.
    pub fn new(
        env: &dyn Env,
        config: &PpoConfig,
        total_steps: usize,
        seed: u64,
    ) -> Result<Self, RlError> {
        config.validate()?;
        if total_steps == 0 {
            return Err(RlError::config("total_steps", "must be ≥ 1"));
        }
        let (od, ad) = (env.observation_dim(), env.action_dim());
        let learner = PpoLearner::new(od, ad, config, seed)?;
        let obs_rms = if config.norm_obs {
            Some(RunningMeanStd::with_prior(
                od,
                RunningMeanStd::GYMNASIUM_PRIOR_COUNT,
            )?)
        } else {
            None
        };
        Ok(PpoTrainer {
            buffer: learner.new_buffer(),
            learner,
            action_space: env.action_space().clone(),
            obs_rms,
            reward_scaler: RewardScaler::new(config)?,
            rng: stream_rng(seed, Stream::Act, 0),
            num_iterations: total_steps.div_ceil(config.num_steps),
            iteration: 0,
            started: false,
            raw: vec![0.0; od],
            obs: vec![0.0; od],
            next_obs: vec![0.0; od],
            action: vec![0.0; ad],
            env_action: vec![0.0; ad],
            info: Info::new(),
            episodes: Vec::new(),
            ep_return: 0.0,
            ep_len: 0,
            episode_actions: Vec::new(),
            global_step: 0,
            final_stats: PpoStats::default(),
            start: Instant::now(),
            config: config.clone(),
            seed,
        })
    }

    /// Env steps taken.
    pub fn step(&self) -> usize {
        self.global_step
    }

    /// Runs whole iterations (rollout + update) until at least `until` env steps are taken or
    /// the run's iterations are done, calling `progress` after each.
    pub fn run_until(
        &mut self,
        env: &mut dyn Env,
        until: usize,
        progress: &mut dyn FnMut(&PpoProgress),
    ) -> Result<(), RlError> {
        if !self.started {
            env.reset(self.episode_seed(0), &mut self.raw, &mut self.info)?;
            observe(
                &mut self.obs_rms,
                self.config.obs_clip,
                &self.raw,
                &mut self.obs,
            )?;
            self.started = true;
        }
        while self.global_step < until && self.iteration < self.num_iterations {
            self.iteration += 1;
            // Annealing the rate if instructed to do so.
            if self.config.anneal_lr {
                let done = (self.iteration - 1) as f64 / self.num_iterations as f64;
                self.learner.set_lr_fraction(1.0 - done);
            }
            let first_episode = self.episodes.len();
            self.collect_rollout(env)?;
            self.learner.finish_rollout(&mut self.buffer, &self.obs);
            self.final_stats = self.learner.update(&self.buffer)?;
            progress(&self.iteration_progress(first_episode));
        }
        Ok(())
    }

    /// The agent (policy and frozen observation statistics) and the summary.
    pub fn finish(self) -> (PpoAgent, PpoReport) {
        let agent = self.learner.to_agent(self.obs_rms, &self.action_space);
        let report = PpoReport {
            global_steps: self.global_step,
            iterations: self.iteration,
            episodes: self.episodes,
            final_stats: self.final_stats,
            wall_seconds: self.start.elapsed().as_secs_f64(),
        };
        (agent, report)
    }

    /// Writes the trainer into `dir` (created if missing): [`PPO_LEARNER_TENSORS`], then
    /// [`PPO_TRAINER_JSON`], each atomically. Call it between [`run_until`](Self::run_until)s.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<(), RlError> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| RlError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let path = dir.join(PPO_LEARNER_TENSORS);
        let mut state = autodiff::StateDict::new();
        self.learner.save_state(&mut state)?;
        state
            .save(&path)
            .map_err(|e| RlError::checkpoint(&path, e))?;
        let loop_state = TrainerState {
            format: TRAINER_FORMAT.into(),
            seed: self.seed,
            config: self.config.clone(),
            obs_dim: self.obs.len(),
            act_dim: self.action.len(),
            num_iterations: self.num_iterations,
            iteration: self.iteration,
            started: self.started,
            global_step: self.global_step,
            learner_updates: self.learner.num_updates(),
            act_rng: RngState::of(&self.rng),
            obs_rms: self.obs_rms.as_ref().map(RunningMeanStd::state),
            return_rms: self.reward_scaler.rms.as_ref().map(RunningMeanStd::state),
            return_g: self.reward_scaler.ret,
            raw: self.raw.clone(),
            obs: self.obs.clone(),
            episode_actions: self.episode_actions.clone(),
            episodes: self.episodes.clone(),
            ep_return: self.ep_return,
            ep_len: self.ep_len,
        };
        write_json_atomic(&dir.join(PPO_TRAINER_JSON), &loop_state)
    }

    /// The trainer saved in `dir` by [`save`](Self::save), for `env` (checked against the saved
    /// dimensions), with `env` brought back into the open episode: reset with its seed, its
    /// stored actions stepped again and the observation checked against the stored one. The
    /// next [`run_until`](Self::run_until) continues as if the run had never stopped.
    pub fn load(dir: impl AsRef<Path>, env: &mut dyn Env) -> Result<PpoTrainer, RlError> {
        let dir = dir.as_ref();
        let path = dir.join(PPO_TRAINER_JSON);
        let s: TrainerState = read_json(&path)?;
        let bad = |reason: String| RlError::CheckpointFormat {
            path: path.clone(),
            reason,
        };
        if s.format != TRAINER_FORMAT {
            return Err(bad(format!(
                "format `{}`, expected `{TRAINER_FORMAT}`",
                s.format
            )));
        }
        let (od, ad) = (env.observation_dim(), env.action_dim());
        if (s.obs_dim, s.act_dim) != (od, ad) {
            return Err(bad(format!(
                "saved for observations of {} and actions of {}, the env has {od} and {ad}",
                s.obs_dim, s.act_dim
            )));
        }
        let shapes_ok = s.raw.len() == od
            && s.obs.len() == od
            && s.episode_actions.len() == s.ep_len * ad
            && s.iteration <= s.num_iterations;
        if !shapes_ok {
            return Err(bad("inconsistent loop state".into()));
        }
        let rms = |r: Option<RunningMeanStdState>| {
            r.map(RunningMeanStd::from_state)
                .transpose()
                .map_err(|e| bad(format!("normaliser statistics: {e}")))
        };
        let mut trainer = PpoTrainer::new(&*env, &s.config, 1, s.seed)?;
        let tensors = dir.join(PPO_LEARNER_TENSORS);
        let mut state =
            autodiff::StateDict::load(&tensors).map_err(|e| RlError::checkpoint(&tensors, e))?;
        trainer.learner.load_state(&mut state)?;
        if trainer.learner.num_updates() != s.learner_updates {
            return Err(bad(format!(
                "`{PPO_LEARNER_TENSORS}` holds the learner after {} updates, this file after {}: \
                 the checkpoint is damaged",
                trainer.learner.num_updates(),
                s.learner_updates
            )));
        }
        trainer.rng = s
            .act_rng
            .restore()
            .ok_or_else(|| bad("unreadable generator state `act_rng`".into()))?;
        trainer.obs_rms = rms(s.obs_rms)?;
        if trainer.obs_rms.is_some() != s.config.norm_obs {
            return Err(bad("observation statistics do not match `norm_obs`".into()));
        }
        trainer.reward_scaler.rms = rms(s.return_rms)?;
        if trainer.reward_scaler.rms.is_some() != s.config.norm_reward {
            return Err(bad("return statistics do not match `norm_reward`".into()));
        }
        trainer.reward_scaler.ret = s.return_g;
        (trainer.num_iterations, trainer.iteration) = (s.num_iterations, s.iteration);
        (trainer.started, trainer.global_step) = (s.started, s.global_step);
        (trainer.episodes, trainer.ep_return, trainer.ep_len) = (s.episodes, s.ep_return, s.ep_len);
        (trainer.raw, trainer.obs) = (s.raw, s.obs);
        trainer.episode_actions = s.episode_actions;
        if trainer.started {
            trainer.replay_open_episode(env)?;
        }
        Ok(trainer)
    }

    /// Resets `env` with the open episode's seed and steps its stored actions, checking that it
    /// ends at the stored observation.
    fn replay_open_episode(&mut self, env: &mut dyn Env) -> Result<(), RlError> {
        let mut raw = vec![0.0; self.raw.len()];
        env.reset(
            self.episode_seed(self.episodes.len()),
            &mut raw,
            &mut self.info,
        )?;
        for action in self.episode_actions.chunks_exact(self.action.len()) {
            env.step(action, &mut raw, &mut self.info)?;
        }
        if raw != self.raw {
            return Err(RlError::config(
                "env",
                format!(
                    "replaying the {} steps of the open episode gave another observation: the \
                     environment is not deterministic in its reset seed",
                    self.ep_len
                ),
            ));
        }
        Ok(())
    }

    fn episode_seed(&self, k: usize) -> Option<u64> {
        Some(derive_seed(self.seed, Stream::Episode, k as u64))
    }

    /// `num_steps` transitions of the current policy into the rollout buffer.
    fn collect_rollout(&mut self, env: &mut dyn Env) -> Result<(), RlError> {
        let clip = self.config.obs_clip;
        self.buffer.clear();
        for _ in 0..self.config.num_steps {
            self.global_step += 1;
            // ALGO LOGIC: action logic (unclipped sample, clipped copy for the env)
            let (log_prob, value) =
                self.learner
                    .sample_action(&self.obs, &mut self.rng, &mut self.action);
            self.env_action.copy_from_slice(&self.action);
            self.action_space.clip(&mut self.env_action)?;
            let step = env.step(&self.env_action, &mut self.raw, &mut self.info)?;
            self.episode_actions.extend_from_slice(&self.env_action);
            if !step.reward.is_finite() {
                return Err(RlError::NonFinite {
                    what: "env reward",
                    update: self.learner.num_updates() as u64,
                    value: step.reward,
                });
            }
            self.ep_return += step.reward;
            self.ep_len += 1;
            let reward = self.reward_scaler.scale(step.reward, step.done())?;
            observe(&mut self.obs_rms, clip, &self.raw, &mut self.next_obs)?;
            let end = if step.terminated {
                StepEnd::Terminated
            } else if step.truncated {
                StepEnd::Truncated {
                    final_value: self.learner.value(&self.next_obs),
                }
            } else {
                StepEnd::Continue
            };
            self.buffer
                .push(&self.obs, &self.action, log_prob, reward, value, end);
            if step.done() {
                self.episodes.push(PpoEpisode {
                    global_step: self.global_step,
                    episode_return: self.ep_return,
                    length: self.ep_len,
                    success: self.info.get(Info::SUCCESS).map(|s| s > 0.5),
                });
                (self.ep_return, self.ep_len) = (0.0, 0);
                self.episode_actions.clear();
                let seed = self.episode_seed(self.episodes.len());
                env.reset(seed, &mut self.raw, &mut self.info)?;
                observe(&mut self.obs_rms, clip, &self.raw, &mut self.next_obs)?;
            }
            // CRUCIAL step easy to overlook
            self.obs.copy_from_slice(&self.next_obs);
        }
        Ok(())
    }

    /// The report of the iteration just run (its episodes start at `first_episode`).
    fn iteration_progress(&self, first_episode: usize) -> PpoProgress {
        let finished = &self.episodes[first_episode..];
        let k = finished.len() as f64;
        let mean_of = |f: &dyn Fn(&PpoEpisode) -> f64| {
            (!finished.is_empty()).then(|| finished.iter().map(f).sum::<f64>() / k)
        };
        let with_success: Vec<bool> = finished.iter().filter_map(|e| e.success).collect();
        PpoProgress {
            iteration: self.iteration,
            num_iterations: self.num_iterations,
            global_step: self.global_step,
            episodes: finished.len(),
            mean_return: mean_of(&|e| e.episode_return),
            mean_length: mean_of(&|e| e.length as f64),
            success_rate: (!with_success.is_empty()).then(|| {
                with_success.iter().filter(|&&s| s).count() as f64 / with_success.len() as f64
            }),
            stats: self.final_stats.clone(),
            steps_per_second: self.global_step as f64
                / self.start.elapsed().as_secs_f64().max(1e-9),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ppo::test_util::assert_close;

    #[test]
    fn reward_scaler_divides_by_the_return_std_and_clips() {
        let config = PpoConfig {
            gamma: 0.5,
            reward_clip: Some(1.5),
            ..PpoConfig::default()
        };
        let mut scaler = RewardScaler::new(&config).unwrap();
        // G: 2, then 0.5·2 + 2 = 3 (episode ends), then 2 again.
        let r0 = scaler.scale(2.0, false).unwrap();
        let r1 = scaler.scale(2.0, true).unwrap();
        let rms = scaler.return_stats().unwrap().clone();
        let want = 2.0 / (rms.var()[0] + NORM_EPS).sqrt();
        assert_close(r1, want.min(1.5), "scaled");
        assert_eq!(
            r0, 1.5,
            "the first step divides by the prior σ ≈ 0: clipped"
        );
        scaler.set_frozen(true);
        let r2 = scaler.scale(2.0, false).unwrap();
        assert_eq!(scaler.return_stats().unwrap(), &rms, "frozen statistics");
        assert_close(
            r2,
            (2.0 / (rms.var()[0] + NORM_EPS).sqrt()).min(1.5),
            "restarted G",
        );
        let plain = PpoConfig {
            norm_reward: false,
            reward_clip: None,
            ..PpoConfig::default()
        };
        assert_eq!(
            RewardScaler::new(&plain)
                .unwrap()
                .scale(-42.0, false)
                .unwrap(),
            -42.0
        );
    }
}
