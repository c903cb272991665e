//! The learned baselines BATTLE compares against ([RAT] §5, Tables 4 and 6; spec:
//! docs/baselines.md §1 and §3): SA-RL (Zhang et al., ICLR 2021, "optimal state
//! adversary") and PA-AD (Sun et al., ICLR 2022, actor–director). Both are PPO agents in a
//! victim-in-the-loop MDP; this module holds the PPO core they share.
//!
//! The PPO core mirrors [`rl_core::PpoLearner::update`] step for step (same initialisation
//! streams, the same losses [`clipped_surrogate_loss`] ([PPO] eq. (7)) and
//! [`clipped_value_loss`], the same minibatch sampler), but owns its networks and optimisers so
//! that an attack can be checkpointed and restored (`PpoLearner` exposes no mutable access to
//! its parameters or optimiser state). A test checks that both give the same parameters.

mod pa_ad;
mod sa_rl;

pub use pa_ad::{
    PaAdActor, PaAdActorConfig, PaAdAttack, PaAdConfig, PaAdSign, PolicyOutput, RandomStart,
};
pub use sa_rl::{SaRlAttack, SaRlConfig};

use crate::attack::{AttackLosses, put_error, state_error};
use crate::error::AdversaryError;
use autodiff::{Adam, AdamConfig, Mlp, MlpScratch, StateDict, Tape, Tensor, clip_grad_norm_stores};
use rand::Rng;
use rl_core::{
    ActMode, CRITIC_OUT_GAIN, CRITIC_PREFIX, GaeBootstrap, GaussianPolicy, Minibatches, PpoConfig,
    PpoStats, RlError, RolloutBuffer, StepEnd, Stream, ValueOptimizer, clipped_surrogate_loss,
    clipped_value_loss, layer_init_mlp, stream_rng,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// PPO hyper-parameters of an attack's policy (the SA-RL adversary, the PA-AD director).
///
/// `Default` = BATTLE's Table 4 (appendix; docs/baselines.md §1.5) over the ATLA code's PPO
/// (docs/baselines.md §1.3): lr 5e-5, 32 minibatches ("mini-batch 32" is ATLA's minibatch *count*),
/// clip 0.2, entropy 0, γ 0.99, λ 0.95, 3 hidden layers of 256; rollout 2048 steps, 10 epochs,
/// Adam ε 1e-5, clipped value loss, per-minibatch advantage normalisation, initial σ 1 (ATLA).
/// Table 4's "KL target 0.01" is ATLA's `max_kl`, used only by TRPO (§7 item 7), so
/// `target_kl` is off. Rewards are used as passed (no reward filter: BATTLE's reward is the
/// learned preference reward, already bounded by a tanh), observations as passed (the
/// perturbation space is the victim's observation space).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoAttackConfig {
    /// Steps per rollout T (ATLA 2048); one PPO update per full rollout.
    pub num_steps: usize,
    /// Passes over each rollout (ATLA `ppo_epochs` 10).
    pub update_epochs: usize,
    /// Minibatches per epoch (Table 4 "mini-batch 32" = ATLA `num_minibatches`).
    pub num_minibatches: usize,
    /// Policy Adam learning rate (Table 4: 5e-5).
    pub learning_rate: f64,
    /// Critic Adam learning rate (separate optimiser as ATLA; Table 4 lists one rate, 5e-5).
    pub value_learning_rate: f64,
    /// Adam ε (ATLA 1e-5).
    pub adam_eps: f64,
    /// Discount γ (Table 4: 0.99).
    pub gamma: f64,
    /// GAE λ (Table 4: 0.95).
    pub gae_lambda: f64,
    /// Bootstrap convention of GAE ([`GaeBootstrap::Correct`]; ATLA's is `AtlaCode`).
    pub gae_bootstrap: GaeBootstrap,
    /// Surrogate clip ε (Table 4: 0.2).
    pub clip_coef: f64,
    /// Clip the value loss around the rollout values (ATLA true).
    pub clip_vloss: bool,
    /// Value clip range (ATLA 0.2).
    pub vf_clip_coef: f64,
    /// Normalise advantages per minibatch (ATLA true).
    pub norm_adv: bool,
    /// Entropy bonus (Table 4: 0).
    pub ent_coef: f64,
    /// Global gradient-norm clip per network; `None` = off (ATLA).
    pub max_grad_norm: Option<f64>,
    /// KL early stop; `None` = off (see the type docs).
    pub target_kl: Option<f64>,
    /// Hidden width of policy and critic (Table 4: 256).
    pub hidden_dim: usize,
    /// Hidden layers of policy and critic (Table 4: 3).
    pub hidden_depth: usize,
    /// Initial policy σ (ATLA: the adversary always starts at 1).
    pub initial_std: f64,
}

