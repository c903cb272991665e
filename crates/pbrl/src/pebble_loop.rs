//! The PEBBLE loop as a steppable state machine with hooks ([PEBBLE] Alg. 1; RAT Alg. 1 when the
//! hooks are BATTLE's): [`Pebble`] owns the intention agent π_θ, the reward ensemble r̂ψ, the
//! replay buffer, the trajectory store, the preference buffer, every RNG stream and counter;
//! [`PebbleHooks`] says what differs between plain PEBBLE and a loop built on it:
//!
//! * which action is taken after the seed steps (PEBBLE: a sample of π_θ; BATTLE: the combined
//!   behaviour policy — the perturbed victim for the first h steps of an episode, π_θ after);
//! * what the teacher scores (PEBBLE: the environment's reward; BATTLE's manipulation scenario:
//!   the attack target's reward);
//! * what is learned besides π_θ (BATTLE: the attacker's inner and outer updates);
//! * what an evaluation measures (PEBBLE: π_θ's return; BATTLE: the attacked victim).
//!
//! The schedule is docs/algorithm.md §2's: uniform seed steps, unsupervised pre-training on the k-NN
//! state entropy, the first (uniform) feedback round at `num_seed_steps + num_unsup_steps` with a
//! relabel, a critic reset and `reset_update` updates, then a round every `num_interact` steps
//! until the budget is spent, each followed by a relabel, and one SAC update per step on r̂. The
//! action of a step is chosen before that step's updates and the transition stored after them.

use crate::error::{PbrlError, Result};
use crate::pebble::{FeedbackBudget, FeedbackRound, PebbleConfig, PebbleProgress};
use crate::pebble_hooks::{PebbleHooks, Transition};
use crate::preference::{Answer, PreferenceBuffer, TrajectoryStore};
use crate::query::{QuerySelection, select_queries};
use crate::reward_model::RewardEnsemble;
use crate::state_entropy::{IntrinsicRewardStats, state_entropy_reward};
use crate::teacher::{Teacher, TeacherContext};
use envs::{Env, Info};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rl_core::{
    EvalStats, OpenEpisode, PhaseClock, ReplayBatch, ReplayBuffer, RlError, RngState, SacAgent,
    ScalarLog, Stream, derive_seed, stream_rng,
};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::time::Instant;

/// The loop's scalars, as [`Pebble::save_state`] writes them.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LoopState {
    seed: u64,
    step: u64,
    episode: u64,
    done: bool,
    ep_return: f64,
    ep_len: usize,
    interact: u64,
    total_fb: u64,
    next_eval: u64,
    last10: Vec<(f64, usize)>,
    ent_stats: IntrinsicRewardStats,
    obs: Vec<f32>,
}

/// The PEBBLE loop's whole state (see the module docs).
pub struct Pebble {
    config: PebbleConfig,
    seed: u64,
    agent: SacAgent,
    ensemble: RewardEnsemble,
    replay: ReplayBuffer,
    store: TrajectoryStore,
    prefs: PreferenceBuffer,
    batch: ReplayBatch,
    act_rng: ChaCha8Rng,
    sampler: ChaCha8Rng,
    query_rng: ChaCha8Rng,
    teacher_rng: ChaCha8Rng,
    ent_stats: IntrinsicRewardStats,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<f32>,
    info: Info,
    /// (teacher return, length) of the last 10 episodes (B-Pref's margin).
    last10: VecDeque<(f64, usize)>,
    ep_return: f64,
    ep_len: usize,
    episode: u64,
    done: bool,
    interact: u64,
    total_fb: u64,
    next_eval: u64,
    step: u64,
    rounds: Vec<FeedbackRound>,
    evals: Vec<(u64, EvalStats)>,
    /// Whether the environment is in the loop's state (false after [`Pebble::load_state`] until
    /// the open episode has been replayed).
    env_synced: bool,
    /// π_θ's update losses and the reward model's rounds since the last [`Pebble::take_scalars`].
    scalars: ScalarLog,
    /// Wall time per phase (not part of the state).
    clock: PhaseClock,
}

