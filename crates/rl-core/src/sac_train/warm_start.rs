//! Warm-starting a SAC run from an expert before online training ([`SacTrainer::warm_start`]).
//!
//! Reaching a high success rate on the Sawyer tasks with SAC from scratch takes about 10⁶ steps
//! (the official victims' budget). A scripted expert shortens that, in three phases that all run
//! before the trainer's first online step:
//!
//! 1. **Demonstrations and DAgger** (Ross et al., 2011). Round 0 runs the expert with Gaussian
//!    action noise; every later round runs the current actor deterministically. Every visited
//!    state is labelled with the expert's action, and every transition (with the task's true
//!    reward) goes into the trainer's replay buffer.
//! 2. **Behaviour cloning** after each round: Adam steps on the actor's mean, minimising
//!    mean‖tanh μ(s) − a*(s)‖² over the aggregated labels (the log-σ head is left to SAC).
//! 3. **Critic warm-up**: SAC critic steps (eq. (3), targets from the cloned actor) with the
//!    target EMA, so the first actor steps of online SAC follow a critic that has seen the data.
//!
//! Online SAC then continues from that agent and replay buffer unchanged (set `num_seed_steps`
//! to 0 so it does not throw the cloned policy away for uniform actions). Episode `k` of the
//! warm start resets with `derive_seed(seed, Demo, k)`: never a training or evaluation episode.

use super::SacTrainer;
use crate::error::{Result, RlError};
use crate::policy::{ActMode, Policy};
use crate::seeding::{RngState, Stream, derive_seed, stream_rng};
use autodiff::{Adam, AdamConfig, StateDict, Tape};
use envs::{Env, Info};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Settings of [`SacTrainer::warm_start`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WarmStartConfig {
    /// Episodes of the noisy expert (round 0).
    pub demo_episodes: usize,
    /// Std of the Gaussian noise added to the expert's actions in round 0 (then clipped to ±1).
    pub demo_noise: f64,
    /// DAgger rounds after round 0, each running the cloned actor.
    pub dagger_rounds: usize,
    /// Episodes per DAgger round.
    pub dagger_episodes: usize,
    /// Behaviour-cloning Adam steps after every round.
    pub bc_updates: usize,
    /// Rows per behaviour-cloning step.
    pub bc_batch_size: usize,
    /// Learning rate of the behaviour-cloning Adam (its own optimiser, not the actor's SAC one).
    pub bc_lr: f64,
    /// SAC critic steps on the collected transitions after the last round.
    pub critic_updates: usize,
    /// During online SAC, one behaviour-cloning step on the expert labels after every this many
    /// SAC updates (0: none). Without it SAC's first actor steps, following a critic that has
    /// only seen near-expert actions, undo the cloned policy within a few thousand updates.
    pub online_bc_every: u64,
    /// Learning rate of the online behaviour-cloning Adam (its own optimiser).
    pub online_bc_lr: f64,
}

impl Default for WarmStartConfig {
    /// 20 noisy demonstrations (σ = 0.3), 4 DAgger rounds of 10 episodes, 2000 cloning steps of
    /// 256 rows at lr 1e-3 per round, 5000 critic steps; online, a cloning step at lr 1e-4 (the
    /// actor's SAC rate) after every SAC update.
    fn default() -> Self {
        WarmStartConfig {
            demo_episodes: 20,
            demo_noise: 0.3,
            dagger_rounds: 4,
            dagger_episodes: 10,
            bc_updates: 2000,
            bc_batch_size: 256,
            bc_lr: 1e-3,
            critic_updates: 5000,
            online_bc_every: 1,
            online_bc_lr: 1e-4,
        }
    }
}

impl WarmStartConfig {
    /// Checks every value's domain.
    pub fn validate(&self) -> Result<()> {
        if self.demo_episodes == 0 {
            return Err(RlError::config(
                "warm_start.demo_episodes",
                "must be at least 1",
            ));
        }
        if !(self.demo_noise.is_finite() && self.demo_noise >= 0.0) {
            return Err(RlError::config(
                "warm_start.demo_noise",
                format!("{} is not a finite std ≥ 0", self.demo_noise),
            ));
        }
        if self.bc_batch_size == 0 {
            return Err(RlError::config(
                "warm_start.bc_batch_size",
                "must be at least 1",
            ));
        }
        if !(self.bc_lr.is_finite() && self.bc_lr > 0.0) {
            return Err(RlError::config(
                "warm_start.bc_lr",
                format!("{} is not a finite rate > 0", self.bc_lr),
            ));
        }
        if !(self.online_bc_lr.is_finite() && self.online_bc_lr > 0.0) {
            return Err(RlError::config(
                "warm_start.online_bc_lr",
                format!("{} is not a finite rate > 0", self.online_bc_lr),
            ));
        }
        if self.dagger_rounds > 0 && self.dagger_episodes == 0 {
            return Err(RlError::config(
                "warm_start.dagger_episodes",
                "must be at least 1 when dagger_rounds > 0",
            ));
        }
        Ok(())
    }
}

/// One warm-start round's record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WarmStartRound {
    /// 0 for the noisy expert, then the DAgger rounds.
    pub round: usize,
    /// Fraction of this round's episodes that reached `info["success"]` at some step.
    pub success_rate: f64,
    /// Mean return of this round's episodes.
    pub return_mean: f64,
    /// Behaviour-cloning loss of the last step after the round.
    pub bc_loss: f64,
    /// Expert-labelled states so far.
    pub labels: usize,
}