impl Default for PpoAttackConfig {
    /// BATTLE appendix Table 4 with ATLA's PPO for the rest (see the type docs).
    fn default() -> Self {
        PpoAttackConfig {
            num_steps: 2048,
            update_epochs: 10,
            num_minibatches: 32,
            learning_rate: 5e-5,
            value_learning_rate: 5e-5,
            adam_eps: 1e-5,
            gamma: 0.99,
            gae_lambda: 0.95,
            gae_bootstrap: GaeBootstrap::Correct,
            clip_coef: 0.2,
            clip_vloss: true,
            vf_clip_coef: 0.2,
            norm_adv: true,
            ent_coef: 0.0,
            max_grad_norm: None,
            target_kl: None,
            hidden_dim: 256,
            hidden_depth: 3,
            initial_std: 1.0,
        }
    }
}

impl PpoAttackConfig {
    /// The equivalent [`PpoConfig`] (no normalisers, no annealing, separate critic optimiser).
    pub fn to_ppo_config(&self) -> PpoConfig {
        PpoConfig {
            num_steps: self.num_steps,
            gamma: self.gamma,
            gae_lambda: self.gae_lambda,
            gae_bootstrap: self.gae_bootstrap,
            update_epochs: self.update_epochs,
            num_minibatches: self.num_minibatches,
            learning_rate: self.learning_rate,
            value_learning_rate: self.value_learning_rate,
            value_optimizer: ValueOptimizer::Separate,
            adam_eps: self.adam_eps,
            anneal_lr: false,
            max_grad_norm: self.max_grad_norm,
            target_kl: self.target_kl,
            clip_coef: self.clip_coef,
            clip_vloss: self.clip_vloss,
            vf_clip_coef: self.vf_clip_coef,
            norm_adv: self.norm_adv,
            ent_coef: self.ent_coef,
            hidden_dim: self.hidden_dim,
            hidden_depth: self.hidden_depth,
            initial_std: self.initial_std,
            norm_obs: false,
            norm_reward: false,
            reward_clip: None,
            ..PpoConfig::default()
        }
    }

    /// Checks every value (the error names the field).
    pub fn validate(&self) -> Result<(), AdversaryError> {
        self.to_ppo_config().validate().map_err(|e| match e {
            RlError::Config { key, reason } => AdversaryError::Config {
                key: format!("ppo.{key}"),
                reason,
            },
            other => AdversaryError::Rl(Box::new(other)),
        })
    }
}

/// The sample the policy drew at the last `perturb`, waiting for its reward in `observe`.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Pending {
    obs: Vec<f32>,
    action: Vec<f32>,
    log_prob: f32,
    value: f32,
}

/// PPO in a victim-in-the-loop MDP: the Gaussian policy, the critic, their optimisers and the
/// rollout being collected (see the [module docs](self)).
#[derive(Clone, Debug)]
pub(crate) struct PpoCore {
    config: PpoAttackConfig,
    policy: GaussianPolicy,
    value: Mlp<f32>,
    mean_opt: Adam<f32>,
    log_std_opt: Adam<f32>,
    value_opt: Adam<f32>,
    buffer: RolloutBuffer,
    minibatches: Minibatches,
    scratch: MlpScratch<f32>,
    mb_advantages: Vec<f32>,
    pending: Option<Pending>,
    spare: Option<Pending>,
    last_next_obs: Vec<f32>,
    dropped: u64,
    updates: u64,
}

