//! Proximal Policy Optimization with a clipped surrogate ([PPO] Schulman et al. 2017,
//! arXiv:1707.06347v2) as the ATLA code runs it (`huanzhang12/ATLA_robust_RL`,
//! `src/policy_gradients/{agent,steps}.py`; spec: shared/research/baselines.md §1.3), laid out
//! like CleanRL's `ppo_continuous_action.py`.
//!
//! Reading order: [`PpoConfig`] → the losses ([`clipped_surrogate_loss`] eq. (7),
//! [`clipped_value_loss`]) → [`PpoLearner`] (networks, optimisers, [`PpoLearner::update`]) →
//! [`train_ppo`] (the env loop) → [`PpoAgent`] (the trained policy: acting, save/load).
//!
//! Actions: PPO samples unbounded Gaussian actions x ~ N(μ_θ(s), σ²); the buffer stores x and
//! log π(x|s), and the environment gets x clipped to its action box (CleanRL's `ClipAction`, ATLA
//! passes the raw sample to gym, which clips). The log-probability is of the *unclipped* sample.
//!
//! The learner is separate from the env loop so that other loops can feed it rollouts: the SA-RL
//! adversary and the PA-AD director are PPO agents whose "environment" is the victim-in-the-loop
//! MDP (baselines.md §1.1, §3.2): collect into a [`RolloutBuffer`], call
//! [`PpoLearner::finish_rollout`] and [`PpoLearner::update`].

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use autodiff::{
    Adam, AdamConfig, Mlp, MlpScratch, Tape, Var, clip_grad_norm_stores, load_params_into,
    save_safetensors,
};
use envs::{BoxSpace, Env, Info, RunningMeanStd, RunningMeanStdState};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::gaussian_policy::{GaussianPolicy, layer_init_mlp};
use crate::rollout_buffer::{GaeBootstrap, Minibatches, RolloutBuffer, StepEnd};
use crate::{ActMode, Policy, RlError};

/// ε added to the per-minibatch advantage std (ATLA `steps.py`, CleanRL: `std + 1e-8`).
pub const ADV_NORM_EPS: f64 = 1e-8;
/// ε inside the observation and reward normalisers' √(σ² + ε) (Gymnasium, CleanRL).
pub const NORM_EPS: f64 = 1e-8;
/// Prefix of the critic's parameters (CleanRL's `critic.<2j>.weight|bias`).
pub const CRITIC_PREFIX: &str = "critic";
/// Orthogonal gain of the critic's output layer (CleanRL `layer_init(.., std=1.0)`, ATLA
/// `ValueNet`).
pub const CRITIC_OUT_GAIN: f64 = 1.0;
/// Sub-seed streams derived from the run's seed (seed ⊕ constant).
const INIT_STREAM: u64 = 0x5050_4f5f_494e_4954; // "PPO_INIT"
const SHUFFLE_STREAM: u64 = 0x5050_4f5f_5348_5546; // "PPO_SHUF"
const ACTION_STREAM: u64 = 0x5050_4f5f_4143_5453; // "PPO_ACTS"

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
/// every released config; baselines.md §1.3), with CleanRL's names.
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
    /// Surrogate clip ε ([PPO] eq. (7); ATLA `clip_eps` 0.2).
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
    /// ATLA `src/MuJoCo.json` (baselines.md §1.3).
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
    /// Samples per minibatch, `num_steps / num_minibatches` (CleanRL `minibatch_size`).
    pub fn minibatch_size(&self) -> usize {
        (self.num_steps / self.num_minibatches.max(1)).max(1)
    }

    /// Checks every field's range; the error names the field.
    pub fn validate(&self) -> Result<(), RlError> {
        let bad = |field: &'static str, reason: String| Err(RlError::InvalidConfig { field, reason });
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        let finite_nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if self.num_steps == 0 {
            return bad("num_steps", "must be ≥ 1".into());
        }
        if self.num_minibatches == 0 || self.num_minibatches > self.num_steps {
            return bad(
                "num_minibatches",
                format!("must be in 1..={} (num_steps), got {}", self.num_steps, self.num_minibatches),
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
            return bad("target_kl", format!("must be finite and ≥ 0 when set, got {kl}"));
        }
        if self.hidden_depth > 0 && self.hidden_dim == 0 {
            return bad("hidden_dim", "must be ≥ 1 when hidden_depth > 0".into());
        }
        Ok(())
    }
}

