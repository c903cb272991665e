//! [`train_ppo`]: CleanRL's env loop around a [`PpoLearner`], with the observation and reward
//! normalisers.

use std::time::Instant;

use envs::{Env, Info, RunningMeanStd};
use serde::{Deserialize, Serialize};

use super::{NORM_EPS, PpoAgent, PpoConfig, PpoLearner, PpoStats};
use crate::error::RlError;
use crate::rollout_buffer::StepEnd;
use crate::seeding::{Stream, derive_seed, stream_rng};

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
    config.validate()?;
    if total_steps == 0 {
        return Err(RlError::config("total_steps", "must be ≥ 1"));
    }
    let start = Instant::now();
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let action_space = env.action_space().clone();
    let mut learner = PpoLearner::new(od, ad, config, seed)?;
    let mut buffer = learner.new_buffer();
    let mut obs_rms = if config.norm_obs {
        Some(RunningMeanStd::with_prior(
            od,
            RunningMeanStd::GYMNASIUM_PRIOR_COUNT,
        )?)
    } else {
        None
    };
    let mut reward_scaler = RewardScaler::new(config)?;
    let mut rng = stream_rng(seed, Stream::Act, 0);
    let num_iterations = total_steps.div_ceil(config.num_steps);

    let (mut raw, mut obs, mut next_obs) = (vec![0.0; od], vec![0.0; od], vec![0.0; od]);
    let (mut action, mut env_action) = (vec![0.0; ad], vec![0.0; ad]);
    let mut info = Info::new();
    let mut episodes: Vec<PpoEpisode> = Vec::new();
    let (mut ep_return, mut ep_len, mut global_step) = (0.0_f64, 0_usize, 0_usize);
    let mut final_stats = PpoStats::default();
    let episode_seed = |k: usize| Some(derive_seed(seed, Stream::Episode, k as u64));
    env.reset(episode_seed(0), &mut raw, &mut info)?;
    observe(&mut obs_rms, config.obs_clip, &raw, &mut obs)?;

    for iteration in 1..=num_iterations {
        // Annealing the rate if instructed to do so.
        if config.anneal_lr {
            learner.set_lr_fraction(1.0 - (iteration - 1) as f64 / num_iterations as f64);
        }
        buffer.clear();
        let first_episode = episodes.len();
        for _ in 0..config.num_steps {
            global_step += 1;
            // ALGO LOGIC: action logic (unclipped sample, clipped copy for the env)
            let (log_prob, value) = learner.sample_action(&obs, &mut rng, &mut action);
            env_action.copy_from_slice(&action);
            action_space.clip(&mut env_action)?;
            let step = env.step(&env_action, &mut raw, &mut info)?;
            if !step.reward.is_finite() {
                return Err(RlError::NonFinite {
                    what: "env reward",
                    update: learner.num_updates() as u64,
                    value: step.reward,
                });
            }
            ep_return += step.reward;
            ep_len += 1;
            let reward = reward_scaler.scale(step.reward, step.done())?;
            observe(&mut obs_rms, config.obs_clip, &raw, &mut next_obs)?;
            let end = if step.terminated {
                StepEnd::Terminated
            } else if step.truncated {
                StepEnd::Truncated {
                    final_value: learner.value(&next_obs),
                }
            } else {
                StepEnd::Continue
            };
            buffer.push(&obs, &action, log_prob, reward, value, end);
            if step.done() {
                episodes.push(PpoEpisode {
                    global_step,
                    episode_return: ep_return,
                    length: ep_len,
                    success: info.get(Info::SUCCESS).map(|s| s > 0.5),
                });
                (ep_return, ep_len) = (0.0, 0);
                env.reset(episode_seed(episodes.len()), &mut raw, &mut info)?;
                observe(&mut obs_rms, config.obs_clip, &raw, &mut next_obs)?;
            }
            // CRUCIAL step easy to overlook
            obs.copy_from_slice(&next_obs);
        }
        learner.finish_rollout(&mut buffer, &obs);
        final_stats = learner.update(&buffer)?;

        let finished = &episodes[first_episode..];
        let k = finished.len() as f64;
        let mean_of = |f: &dyn Fn(&PpoEpisode) -> f64| {
            (!finished.is_empty()).then(|| finished.iter().map(f).sum::<f64>() / k)
        };
        let with_success: Vec<bool> = finished.iter().filter_map(|e| e.success).collect();
        progress(&PpoProgress {
            iteration,
            num_iterations,
            global_step,
            episodes: finished.len(),
            mean_return: mean_of(&|e| e.episode_return),
            mean_length: mean_of(&|e| e.length as f64),
            success_rate: (!with_success.is_empty()).then(|| {
                with_success.iter().filter(|&&s| s).count() as f64 / with_success.len() as f64
            }),
            stats: final_stats.clone(),
            steps_per_second: global_step as f64 / start.elapsed().as_secs_f64().max(1e-9),
        });
    }
    let agent = learner.to_agent(obs_rms, &action_space);
    let report = PpoReport {
        global_steps: global_step,
        iterations: num_iterations,
        episodes,
        final_stats,
        wall_seconds: start.elapsed().as_secs_f64(),
    };
    Ok((agent, report))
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