/// What [`SacTrainer::warm_start`] did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WarmStartReport {
    /// One record per round.
    pub rounds: Vec<WarmStartRound>,
    /// Environment steps taken (all stored in the replay buffer).
    pub env_steps: u64,
    /// Critic loss of the last warm-up step (`None` without critic steps).
    pub critic_loss: Option<f64>,
}

/// Behaviour cloning on the warm start's labels between online SAC updates.
pub(super) struct Regulariser {
    pub(super) labels: Labels,
    pub(super) bc: BehaviourCloning,
    pub(super) rng: ChaCha8Rng,
    pub(super) every: u64,
    pub(super) updates: u64,
}

impl Regulariser {
    /// Writes the labels, the cloning Adam, the generator and the counters into `state`.
    pub(super) fn save_state(&self, state: &mut StateDict) -> autodiff::Result<()> {
        let rows = self.labels.act.len() / self.bc.act_dim.max(1);
        state.put_slice("labels.obs", &self.labels.obs, &[rows, self.bc.obs_dim])?;
        state.put_slice("labels.act", &self.labels.act, &[rows, self.bc.act_dim])?;
        state.put_adam("bc_adam.", &self.bc.adam)?;
        state.put_value("rows", &rows)?;
        state.put_value("rng", &RngState::of(&self.rng))?;
        state.put_value("every", &self.every)?;
        state.put_value("updates", &self.updates)?;
        state.put_value("batch", &self.bc.batch)?;
        state.put_value("lr", &self.bc.adam.lr())
    }

    /// Restores a state written by [`save_state`](Self::save_state) for `agent`'s actor.
    pub(super) fn load_state(
        state: &mut StateDict,
        agent: &crate::sac::SacAgent,
    ) -> autodiff::Result<Self> {
        let (od, ad) = (agent.obs_dim, agent.act_dim);
        let rows = state.value::<usize>("rows")?;
        let obs = state.take_tensor("labels.obs", &[rows, od])?;
        let act = state.take_tensor("labels.act", &[rows, ad])?;
        let config = WarmStartConfig {
            bc_batch_size: state.value("batch")?,
            bc_lr: state.value("lr")?,
            ..WarmStartConfig::default()
        };
        let mut bc = BehaviourCloning::new(agent, &config);
        state.load_adam("bc_adam.", &mut bc.adam)?;
        let rng: RngState = state.value("rng")?;
        Ok(Regulariser {
            labels: Labels {
                obs: obs.data().to_vec(),
                act: act.data().to_vec(),
            },
            bc,
            rng: rng.restore().ok_or_else(|| autodiff::Error::StateValue {
                path: state.origin().to_path_buf(),
                key: "rng".into(),
                reason: "unreadable generator state".into(),
            })?,
            every: state.value("every")?,
            updates: state.value("updates")?,
        })
    }

    /// Called after every SAC update: a cloning step after every `every`-th.
    pub(super) fn after_update(&mut self, agent: &mut crate::sac::SacAgent) -> Result<()> {
        self.updates += 1;
        if self.updates.is_multiple_of(self.every) {
            self.bc.step(agent, &self.labels, &mut self.rng)?;
        }
        Ok(())
    }
}

/// Expert-labelled states: `obs` rows with the expert's action `act` for each.
pub(super) struct Labels {
    pub(super) obs: Vec<f32>,
    pub(super) act: Vec<f32>,
}