// ALGO LOGIC: the two PPO losses, on the tape.

/// [PPO] eq. (7), negated for minimisation: L^CLIP = mean_i max(−A_i·r_i, −A_i·clip(r_i, 1−ε,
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

/// 1 − Var(y − ŷ)/Var(y) (NaN if Var(y) = 0), CleanRL's `explained_var`.
fn explained_variance(pred: &[f32], target: &[f32]) -> f64 {
    let n = target.len() as f64;
    let mean = |it: &mut dyn Iterator<Item = f64>| it.sum::<f64>() / n;
    let var = |xs: &[f64]| {
        let m = mean(&mut xs.iter().copied());
        mean(&mut xs.iter().map(|x| (x - m).powi(2)))
    };
    let y: Vec<f64> = target.iter().map(|&v| f64::from(v)).collect();
    let diff: Vec<f64> = y.iter().zip(pred).map(|(a, &b)| a - f64::from(b)).collect();
    let var_y = var(&y);
    if var_y == 0.0 {
        f64::NAN
    } else {
        1.0 - var(&diff) / var_y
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
    /// the networks are initialised from `seed ⊕ INIT_STREAM`, minibatch shuffles drawn from
    /// `seed ⊕ SHUFFLE_STREAM`. Fails on an invalid config or a zero dimension.
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        config: &PpoConfig,
        seed: u64,
    ) -> Result<Self, RlError> {
        config.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(RlError::InvalidConfig {
                field: "dimensions",
                reason: format!("observation ({obs_dim}) and action ({act_dim}) must be ≥ 1"),
            });
        }
        let mut init_rng = ChaCha8Rng::seed_from_u64(seed ^ INIT_STREAM);
        let (hidden, depth) = (config.hidden_dim, config.hidden_depth);
        let policy =
            GaussianPolicy::new(obs_dim, act_dim, hidden, depth, config.initial_std, &mut init_rng);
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
            shuffle_rng: ChaCha8Rng::seed_from_u64(seed ^ SHUFFLE_STREAM),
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
        let log_prob = self
            .policy
            .sample_into(obs, rng, action, &mut self.scratch);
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
        self.log_std_opt.set_lr(self.config.learning_rate * fraction);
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
    /// on L = L^CLIP − c_ent·H + c_V·L^V ([PPO] eq. (9); c_V = 1 and separate optimisers with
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
                let pg_loss = clipped_surrogate_loss(ratio, t.constant_slice(mb_advantages, &[m]), clip);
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
                    return Err(RlError::NonFinite {
                        what: format!(
                            "PPO loss {loss_value} (policy {}, value {}) at update {}, epoch {epoch}, minibatch {k}",
                            pg_loss.item(),
                            v_loss.item(),
                            *updates + 1
                        ),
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
                            clip_grad_norm_stores(&mut [mean_net, log_std, value.params_mut()], max_norm);
                        }
                        ValueOptimizer::Separate => {
                            clip_grad_norm_stores(&mut [mean_net, log_std], max_norm);
                            clip_grad_norm_stores(&mut [value.params_mut()], max_norm);
                        }
                    }
                }
                mean_opt.step(policy.mean_net_mut().params_mut())?;
                log_std_opt.step(policy.log_std_mut())?;
                value_opt.step(value.params_mut())?;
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
                what: format!("PPO parameters after update {}", *updates),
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
            obs_buf: vec![0.0; od],
            scratch: MlpScratch::default(),
        }
    }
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
/// "returns", CleanRL `NormalizeReward`; G restarts at every episode end), then clipping.
struct RewardScaler {
    rms: Option<RunningMeanStd>,
    ret: f64,
    gamma: f64,
    clip: Option<f64>,
}