impl PpoCore {
    /// Networks initialised exactly as [`rl_core::PpoLearner::new`] does for the same seed.
    pub(crate) fn new(
        obs_dim: usize,
        act_dim: usize,
        config: &PpoAttackConfig,
        seed: u64,
    ) -> Result<Self, AdversaryError> {
        config.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(AdversaryError::Config {
                key: "dimensions".into(),
                reason: format!("observation ({obs_dim}) and action ({act_dim}) must be ≥ 1"),
            });
        }
        let mut init_rng = stream_rng(seed, Stream::Init, 0);
        let (hidden, depth) = (config.hidden_dim, config.hidden_depth);
        let policy = GaussianPolicy::new(
            obs_dim,
            act_dim,
            hidden,
            depth,
            config.initial_std,
            &mut init_rng,
        );
        let value = layer_init_mlp(
            CRITIC_PREFIX,
            obs_dim,
            hidden,
            depth,
            1,
            CRITIC_OUT_GAIN,
            &mut init_rng,
        );
        let adam = |lr| AdamConfig {
            lr,
            eps: config.adam_eps,
            ..AdamConfig::default()
        };
        Ok(PpoCore {
            mean_opt: Adam::new(policy.mean_net().params(), adam(config.learning_rate)),
            log_std_opt: Adam::new(policy.log_std(), adam(config.learning_rate)),
            value_opt: Adam::new(value.params(), adam(config.value_learning_rate)),
            buffer: RolloutBuffer::new(config.num_steps, obs_dim, act_dim),
            config: config.clone(),
            policy,
            value,
            minibatches: Minibatches::new(),
            scratch: MlpScratch::default(),
            mb_advantages: Vec::new(),
            pending: None,
            spare: None,
            last_next_obs: vec![0.0; obs_dim],
            dropped: 0,
            updates: 0,
        })
    }

    pub(crate) fn policy(&self) -> &GaussianPolicy {
        &self.policy
    }

    pub(crate) fn value_net(&self) -> &Mlp<f32> {
        &self.value
    }

    pub(crate) fn buffer(&self) -> &RolloutBuffer {
        &self.buffer
    }

    pub(crate) fn num_updates(&self) -> u64 {
        self.updates
    }

    fn value_of(&mut self, obs: &[f32]) -> f32 {
        let mut v = [0.0_f32];
        self.value.predict_into(obs, 1, &mut v, &mut self.scratch);
        v[0]
    }

    /// The policy's action for `obs`: the mean μ(obs) (deterministic; nothing is recorded) or a
    /// sample x ~ N(μ, σ²), remembered with its log-probability and V(obs) for the next
    /// [`PpoCore::record`].
    pub(crate) fn act(
        &mut self,
        obs: &[f32],
        mode: ActMode,
        rng: &mut (impl Rng + ?Sized),
        action: &mut [f32],
    ) {
        match mode {
            ActMode::Deterministic => {
                self.policy.mean_into(obs, action, &mut self.scratch);
                if let Some(p) = self.pending.take() {
                    self.spare = Some(p);
                }
            }
            ActMode::Sample => {
                let log_prob = self.policy.sample_into(obs, rng, action, &mut self.scratch);
                let value = self.value_of(obs);
                let mut p = self
                    .pending
                    .take()
                    .or_else(|| self.spare.take())
                    .unwrap_or_else(|| Pending {
                        obs: Vec::new(),
                        action: Vec::new(),
                        log_prob: 0.0,
                        value: 0.0,
                    });
                p.obs.clear();
                p.obs.extend_from_slice(obs);
                p.action.clear();
                p.action.extend_from_slice(action);
                p.log_prob = log_prob;
                p.value = value;
                self.pending = Some(p);
            }
        }
    }

    /// Stores the pending sample with its reward and how the step ended (a time-limit
    /// truncation bootstraps from V(next_obs)). Without a pending sample (the step was acted
    /// deterministically) nothing is stored; a step that arrives while a full rollout awaits its
    /// update is dropped and counted.
    pub(crate) fn record(
        &mut self,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) {
        let Some(p) = self.pending.take() else {
            return;
        };
        if self.buffer.is_full() {
            self.dropped += 1;
        } else {
            let end = if terminated {
                StepEnd::Terminated
            } else if truncated {
                StepEnd::Truncated {
                    final_value: self.value_of(next_obs),
                }
            } else {
                StepEnd::Continue
            };
            self.buffer
                .push(&p.obs, &p.action, p.log_prob, reward, p.value, end);
            self.last_next_obs.copy_from_slice(next_obs);
        }
        // Consumed: keep its buffers for the next sample.
        self.spare = Some(p);
    }

    /// A PPO update when the rollout is full ([PPO] Alg. 1): GAE with V(last next_obs) as the
    /// end-of-rollout bootstrap, then the epochs; the rollout is cleared afterwards.
    pub(crate) fn update_if_full(
        &mut self,
        rng: &mut (impl Rng + ?Sized),
        attack: &'static str,
        step: u64,
    ) -> Result<Option<AttackLosses>, AdversaryError> {
        if !self.buffer.is_full() {
            return Ok(None);
        }
        let last_value = {
            let obs = std::mem::take(&mut self.last_next_obs);
            let v = self.value_of(&obs);
            self.last_next_obs = obs;
            v
        };
        let c = &self.config;
        self.buffer
            .compute_gae(last_value, c.gamma, c.gae_lambda, c.gae_bootstrap);
        let reward_mean = self
            .buffer
            .rewards()
            .iter()
            .map(|&r| f64::from(r))
            .sum::<f64>()
            / self.buffer.len() as f64;
        let buffer = std::mem::replace(&mut self.buffer, RolloutBuffer::new(0, 1, 1));
        let result = self.update_on(&buffer, rng);
        self.buffer = buffer;
        self.buffer.clear();
        let stats = result.map_err(|e| match *e {
            RlError::NonFinite { what, .. } => AdversaryError::NonFinite { attack, what, step },
            other => AdversaryError::Rl(Box::new(other)),
        })?;
        let dropped = std::mem::take(&mut self.dropped);
        Ok(Some(AttackLosses {
            values: vec![
                ("policy_loss", stats.policy_loss),
                ("value_loss", stats.value_loss),
                ("entropy", stats.entropy),
                ("approx_kl", stats.approx_kl),
                ("clip_fraction", stats.clip_fraction),
                ("explained_variance", stats.explained_variance),
                ("mean_std", stats.mean_std),
                ("rollout_reward_mean", reward_mean),
                ("dropped_steps", dropped as f64),
            ],
        }))
    }

    /// One PPO update on a rollout with computed advantages, exactly as
    /// [`rl_core::PpoLearner::update`] with [`ValueOptimizer::Separate`]; minibatch shuffles are
    /// drawn from `rng`.
    pub(crate) fn update_on(
        &mut self,
        buffer: &RolloutBuffer,
        rng: &mut (impl Rng + ?Sized),
    ) -> Result<PpoStats, Box<RlError>> {
        let (od, ad) = (self.policy.obs_dim(), self.policy.act_dim());
        let config = &self.config;
        let n = buffer.len();
        let mb_size = (n / config.num_minibatches).max(1);
        let n_minibatches = n.div_ceil(mb_size);
        let clip = config.clip_coef as f32;
        let v_clip = config.clip_vloss.then_some(config.vf_clip_coef as f32);
        let mut stats = PpoStats {
            learning_rate: self.mean_opt.lr(),
            explained_variance: explained_variance(buffer.values(), buffer.returns()),
            ..PpoStats::default()
        };
        let update_index = self.updates + 1;
        let (mut sum_pg, mut sum_v, mut sum_clip) = (0.0, 0.0, 0.0);
        let mut tape = Tape::<f32>::new();
        for epoch in 0..config.update_epochs {
            self.minibatches.shuffle(n, rng);
            for k in 0..n_minibatches {
                let mb = self.minibatches.gather(buffer, k, mb_size);
                let m = mb.len();
                normalize_advantages(mb.advantages, config.norm_adv, &mut self.mb_advantages);
                tape.reset();
                let t = &tape;
                let obs = t.constant_slice(mb.obs, &[m, od]);
                let actions = t.constant_slice(mb.actions, &[m, ad]);
                // [PPO] eq. (6): r_t(θ) = π_θ(a_t|s_t) / π_θ_old(a_t|s_t)
                let (new_log_prob, entropy) = self.policy.log_prob_and_entropy(t, obs, actions);
                let log_ratio = new_log_prob - t.constant_slice(mb.log_probs, &[m]);
                let ratio = log_ratio.exp();
                {
                    let (lr, r) = (log_ratio.data(), ratio.data());
                    let mean = |f: &dyn Fn(f64, f64) -> f64| {
                        lr.iter()
                            .zip(r.iter())
                            .map(|(&l, &r)| f(f64::from(l), f64::from(r)))
                            .sum::<f64>()
                            / m as f64
                    };
                    stats.old_approx_kl = mean(&|l, _| -l);
                    stats.approx_kl = mean(&|l, r| (r - 1.0) - l);
                    let c = f64::from(clip);
                    sum_clip += mean(&|_, r| f64::from(u8::from((r - 1.0).abs() > c)));
                }
                // [PPO] eq. (7), the clipped surrogate
                let pg_loss = clipped_surrogate_loss(
                    ratio,
                    t.constant_slice(&self.mb_advantages, &[m]),
                    clip,
                );
                let new_value = self.value.forward(t, obs).reshape(&[m]);
                let v_loss = clipped_value_loss(
                    new_value,
                    t.constant_slice(mb.values, &[m]),
                    t.constant_slice(mb.returns, &[m]),
                    mb.value_mask,
                    v_clip,
                );
                // [PPO] eq. (9): L^CLIP − c_ent·S[π] + L^VF (the critic has its own optimiser)
                let loss = pg_loss - entropy * config.ent_coef as f32 + v_loss;
                let loss_value = loss.item();
                if !loss_value.is_finite() {
                    let (pg, vl) = (pg_loss.item(), v_loss.item());
                    let (what, value) = match (pg.is_finite(), vl.is_finite()) {
                        (false, _) => ("PPO policy loss", pg),
                        (_, false) => ("PPO value loss", vl),
                        _ => ("PPO loss", loss_value),
                    };
                    return Err(Box::new(RlError::NonFinite {
                        what,
                        update: update_index,
                        value: f64::from(value),
                    }));
                }
                sum_pg += f64::from(pg_loss.item());
                sum_v += f64::from(v_loss.item());
                stats.entropy = f64::from(entropy.item());
                loss.backward();
                t.write_param_grads(self.policy.mean_net_mut().params_mut());
                t.write_param_grads(self.policy.log_std_mut());
                t.write_param_grads(self.value.params_mut());
                if let Some(max_norm) = config.max_grad_norm {
                    let (mean_net, log_std) = self.policy.nets_mut();
                    clip_grad_norm_stores(&mut [mean_net, log_std], max_norm);
                    clip_grad_norm_stores(&mut [self.value.params_mut()], max_norm);
                }
                let optimizer = |what| move |source| RlError::Optimizer { what, source };
                self.mean_opt
                    .step(self.policy.mean_net_mut().params_mut())
                    .map_err(optimizer("policy mean"))?;
                self.log_std_opt
                    .step(self.policy.log_std_mut())
                    .map_err(optimizer("policy log-std"))?;
                self.value_opt
                    .step(self.value.params_mut())
                    .map_err(optimizer("critic"))?;
                stats.minibatch_steps += 1;
            }
            stats.epochs = epoch + 1;
            if let Some(target) = config.target_kl
                && stats.approx_kl > target
            {
                stats.early_stopped = true;
                break;
            }
        }
        self.updates += 1;
        if !(self.policy.all_finite() && self.value.params().all_finite()) {
            return Err(Box::new(RlError::NonFinite {
                what: "PPO parameters",
                update: update_index,
                value: f64::NAN,
            }));
        }
        let steps = stats.minibatch_steps as f64;
        stats.policy_loss = sum_pg / steps;
        stats.value_loss = sum_v / steps;
        stats.clip_fraction = sum_clip / steps;
        let log_std = self.policy.log_std_values();
        stats.mean_std =
            log_std.iter().map(|l| f64::from(l.exp())).sum::<f64>() / log_std.len() as f64;
        Ok(stats)
    }

    /// Every tensor of the state: the policy (`actor_mean.*`, `actor_logstd`), the critic
    /// (`critic.*`) and the three Adam states (`mean_optim.*`, `log_std_optim.*`,
    /// `value_optim.*`).
    pub(crate) fn checkpoint_tensors(&self) -> Vec<(String, Tensor<f32>)> {
        let mut out: Vec<(String, Tensor<f32>)> = Vec::new();
        for p in self
            .policy
            .mean_net()
            .params()
            .iter()
            .chain(self.policy.log_std().iter())
            .chain(self.value.params().iter())
        {
            out.push((p.name().to_string(), p.value.clone()));
        }
        for (prefix, opt) in [
            ("mean_optim.", &self.mean_opt),
            ("log_std_optim.", &self.log_std_opt),
            ("value_optim.", &self.value_opt),
        ] {
            for (n, t) in opt.state() {
                out.push((format!("{prefix}{n}"), t));
            }
        }
        out
    }

    /// Restores [`PpoCore::checkpoint_tensors`] (all or nothing); the rollout in progress is
    /// discarded. `updates` is the update counter saved in the metadata.
    pub(crate) fn restore(
        &mut self,
        path: &Path,
        tensors: &[(String, Tensor<f32>)],
        updates: u64,
    ) -> Result<(), AdversaryError> {
        let mut fresh = self.clone();
        let find = |name: &str| tensors.iter().find(|(n, _)| n == name).map(|(_, t)| t);
        let err = |source| AdversaryError::Checkpoint {
            path: path.to_path_buf(),
            source: Box::new(source),
        };
        {
            let (mean_net, log_std) = fresh.policy.nets_mut();
            for p in mean_net
                .iter_mut()
                .chain(log_std.iter_mut())
                .chain(fresh.value.params_mut().iter_mut())
            {
                let t = find(p.name()).ok_or_else(|| {
                    err(autodiff::Error::MissingTensor {
                        path: path.to_path_buf(),
                        name: p.name().to_string(),
                    })
                })?;
                if t.shape() != p.value.shape() {
                    return Err(err(autodiff::Error::TensorShape {
                        path: path.to_path_buf(),
                        name: p.name().to_string(),
                        found: t.dims().to_vec(),
                        expected: p.value.dims().to_vec(),
                    }));
                }
                p.value = t.clone();
            }
        }
        if !(fresh.policy.all_finite() && fresh.value.params().all_finite()) {
            return Err(AdversaryError::Metadata {
                path: path.to_path_buf(),
                reason: "non-finite parameter values".into(),
            });
        }
        let strip = |prefix: &str| -> Vec<(String, Tensor<f32>)> {
            tensors
                .iter()
                .filter_map(|(n, t)| n.strip_prefix(prefix).map(|s| (s.to_string(), t.clone())))
                .collect()
        };
        fresh
            .mean_opt
            .load_state(&strip("mean_optim."))
            .map_err(err)?;
        fresh
            .log_std_opt
            .load_state(&strip("log_std_optim."))
            .map_err(err)?;
        fresh
            .value_opt
            .load_state(&strip("value_optim."))
            .map_err(err)?;
        fresh.buffer.clear();
        fresh.pending = None;
        fresh.dropped = 0;
        fresh.updates = updates;
        *self = fresh;
        Ok(())
    }
}