impl SacTrainer {
    /// Runs the warm start of the module docs on `env` with `expert` (a map from an
    /// observation to an action in [-1, 1]^|A|), before any online step. The trainer's agent
    /// and replay buffer come out trained and filled; its step counter stays 0.
    pub fn warm_start(
        &mut self,
        env: &mut dyn Env,
        expert: &mut dyn FnMut(&[f32]) -> Vec<f32>,
        config: &WarmStartConfig,
        progress: &mut dyn FnMut(&WarmStartRound),
    ) -> Result<WarmStartReport> {
        self.check_warm_start(env, config)?;
        let mut demo = Demonstrations::new(self.seed, self.agent.obs_dim, self.agent.act_dim);
        let mut bc_rng = stream_rng(self.seed, Stream::Demo, 1);
        let mut bc = BehaviourCloning::new(&self.agent, config);
        let mut report = WarmStartReport {
            rounds: Vec::new(),
            env_steps: 0,
            critic_loss: None,
        };
        for round in 0..=config.dagger_rounds {
            // 1. Round 0: the noisy expert; later rounds: DAgger with the cloned actor.
            let episodes = if round == 0 {
                config.demo_episodes
            } else {
                config.dagger_episodes
            };
            let (mut successes, mut return_sum) = (0usize, 0.0f64);
            for _ in 0..episodes {
                let noise = (round == 0).then_some(config.demo_noise);
                let (success, ret, steps) = self.labelled_episode(env, expert, noise, &mut demo)?;
                successes += usize::from(success);
                return_sum += ret;
                report.env_steps += steps;
            }
            // 2. Behaviour cloning on every label so far.
            let mut bc_loss = f64::NAN;
            for _ in 0..config.bc_updates {
                bc_loss = bc.step(&mut self.agent, &demo.labels, &mut bc_rng)?;
            }
            let record = WarmStartRound {
                round,
                success_rate: successes as f64 / episodes.max(1) as f64,
                return_mean: return_sum / episodes.max(1) as f64,
                bc_loss,
                labels: demo.labels.act.len() / self.agent.act_dim,
            };
            progress(&record);
            report.rounds.push(record);
        }
        // 3. Critic warm-up.
        report.critic_loss = self.warm_up_critic(config.critic_updates)?;
        if config.online_bc_every > 0 {
            let online = WarmStartConfig {
                bc_lr: config.online_bc_lr,
                ..config.clone()
            };
            self.regulariser = Some(Box::new(Regulariser {
                bc: BehaviourCloning::new(&self.agent, &online),
                labels: demo.labels,
                rng: stream_rng(self.seed, Stream::Demo, 2),
                every: config.online_bc_every,
                updates: 0,
            }));
        }
        self.warm_start_rows = report.env_steps;
        Ok(report)
    }

    /// The warm start's preconditions: a valid config, a fresh trainer, the agent's spaces.
    fn check_warm_start(&self, env: &dyn Env, config: &WarmStartConfig) -> Result<()> {
        config.validate()?;
        if !self.is_fresh() {
            return Err(RlError::config(
                "warm_start",
                "must run before the first online step",
            ));
        }
        let (od, ad) = (self.agent.obs_dim, self.agent.act_dim);
        if env.observation_dim() != od || env.action_dim() != ad {
            return Err(RlError::config(
                "warm_start",
                format!(
                    "the environment has {}-D observations and {}-D actions, the agent {od} and {ad}",
                    env.observation_dim(),
                    env.action_dim()
                ),
            ));
        }
        Ok(())
    }

    /// One episode driven by the expert with Gaussian noise of std `noise` (round 0) or, for
    /// `None`, by the actor's deterministic action (DAgger); every state is labelled with the
    /// expert's action and every transition stored in the replay buffer. Returns (success,
    /// return, steps).
    fn labelled_episode(
        &mut self,
        env: &mut dyn Env,
        expert: &mut dyn FnMut(&[f32]) -> Vec<f32>,
        noise: Option<f64>,
        demo: &mut Demonstrations,
    ) -> Result<(bool, f64, u64)> {
        let ad = self.agent.act_dim;
        let d = demo;
        env.reset(
            Some(derive_seed(self.seed, Stream::Demo, d.episode)),
            &mut d.obs,
            &mut d.info,
        )?;
        d.episode += 1;
        let (mut success, mut ret, mut steps) = (false, 0.0f64, 0u64);
        loop {
            let label = expert(&d.obs);
            if label.len() != ad {
                return Err(RlError::Dimension {
                    what: "warm start: expert action",
                    expected: ad,
                    got: label.len(),
                });
            }
            match noise {
                Some(sigma) => {
                    for (a, &l) in d.action.iter_mut().zip(&label) {
                        let n: f64 = StandardNormal.sample(&mut d.noise_rng);
                        *a = (f64::from(l) + sigma * n).clamp(-1.0, 1.0) as f32;
                    }
                }
                None => {
                    self.agent.act(
                        &d.obs,
                        ActMode::Deterministic,
                        &mut d.noise_rng,
                        &mut d.action,
                    );
                }
            }
            d.labels.obs.extend_from_slice(&d.obs);
            d.labels
                .act
                .extend(label.iter().map(|&l| l.clamp(-1.0, 1.0)));
            let s = env.step(&d.action, &mut d.next_obs, &mut d.info)?;
            if !s.reward.is_finite() {
                return Err(RlError::NonFinite {
                    what: "environment reward (warm start)",
                    update: 0,
                    value: s.reward,
                });
            }
            success |= d.info.get(Info::SUCCESS) == Some(1.0);
            ret += s.reward;
            self.buffer.add(
                &d.obs,
                &d.action,
                s.reward as f32,
                &d.next_obs,
                s.terminated,
                s.truncated,
            )?;
            steps += 1;
            std::mem::swap(&mut d.obs, &mut d.next_obs);
            if s.done() {
                return Ok((success, ret, steps));
            }
        }
    }

