//! Proximal Policy Optimization with a clipped surrogate (\[PPO\] Schulman et al. 2017,
//! arXiv:1707.06347v2) as the ATLA code runs it (`huanzhang12/ATLA_robust_RL`,
//! `src/policy_gradients/{agent,steps}.py`; spec: docs/baselines.md §1.3), laid out
//! like CleanRL's `ppo_continuous_action.py`.
//!
//! Reading order: [`PpoConfig`] → the losses ([`clipped_surrogate_loss`] eq. (7),
//! [`clipped_value_loss`]) → [`PpoLearner`] (networks, optimisers, [`PpoLearner::update`]) →
//! [`train_ppo`] (the env loop) → [`PpoAgent`] (the trained policy: acting, save/load).
//!
//! Actions: PPO samples unbounded Gaussian actions x ~ N(μ_θ(s), σ²); the buffer stores x and
//! log π(x|s), and the environment gets x clipped to its action box (CleanRL's `ClipAction`; ATLA
//! passes the raw sample to the MuJoCo env, which clamps controls to their range). The
//! log-probability is of the *unclipped* sample (docs/baselines.md §7 item 2).
//!
//! Known differences from the ATLA code, by choice: policy and value minibatches share one
//! shuffle per epoch (ATLA shuffles its value and policy passes separately), and the GAE
//! bootstrap defaults to the unbiased [`GaeBootstrap::Correct`] (ATLA's is
//! [`GaeBootstrap::AtlaCode`]).
//!
//! The learner is separate from the env loop so that other loops can feed it rollouts: the SA-RL
//! adversary and the PA-AD director are PPO agents whose "environment" is the victim-in-the-loop
//! MDP (docs/baselines.md §1.1, §3.2): collect into a [`RolloutBuffer`], call
//! [`PpoLearner::finish_rollout`] and [`PpoLearner::update`].

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::time::Instant;

use autodiff::{
    Adam, AdamConfig, Mlp, MlpScratch, Tape, Var, clip_grad_norm_stores, load_safetensors,
    save_safetensors,
};
use envs::{BoxSpace, Env, Info, RunningMeanStd, RunningMeanStdState};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{AGENT_JSON, AGENT_TENSORS, read_json, write_json_atomic};
use crate::error::RlError;
use crate::gaussian_policy::{GaussianPolicy, layer_init_mlp};
use crate::policy::{ActMode, Policy};
use crate::rollout_buffer::{GaeBootstrap, Minibatches, RolloutBuffer, StepEnd};
use crate::seeding::{Stream, derive_seed, stream_rng};

/// ε added to the per-minibatch advantage std (ATLA `steps.py`, CleanRL: `std + 1e-8`).
pub const ADV_NORM_EPS: f64 = 1e-8;
/// ε inside the observation and reward normalisers' √(σ² + ε) (Gymnasium, CleanRL).
pub const NORM_EPS: f64 = 1e-8;
/// Prefix of the critic's parameters (CleanRL's `critic.<2j>.weight|bias`).
pub const CRITIC_PREFIX: &str = "critic";
/// Orthogonal gain of the critic's output layer (CleanRL `layer_init(.., std=1.0)`, ATLA
/// `ValueNet`).
pub const CRITIC_OUT_GAIN: f64 = 1.0;

/// How the critic is optimised.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ValueOptimizer {
    /// As ATLA: the value net has its own Adam with [`PpoConfig::value_learning_rate`], its loss
    /// is not weighted, and gradient clipping (if any) is per network.
    #[default]
    Separate,
    /// As CleanRL: one loss `pg − c_ent·H + vf_coef·L^V` and one learning rate for all
    /// parameters; gradient clipping over all of them together.
    Shared,
}

/// PPO hyper-parameters. `Default` = the ATLA code's MLP PPO (`src/MuJoCo.json`, the base of
/// every released config; docs/baselines.md §1.3), with CleanRL's names.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Env steps per rollout T (ATLA `t` 2048, one actor).
    pub num_steps: usize,
    /// Discount γ (0.99).
    pub gamma: f64,
    /// GAE λ (0.95).
    pub gae_lambda: f64,
    /// Bootstrap convention of GAE and the value loss ([`GaeBootstrap::Correct`]; the ATLA
    /// code's is [`GaeBootstrap::AtlaCode`]).
    pub gae_bootstrap: GaeBootstrap,
    /// Passes over each rollout K (ATLA `ppo_epochs` = `val_epochs` = 10).
    pub update_epochs: usize,
    /// Minibatches per epoch (ATLA `num_minibatches` 32, i.e. 64 samples of 2048).
    pub num_minibatches: usize,
    /// Policy Adam learning rate (ATLA `ppo_lr_adam` 3e-4).
    pub learning_rate: f64,
    /// Critic Adam learning rate with [`ValueOptimizer::Separate`] (ATLA `val_lr` 1.5e-4).
    pub value_learning_rate: f64,
    /// Separate critic optimiser (ATLA) or one shared loss (CleanRL).
    pub value_optimizer: ValueOptimizer,
    /// Weight c_V of the value loss with [`ValueOptimizer::Shared`] (CleanRL `vf_coef` 0.5;
    /// CleanRL's loss has an extra ½, so 0.25 here reproduces it).
    pub vf_coef: f64,
    /// Adam ε (ATLA `adam_eps` 1e-5).
    pub adam_eps: f64,
    /// Anneal the learning rates linearly to 0 over the iterations (ATLA `anneal_lr` true).
    pub anneal_lr: bool,
    /// Clip the global gradient norm to this value; `None` = off (ATLA `clip_grad_norm` −1).
    pub max_grad_norm: Option<f64>,
    /// Stop the epochs of an update once the last minibatch's approx-KL exceeds this (CleanRL
    /// `target_kl`); `None` = off (ATLA's `max_kl` is used only by TRPO).
    pub target_kl: Option<f64>,
    /// Surrogate clip ε (\[PPO\] eq. (7); ATLA `clip_eps` 0.2).
    pub clip_coef: f64,
    /// Clip the value loss around the rollout values (ATLA `value_clipping` true in MuJoCo.json).
    pub clip_vloss: bool,
    /// Value clip range (ATLA `clip_val_eps` 0.2).
    pub vf_clip_coef: f64,
    /// Normalise advantages per minibatch, (A − mean)/(std + 1e-8) (ATLA, CleanRL `norm_adv`).
    pub norm_adv: bool,
    /// Entropy bonus c_ent (ATLA `entropy_coeff` 0).
    pub ent_coef: f64,
    /// Width of the hidden layers of policy and critic (ATLA 64).
    pub hidden_dim: usize,
    /// Number of hidden layers of policy and critic (ATLA 2).
    pub hidden_depth: usize,
    /// Initial σ of the policy, log σ = ln(initial_std) (ATLA `initial_std` 1.0).
    pub initial_std: f64,
    /// Normalise observations with running mean/std (ATLA `norm_states` true).
    pub norm_obs: bool,
    /// Clip normalised observations to ±this (ATLA `clip_observations` 10).
    pub obs_clip: f64,
    /// Divide rewards by the running std of the discounted return (ATLA `norm_rewards:
    /// returns`, CleanRL `NormalizeReward`).
    pub norm_reward: bool,
    /// Clip (scaled) rewards to ±this; `None` = off (ATLA `clip_rewards` 10).
    pub reward_clip: Option<f64>,
}

