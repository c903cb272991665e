//! [`PpoLearner`]: the networks, their optimisers and one PPO update on a rollout.

use autodiff::{Adam, AdamConfig, Mlp, MlpScratch, StateDict, Tape, Var, clip_grad_norm_stores};
use envs::{BoxSpace, RunningMeanStd};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::loss::{explained_variance, normalize_advantages};
use super::{CRITIC_OUT_GAIN, CRITIC_PREFIX, PpoAgent, PpoConfig, ValueOptimizer};
use super::{clipped_surrogate_loss, clipped_value_loss};
use crate::error::RlError;
use crate::gaussian_policy::{GaussianPolicy, layer_init_mlp};
use crate::rollout_buffer::{Minibatch, Minibatches, RolloutBuffer};
use crate::seeding::{RngState, Stream, stream_rng};

/// Prefixes of the policy-mean, policy-log-σ and critic Adam states in a [`StateDict`].
const OPTIM_PREFIXES: [&str; 3] = ["mean_optim.", "log_std_optim.", "value_optim."];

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

/// The PPO learner: Gaussian policy π_θ, critic V_φ, their Adam optimisers and the reusable
/// buffers of an update. Fed with rollouts by [`train_ppo`](super::train_ppo) or by any other loop:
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
    pub(super) policy: GaussianPolicy,
    pub(super) value: Mlp<f32>,
    mean_opt: Adam<f32>,
    log_std_opt: Adam<f32>,
    value_opt: Adam<f32>,
    tape: Tape<f32>,
    minibatches: Minibatches,
    shuffle_rng: ChaCha8Rng,
    scratch: MlpScratch<f32>,
    mb_advantages: Vec<f32>,
    pub(super) updates: usize,
}

/// A copy with the same networks, optimiser states, generator and counter; the tape and the
/// other scratch buffers start empty (they hold nothing between updates).
impl Clone for PpoLearner {
    fn clone(&self) -> Self {
        PpoLearner {
            config: self.config.clone(),
            policy: self.policy.clone(),
            value: self.value.clone(),
            mean_opt: self.mean_opt.clone(),
            log_std_opt: self.log_std_opt.clone(),
            value_opt: self.value_opt.clone(),
            tape: Tape::new(),
            minibatches: Minibatches::new(),
            shuffle_rng: self.shuffle_rng.clone(),
            scratch: MlpScratch::default(),
            mb_advantages: Vec::new(),
            updates: self.updates,
        }
    }
}