impl PpoCore {
    /// Writes the full state into `state`: [`PpoCore::checkpoint_tensors`], the rollout being
    /// collected (`rollout.`), the sample awaiting its reward, the last next observation and the
    /// counters.
    pub(crate) fn save_state(&self, state: &mut StateDict) -> Result<(), AdversaryError> {
        for (n, t) in self.checkpoint_tensors() {
            state.put_tensor(&n, t).map_err(put_error)?;
        }
        state
            .scoped("rollout.", |s| self.buffer.save_state(s))
            .map_err(put_error)?;
        state
            .put_value("pending", &self.pending)
            .map_err(put_error)?;
        state
            .put_value("last_next_obs", &self.last_next_obs)
            .map_err(put_error)?;
        state
            .put_value("counters", &[self.dropped, self.updates])
            .map_err(put_error)
    }

    /// Restores a state written by [`PpoCore::save_state`] (all or nothing).
    pub(crate) fn load_state(&mut self, state: &mut StateDict) -> Result<(), AdversaryError> {
        let (pending, last_next_obs, [dropped, updates]) = {
            let err = state_error(state);
            let pending: Option<Pending> = state.value("pending").map_err(&err)?;
            let last_next_obs: Vec<f32> = state.value("last_next_obs").map_err(&err)?;
            let counters: [u64; 2] = state.value("counters").map_err(&err)?;
            (pending, last_next_obs, counters)
        };
        let (od, ad) = (self.buffer.obs_dim(), self.buffer.act_dim());
        if last_next_obs.len() != od
            || pending
                .as_ref()
                .is_some_and(|p| p.obs.len() != od || p.action.len() != ad)
        {
            return Err(AdversaryError::Metadata {
                path: state.origin().to_path_buf(),
                reason: "PPO state of other dimensions".into(),
            });
        }
        let mut fresh = self.clone();
        let mut load = |state: &mut StateDict| -> autodiff::Result<()> {
            let (mean_net, log_std) = fresh.policy.nets_mut();
            state.load_params(mean_net)?;
            state.load_params(log_std)?;
            state.load_params(fresh.value.params_mut())?;
            state.load_adam("mean_optim.", &mut fresh.mean_opt)?;
            state.load_adam("log_std_optim.", &mut fresh.log_std_opt)?;
            state.load_adam("value_optim.", &mut fresh.value_opt)?;
            state.scoped("rollout.", |s| fresh.buffer.load_state(s))
        };
        load(state).map_err(state_error(state))?;
        if !(fresh.policy.all_finite() && fresh.value.params().all_finite()) {
            return Err(AdversaryError::Metadata {
                path: state.origin().to_path_buf(),
                reason: "non-finite parameter values".into(),
            });
        }
        (fresh.pending, fresh.last_next_obs) = (pending, last_next_obs);
        (fresh.dropped, fresh.updates) = (dropped, updates);
        *self = fresh;
        Ok(())
    }
}