impl Default for PpoConfig {
    /// ATLA `src/MuJoCo.json` (docs/baselines.md §1.3).
    fn default() -> Self {
        PpoConfig {
            num_steps: 2048,
            gamma: 0.99,
            gae_lambda: 0.95,
            gae_bootstrap: GaeBootstrap::Correct,
            update_epochs: 10,
            num_minibatches: 32,
            learning_rate: 3e-4,
            value_learning_rate: 1.5e-4,
            value_optimizer: ValueOptimizer::Separate,
            vf_coef: 0.5,
            adam_eps: 1e-5,
            anneal_lr: true,
            max_grad_norm: None,
            target_kl: None,
            clip_coef: 0.2,
            clip_vloss: true,
            vf_clip_coef: 0.2,
            norm_adv: true,
            ent_coef: 0.0,
            hidden_dim: 64,
            hidden_depth: 2,
            initial_std: 1.0,
            norm_obs: true,
            obs_clip: 10.0,
            norm_reward: true,
            reward_clip: Some(10.0),
        }
    }
}

impl PpoConfig {
    /// Bytes the rollout buffer and a minibatch's workspaces take, roughly (observations,
    /// actions and six scalars per step; activations and gradients per minibatch row).
    pub fn memory_bytes(&self, obs_dim: usize, act_dim: usize) -> u128 {
        let rollout = self.num_steps as u128 * (2 * obs_dim + 2 * act_dim + 6) as u128 * 4;
        let width = (self.hidden_dim * self.hidden_depth + 2 * (obs_dim + act_dim)) as u128;
        rollout + self.minibatch_size() as u128 * width * 4 * 24
    }

    /// Samples per minibatch, `num_steps / num_minibatches` (CleanRL `minibatch_size`).
    pub fn minibatch_size(&self) -> usize {
        (self.num_steps / self.num_minibatches.max(1)).max(1)
    }

    /// Checks every field's range; the error names the field.
    pub fn validate(&self) -> Result<(), RlError> {
        let bad = |field: &str, reason: String| Err(RlError::config(field, reason));
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        let finite_nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if self.num_steps == 0 {
            return bad("num_steps", "must be ≥ 1".into());
        }
        if self.num_minibatches == 0 || self.num_minibatches > self.num_steps {
            return bad(
                "num_minibatches",
                format!(
                    "must be in 1..={} (num_steps), got {}",
                    self.num_steps, self.num_minibatches
                ),
            );
        }
        if self.update_epochs == 0 {
            return bad("update_epochs", "must be ≥ 1".into());
        }
        for (field, v) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(field, format!("must be in [0, 1], got {v}"));
            }
        }
        for (field, v) in [
            ("learning_rate", self.learning_rate),
            ("value_learning_rate", self.value_learning_rate),
            ("vf_coef", self.vf_coef),
        ] {
            if !finite_nonneg(v) {
                return bad(field, format!("must be finite and ≥ 0, got {v}"));
            }
        }
        for (field, v) in [
            ("adam_eps", self.adam_eps),
            ("clip_coef", self.clip_coef),
            ("vf_clip_coef", self.vf_clip_coef),
            ("initial_std", self.initial_std),
            ("obs_clip", self.obs_clip),
        ] {
            if !finite_pos(v) {
                return bad(field, format!("must be finite and > 0, got {v}"));
            }
        }
        if !self.ent_coef.is_finite() {
            return bad("ent_coef", format!("must be finite, got {}", self.ent_coef));
        }
        for (field, v) in [
            ("max_grad_norm", self.max_grad_norm),
            ("reward_clip", self.reward_clip),
        ] {
            if let Some(v) = v
                && !finite_pos(v)
            {
                return bad(field, format!("must be finite and > 0 when set, got {v}"));
            }
        }
        if let Some(kl) = self.target_kl
            && !finite_nonneg(kl)
        {
            return bad(
                "target_kl",
                format!("must be finite and ≥ 0 when set, got {kl}"),
            );
        }
        if self.hidden_depth > 0 && self.hidden_dim == 0 {
            return bad("hidden_dim", "must be ≥ 1 when hidden_depth > 0".into());
        }
        Ok(())
    }
}

// ALGO LOGIC: the two PPO losses, on the tape.

/// \[PPO\] eq. (7), negated for minimisation: L^CLIP = mean_i max(−A_i·r_i, −A_i·clip(r_i, 1−ε,
/// 1+ε)) with r_i = π_θ(a_i|s_i)/π_θ_old(a_i|s_i) (CleanRL `pg_loss`). `ratio` and
/// `advantages` are `[n]`; the result is a scalar.
pub fn clipped_surrogate_loss<'t>(
    ratio: Var<'t, f32>,
    advantages: Var<'t, f32>,
    clip_coef: f32,
) -> Var<'t, f32> {
    let pg_loss1 = -(advantages * ratio);
    let pg_loss2 = -(advantages * ratio.clamp(1.0 - clip_coef, 1.0 + clip_coef));
    pg_loss1.maximum(pg_loss2).mean()
}