impl std::fmt::Debug for PpoLearner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PpoLearner")
            .field("obs_dim", &self.policy.obs_dim())
            .field("act_dim", &self.policy.act_dim())
            .field("updates", &self.updates)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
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

    /// The mean action μ_θ(obs) into `action`, tape-free and allocation-free.
    pub fn mean_action(&mut self, obs: &[f32], action: &mut [f32]) {
        self.policy.mean_into(obs, action, &mut self.scratch);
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
        let mut rng = self.shuffle_rng.clone();
        let stats = self.update_with(buffer, &mut rng);
        self.shuffle_rng = rng;
        stats
    }

    /// [`PpoLearner::update`] with the minibatch shuffles drawn from `rng` instead of the
    /// learner's own [`Stream::Sampler`] generator (a loop that owns its generator, such as an
    /// attack's, keeps one stream for everything it draws).
    ///
    /// # Panics
    /// As [`PpoLearner::update`].
    #[track_caller]
    pub fn update_with<R: Rng + ?Sized>(
        &mut self,
        buffer: &RolloutBuffer,
        rng: &mut R,
    ) -> Result<PpoStats, RlError> {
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
            mb_advantages,
            updates,
            ..
        } = self;
        let n = buffer.len();
        let mb_size = (n / config.num_minibatches).max(1);
        let n_minibatches = n.div_ceil(mb_size);
        let mut stats = PpoStats {
            learning_rate: mean_opt.lr(),
            explained_variance: explained_variance(buffer.values(), buffer.returns()),
            ..PpoStats::default()
        };
        let (mut sum_pg, mut sum_v, mut sum_clip) = (0.0, 0.0, 0.0);
        for epoch in 0..config.update_epochs {
            minibatches.shuffle(n, rng);
            for k in 0..n_minibatches {
                let mb = minibatches.gather(buffer, k, mb_size);
                normalize_advantages(mb.advantages, config.norm_adv, mb_advantages);
                tape.reset();
                let t: &Tape<f32> = tape;
                let l = MinibatchLoss::new(t, policy, value, &mb, mb_advantages, config);
                stats.old_approx_kl = l.old_approx_kl;
                stats.approx_kl = l.approx_kl;
                sum_clip += l.clip_fraction;
                l.check_finite(*updates as u64 + 1)?;
                sum_pg += f64::from(l.pg_loss.item());
                sum_v += f64::from(l.v_loss.item());
                stats.entropy = f64::from(l.entropy.item());
                l.loss.backward();
                apply_gradients(t, policy, value, [mean_opt, log_std_opt, value_opt], config)?;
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

    /// The networks and their optimiser moments, under the names PPO checkpoints have always
    /// used: the policy (`actor_mean.*`, `actor_logstd`), the critic (`critic.*`) and the three
    /// Adam states (`mean_optim.*`, `log_std_optim.*`, `value_optim.*`).
    pub fn put_tensors(&self, state: &mut StateDict) -> autodiff::Result<()> {
        state.put_params(self.policy.mean_net().params())?;
        state.put_params(self.policy.log_std())?;
        state.put_params(self.value.params())?;
        for (prefix, opt) in OPTIM_PREFIXES.into_iter().zip(self.optimisers()) {
            state.put_adam(prefix, opt)?;
        }
        Ok(())
    }

    /// Restores what [`PpoLearner::put_tensors`] wrote, all or nothing: on any error (a missing
    /// tensor, another shape, a non-finite value) the learner is unchanged.
    pub fn load_tensors(&mut self, state: &mut StateDict) -> Result<(), RlError> {
        let path = state.origin().to_path_buf();
        let mut policy = self.policy.clone();
        let mut value = self.value.clone();
        let mut opts = [
            self.mean_opt.clone(),
            self.log_std_opt.clone(),
            self.value_opt.clone(),
        ];
        let mut load = || -> autodiff::Result<()> {
            let (mean_net, log_std) = policy.nets_mut();
            state.load_params(mean_net)?;
            state.load_params(log_std)?;
            state.load_params(value.params_mut())?;
            for (prefix, opt) in OPTIM_PREFIXES.into_iter().zip(opts.iter_mut()) {
                state.load_adam(prefix, opt)?;
            }
            Ok(())
        };
        load().map_err(|e| RlError::checkpoint(&path, e))?;
        if !(policy.all_finite() && value.params().all_finite()) {
            return Err(RlError::CheckpointFormat {
                path,
                reason: "non-finite parameter values".into(),
            });
        }
        let [m, l, v] = opts;
        (self.policy, self.value) = (policy, value);
        (self.mean_opt, self.log_std_opt, self.value_opt) = (m, l, v);
        Ok(())
    }

    /// Sets the update counter (for a caller that restores [`PpoLearner::load_tensors`] and
    /// keeps the counter in its own metadata).
    pub fn set_num_updates(&mut self, updates: usize) {
        self.updates = updates;
    }

    /// The learner's full state: [`PpoLearner::put_tensors`], the shuffle generator's position
    /// (`shuffle_rng`) and the update counter (`updates`) — what [`PpoLearner::load_state`]
    /// needs to continue bit for bit.
    pub fn save_state(&self, state: &mut StateDict) -> Result<(), RlError> {
        let err = |e| RlError::checkpoint("<state>", e);
        self.put_tensors(state).map_err(err)?;
        state
            .put_value("shuffle_rng", &RngState::of(&self.shuffle_rng))
            .map_err(err)?;
        state.put_value("updates", &self.updates).map_err(err)
    }

    /// Restores a state written by [`PpoLearner::save_state`] into a learner of the same
    /// dimensions and configuration (all or nothing).
    pub fn load_state(&mut self, state: &mut StateDict) -> Result<(), RlError> {
        let path = state.origin().to_path_buf();
        let err = |e| RlError::checkpoint(&path, e);
        let rng: RngState = state.value("shuffle_rng").map_err(err)?;
        let updates: usize = state.value("updates").map_err(err)?;
        let rng = rng.restore().ok_or_else(|| RlError::CheckpointFormat {
            path: path.clone(),
            reason: "unreadable generator state `shuffle_rng`".into(),
        })?;
        self.load_tensors(state)?;
        (self.shuffle_rng, self.updates) = (rng, updates);
        Ok(())
    }

    fn optimisers(&self) -> [&Adam<f32>; 3] {
        [&self.mean_opt, &self.log_std_opt, &self.value_opt]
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
/// One minibatch's loss on the tape, with the no-grad diagnostics of its probability ratios.
struct MinibatchLoss<'t> {
    /// \[PPO\] eq. (9): L^CLIP − c_ent·S\[π\] + c_V·L^VF.
    loss: Var<'t, f32>,
    pg_loss: Var<'t, f32>,
    v_loss: Var<'t, f32>,
    entropy: Var<'t, f32>,
    /// mean(−log r).
    old_approx_kl: f64,
    /// mean((r − 1) − log r).
    approx_kl: f64,
    /// Fraction of rows with |r − 1| > ε.
    clip_fraction: f64,
}

impl<'t> MinibatchLoss<'t> {
    /// Builds the loss of `mb` (advantages already normalised into `advantages`) on `t`.
    fn new(
        t: &'t Tape<f32>,
        policy: &GaussianPolicy,
        value: &Mlp<f32>,
        mb: &Minibatch<'_>,
        advantages: &[f32],
        config: &PpoConfig,
    ) -> Self {
        let (m, od, ad) = (mb.len(), policy.obs_dim(), policy.act_dim());
        let clip = config.clip_coef as f32;
        let obs = t.constant_slice(mb.obs, &[m, od]);
        let actions = t.constant_slice(mb.actions, &[m, ad]);
        let (new_log_prob, entropy) = policy.log_prob_and_entropy(t, obs, actions);
        let log_ratio = new_log_prob - t.constant_slice(mb.log_probs, &[m]);
        let ratio = log_ratio.exp();
        let (old_approx_kl, approx_kl, clip_fraction) = {
            // no-grad diagnostics (the tape's data is borrowed only in this block); approx-KL
            // from http://joschu.net/blog/kl-approx.html
            let (lr, r) = (log_ratio.data(), ratio.data());
            let mean = |f: &dyn Fn(f64, f64) -> f64| {
                lr.iter()
                    .zip(r.iter())
                    .map(|(&l, &r)| f(f64::from(l), f64::from(r)))
                    .sum::<f64>()
                    / m as f64
            };
            let c = f64::from(clip);
            (
                mean(&|l, _| -l),
                mean(&|l, r| (r - 1.0) - l),
                mean(&|_, r| f64::from(u8::from((r - 1.0).abs() > c))),
            )
        };
        let pg_loss = clipped_surrogate_loss(ratio, t.constant_slice(advantages, &[m]), clip);
        let new_value = value.forward(t, obs).reshape(&[m]);
        let v_loss = clipped_value_loss(
            new_value,
            t.constant_slice(mb.values, &[m]),
            t.constant_slice(mb.returns, &[m]),
            mb.value_mask,
            config.clip_vloss.then_some(config.vf_clip_coef as f32),
        );
        let v_coef = match config.value_optimizer {
            ValueOptimizer::Separate => 1.0,
            ValueOptimizer::Shared => config.vf_coef as f32,
        };
        // [PPO] eq. (9): L^CLIP − c_ent·S[π] + c_V·L^VF
        let loss = pg_loss - entropy * config.ent_coef as f32 + v_loss * v_coef;
        MinibatchLoss {
            loss,
            pg_loss,
            v_loss,
            entropy,
            old_approx_kl,
            approx_kl,
            clip_fraction,
        }
    }

    /// A NaN/∞ loss is an [`RlError::NonFinite`] naming the first non-finite part (`update` is
    /// the number of the update that failed).
    fn check_finite(&self, update: u64) -> Result<(), RlError> {
        let loss_value = self.loss.item();
        if loss_value.is_finite() {
            return Ok(());
        }
        let (pg, vl) = (self.pg_loss.item(), self.v_loss.item());
        let (what, value) = match (pg.is_finite(), vl.is_finite()) {
            (false, _) => ("PPO policy loss", pg),
            (_, false) => ("PPO value loss", vl),
            _ => ("PPO loss", loss_value),
        };
        Err(RlError::NonFinite {
            what,
            update,
            value: f64::from(value),
        })
    }
}

/// After `backward`: the gradients into the parameters, their norm clipped (`max_grad_norm`,
/// jointly or per optimiser group), one Adam step each for the policy mean, log σ and critic.
fn apply_gradients(
    t: &Tape<f32>,
    policy: &mut GaussianPolicy,
    value: &mut Mlp<f32>,
    [mean_opt, log_std_opt, value_opt]: [&mut Adam<f32>; 3],
    config: &PpoConfig,
) -> Result<(), RlError> {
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
    Ok(())
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rollout_buffer::StepEnd;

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

    /// Every parameter value of the learner, in checkpoint order, as bits.
    fn param_bits(learner: &PpoLearner) -> Vec<u32> {
        let p = learner.policy();
        p.mean_net()
            .params()
            .iter()
            .chain(p.log_std().iter())
            .chain(learner.value_net().params().iter())
            .flat_map(|p| p.value.data().iter().map(|v| v.to_bits()))
            .collect()
    }

    #[test]
    fn a_saved_state_continues_bit_for_bit_and_a_bad_one_changes_nothing() {
        let config = PpoConfig {
            num_steps: 32,
            num_minibatches: 4,
            update_epochs: 2,
            hidden_dim: 16,
            ..PpoConfig::default()
        };
        let rollout = |learner: &mut PpoLearner| {
            let mut buffer = learner.new_buffer();
            let mut rng = stream_rng(3, Stream::Act, 0);
            let mut action = [0.0; 2];
            for t in 0..32 {
                let obs = [(t as f32 * 0.3).sin(), 0.5, -0.25];
                let (lp, v) = learner.sample_action(&obs, &mut rng, &mut action);
                buffer.push(
                    &obs,
                    &action,
                    lp,
                    action[1] - action[0].abs(),
                    v,
                    StepEnd::Continue,
                );
            }
            learner.finish_rollout(&mut buffer, &[0.0, 0.5, -0.25]);
            buffer
        };
        let mut a = PpoLearner::new(3, 2, &config, 5).unwrap();
        let buffer = rollout(&mut a);
        a.update(&buffer).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ppo.safetensors");
        let mut state = StateDict::new();
        a.save_state(&mut state).unwrap();
        state.save(&path).unwrap();

        // Another seed: every parameter differs until the state is loaded.
        let mut b = PpoLearner::new(3, 2, &config, 77).unwrap();
        assert_ne!(param_bits(&a), param_bits(&b));
        b.load_state(&mut StateDict::load(&path).unwrap()).unwrap();
        assert_eq!(param_bits(&a), param_bits(&b));
        assert_eq!(b.num_updates(), 1);
        let (sa, sb) = (a.update(&buffer).unwrap(), b.update(&buffer).unwrap());
        assert_eq!(param_bits(&a), param_bits(&b));
        assert_eq!(sa.policy_loss.to_bits(), sb.policy_loss.to_bits());

        // A state without the critic's Adam moments is refused and leaves the learner as it was.
        let mut partial = StateDict::new();
        partial.put_params(a.policy().mean_net().params()).unwrap();
        partial.put_params(a.policy().log_std()).unwrap();
        partial.put_params(a.value_net().params()).unwrap();
        let mut c = PpoLearner::new(3, 2, &config, 77).unwrap();
        let before = param_bits(&c);
        assert!(matches!(
            c.load_tensors(&mut partial),
            Err(RlError::Checkpoint { .. })
        ));
        assert_eq!(param_bits(&c), before);
    }
}