/// Per-minibatch advantage normalisation (A − mean)/(std + 1e-8) with the unbiased std (ATLA
/// `steps.py`, as [`rl_core::PpoLearner`]).
fn normalize_advantages(advantages: &[f32], normalize: bool, out: &mut Vec<f32>) {
    out.clear();
    out.extend_from_slice(advantages);
    let n = advantages.len();
    if !normalize || n == 0 {
        return;
    }
    let mean = advantages.iter().map(|&a| f64::from(a)).sum::<f64>() / n as f64;
    let var = if n > 1 {
        advantages
            .iter()
            .map(|&a| (f64::from(a) - mean).powi(2))
            .sum::<f64>()
            / (n - 1) as f64
    } else {
        0.0
    };
    let denom = var.sqrt() + rl_core::ADV_NORM_EPS;
    out.iter_mut()
        .for_each(|a| *a = ((f64::from(*a) - mean) / denom) as f32);
}

/// 1 − Var(y − ŷ)/Var(y) (NaN if Var(y) = 0).
fn explained_variance(pred: &[f32], target: &[f32]) -> f64 {
    let n = target.len() as f64;
    let y: Vec<f64> = target.iter().map(|&v| f64::from(v)).collect();
    let var = |xs: &[f64]| {
        let m = xs.iter().sum::<f64>() / n;
        xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n
    };
    let diff: Vec<f64> = y.iter().zip(pred).map(|(a, &b)| a - f64::from(b)).collect();
    let var_y = var(&y);
    if var_y == 0.0 {
        f64::NAN
    } else {
        1.0 - var(&diff) / var_y
    }
}