/// The value loss of the ATLA code (`steps.py::value_loss_gae`): with clipping,
/// mean_i m_i·max((V_i − R_i)², (V_old,i + clip(V_i − V_old,i, ±c) − R_i)²) / Σ m_i, else the
/// masked mean of (V_i − R_i)²; R = A + V_old is the GAE target, m the value mask (1 = used).
/// All inputs `[n]`, result scalar. (CleanRL multiplies by ½; see [`PpoConfig::vf_coef`].)
pub fn clipped_value_loss<'t>(
    new_value: Var<'t, f32>,
    old_value: Var<'t, f32>,
    returns: Var<'t, f32>,
    mask: &[f32],
    clip: Option<f32>,
) -> Var<'t, f32> {
    let v_loss_unclipped = (new_value - returns).square();
    let per_sample = match clip {
        Some(c) => {
            let v_clipped = old_value + (new_value - old_value).clamp(-c, c);
            v_loss_unclipped.maximum((v_clipped - returns).square())
        }
        None => v_loss_unclipped,
    };
    let count = mask.iter().map(|&m| f64::from(m)).sum::<f64>().max(1.0);
    let tape = new_value.tape();
    let mask = tape.constant_slice(mask, &[mask.len()]);
    (per_sample * mask).sum().scale((1.0 / count) as f32)
}

/// Diagnostics of one [`PpoLearner::update`] (CleanRL's `losses/*` and `charts/*`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PpoStats {
    /// Mean clipped-surrogate loss over the minibatch steps.
    pub policy_loss: f64,
    /// Mean value loss over the minibatch steps.
    pub value_loss: f64,
    /// Policy entropy (nats, the same for every state) at the last step.
    pub entropy: f64,
    /// approx-KL of the last minibatch, mean((r − 1) − log r) (what the early stop tests).
    pub approx_kl: f64,
    /// mean(−log r) of the last minibatch (CleanRL `old_approx_kl`).
    pub old_approx_kl: f64,
    /// Fraction of samples with |r − 1| > ε, averaged over the minibatch steps.
    pub clip_fraction: f64,
    /// 1 − Var(R − V_old)/Var(R) over the rollout (NaN if Var(R) = 0).
    pub explained_variance: f64,
    /// Epochs run (fewer than `update_epochs` after a KL early stop).
    pub epochs: usize,
    /// Minibatch gradient steps taken.
    pub minibatch_steps: usize,
    /// True if the KL early stop ended the update.
    pub early_stopped: bool,
    /// Policy learning rate used.
    pub learning_rate: f64,
    /// Mean policy σ after the update.
    pub mean_std: f64,
}

/// Per-minibatch advantage normalisation (ATLA `steps.py`, CleanRL `norm_adv`):
/// `out = (A − mean)/(std + 1e-8)` with PyTorch's unbiased std (0 for one sample), or a copy.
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
    let denom = var.sqrt() + ADV_NORM_EPS;
    out.iter_mut()
        .for_each(|a| *a = ((f64::from(*a) - mean) / denom) as f32);
}

/// 1 − Var(y − ŷ)/Var(y) (NaN if Var(y) = 0), CleanRL's `explained_var`; two passes in f64,
/// no allocation.
fn explained_variance(pred: &[f32], target: &[f32]) -> f64 {
    let n = target.len() as f64;
    let pairs = || {
        target
            .iter()
            .zip(pred)
            .map(|(&y, &p)| (f64::from(y), f64::from(p)))
    };
    let (mean_y, mean_d) = pairs().fold((0.0, 0.0), |(a, b), (y, p)| (a + y / n, b + (y - p) / n));
    let (var_y, var_d) = pairs().fold((0.0, 0.0), |(a, b), (y, p)| {
        (
            a + (y - mean_y).powi(2) / n,
            b + (y - p - mean_d).powi(2) / n,
        )
    });
    if var_y == 0.0 {
        f64::NAN
    } else {
        1.0 - var_d / var_y
    }
}

/// The PPO learner: Gaussian policy π_θ, critic V_φ, their Adam optimisers and the reusable
/// buffers of an update. Fed with rollouts by [`train_ppo`] or by any other loop:
///
/// ```
/// use rl_core::{PpoConfig, PpoLearner, RolloutBuffer, StepEnd};
/// use rand::SeedableRng;
///
/// let config = PpoConfig { num_steps: 8, num_minibatches: 2, ..PpoConfig::default() };
/// let mut learner = PpoLearner::new(3, 2, &config, 0)?;
/// let mut buffer = learner.new_buffer();
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let (obs, mut action) = ([0.1_f32, -0.2, 0.3], [0.0_f32; 2]);
/// for _ in 0..8 {
///     let (log_prob, value) = learner.sample_action(&obs, &mut rng, &mut action);
///     let reward = -action[0].abs(); // any MDP: here the "env" is a closure
///     buffer.push(&obs, &action, log_prob, reward, value, StepEnd::Continue);
/// }
/// learner.finish_rollout(&mut buffer, &obs);
/// let stats = learner.update(&buffer)?;
/// assert_eq!(stats.epochs, 10);
/// # Ok::<(), rl_core::RlError>(())
/// ```
pub struct PpoLearner {
    config: PpoConfig,
    policy: GaussianPolicy,
    value: Mlp<f32>,
    mean_opt: Adam<f32>,
    log_std_opt: Adam<f32>,
    value_opt: Adam<f32>,
    tape: Tape<f32>,
    minibatches: Minibatches,
    shuffle_rng: ChaCha8Rng,
    scratch: MlpScratch<f32>,
    mb_advantages: Vec<f32>,
    updates: usize,
}