    /// Critic warm-up: `updates` eq. (3) steps with the target EMA on its schedule, no actor
    /// steps; returns the last critic loss.
    fn warm_up_critic(&mut self, updates: usize) -> Result<Option<f64>> {
        let mut critic_loss = None;
        for k in 1..=updates as u64 {
            self.buffer
                .sample_into(&mut self.sampler_rng, &mut self.batch)?;
            critic_loss = Some(f64::from(self.agent.update_critic(&self.batch)?));
            if k.is_multiple_of(self.agent.config.critic_target_update_frequency) {
                self.agent.soft_update_targets();
            }
        }
        if !self.agent.all_finite() {
            return Err(RlError::NonFinite {
                what: "parameters after the warm start",
                update: 0,
                value: f64::NAN,
            });
        }
        Ok(critic_loss)
    }
}

/// The rounds' collection state: the expert labels so far, the episode counter, the noise
/// generator and the step buffers.
struct Demonstrations {
    labels: Labels,
    episode: u64,
    noise_rng: ChaCha8Rng,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<f32>,
    info: Info,
}

impl Demonstrations {
    fn new(seed: u64, obs_dim: usize, act_dim: usize) -> Self {
        Demonstrations {
            labels: Labels {
                obs: Vec::new(),
                act: Vec::new(),
            },
            episode: 0,
            noise_rng: stream_rng(seed, Stream::Demo, 0),
            obs: vec![0.0; obs_dim],
            next_obs: vec![0.0; obs_dim],
            action: vec![0.0; act_dim],
            info: Info::new(),
        }
    }
}

/// Adam on the actor's mean head: mean over rows and action dimensions of (tanh μ(s) − a*)².
pub(super) struct BehaviourCloning {
    pub(super) adam: Adam<f32>,
    tape: Tape<f32>,
    obs: Vec<f32>,
    act: Vec<f32>,
    batch: usize,
    obs_dim: usize,
    act_dim: usize,
}

impl BehaviourCloning {
    fn new(agent: &crate::sac::SacAgent, config: &WarmStartConfig) -> Self {
        let adam = Adam::new(
            agent.actor.params(),
            AdamConfig {
                lr: config.bc_lr,
                ..AdamConfig::default()
            },
        );
        BehaviourCloning {
            adam,
            tape: Tape::new(),
            obs: Vec::new(),
            act: Vec::new(),
            batch: config.bc_batch_size,
            obs_dim: agent.obs_dim,
            act_dim: agent.act_dim,
        }
    }

    fn step(
        &mut self,
        agent: &mut crate::sac::SacAgent,
        labels: &Labels,
        rng: &mut ChaCha8Rng,
    ) -> Result<f64> {
        let (od, ad) = (agent.obs_dim, agent.act_dim);
        let rows = labels.act.len() / ad;
        if rows == 0 {
            return Err(RlError::config("warm_start", "no expert labels to clone"));
        }
        let b = self.batch;
        self.obs.clear();
        self.act.clear();
        for _ in 0..b {
            let i = rng.random_range(0..rows);
            self.obs
                .extend_from_slice(&labels.obs[i * od..(i + 1) * od]);
            self.act
                .extend_from_slice(&labels.act[i * ad..(i + 1) * ad]);
        }
        self.tape.reset();
        let tape = &self.tape;
        let out = agent
            .actor
            .net()
            .forward(tape, tape.constant_slice(&self.obs, &[b, od]));
        let mean = out.slice_last(0, ad).tanh();
        let diff = mean - tape.constant_slice(&self.act, &[b, ad]);
        let loss = diff.square().mean();
        let value = f64::from(loss.item());
        if !value.is_finite() {
            return Err(RlError::NonFinite {
                what: "behaviour-cloning loss",
                update: 0,
                value,
            });
        }
        loss.backward();
        self.tape.write_param_grads(agent.actor.params_mut());
        self.adam
            .step(agent.actor.params_mut())
            .map_err(|source| RlError::Optimizer {
                what: "behaviour cloning",
                source,
            })?;
        Ok(value)
    }
}