impl RewardScaler {
    fn new(config: &PpoConfig) -> Result<Self, RlError> {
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
        })
    }

    fn scale(&mut self, reward: f64, done: bool) -> Result<f32, RlError> {
        let mut r = reward;
        if let Some(rms) = &mut self.rms {
            self.ret = self.ret * self.gamma + reward;
            rms.update(&[self.ret as f32])?;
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
/// [`PpoLearner::update`], report. The first reset uses `seed`, later ones continue the env's
/// stream; networks, actions and shuffles come from sub-seeds of `seed`, so the same seed and
/// the same rayon thread count give the same numbers.
///
/// Observations are normalised (if `norm_obs`) with statistics updated online; the returned
/// agent keeps the final statistics frozen. Truncations are bootstrapped from V(s_final) under
/// [`GaeBootstrap::Correct`].
///
/// Fails on an invalid config or `total_steps = 0` ([`RlError::InvalidConfig`]), an env error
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
        return Err(RlError::InvalidConfig {
            field: "total_steps",
            reason: "must be ≥ 1".into(),
        });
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
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ ACTION_STREAM);
    let num_iterations = total_steps.div_ceil(config.num_steps);

    let (mut raw, mut obs, mut next_obs) = (vec![0.0; od], vec![0.0; od], vec![0.0; od]);
    let (mut action, mut env_action) = (vec![0.0; ad], vec![0.0; ad]);
    let mut info = Info::new();
    let mut episodes: Vec<PpoEpisode> = Vec::new();
    let (mut ep_return, mut ep_len, mut global_step) = (0.0_f64, 0_usize, 0_usize);
    let mut final_stats = PpoStats::default();
    env.reset(Some(seed), &mut raw, &mut info)?;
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
                    what: format!("env reward {} at step {global_step}", step.reward),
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
                env.reset(None, &mut raw, &mut info)?;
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
#[derive(Clone, Debug)]
pub struct PpoAgent {
    config: PpoConfig,
    policy: GaussianPolicy,
    value: Mlp<f32>,
    obs_rms: Option<RunningMeanStd>,
    action_space: BoxSpace,
    obs_buf: Vec<f32>,
    scratch: MlpScratch<f32>,
}

/// `format` metadata value of a PPO agent checkpoint.
pub const PPO_AGENT_FORMAT: &str = "battle/ppo-agent";
/// `format_version` metadata value written by [`PpoAgent::save`].
pub const PPO_AGENT_FORMAT_VERSION: &str = "1";

/// JSON of a metadata value (the types written here always serialise).
fn to_json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).expect("checkpoint metadata serialises to JSON")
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

    /// Fails with [`RlError::TaskMismatch`] unless the agent has these dimensions.
    pub fn check_dims(&self, observation_dim: usize, action_dim: usize) -> Result<(), RlError> {
        for (what, expected, found) in [
            ("observation", observation_dim, self.policy.obs_dim()),
            ("action", action_dim, self.policy.act_dim()),
        ] {
            if expected != found {
                return Err(RlError::TaskMismatch {
                    what,
                    expected,
                    found,
                });
            }
        }
        Ok(())
    }

    /// Saves the agent atomically as one safetensors file: tensors `actor_mean.<2j>.weight|bias`,
    /// `actor_logstd` `[1, act_dim]`, `critic.<2j>.weight|bias` (CleanRL's `Agent.state_dict()`
    /// names, weights `[out, in]`), and header metadata `format` = [`PPO_AGENT_FORMAT`],
    /// `format_version`, `observation_dim`, `action_dim`, `config` (JSON [`PpoConfig`]),
    /// `obs_rms` (JSON [`RunningMeanStdState`] or `null`), `action_low` / `action_high` (JSON
    /// arrays, `null` for an unbounded side).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), RlError> {
        let bounds = |b: &[f32]| -> Vec<Option<f32>> {
            b.iter().map(|&x| x.is_finite().then_some(x)).collect()
        };
        let mut meta = BTreeMap::new();
        meta.insert("format".to_string(), PPO_AGENT_FORMAT.to_string());
        meta.insert(
            "format_version".to_string(),
            PPO_AGENT_FORMAT_VERSION.to_string(),
        );
        meta.insert(
            "observation_dim".to_string(),
            self.policy.obs_dim().to_string(),
        );
        meta.insert("action_dim".to_string(), self.policy.act_dim().to_string());
        meta.insert("config".to_string(), to_json(&self.config));
        meta.insert(
            "obs_rms".to_string(),
            to_json(&self.obs_rms.as_ref().map(RunningMeanStd::state)),
        );
        meta.insert(
            "action_low".to_string(),
            to_json(&bounds(self.action_space.low())),
        );
        meta.insert(
            "action_high".to_string(),
            to_json(&bounds(self.action_space.high())),
        );
        let tensors: Vec<(&str, &autodiff::Tensor<f32>)> = self
            .policy
            .mean_net()
            .params()
            .iter()
            .chain(self.policy.log_std().iter())
            .chain(self.value.params().iter())
            .map(|p| (p.name(), &p.value))
            .collect();
        save_safetensors(path, &tensors, &meta)?;
        Ok(())
    }

    /// Loads an agent written by [`save`](Self::save). Fails with [`RlError::Checkpoint`] for
    /// missing or invalid metadata (another format, a config with unknown fields, bad
    /// statistics), and with the autodiff error for unreadable files or tensors that are missing
    /// or shaped differently from the recorded dimensions and config.
    pub fn load(path: impl AsRef<Path>) -> Result<PpoAgent, RlError> {
        let path = path.as_ref();
        let (_, meta) = autodiff::load_safetensors::<f32>(path)?;
        let bad = |reason: String| RlError::Checkpoint {
            path: path.to_path_buf(),
            reason,
        };
        let get = |key: &str| {
            meta.get(key)
                .ok_or_else(|| bad(format!("metadata has no `{key}`")))
        };
        let format = get("format")?;
        if format != PPO_AGENT_FORMAT {
            return Err(bad(format!(
                "format `{format}`, expected `{PPO_AGENT_FORMAT}`"
            )));
        }
        let version = get("format_version")?;
        if version != PPO_AGENT_FORMAT_VERSION {
            return Err(bad(format!(
                "format version {version}, this build reads {PPO_AGENT_FORMAT_VERSION}"
            )));
        }
        fn parse<T: serde::de::DeserializeOwned>(
            raw: &str,
            key: &str,
            bad: &dyn Fn(String) -> RlError,
        ) -> Result<T, RlError> {
            serde_json::from_str(raw).map_err(|e| bad(format!("metadata `{key}`: {e}")))
        }
        let od: usize = parse(get("observation_dim")?, "observation_dim", &bad)?;
        let ad: usize = parse(get("action_dim")?, "action_dim", &bad)?;
        let config: PpoConfig = parse(get("config")?, "config", &bad)?;
        config
            .validate()
            .map_err(|e| bad(format!("metadata `config`: {e}")))?;
        let rms_state: Option<RunningMeanStdState> = parse(get("obs_rms")?, "obs_rms", &bad)?;
        let unbounded = |side: Vec<Option<f32>>, inf: f32| -> Vec<f32> {
            side.into_iter().map(|x| x.unwrap_or(inf)).collect()
        };
        let low: Vec<Option<f32>> = parse(get("action_low")?, "action_low", &bad)?;
        let high: Vec<Option<f32>> = parse(get("action_high")?, "action_high", &bad)?;
        let action_space = BoxSpace::new(
            unbounded(low, f32::NEG_INFINITY),
            unbounded(high, f32::INFINITY),
        )
        .map_err(|e| bad(format!("action bounds: {e}")))?;
        let obs_rms = rms_state
            .map(RunningMeanStd::from_state)
            .transpose()
            .map_err(|e| bad(format!("observation statistics: {e}")))?;
        if od == 0 || action_space.dim() != ad || obs_rms.as_ref().is_some_and(|r| r.dim() != od)
        {
            return Err(bad(format!(
                "inconsistent dimensions: observation {od}, action {ad}, action bounds {}, statistics {:?}",
                action_space.dim(),
                obs_rms.as_ref().map(RunningMeanStd::dim)
            )));
        }
        let mut learner = PpoLearner::new(od, ad, &config, 0)?;
        let (mean_net, log_std) = learner.policy.nets_mut();
        load_params_into(mean_net, path)?;
        load_params_into(log_std, path)?;
        load_params_into(learner.value.params_mut(), path)?;
        if !(learner.policy.all_finite() && learner.value.params().all_finite()) {
            return Err(bad("non-finite parameter values".into()));
        }
        Ok(learner.to_agent(obs_rms, &action_space))
    }

    /// [`load`](Self::load), then [`check_dims`](Self::check_dims) against the task the agent
    /// is meant for (e.g. `env.observation_dim(), env.action_dim()`).
    pub fn load_for_task(
        path: impl AsRef<Path>,
        observation_dim: usize,
        action_dim: usize,
    ) -> Result<PpoAgent, RlError> {
        let agent = Self::load(path)?;
        agent.check_dims(observation_dim, action_dim)?;
        Ok(agent)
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