impl PpoLearner {
    /// A fresh learner for `obs_dim`-dimensional observations and `act_dim`-dimensional actions;
    /// the networks are initialised from the run's [`Stream::Init`] generator, minibatch shuffles
    /// drawn from its [`Stream::Sampler`] one. Fails on an invalid config or a zero dimension.
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        config: &PpoConfig,
        seed: u64,
    ) -> Result<Self, RlError> {
        config.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(RlError::config(
                "dimensions",
                format!("observation ({obs_dim}) and action ({act_dim}) must be ≥ 1"),
            ));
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
        let value_lr = match config.value_optimizer {
            ValueOptimizer::Separate => config.value_learning_rate,
            ValueOptimizer::Shared => config.learning_rate,
        };
        Ok(PpoLearner {
            mean_opt: Adam::new(policy.mean_net().params(), adam(config.learning_rate)),
            log_std_opt: Adam::new(policy.log_std(), adam(config.learning_rate)),
            value_opt: Adam::new(value.params(), adam(value_lr)),
            config: config.clone(),
            policy,
            value,
            tape: Tape::new(),
            minibatches: Minibatches::new(),
            shuffle_rng: stream_rng(seed, Stream::Sampler, 0),
            scratch: MlpScratch::default(),
            mb_advantages: Vec::new(),
            updates: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// The policy π_θ.
    pub fn policy(&self) -> &GaussianPolicy {
        &self.policy
    }

    /// The critic V_φ (`obs_dim → 1`).
    pub fn value_net(&self) -> &Mlp<f32> {
        &self.value
    }

    /// Updates done so far.
    pub fn num_updates(&self) -> usize {
        self.updates
    }

    /// A rollout buffer of `num_steps` steps with this learner's dimensions.
    pub fn new_buffer(&self) -> RolloutBuffer {
        RolloutBuffer::new(
            self.config.num_steps,
            self.policy.obs_dim(),
            self.policy.act_dim(),
        )
    }

    /// Draws x ~ π_θ(·|obs) into `action` (unclipped) and returns (log π_θ(x|obs), V_φ(obs)),
    /// tape-free and allocation-free.
    pub fn sample_action<R: rand::Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        rng: &mut R,
        action: &mut [f32],
    ) -> (f32, f32) {
        let log_prob = self.policy.sample_into(obs, rng, action, &mut self.scratch);
        (log_prob, self.value(obs))
    }

    /// V_φ(obs), tape-free.
    pub fn value(&mut self, obs: &[f32]) -> f32 {
        let mut v = [0.0_f32];
        self.value.predict_into(obs, 1, &mut v, &mut self.scratch);
        v[0]
    }

    /// Sets both learning rates to `fraction` × their configured values (linear annealing:
    /// CleanRL `frac = 1 − (iteration − 1)/num_iterations`).
    pub fn set_lr_fraction(&mut self, fraction: f64) {
        let value_lr = match self.config.value_optimizer {
            ValueOptimizer::Separate => self.config.value_learning_rate,
            ValueOptimizer::Shared => self.config.learning_rate,
        };
        self.mean_opt.set_lr(self.config.learning_rate * fraction);
        self.log_std_opt
            .set_lr(self.config.learning_rate * fraction);
        self.value_opt.set_lr(value_lr * fraction);
    }

    /// Computes the advantages of a full rollout: V(next_obs) as the end-of-rollout bootstrap,
    /// then [`RolloutBuffer::compute_gae`] with this config's γ, λ and bootstrap mode.
    pub fn finish_rollout(&mut self, buffer: &mut RolloutBuffer, next_obs: &[f32]) {
        let last_value = self.value(next_obs);
        let c = &self.config;
        buffer.compute_gae(last_value, c.gamma, c.gae_lambda, c.gae_bootstrap);
    }

    /// One PPO update on a rollout whose advantages are computed: `update_epochs` passes, each
    /// over a fresh shuffle cut into `num_minibatches` minibatches, one Adam step per minibatch
    /// on L = L^CLIP − c_ent·H + c_V·L^V (\[PPO\] eq. (9); c_V = 1 and separate optimisers with
    /// [`ValueOptimizer::Separate`]). With `target_kl`, stops after the epoch whose last
    /// minibatch had approx-KL above it (CleanRL).
    ///
    /// Fails with [`RlError::NonFinite`] if a loss or a parameter becomes NaN/∞.
    ///
    /// # Panics
    /// If the buffer's advantages are not computed or its dimensions differ (caller bugs).
    #[track_caller]
    pub fn update(&mut self, buffer: &RolloutBuffer) -> Result<PpoStats, RlError> {
        assert!(
            buffer.gae_mode().is_some(),
            "PpoLearner::update: compute the advantages first (finish_rollout)"
        );
        let (od, ad) = (self.policy.obs_dim(), self.policy.act_dim());
        assert_eq!(
            (buffer.obs_dim(), buffer.act_dim()),
            (od, ad),
            "PpoLearner::update: buffer dimensions"
        );
        let Self {
            config,
            policy,
            value,
            mean_opt,
            log_std_opt,
            value_opt,
            tape,
            minibatches,
            shuffle_rng,
            mb_advantages,
            updates,
            ..
        } = self;
        let n = buffer.len();
        let mb_size = (n / config.num_minibatches).max(1);
        let n_minibatches = n.div_ceil(mb_size);
        let clip = config.clip_coef as f32;
        let v_clip = config.clip_vloss.then_some(config.vf_clip_coef as f32);
        let v_coef = match config.value_optimizer {
            ValueOptimizer::Separate => 1.0,
            ValueOptimizer::Shared => config.vf_coef as f32,
        };
        let mut stats = PpoStats {
            learning_rate: mean_opt.lr(),
            explained_variance: explained_variance(buffer.values(), buffer.returns()),
            ..PpoStats::default()
        };
        let (mut sum_pg, mut sum_v, mut sum_clip) = (0.0, 0.0, 0.0);
        for epoch in 0..config.update_epochs {
            minibatches.shuffle(n, shuffle_rng);
            for k in 0..n_minibatches {
                let mb = minibatches.gather(buffer, k, mb_size);
                let m = mb.len();
                normalize_advantages(mb.advantages, config.norm_adv, mb_advantages);
                tape.reset();
                let t: &Tape<f32> = tape;
                let obs = t.constant_slice(mb.obs, &[m, od]);
                let actions = t.constant_slice(mb.actions, &[m, ad]);
                let (new_log_prob, entropy) = policy.log_prob_and_entropy(t, obs, actions);
                let log_ratio = new_log_prob - t.constant_slice(mb.log_probs, &[m]);
                let ratio = log_ratio.exp();
                {
                    // no-grad diagnostics; approx-KL from http://joschu.net/blog/kl-approx.html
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
                let pg_loss =
                    clipped_surrogate_loss(ratio, t.constant_slice(mb_advantages, &[m]), clip);
                let new_value = value.forward(t, obs).reshape(&[m]);
                let v_loss = clipped_value_loss(
                    new_value,
                    t.constant_slice(mb.values, &[m]),
                    t.constant_slice(mb.returns, &[m]),
                    mb.value_mask,
                    v_clip,
                );
                // [PPO] eq. (9): L^CLIP − c_ent·S[π] + c_V·L^VF
                let loss = pg_loss - entropy * config.ent_coef as f32 + v_loss * v_coef;
                let loss_value = loss.item();
                if !loss_value.is_finite() {
                    let (pg, vl) = (pg_loss.item(), v_loss.item());
                    let (what, value) = match (pg.is_finite(), vl.is_finite()) {
                        (false, _) => ("PPO policy loss", pg),
                        (_, false) => ("PPO value loss", vl),
                        _ => ("PPO loss", loss_value),
                    };
                    return Err(RlError::NonFinite {
                        what,
                        update: *updates as u64 + 1,
                        value: f64::from(value),
                    });
                }
                sum_pg += f64::from(pg_loss.item());
                sum_v += f64::from(v_loss.item());
                stats.entropy = f64::from(entropy.item());
                loss.backward();
                t.write_param_grads(policy.mean_net_mut().params_mut());
                t.write_param_grads(policy.log_std_mut());
                t.write_param_grads(value.params_mut());
                if let Some(max_norm) = config.max_grad_norm {
                    let (mean_net, log_std) = policy.nets_mut();
                    match config.value_optimizer {
                        ValueOptimizer::Shared => {
                            clip_grad_norm_stores(
                                &mut [mean_net, log_std, value.params_mut()],
                                max_norm,
                            );
                        }
                        ValueOptimizer::Separate => {
                            clip_grad_norm_stores(&mut [mean_net, log_std], max_norm);
                            clip_grad_norm_stores(&mut [value.params_mut()], max_norm);
                        }
                    }
                }
                let optimizer = |what| move |source| RlError::Optimizer { what, source };
                mean_opt
                    .step(policy.mean_net_mut().params_mut())
                    .map_err(optimizer("policy mean"))?;
                log_std_opt
                    .step(policy.log_std_mut())
                    .map_err(optimizer("policy log-std"))?;
                value_opt
                    .step(value.params_mut())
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
        *updates += 1;
        if !(policy.all_finite() && value.params().all_finite()) {
            return Err(RlError::NonFinite {
                what: "PPO parameters",
                update: *updates as u64,
                value: first_non_finite(policy, value),
            });
        }
        let steps = stats.minibatch_steps as f64;
        stats.policy_loss = sum_pg / steps;
        stats.value_loss = sum_v / steps;
        stats.clip_fraction = sum_clip / steps;
        let log_std = policy.log_std_values();
        stats.mean_std =
            log_std.iter().map(|l| f64::from(l.exp())).sum::<f64>() / log_std.len() as f64;
        Ok(stats)
    }

    /// A [`PpoAgent`] with copies of the current networks, the (frozen) observation statistics
    /// `obs_rms` (`None`: observations are used raw) and the action box actions are clipped to.
    ///
    /// # Panics
    /// If `obs_rms` or `action_space` has another dimension than the learner (caller bug).
    #[track_caller]
    pub fn to_agent(&self, obs_rms: Option<RunningMeanStd>, action_space: &BoxSpace) -> PpoAgent {
        let (od, ad) = (self.policy.obs_dim(), self.policy.act_dim());
        assert_eq!(action_space.dim(), ad, "to_agent: action space dimension");
        if let Some(rms) = &obs_rms {
            assert_eq!(rms.dim(), od, "to_agent: observation statistics dimension");
        }
        PpoAgent {
            config: self.config.clone(),
            policy: self.policy.clone(),
            value: self.value.clone(),
            obs_rms,
            action_space: action_space.clone(),
            updates: self.updates as u64,
            obs_buf: vec![0.0; od],
            scratch: MlpScratch::default(),
        }
    }
}

/// The first non-finite parameter value of the policy or the critic (NaN if none is).
fn first_non_finite(policy: &GaussianPolicy, value: &Mlp<f32>) -> f64 {
    policy
        .mean_net()
        .params()
        .iter()
        .chain(policy.log_std().iter())
        .chain(value.params().iter())
        .flat_map(|p| p.value.data().iter())
        .find(|v| !v.is_finite())
        .map_or(f64::NAN, |&v| f64::from(v))
}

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
/// [`GaeBootstrap::Correct`].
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

/// A trained PPO policy: networks, frozen observation statistics, action bounds and config.
///
/// As a [`Policy`]: the raw observation is normalised with the frozen statistics,
/// [`ActMode::Deterministic`] gives μ_θ(s), [`ActMode::Sample`] μ_θ(s) + σ ⊙ ε; either is
/// clipped to the action box (the identity for unbounded dimensions). No tape, no allocation.
///
/// Checkpoints use the crate's layout ([`crate::save_agent`] for SAC): a directory holding
/// [`AGENT_TENSORS`] (CleanRL's `Agent.state_dict()` names: `actor_mean.<2j>.weight|bias`
/// `[out, in]`, `actor_logstd` `[1, act_dim]`, `critic.<2j>.weight|bias`) and [`AGENT_JSON`]
/// ([`PpoAgentMetadata`]: algorithm, task, dimensions, config, observation statistics, action
/// bounds), each written atomically.
#[derive(Clone, Debug)]
pub struct PpoAgent {
    config: PpoConfig,
    policy: GaussianPolicy,
    value: Mlp<f32>,
    obs_rms: Option<RunningMeanStd>,
    action_space: BoxSpace,
    updates: u64,
    obs_buf: Vec<f32>,
    scratch: MlpScratch<f32>,
}

/// The `format` tag of [`PpoAgentMetadata`] (and of the tensor file's header).
pub const PPO_AGENT_FORMAT: &str = "rl-core ppo agent v1";

/// The content of a PPO checkpoint's [`AGENT_JSON`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpoAgentMetadata {
    /// [`PPO_AGENT_FORMAT`].
    pub format: String,
    /// `"ppo"`.
    pub algo: String,
    /// The task the agent was trained on (free text, e.g. `point-reach`).
    pub task: String,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// The hyper-parameters.
    pub config: PpoConfig,
    /// PPO updates done (also in the tensor file's header, to detect files of different saves).
    pub updates: u64,
    /// The frozen observation statistics (`None`: raw observations).
    pub obs_rms: Option<RunningMeanStdState>,
    /// Lower action bounds (`None` = −∞).
    pub action_low: Vec<Option<f32>>,
    /// Upper action bounds (`None` = +∞).
    pub action_high: Vec<Option<f32>>,
}

impl PpoAgent {
    /// The configuration it was trained with.
    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// The policy π_θ.
    pub fn policy(&self) -> &GaussianPolicy {
        &self.policy
    }

    /// The critic V_φ.
    pub fn value_net(&self) -> &Mlp<f32> {
        &self.value
    }

    /// The frozen observation statistics (`None`: observations are used raw).
    pub fn obs_rms(&self) -> Option<&RunningMeanStd> {
        self.obs_rms.as_ref()
    }

    /// The box actions are clipped to.
    pub fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }

    /// PPO updates the networks went through.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Writes the normalised observation the networks see, `clip((o − μ)/√(σ² + ε), ±obs_clip)`
    /// (a copy without statistics).
    ///
    /// # Panics
    /// If `obs` or `out` has the wrong length.
    #[track_caller]
    pub fn normalize_observation(&self, obs: &[f32], out: &mut [f32]) {
        let od = self.policy.obs_dim();
        assert_eq!(obs.len(), od, "PpoAgent: observation length");
        assert_eq!(out.len(), od, "PpoAgent: output length");
        out.copy_from_slice(obs);
        if let Some(rms) = &self.obs_rms {
            let clip = self.config.obs_clip;
            for ((x, &m), &v) in out.iter_mut().zip(rms.mean()).zip(rms.var()) {
                *x = ((f64::from(*x) - m) / (v + NORM_EPS).sqrt()).clamp(-clip, clip) as f32;
            }
        }
    }

    /// V_φ of a raw observation (normalised as in [`Policy::act`]).
    pub fn value(&mut self, obs: &[f32]) -> f32 {
        let mut buf = std::mem::take(&mut self.obs_buf);
        self.normalize_observation(obs, &mut buf);
        let mut v = [0.0_f32];
        self.value.predict_into(&buf, 1, &mut v, &mut self.scratch);
        self.obs_buf = buf;
        v[0]
    }

    /// Writes the agent (trained on `task`) into the directory `dir` (created if needed) as
    /// [`AGENT_TENSORS`] + [`AGENT_JSON`] (see the [type docs](Self)).
    pub fn save(&self, dir: impl AsRef<Path>, task: &str) -> Result<(), RlError> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| RlError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let path = dir.join(AGENT_TENSORS);
        let tensors: Vec<(&str, &autodiff::Tensor<f32>)> = self
            .policy
            .mean_net()
            .params()
            .iter()
            .chain(self.policy.log_std().iter())
            .chain(self.value.params().iter())
            .map(|p| (p.name(), &p.value))
            .collect();
        let header: BTreeMap<String, String> = [
            ("format".to_string(), PPO_AGENT_FORMAT.to_string()),
            ("updates".to_string(), self.updates.to_string()),
        ]
        .into();
        save_safetensors(&path, &tensors, &header).map_err(|e| RlError::checkpoint(&path, e))?;
        let bounds = |b: &[f32]| b.iter().map(|&x| x.is_finite().then_some(x)).collect();
        let meta = PpoAgentMetadata {
            format: PPO_AGENT_FORMAT.into(),
            algo: "ppo".into(),
            task: task.into(),
            obs_dim: self.policy.obs_dim(),
            act_dim: self.policy.act_dim(),
            config: self.config.clone(),
            updates: self.updates,
            obs_rms: self.obs_rms.as_ref().map(RunningMeanStd::state),
            action_low: bounds(self.action_space.low()),
            action_high: bounds(self.action_space.high()),
        };
        write_json_atomic(&dir.join(AGENT_JSON), &meta)
    }

    /// Reads and checks the [`AGENT_JSON`] of a PPO checkpoint directory: fails with
    /// [`RlError::CheckpointFormat`] for another algorithm or format, unknown fields or a config
    /// out of range, and [`RlError::Io`] if it cannot be read.
    pub fn read_metadata(dir: impl AsRef<Path>) -> Result<PpoAgentMetadata, RlError> {
        let path = dir.as_ref().join(AGENT_JSON);
        let bad = |reason: String| RlError::CheckpointFormat {
            path: path.clone(),
            reason,
        };
        // Check the tag first, so that another algorithm's checkpoint is named as such.
        let value: serde_json::Value = read_json(&path)?;
        let tag = |k: &str| {
            value
                .get(k)
                .and_then(|v| v.as_str())
                .unwrap_or("?")
                .to_string()
        };
        if tag("format") != PPO_AGENT_FORMAT || tag("algo") != "ppo" {
            return Err(bad(format!(
                "format `{}`, algo `{}`: expected `{PPO_AGENT_FORMAT}`, `ppo`",
                tag("format"),
                tag("algo")
            )));
        }
        let meta: PpoAgentMetadata =
            serde_json::from_value(value).map_err(|e| bad(e.to_string()))?;
        meta.config
            .validate()
            .map_err(|e| bad(format!("config: {e}")))?;
        Ok(meta)
    }

    /// Loads the agent saved in `dir` for an environment with `obs_dim`-dimensional observations
    /// and `act_dim`-dimensional actions (pass `env.observation_dim()`, `env.action_dim()`).
    ///
    /// Fails with [`RlError::TaskMismatch`] if the checkpoint records other dimensions (before
    /// reading any tensor), [`RlError::CheckpointShape`] if a tensor does not have the shape the
    /// dimensions and config need, [`RlError::CheckpointFormat`] for bad or inconsistent
    /// metadata and [`RlError::Checkpoint`]/[`RlError::Io`] for unreadable or corrupt files.
    pub fn load(
        dir: impl AsRef<Path>,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<PpoAgent, RlError> {
        let dir = dir.as_ref();
        let meta = Self::read_metadata(dir)?;
        let json_path = dir.join(AGENT_JSON);
        let spaces = format!("observation dim {obs_dim}, action dim {act_dim}");
        for (what, expected, found) in [
            ("obs_dim", obs_dim, meta.obs_dim),
            ("act_dim", act_dim, meta.act_dim),
        ] {
            if expected != found {
                return Err(RlError::TaskMismatch {
                    path: json_path,
                    what,
                    task: meta.task.clone(),
                    expected,
                    found,
                    spaces,
                });
            }
        }
        let bad = |reason: String| RlError::CheckpointFormat {
            path: json_path.clone(),
            reason,
        };
        let side = |v: &[Option<f32>], inf: f32| v.iter().map(|x| x.unwrap_or(inf)).collect();
        let action_space = BoxSpace::new(
            side(&meta.action_low, f32::NEG_INFINITY),
            side(&meta.action_high, f32::INFINITY),
        )
        .map_err(|e| bad(format!("action bounds: {e}")))?;
        let obs_rms = meta
            .obs_rms
            .clone()
            .map(RunningMeanStd::from_state)
            .transpose()
            .map_err(|e| bad(format!("observation statistics: {e}")))?;
        let rms_dim = obs_rms.as_ref().map(RunningMeanStd::dim);
        if action_space.dim() != act_dim || rms_dim.is_some_and(|d| d != obs_dim) {
            return Err(bad(format!(
                "action bounds of dim {}, statistics of dim {rms_dim:?} for {spaces}",
                action_space.dim()
            )));
        }

        let mut learner = PpoLearner::new(obs_dim, act_dim, &meta.config, 0)?;
        let path = dir.join(AGENT_TENSORS);
        let (tensors, header) =
            load_safetensors::<f32>(&path).map_err(|e| RlError::checkpoint(&path, e))?;
        if header.get("updates").map(String::as_str) != Some(meta.updates.to_string().as_str()) {
            return Err(bad(format!(
                "{AGENT_JSON} records {} updates but {AGENT_TENSORS} {:?}: the two files come from different saves",
                meta.updates,
                header.get("updates")
            )));
        }
        let by_name: HashMap<&str, &autodiff::Tensor<f32>> =
            tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let (mean_net, log_std) = learner.policy.nets_mut();
        let mut stores = [mean_net, log_std, learner.value.params_mut()];
        // Every shape first (all-or-nothing), then the values.
        for p in stores.iter().flat_map(|s| s.iter()) {
            let t = by_name
                .get(p.name())
                .ok_or_else(|| RlError::CheckpointFormat {
                    path: path.clone(),
                    reason: format!("missing tensor `{}`", p.name()),
                })?;
            if t.dims() != p.value.dims() {
                return Err(RlError::CheckpointShape {
                    path: path.clone(),
                    tensor: p.name().to_string(),
                    expected: p.value.dims().to_vec(),
                    found: t.dims().to_vec(),
                    spaces: spaces.clone(),
                });
            }
        }
        for p in stores.iter_mut().flat_map(|s| s.iter_mut()) {
            let t = by_name[p.name()];
            p.value.data_mut().copy_from_slice(t.data());
        }
        if !(learner.policy.all_finite() && learner.value.params().all_finite()) {
            return Err(RlError::CheckpointFormat {
                path,
                reason: "non-finite parameter values".into(),
            });
        }
        learner.updates = meta.updates as usize;
        Ok(learner.to_agent(obs_rms, &action_space))
    }
}

impl Policy for PpoAgent {
    fn observation_dim(&self) -> usize {
        self.policy.obs_dim()
    }

    fn action_dim(&self) -> usize {
        self.policy.act_dim()
    }

    fn act(&mut self, obs: &[f32], mode: ActMode, rng: &mut ChaCha8Rng, action: &mut [f32]) {
        let mut buf = std::mem::take(&mut self.obs_buf);
        self.normalize_observation(obs, &mut buf);
        self.policy.mean_into(&buf, action, &mut self.scratch);
        self.obs_buf = buf;
        if mode == ActMode::Sample {
            for (a, &ls) in action.iter_mut().zip(self.policy.log_std_values()) {
                let eps: f32 = StandardNormal.sample(rng);
                *a += ls.exp() * eps;
            }
        }
        let bounds = self.action_space.low().iter().zip(self.action_space.high());
        for (a, (&lo, &hi)) in action.iter_mut().zip(bounds) {
            *a = a.clamp(lo, hi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use autodiff::Tensor;

    fn assert_close(got: f32, want: f64, what: &str) {
        assert!(
            (f64::from(got) - want).abs() < 1e-6,
            "{what}: {got} vs {want}"
        );
    }

    #[test]
    fn clipped_surrogate_matches_hand_computation() {
        // ε = 0.2, n = 5; per sample max(−A·r, −A·clip(r, 0.8, 1.2)) and ∂/∂r (then ÷ 5):
        // r=0.5, A= 1: max(−0.5, −0.8) = −0.5 (unclipped)  ∂ = −A = −1
        // r=1.0, A=−1: max( 1.0,  1.0) =  1.0              ∂ = −A =  1
        // r=1.5, A= 2: max(−3.0, −2.4) = −2.4 (clipped)    ∂ = 0
        // r=1.1, A=−2: max( 2.2,  2.2) =  2.2 (inside)     ∂ = −A =  2
        // r=0.5, A=−1: max( 0.5,  0.8) =  0.8 (clipped)    ∂ = 0
        // mean = (−0.5 + 1 − 2.4 + 2.2 + 0.8)/5 = 0.22
        let tape = Tape::<f32>::new();
        let ratio = tape.variable(&Tensor::from_vec(vec![0.5, 1.0, 1.5, 1.1, 0.5], &[5]).unwrap());
        let adv = tape.constant_slice(&[1.0, -1.0, 2.0, -2.0, -1.0], &[5]);
        let loss = clipped_surrogate_loss(ratio, adv, 0.2);
        assert_close(loss.item(), 0.22, "loss");
        loss.backward();
        let g = ratio.grad().unwrap();
        for (i, (&g, w)) in g.data().iter().zip([-0.2, 0.2, 0.0, 0.4, 0.0]).enumerate() {
            assert_close(g, w, &format!("grad {i}"));
        }
    }

    #[test]
    fn clipped_value_loss_matches_hand_computation() {
        // V = (1, 2, 0), V_old = (0.5, 1, 0.1), R = (1.5, 1.5, 1), c = 0.2:
        // i0: (1 − 1.5)² = 0.25 vs (0.5 + 0.2 − 1.5)² = 0.64 → 0.64 (clipped, ∂ = 0)
        // i1: (2 − 1.5)² = 0.25 vs (1 + 0.2 − 1.5)² = 0.09 → 0.25 (∂ = 2·0.5 = 1)
        // i2: (0 − 1)² = 1 vs (0.1 − 0.1 − 1)² = 1 → 1 (inside the clip, ∂ = 2·(−1) = −2)
        let new_v = [1.0, 2.0, 0.0];
        let run = |mask: &[f32], clip: Option<f32>| {
            let tape = Tape::<f32>::new();
            let v = tape.variable(&Tensor::from_vec(new_v.to_vec(), &[3]).unwrap());
            let old = tape.constant_slice(&[0.5, 1.0, 0.1], &[3]);
            let ret = tape.constant_slice(&[1.5, 1.5, 1.0], &[3]);
            let loss = clipped_value_loss(v, old, ret, mask, clip);
            loss.backward();
            (loss.item(), v.grad().unwrap().into_vec())
        };
        let (loss, grad) = run(&[1.0; 3], Some(0.2));
        assert_close(loss, (0.64 + 0.25 + 1.0) / 3.0, "clipped");
        for (g, w) in grad.iter().zip([0.0, 1.0 / 3.0, -2.0 / 3.0]) {
            assert_close(*g, w, "clipped grad");
        }
        // The ATLA mask drops sample 1 and averages over the two others.
        let (loss, grad) = run(&[1.0, 0.0, 1.0], Some(0.2));
        assert_close(loss, (0.64 + 1.0) / 2.0, "masked");
        assert_close(grad[1], 0.0, "masked grad");
        let (loss, _) = run(&[1.0; 3], None);
        assert_close(loss, (0.25 + 0.25 + 1.0) / 3.0, "unclipped");
    }

    #[test]
    fn advantages_are_normalised_with_the_unbiased_std() {
        let mut out = Vec::new();
        // mean 2, unbiased var ((1 + 0 + 1)/2) = 1
        normalize_advantages(&[1.0, 2.0, 3.0], true, &mut out);
        for (g, w) in out.iter().zip([-1.0, 0.0, 1.0]) {
            assert_close(*g, w, "normalised");
        }
        normalize_advantages(&[1.0, 2.0, 3.0], false, &mut out);
        assert_eq!(out, [1.0, 2.0, 3.0]);
        normalize_advantages(&[5.0], true, &mut out);
        assert_eq!(out, [0.0]);
    }

    #[test]
    fn explained_variance_is_one_for_perfect_and_zero_for_mean_predictions() {
        assert!((explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]) - 1.0).abs() < 1e-12);
        assert!(explained_variance(&[2.0, 2.0, 2.0], &[1.0, 2.0, 3.0]).abs() < 1e-12);
        assert!(explained_variance(&[0.0, 1.0], &[1.0, 1.0]).is_nan());
    }

    #[test]
    fn config_defaults_serde_and_validation() {
        let c = PpoConfig::default();
        assert_eq!(
            (
                c.num_steps,
                c.update_epochs,
                c.num_minibatches,
                c.minibatch_size()
            ),
            (2048, 10, 32, 64)
        );
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<PpoConfig>(&json).unwrap(), c);
        let partial: PpoConfig =
            serde_json::from_str(r#"{"target_kl": 0.01, "value_optimizer": "shared"}"#).unwrap();
        assert_eq!(partial.target_kl, Some(0.01));
        assert_eq!(partial.value_optimizer, ValueOptimizer::Shared);
        assert_eq!(partial.gae_bootstrap, GaeBootstrap::Correct);
        let unknown = serde_json::from_str::<PpoConfig>(r#"{"clip_eps": 0.2}"#).unwrap_err();
        assert!(unknown.to_string().contains("clip_eps"), "{unknown}");
        let atla: PpoConfig = serde_json::from_str(r#"{"gae_bootstrap": "atla_code"}"#).unwrap();
        assert_eq!(atla.gae_bootstrap, GaeBootstrap::AtlaCode);
        assert!(c.validate().is_ok());
        for (bad, key) in [
            (
                PpoConfig {
                    num_minibatches: 4096,
                    ..c.clone()
                },
                "num_minibatches",
            ),
            (
                PpoConfig {
                    gamma: 1.5,
                    ..c.clone()
                },
                "gamma",
            ),
            (
                PpoConfig {
                    learning_rate: f64::NAN,
                    ..c.clone()
                },
                "learning_rate",
            ),
            (
                PpoConfig {
                    initial_std: 0.0,
                    ..c.clone()
                },
                "initial_std",
            ),
            (
                PpoConfig {
                    target_kl: Some(-1.0),
                    ..c.clone()
                },
                "target_kl",
            ),
            (
                PpoConfig {
                    max_grad_norm: Some(0.0),
                    ..c.clone()
                },
                "max_grad_norm",
            ),
        ] {
            let e = bad.validate().unwrap_err();
            assert!(
                matches!(&e, RlError::Config { key: k, .. } if k == key),
                "{e}"
            );
        }
    }

    #[test]
    fn first_update_has_unit_ratio_and_changes_the_policy() {
        // The rollout's log-probs come from the tape-free sampler; the first minibatch on the
        // tape must reproduce them (ratio 1, approx-KL ≈ 0 before any step).
        let config = PpoConfig {
            num_steps: 64,
            num_minibatches: 1,
            update_epochs: 1,
            ..PpoConfig::default()
        };
        let mut learner = PpoLearner::new(3, 2, &config, 5).unwrap();
        let mut buffer = learner.new_buffer();
        let mut rng = stream_rng(9, Stream::Act, 0);
        let mut action = [0.0; 2];
        for t in 0..64 {
            let obs = [t as f32 / 64.0, 0.5, -0.25];
            let (lp, v) = learner.sample_action(&obs, &mut rng, &mut action);
            buffer.push(&obs, &action, lp, -action[0].abs(), v, StepEnd::Continue);
        }
        learner.finish_rollout(&mut buffer, &[1.0, 0.5, -0.25]);
        let before = learner.policy().mean_net().params().get(0).value.clone();
        let stats = learner.update(&buffer).unwrap();
        assert!(stats.approx_kl.abs() < 1e-6, "{}", stats.approx_kl);
        assert_eq!(stats.clip_fraction, 0.0);
        assert_eq!((stats.epochs, stats.minibatch_steps), (1, 1));
        let after = &learner.policy().mean_net().params().get(0).value;
        assert!(before.max_abs_diff(after) > 0.0);
        assert_eq!(learner.num_updates(), 1);
    }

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

    #[test]
    fn non_finite_rewards_stop_the_update_with_a_typed_error() {
        let config = PpoConfig {
            num_steps: 8,
            num_minibatches: 2,
            ..PpoConfig::default()
        };
        let mut learner = PpoLearner::new(1, 1, &config, 0).unwrap();
        let mut buffer = learner.new_buffer();
        for t in 0..8 {
            let r = if t == 3 { f32::NAN } else { 0.0 };
            buffer.push(&[0.0], &[0.0], 0.0, r, 0.0, StepEnd::Continue);
        }
        learner.finish_rollout(&mut buffer, &[0.0]);
        let e = learner.update(&buffer).err().unwrap();
        assert!(matches!(e, RlError::NonFinite { update: 1, .. }), "{e}");
    }
}