impl Pebble {
    /// A fresh loop for an environment with these dimensions; networks initialised from `seed`.
    pub fn new(obs_dim: usize, act_dim: usize, config: &PebbleConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let c = config;
        let capacity = c
            .replay_capacity
            .unwrap_or(c.num_train_steps.max(1) as usize);
        Ok(Pebble {
            agent: SacAgent::new(obs_dim, act_dim, c.sac.clone(), seed)?,
            ensemble: RewardEnsemble::new(
                obs_dim + act_dim,
                c.reward_model.clone(),
                derive_seed(seed, Stream::Init, 1),
            )?,
            replay: ReplayBuffer::new(capacity, obs_dim, act_dim)?,
            store: TrajectoryStore::new(obs_dim, act_dim, c.max_trajectories)?,
            prefs: PreferenceBuffer::new(c.preference_capacity, c.segment, obs_dim, act_dim)?,
            batch: ReplayBatch::new(c.sac.batch_size, obs_dim, act_dim),
            act_rng: stream_rng(seed, Stream::Act, 0),
            sampler: stream_rng(seed, Stream::Sampler, 0),
            query_rng: stream_rng(seed, Stream::Sampler, 1),
            teacher_rng: stream_rng(seed, Stream::Sampler, 2),
            ent_stats: IntrinsicRewardStats::new(c.entropy_stat_update),
            obs: vec![0.0; obs_dim],
            next_obs: vec![0.0; obs_dim],
            action: vec![0.0; act_dim],
            info: Info::new(),
            last10: VecDeque::with_capacity(10),
            ep_return: 0.0,
            ep_len: 0,
            episode: 0,
            done: true,
            interact: 0,
            total_fb: 0,
            next_eval: c.eval_frequency,
            step: 0,
            rounds: Vec::new(),
            evals: Vec::new(),
            env_synced: true,
            scalars: ScalarLog::new(),
            clock: PhaseClock::new(),
            config: c.clone(),
            seed,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PebbleConfig {
        &self.config
    }

    /// Environment steps taken.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Whether the last step ended an episode (or none has started): the next step resets.
    pub fn episode_done(&self) -> bool {
        self.done
    }

    /// The intention agent π_θ.
    pub fn agent(&self) -> &SacAgent {
        &self.agent
    }

    /// The reward ensemble r̂ψ.
    pub fn reward_model(&self) -> &RewardEnsemble {
        &self.ensemble
    }

    /// The replay buffer (rewards are r̂ as of the last relabel).
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// The preference buffer.
    pub fn preferences(&self) -> &PreferenceBuffer {
        &self.prefs
    }

    /// Every feedback round so far.
    pub fn rounds(&self) -> &[FeedbackRound] {
        &self.rounds
    }

    /// (step, statistics) of every evaluation so far.
    pub fn evaluations(&self) -> &[(u64, EvalStats)] {
        &self.evals
    }

    /// Queries the budget has been charged for (or labels, per [`FeedbackBudget`]).
    pub fn feedback_spent(&self) -> u64 {
        self.total_fb
    }

    /// The means of what π_θ's updates (`sac/…`) and the feedback rounds (`reward/loss`,
    /// `reward/accuracy`, `reward/epochs`) measured since the last call, sorted by name.
    pub fn take_scalars(&mut self) -> Vec<(String, f64)> {
        self.scalars.take_means()
    }

    /// The wall seconds spent in each phase of the loop since the last call: `act` (the
    /// behaviour policy), `env_step`, `reward_model` (r̂ψ of each transition), `store` (the
    /// transition into the hooks, the trajectory store and the replay buffer), `sac_update`
    /// (π_θ's updates, with their batch sampling and the updates after the first round's critic
    /// reset), `unsup_update` (pre-training on the state entropy), `hooks_update` (what the hooks
    /// learn after π_θ's update: BATTLE's attacker and h_ω), `evaluation`, and the feedback
    /// rounds' `feedback_queries`, `feedback_teacher`, `feedback_reward_training` and
    /// `feedback_relabel`. Not part of the loop's state.
    pub fn take_phase_times(&mut self) -> Vec<(&'static str, f64)> {
        self.clock.take()
    }

    /// The loop's phase clock (see [`Pebble::take_phase_times`]).
    pub fn phase_clock(&self) -> &PhaseClock {
        &self.clock
    }

    /// Consumes the loop, returning π_θ and r̂ψ.
    pub fn into_parts(self) -> (SacAgent, RewardEnsemble) {
        (self.agent, self.ensemble)
    }

    /// Runs until `until` environment steps (at most `num_train_steps`) have been taken.
    pub fn run_until<E: Env, T: Teacher + ?Sized, H: PebbleHooks + ?Sized>(
        &mut self,
        env: &mut E,
        teacher: &mut T,
        hooks: &mut H,
        until: u64,
        progress: &mut dyn FnMut(&PebbleProgress),
    ) -> Result<()> {
        self.check_env(env)?;
        let until = until.min(self.config.num_train_steps);
        if !self.env_synced && self.step < until {
            self.sync_env(env)?;
        }
        while self.step < until {
            self.one_step(env, teacher, hooks, progress)?;
        }
        Ok(())
    }

    /// The final evaluation (`num_eval_episodes` through [`PebbleHooks::evaluate`]), recorded and
    /// reported like the periodic ones.
    pub fn final_evaluation<E: Env, H: PebbleHooks + ?Sized>(
        &mut self,
        env: &mut E,
        hooks: &mut H,
        progress: &mut dyn FnMut(&PebbleProgress),
    ) -> Result<EvalStats> {
        self.check_env(env)?;
        self.evaluate(env, hooks, progress)
    }

    fn check_env<E: Env>(&self, env: &E) -> Result<()> {
        let (od, ad) = (self.obs.len(), self.action.len());
        if env.observation_dim() != od || env.action_dim() != ad {
            return Err(PbrlError::config(
                "env",
                format!(
                    "has observations of {} and actions of {}, the loop was made for {od} and {ad}",
                    env.observation_dim(),
                    env.action_dim()
                ),
            ));
        }
        Ok(())
    }

    fn evaluate<E: Env, H: PebbleHooks + ?Sized>(
        &mut self,
        env: &mut E,
        hooks: &mut H,
        progress: &mut dyn FnMut(&PebbleProgress),
    ) -> Result<EvalStats> {
        let seed = derive_seed(self.seed, Stream::EvalEpisode, self.step);
        let t = Instant::now();
        let e = hooks.evaluate(env, &mut self.agent, self.config.num_eval_episodes, seed)?;
        self.clock.add("evaluation", t.elapsed().as_secs_f64());
        progress(&PebbleProgress::Eval {
            step: self.step,
            mean_return: e.return_mean,
        });
        self.evals.push((self.step, e.clone()));
        // The next training step starts a fresh episode: evaluation used the environment.
        self.done = true;
        Ok(e)
    }

    /// One environment step with the learning scheduled before it: at an episode boundary close
    /// the last episode (and evaluate when due) and reset, choose the action, learn, step.
    fn one_step<E: Env, T: Teacher + ?Sized, H: PebbleHooks + ?Sized>(
        &mut self,
        env: &mut E,
        teacher: &mut T,
        hooks: &mut H,
        progress: &mut dyn FnMut(&PebbleProgress),
    ) -> Result<()> {
        if self.done {
            self.close_episode(env, hooks, progress)?;
            env.reset(
                Some(derive_seed(self.seed, Stream::Episode, self.episode)),
                &mut self.obs,
                &mut self.info,
            )?;
            self.episode += 1;
            (self.ep_return, self.ep_len) = (0.0, 0);
            self.done = false;
            hooks.episode_start(&mut self.act_rng);
        }
        // --- action (Alg. 1: uniform seed steps, then the behaviour policy) ---
        if self.step < self.config.num_seed_steps {
            let space = env.action_space();
            for ((a, lo), hi) in self.action.iter_mut().zip(space.low()).zip(space.high()) {
                *a = self.act_rng.random_range(*lo..=*hi);
            }
        } else {
            let t = Instant::now();
            hooks.act(
                &mut self.agent,
                &self.obs,
                self.ep_len,
                &mut self.act_rng,
                &mut self.action,
            );
            self.clock.add("act", t.elapsed().as_secs_f64());
        }
        self.learn(teacher, hooks, progress)?;
        self.env_step(env, hooks)
    }

    /// The episode that just ended (if any): reported, kept among the last 10 (B-Pref's margin),
    /// followed by the periodic evaluation when it is due.
    fn close_episode<E: Env, H: PebbleHooks + ?Sized>(
        &mut self,
        env: &mut E,
        hooks: &mut H,
        progress: &mut dyn FnMut(&PebbleProgress),
    ) -> Result<()> {
        let step = self.step;
        if step == 0 || self.ep_len == 0 {
            return Ok(());
        }
        progress(&PebbleProgress::Episode {
            step,
            true_return: self.ep_return,
        });
        if self.last10.len() == 10 {
            self.last10.pop_front();
        }
        self.last10.push_back((self.ep_return, self.ep_len));
        if step >= self.next_eval {
            self.evaluate(env, hooks, progress)?;
            while self.next_eval <= step {
                self.next_eval += self.config.eval_frequency;
            }
        }
        Ok(())
    }

    /// The learning scheduled before this step's environment step: the first feedback round
    /// (with the critic reset), later rounds every `num_interact` steps and one SAC update on r̂ψ
    /// per step after it, or, between the seed steps and the first feedback, unsupervised
    /// pre-training on the state entropy.
    fn learn<T: Teacher + ?Sized, H: PebbleHooks + ?Sized>(
        &mut self,
        teacher: &mut T,
        hooks: &mut H,
        progress: &mut dyn FnMut(&PebbleProgress),
    ) -> Result<()> {
        let step = self.step;
        let c = &self.config;
        let first_fb = c.first_feedback_step();
        if step == first_fb {
            self.first_feedback(teacher, progress)
        } else if step > first_fb {
            if self.total_fb < c.max_feedback && self.interact >= c.num_interact {
                let m = c
                    .reward_batch
                    .min((c.max_feedback - self.total_fb) as usize);
                let selection = c.feed_type;
                self.feedback(teacher, step, selection, m, progress)?;
                self.interact = 0;
            }
            let mut t = Instant::now();
            self.replay
                .sample_into(&mut self.sampler, &mut self.batch)?;
            let u = self.agent.update(&self.batch, step)?;
            self.scalars.record_sac(&u);
            self.clock.lap("sac_update", &mut t);
            hooks.after_update(step, &self.agent, &self.replay)?;
            self.clock.lap("hooks_update", &mut t);
            Ok(())
        } else if step > c.num_seed_steps {
            // Unsupervised pre-training: SAC on the k-NN state entropy ([PEBBLE] §4.1).
            let t = Instant::now();
            self.replay
                .sample_into(&mut self.sampler, &mut self.batch)?;
            let r = state_entropy_reward(
                &self.batch.obs,
                self.batch.batch_size,
                self.replay.observations(),
                self.replay.len(),
                self.obs.len(),
                c.top_k,
                &mut self.ent_stats,
            );
            self.batch.reward.copy_from_slice(&r);
            let u = self.agent.update(&self.batch, step)?;
            self.scalars.record_sac(&u);
            self.clock.add("unsup_update", t.elapsed().as_secs_f64());
            Ok(())
        } else {
            Ok(())
        }
    }

    /// First feedback: uniform queries, relabel, reset the critic, `reset_update` updates.
    fn first_feedback<T: Teacher + ?Sized>(
        &mut self,
        teacher: &mut T,
        progress: &mut dyn FnMut(&PebbleProgress),
    ) -> Result<()> {
        let m = self
            .config
            .reward_batch
            .min(self.config.max_feedback as usize)
            .max(1);
        self.feedback(teacher, self.step, QuerySelection::Uniform, m, progress)?;
        let t = Instant::now();
        self.agent.reset_critic();
        for i in 0..self.config.reset_update {
            self.replay
                .sample_into(&mut self.sampler, &mut self.batch)?;
            // Gated on the loop index, as `update_after_reset`.
            let u = self.agent.update(&self.batch, i as u64)?;
            self.scalars.record_sac(&u);
        }
        self.clock.add("sac_update", t.elapsed().as_secs_f64());
        self.interact = 0;
        Ok(())
    }

    /// Steps the environment with the chosen action and stores the transition: with the
    /// teacher's reward in the trajectory store, with r̂ψ(s, a) in the replay buffer.
    fn env_step<E: Env, H: PebbleHooks + ?Sized>(
        &mut self,
        env: &mut E,
        hooks: &mut H,
    ) -> Result<()> {
        let step = self.step;
        let mut t = Instant::now();
        let s = env.step(&self.action, &mut self.next_obs, &mut self.info)?;
        self.clock.lap("env_step", &mut t);
        let teacher_reward = hooks.teacher_reward(&s, &self.info);
        let r_hat = self.ensemble.reward(&self.obs, &self.action);
        self.clock.lap("reward_model", &mut t);
        if !r_hat.is_finite() {
            return Err(PbrlError::NonFinite {
                what: "r̂",
                value: r_hat as f64,
                context: format!("step {step}"),
            });
        }
        hooks.transition(&Transition {
            step,
            obs: &self.obs,
            action: &self.action,
            teacher_reward,
            learned_reward: r_hat,
            next_obs: &self.next_obs,
            end: s,
        });
        self.store
            .add(&self.obs, &self.action, teacher_reward, s.done());
        self.replay.add(
            &self.obs,
            &self.action,
            r_hat,
            &self.next_obs,
            s.terminated,
            s.truncated,
        )?;
        self.clock.lap("store", &mut t);
        self.ep_return += teacher_reward;
        self.ep_len += 1;
        self.done = s.done();
        std::mem::swap(&mut self.obs, &mut self.next_obs);
        self.step += 1;
        self.interact += 1;
        Ok(())
    }

    /// Writes the loop's full state into `state` (under its current prefix): π_θ (`agent.`), r̂ψ
    /// (`reward_model.`), the replay buffer (`replay.`), the trajectory store (`trajectories.`),
    /// the preference buffer (`preferences.`), every generator's position, the counters, the
    /// open episode's bookkeeping, the feedback rounds and the evaluations. With the same config,
    /// [`Pebble::load_state`] on a fresh loop continues exactly where this one is.
    pub fn save_state(&self, state: &mut autodiff::StateDict) -> Result<()> {
        state.scoped("agent.", |s| {
            self.agent.save_state(s).map_err(PbrlError::from)
        })?;
        state.scoped("reward_model.", |s| self.ensemble.save_state(s))?;
        state.scoped("replay.", |s| {
            self.replay.save_state(s).map_err(PbrlError::from)
        })?;
        state.scoped("trajectories.", |s| self.store.save_state(s))?;
        state.scoped("preferences.", |s| self.prefs.save_state(s))?;
        let rngs = [
            &self.act_rng,
            &self.sampler,
            &self.query_rng,
            &self.teacher_rng,
        ]
        .map(RngState::of);
        state.put_value("rngs", &rngs)?;
        state.put_value(
            "loop",
            &LoopState {
                seed: self.seed,
                step: self.step,
                episode: self.episode,
                done: self.done,
                ep_return: self.ep_return,
                ep_len: self.ep_len,
                interact: self.interact,
                total_fb: self.total_fb,
                next_eval: self.next_eval,
                last10: self.last10.iter().copied().collect(),
                ent_stats: self.ent_stats,
                obs: self.obs.clone(),
            },
        )?;
        state.put_value("rounds", &self.rounds)?;
        state.put_value("evals", &self.evals)?;
        self.scalars.save_state(state, "scalars")?;
        Ok(())
    }

    /// Restores a state written by [`Pebble::save_state`] into this loop, which must have been
    /// made with the same dimensions, config and seed. The environment is brought to the loop's
    /// state by the next [`Pebble::run_until`]: nothing to do between episodes; inside one, it is
    /// reset with the episode's seed and the episode's stored actions are replayed (checking
    /// that the observations come out identical).
    pub fn load_state(&mut self, state: &mut autodiff::StateDict) -> Result<()> {
        let l: LoopState = state.value("loop")?;
        let bad = |reason: String| PbrlError::checkpoint(state.origin(), reason);
        if l.seed != self.seed {
            return Err(bad(format!(
                "the loop was saved with seed {}, this one has seed {}",
                l.seed, self.seed
            )));
        }
        if l.obs.len() != self.obs.len()
            || l.last10.len() > 10
            || l.step > self.config.num_train_steps
        {
            return Err(bad(format!(
                "loop state: observation of {} values (expected {}), {} recent episodes, step {}",
                l.obs.len(),
                self.obs.len(),
                l.last10.len(),
                l.step
            )));
        }
        let [a, b, c, d]: [RngState; 4] = state.value("rngs")?;
        let restore = |r: &RngState| {
            r.restore()
                .ok_or_else(|| PbrlError::checkpoint(state.origin(), "unreadable generator state"))
        };
        let rngs = [restore(&a)?, restore(&b)?, restore(&c)?, restore(&d)?];
        let rounds: Vec<FeedbackRound> = state.value("rounds")?;
        let evals: Vec<(u64, EvalStats)> = state.value("evals")?;
        self.scalars.load_state(state, "scalars")?;
        state.scoped("agent.", |s| {
            self.agent.load_state(s).map_err(PbrlError::from)
        })?;
        state.scoped("reward_model.", |s| self.ensemble.load_state(s))?;
        state.scoped("replay.", |s| {
            self.replay.load_state(s).map_err(PbrlError::from)
        })?;
        state.scoped("trajectories.", |s| self.store.load_state(s))?;
        state.scoped("preferences.", |s| self.prefs.load_state(s))?;
        [self.act_rng, self.sampler, self.query_rng, self.teacher_rng] = rngs;
        (self.step, self.episode, self.done) = (l.step, l.episode, l.done);
        (self.ep_return, self.ep_len) = (l.ep_return, l.ep_len);
        (self.interact, self.total_fb, self.next_eval) = (l.interact, l.total_fb, l.next_eval);
        self.last10 = l.last10.into_iter().collect();
        self.ent_stats = l.ent_stats;
        self.obs = l.obs;
        (self.rounds, self.evals) = (rounds, evals);
        self.env_synced = false;
        Ok(())
    }

    /// Replays the open episode (see [`Pebble::load_state`]) with [`OpenEpisode::replay`],
    /// which must end in the saved observation.
    fn sync_env<E: Env>(&mut self, env: &mut E) -> Result<()> {
        self.env_synced = true;
        if self.done {
            return Ok(());
        }
        let n = self.ep_len;
        if self.episode == 0 {
            return Err(PbrlError::config(
                "replay_capacity",
                format!(
                    "{} is smaller than the episode to resume ({n} steps)",
                    self.replay.capacity()
                ),
            ));
        }
        let saved_obs = std::mem::take(&mut self.obs);
        self.obs = vec![0.0; saved_obs.len()];
        let open = OpenEpisode {
            seed: self.seed,
            index: self.episode - 1,
            len: n,
        };
        open.replay(
            env,
            &self.replay,
            "replay_capacity",
            &mut self.obs,
            &mut self.info,
        )
        .map_err(|e| match e {
            RlError::Config { key, reason } => PbrlError::Config { key, reason },
            RlError::Env(e) => PbrlError::Env(Box::new(e)),
            e => e.into(),
        })?;
        if self.obs != saved_obs {
            return Err(PbrlError::config(
                "env",
                "the replayed episode ends in another observation than the saved one",
            ));
        }
        Ok(())
    }

    /// One feedback round of `m` queries: select, ask, store, train r̂ψ, relabel the replay.
    fn feedback<T: Teacher + ?Sized>(
        &mut self,
        teacher: &mut T,
        step: u64,
        selection: QuerySelection,
        m: usize,
        progress: &mut dyn FnMut(&PebbleProgress),
    ) -> Result<()> {
        let c = &self.config;
        let first_id = self.prefs.counts().asked;
        let mut t = Instant::now();
        let queries = select_queries(
            selection,
            &self.store,
            &mut self.ensemble,
            &self.prefs,
            m,
            c.large_batch,
            c.segment,
            c.segment_starts,
            first_id,
            &mut self.query_rng,
        )?;
        self.clock.lap("feedback_queries", &mut t);
        // B-Pref margin: mean of the last 10 teacher returns, scaled to a segment (× T / H).
        let margin = if self.last10.is_empty() {
            0.0
        } else {
            let n = self.last10.len() as f64;
            let mean_ret = self.last10.iter().map(|x| x.0).sum::<f64>() / n;
            let mean_len = self.last10.iter().map(|x| x.1 as f64).sum::<f64>() / n;
            mean_ret * c.segment as f64 / mean_len.max(1.0)
        };
        let round = self.rounds.len();
        let answers = teacher.answer(
            &queries,
            &TeacherContext { round, margin },
            &mut self.teacher_rng,
        )?;
        self.clock.lap("feedback_teacher", &mut t);
        if answers.len() != queries.len() {
            return Err(PbrlError::config(
                "teacher",
                format!(
                    "returned {} answers to {} queries",
                    answers.len(),
                    queries.len()
                ),
            ));
        }
        self.prefs.put(&queries, &answers);
        let stored = answers.iter().filter(|a| **a != Answer::Skip).count();
        let train = self.ensemble.train(&self.prefs)?;
        self.clock.lap("feedback_reward_training", &mut t);
        let r = FeedbackRound {
            step,
            round,
            queries: queries.len(),
            stored,
            counts: self.prefs.counts(),
            train,
        };
        self.total_fb += match c.feedback_budget {
            FeedbackBudget::Queries => m as u64,
            FeedbackBudget::Labels => r.stored as u64,
        };
        self.rounds.push(r);
        self.scalars.record("reward/loss", train.loss);
        self.scalars.record("reward/accuracy", train.accuracy);
        self.scalars.record("reward/epochs", train.epochs as f64);
        progress(&PebbleProgress::Feedback(r));
        let t = Instant::now();
        self.ensemble.relabel(&mut self.replay)?;
        self.clock
            .add("feedback_relabel", t.elapsed().as_secs_f64());
        Ok(())
    }
}