/// Writes `tensors` and the metadata `attack`, `config` (JSON) and `updates` atomically to
/// `dir/file`.
pub(crate) fn save_checkpoint<C: Serialize>(
    dir: &Path,
    file: &str,
    attack: &str,
    config: &C,
    updates: u64,
    tensors: &[(String, Tensor<f32>)],
) -> Result<(), AdversaryError> {
    let path = dir.join(file);
    let named: Vec<(&str, &Tensor<f32>)> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let mut meta = BTreeMap::new();
    meta.insert("attack".to_string(), attack.to_string());
    meta.insert(
        "config".to_string(),
        serde_json::to_string(config).map_err(|e| AdversaryError::Metadata {
            path: path.clone(),
            reason: e.to_string(),
        })?,
    );
    meta.insert("updates".to_string(), updates.to_string());
    autodiff::save_safetensors(&path, &named, &meta).map_err(|source| AdversaryError::Checkpoint {
        path,
        source: Box::new(source),
    })
}

/// Reads `dir/file`, checks that it belongs to `attack` and that its recorded config equals
/// `config` (networks of another shape or budget would silently change the attack); returns the
/// path, the tensors and the update counter.
/// What [`load_checkpoint`] returns: the file, its tensors and the update counter.
pub(crate) type LoadedCheckpoint = (std::path::PathBuf, Vec<(String, Tensor<f32>)>, u64);

pub(crate) fn load_checkpoint<C: Serialize + for<'de> Deserialize<'de> + PartialEq>(
    dir: &Path,
    file: &str,
    attack: &str,
    config: &C,
) -> Result<LoadedCheckpoint, AdversaryError> {
    let path = dir.join(file);
    let (tensors, meta) =
        autodiff::load_safetensors::<f32>(&path).map_err(|source| AdversaryError::Checkpoint {
            path: path.clone(),
            source: Box::new(source),
        })?;
    let bad = |reason: String| AdversaryError::Metadata {
        path: path.clone(),
        reason,
    };
    if meta.get("attack").map(String::as_str) != Some(attack) {
        return Err(bad(format!(
            "not a {attack} attack checkpoint (metadata `attack` = {:?})",
            meta.get("attack")
        )));
    }
    let saved: C = serde_json::from_str(
        meta.get("config")
            .ok_or_else(|| bad("metadata `config` is missing".into()))?,
    )
    .map_err(|e| bad(format!("metadata `config`: {e}")))?;
    if &saved != config {
        return Err(bad(
            "the checkpoint was written with another configuration than this attack's".into(),
        ));
    }
    let updates = meta
        .get("updates")
        .ok_or_else(|| bad("metadata `updates` is missing".into()))?
        .parse::<u64>()
        .map_err(|e| bad(format!("metadata `updates`: {e}")))?;
    Ok((path, tensors, updates))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rl_core::PpoLearner;

    #[test]
    fn ppo_core_matches_rl_core_learner() {
        // Same seed, config and rollout ⇒ the same parameters after one update as PpoLearner.
        let config = PpoAttackConfig {
            num_steps: 64,
            num_minibatches: 4,
            update_epochs: 3,
            hidden_dim: 16,
            hidden_depth: 2,
            learning_rate: 1e-3,
            value_learning_rate: 1e-3,
            ..PpoAttackConfig::default()
        };
        let seed = 5;
        let mut core = PpoCore::new(3, 2, &config, seed).unwrap();
        let mut learner = PpoLearner::new(3, 2, &config.to_ppo_config(), seed).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut buffer = learner.new_buffer();
        let mut action = [0.0f32; 2];
        for t in 0..64 {
            let obs = [(t as f32 * 0.37).sin(), (t as f32 * 0.11).cos(), 0.5];
            let (lp, v) = learner.sample_action(&obs, &mut rng, &mut action);
            let end = if t % 16 == 15 {
                StepEnd::Terminated
            } else {
                StepEnd::Continue
            };
            buffer.push(&obs, &action, lp, action[0] - action[1].abs(), v, end);
        }
        learner.finish_rollout(&mut buffer, &[0.0, 0.0, 0.0]);
        let want = learner.update(&buffer).unwrap();
        let got = core
            .update_on(&buffer, &mut stream_rng(seed, Stream::Sampler, 0))
            .unwrap();
        assert_eq!(got.minibatch_steps, want.minibatch_steps);
        assert!(
            (got.policy_loss - want.policy_loss).abs() < 1e-6,
            "{} vs {}",
            got.policy_loss,
            want.policy_loss
        );
        assert!((got.value_loss - want.value_loss).abs() < 1e-5);
        let a = core
            .policy()
            .mean_net()
            .params()
            .iter()
            .chain(core.value_net().params().iter());
        let b = learner
            .policy()
            .mean_net()
            .params()
            .iter()
            .chain(learner.value_net().params().iter());
        for (p, q) in a.zip(b) {
            assert_eq!(p.name(), q.name());
            assert!(p.value.max_abs_diff(&q.value) < 1e-6, "{}", p.name());
        }
        assert_eq!(
            core.policy().log_std_values(),
            learner.policy().log_std_values()
        );
    }

    #[test]
    fn ppo_attack_config_validation_names_the_field() {
        let bad = PpoAttackConfig {
            clip_coef: -1.0,
            ..PpoAttackConfig::default()
        };
        match bad.validate() {
            Err(AdversaryError::Config { key, .. }) => assert_eq!(key, "ppo.clip_coef"),
            other => panic!("{other:?}"),
        }
        assert!(PpoAttackConfig::default().validate().is_ok());
        let json = serde_json::to_string(&PpoAttackConfig::default()).unwrap();
        assert_eq!(
            serde_json::from_str::<PpoAttackConfig>(&json).unwrap(),
            PpoAttackConfig::default()
        );
        assert!(serde_json::from_str::<PpoAttackConfig>(r#"{"bogus": 1}"#).is_err());
    }
}
