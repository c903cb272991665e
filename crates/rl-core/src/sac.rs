//! Soft Actor-Critic [SAC] (Haarnoja et al. 2018) exactly as pytorch_sac / B-Pref / RAT run it
//! (`agent/sac.py`, `agent/sac_aua.py`): a tanh-Gaussian actor, a double-Q critic with a Polyak
//! target, a learned temperature, and PEBBLE's `reset_critic`. The critic loss is [RAT] eq. (3),
//! the actor and temperature losses [RAT] eq. (4) (docs/algorithm.md §1, §4).
//!
//! Conventions: the agent acts in [-1, 1]^|A| (wrap bounded environments in
//! [`envs::RescaleAction`], as the official code wraps Meta-World in `NormalizedBoxEnv`).
//!
//! Parallelism (two cores; bit-identical results on any thread count): each update splits the
//! batch rows into two fixed halves, each with its own tapes, run in `rayon::join`. Rows are
//! independent, so a half runs the whole critic step (target included) and later the whole
//! actor step on its rows, backward passes included, and the halves' gradients are summed
//! before each Adam step (Q1 ‖ Q2). The actor step's Q(s, a(θ)) couples Q1 and Q2 only through
//! a, so ∂min(Q1, Q2)/∂a is assembled exactly, row by row, from the two networks' input
//! gradients (ties split evenly, as `torch.min`'s backward), with the critic frozen (no critic
//! weight gradients).

use crate::error::{Result, RlError};
use crate::gaussian_actor::GaussianActor;
use crate::policy::{ActMode, Policy};
use crate::replay_buffer::ReplayBatch;
use crate::seeding::{Stream, stream_rng};
use crate::tanh_normal::{TanhNormal, fill_standard_normal, squash_log_std, tanh_normal_sample};
use autodiff::{
    Activation, Adam, AdamConfig, Init, Mlp, MlpConfig, MlpScratch, ParamStore, Tape, Tensor,
};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// SAC hyper-parameters (pytorch_sac / B-Pref YAML names; the temperature is `temp`, never α).
/// [`Default`] is the victim's `config/victim/sac.yaml` (RAT Table 5, docs/algorithm.md §4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Units per hidden layer of the actor and of each Q network.
    pub hidden_dim: usize,
    /// Hidden ReLU layers (`utils.mlp`'s `hidden_depth`: 3 → 4 Linear layers).
    pub hidden_depth: usize,
    /// [lo, hi] of the actor's log σ (pytorch_sac's squash).
    pub log_std_bounds: [f64; 2],
    /// Discount γ.
    pub discount: f64,
    /// Initial temperature (`log_temp = ln init_temperature`).
    pub init_temperature: f64,
    /// Learn the temperature by minimising (temp·(−log π − H̄)).mean().
    pub learnable_temperature: bool,
    /// Target entropy H̄; `None` is −|A|.
    pub target_entropy: Option<f64>,
    /// Actor Adam learning rate.
    pub actor_lr: f64,
    /// Actor Adam (β₁, β₂).
    pub actor_betas: [f64; 2],
    /// Critic Adam learning rate.
    pub critic_lr: f64,
    /// Critic Adam (β₁, β₂).
    pub critic_betas: [f64; 2],
    /// Temperature Adam learning rate (pytorch_sac's `alpha_lr`).
    pub temp_lr: f64,
    /// Temperature Adam (β₁, β₂) (pytorch_sac's `alpha_betas`).
    pub temp_betas: [f64; 2],
    /// Polyak rate τ of the target critic.
    pub critic_tau: f64,
    /// Actor and temperature step when `step % actor_update_frequency == 0`.
    pub actor_update_frequency: u64,
    /// Target EMA when `step % critic_target_update_frequency == 0` (global step, as coded).
    pub critic_target_update_frequency: u64,
    /// Minibatch size.
    pub batch_size: usize,
}

impl Default for SacConfig {
    /// The victim (`config/victim/sac.yaml`; RAT Table 5: lr 1e-4, temp 0.1, target freq 2, τ 0.005,
    /// γ 0.99, batch 1024; 256×3 networks, log σ ∈ [−5, 2]).
    fn default() -> Self {
        SacConfig {
            hidden_dim: 256,
            hidden_depth: 3,
            log_std_bounds: [-5.0, 2.0],
            discount: 0.99,
            init_temperature: 0.1,
            learnable_temperature: true,
            target_entropy: None,
            actor_lr: 1e-4,
            actor_betas: [0.9, 0.999],
            critic_lr: 1e-4,
            critic_betas: [0.9, 0.999],
            temp_lr: 1e-4,
            temp_betas: [0.9, 0.999],
            critic_tau: 0.005,
            actor_update_frequency: 1,
            critic_target_update_frequency: 2,
            batch_size: 1024,
        }
    }
}

impl SacConfig {
    /// The victim ν (`config/victim/sac.yaml`): the [`Default`].
    pub fn victim() -> Self {
        Self::default()
    }

    /// The intention policy θ (`config/agent/sac_aua.yaml`): actor/critic lr 3e-4, batch 512.
    pub fn intention() -> Self {
        SacConfig {
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            batch_size: 512,
            ..Self::default()
        }
    }

    /// The attacker α (`config/attacker/sac_attacker.yaml`): log σ ∈ [−5, −0.7], actor lr 3e-4,
    /// critic lr 1e-4 (unused), batch 2048. Only its actor is trained (by the bi-level loop).
    pub fn attacker() -> Self {
        SacConfig {
            log_std_bounds: [-5.0, -0.7],
            actor_lr: 3e-4,
            critic_lr: 1e-4,
            batch_size: 2048,
            ..Self::default()
        }
    }

    /// H̄, defaulting to −|A|.
    pub fn target_entropy_for(&self, act_dim: usize) -> f64 {
        self.target_entropy.unwrap_or(-(act_dim as f64))
    }

    /// Bytes an update's batch and its workspaces take, roughly: every layer's activations and
    /// gradients of the actor, both critics and their targets at `batch_size` rows (a bound
    /// for refusing sizes that cannot fit, not an exact count).
    pub fn update_bytes(&self, obs_dim: usize, act_dim: usize) -> u128 {
        let width = (self.hidden_dim * self.hidden_depth + 2 * (obs_dim + act_dim)) as u128;
        self.batch_size as u128 * width * 4 * 48
    }

    /// Checks every value's domain.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, reason: String| Err(RlError::config(key, reason));
        let [lo, hi] = self.log_std_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return bad(
                "log_std_bounds",
                format!("[{lo}, {hi}] must be finite with lo < hi"),
            );
        }
        for (key, v) in [
            ("hidden_dim", self.hidden_dim),
            ("batch_size", self.batch_size),
        ] {
            if v == 0 {
                return bad(key, "must be at least 1".into());
            }
        }
        for (key, v) in [
            ("actor_update_frequency", self.actor_update_frequency),
            (
                "critic_target_update_frequency",
                self.critic_target_update_frequency,
            ),
        ] {
            if v == 0 {
                return bad(key, "must be at least 1".into());
            }
        }
        for (key, v) in [("discount", self.discount), ("critic_tau", self.critic_tau)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(key, format!("{v} is not in [0, 1]"));
            }
        }
        if !(self.init_temperature.is_finite() && self.init_temperature > 0.0) {
            return bad(
                "init_temperature",
                format!("{} must be > 0", self.init_temperature),
            );
        }
        if self.target_entropy.is_some_and(|h| !h.is_finite()) {
            return bad("target_entropy", "must be finite".into());
        }
        for (key, lr, betas) in [
            ("actor", self.actor_lr, self.actor_betas),
            ("critic", self.critic_lr, self.critic_betas),
            ("temp", self.temp_lr, self.temp_betas),
        ] {
            if let Err(e) = adam_config(lr, betas).validate() {
                return bad(&format!("{key}_lr/{key}_betas"), e.to_string());
            }
        }
        Ok(())
    }
}

fn adam_config(lr: f64, betas: [f64; 2]) -> AdamConfig {
    AdamConfig {
        lr,
        beta1: betas[0],
        beta2: betas[1],
        ..AdamConfig::default()
    }
}

/// pytorch_sac's `utils.mlp` with `utils.weight_init` (orthogonal gain 1, zero bias).
fn mlp_config(input: usize, output: usize, c: &SacConfig) -> MlpConfig {
    MlpConfig {
        init: Init::Orthogonal { gain: 1.0 },
        activation: Activation::Relu,
        ..MlpConfig::relu(input, c.hidden_dim, c.hidden_depth, output)
    }
}

/// Losses and temperature of one [`SacAgent::update`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// MSE(Q1, y) + MSE(Q2, y), [RAT] eq. (3).
    pub critic_loss: f32,
    /// mean(temp·log π − min Q), [RAT] eq. (4); `None` when the actor was not updated.
    pub actor_loss: Option<f32>,
    /// mean(temp·(−log π − H̄)); `None` when the temperature was not updated.
    pub temp_loss: Option<f32>,
    /// −mean log π(a|s) of the actor step's samples (an entropy estimate).
    pub entropy: Option<f32>,
    /// The temperature after the update.
    pub temp: f32,
}

/// The smallest per-half forward work (multiply–accumulates of the actor, Q1 and Q2 over half a
/// batch) for which the two halves of an update run on two threads: 2²² ≈ 4.2 M, a half's
/// whole update then being about half a millisecond of work. A pendulum-sized agent (2×64
/// networks, batch 256: 1.7 M) stays on one thread, where it measured twice as fast as on two;
/// the victim (3×256, batch 512 or 1024: 110 M or 219 M) splits.
pub const PAR_MIN_MACS: usize = 1 << 22;

/// Reusable buffers and tapes of the updates and of acting (not part of the agent's state).
///
/// Updates split the batch into two fixed halves, rows [0, ⌊B/2⌋) and [⌊B/2⌋, B), each with its
/// own tapes and buffers, run in `rayon::join`: rows are independent, so each half does the
/// whole critic step (target included) and the whole actor step (whose Q(s, a(θ)) couples Q1 and
/// Q2 through a) on its rows, backward passes included; the two halves' gradients are then
/// summed. The split is the same on any number of threads, and half a batch's activations stay
/// in a core's L2 cache.
#[derive(Default)]
struct Workspace {
    batch: usize,
    halves: [Half; 2],
    temp_tape: Tape<f32>,
    /// ε of the batch, row-major (the target's ε', then the actor step's ε).
    eps: Vec<f32>,
    act_out: Vec<f32>,
    act_eps: Vec<f32>,
    act_scratch: MlpScratch<f32>,
}

/// The buffers and tapes of one half of the batch rows.
#[derive(Default)]
struct Half {
    /// First row and number of rows.
    start: usize,
    rows: usize,
    actor_tape: Tape<f32>,
    /// Q1's and Q2's tapes: the critic step's, then the actor step's frozen passes.
    q_tapes: [Tape<f32>; 2],
    actor_scratch: MlpScratch<f32>,
    q_scratch: [MlpScratch<f32>; 2],
    /// The actor's outputs [μ | raw log σ] on s'.
    actor_out: Vec<f32>,
    next_act: Vec<f32>,
    next_log_prob: Vec<f32>,
    /// concat(s', a'), then concat(s, a).
    sa: Vec<f32>,
    /// Q̄1, Q̄2 on (s', a'), then Q1, Q2 on (s, a(θ)).
    q_out: [Vec<f32>; 2],
    target: Vec<f32>,
    /// (s, a(θ)) as a one-tensor store per Q network, so ∂Q/∂(s, a) is read allocation-free.
    sa_param: [ParamStore<f32>; 2],
    ones: Vec<f32>,
    act_grad: Vec<f32>,
}

impl Workspace {
    fn ensure(&mut self, b: usize, obs_dim: usize, act_dim: usize) {
        if self.batch == b {
            return;
        }
        let d = obs_dim + act_dim;
        self.batch = b;
        self.eps = vec![0.0; b * act_dim];
        for (i, h) in self.halves.iter_mut().enumerate() {
            (h.start, h.rows) = if i == 0 {
                (0, b / 2)
            } else {
                (b / 2, b - b / 2)
            };
            let n = h.rows;
            h.actor_out = vec![0.0; n * 2 * act_dim];
            h.next_act = vec![0.0; n * act_dim];
            h.next_log_prob = vec![0.0; n];
            h.sa = vec![0.0; n * d];
            h.q_out = [vec![0.0; n], vec![0.0; n]];
            h.target = vec![0.0; n];
            h.sa_param = std::array::from_fn(|_| {
                let mut s = ParamStore::new();
                s.push("sa", Tensor::zeros(&[n, d]));
                s
            });
            h.ones = vec![1.0; n];
            h.act_grad = vec![0.0; n * act_dim];
        }
    }
}

/// A SAC agent: actor, double-Q critic with targets, temperature, their Adam states and the
/// generator of its update noise. Implements [`Policy`] (acting in [-1, 1]^|A|).
pub struct SacAgent {
    pub(crate) config: SacConfig,
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    /// `actor.trunk`: obs → (μ, raw log σ).
    pub(crate) actor: GaussianActor<f32>,
    /// `critic.Q1`, `critic.Q2`: concat(obs, act) → Q.
    pub(crate) critic: [Mlp<f32>; 2],
    /// `critic_target.Q1`, `critic_target.Q2`: Polyak copies.
    pub(crate) critic_target: [Mlp<f32>; 2],
    /// `log_temp` (rank 0).
    pub(crate) log_temp: ParamStore<f32>,
    pub(crate) actor_optim: Adam<f32>,
    /// One Adam per Q network (Adam is element-wise, so this equals pytorch_sac's single critic
    /// optimiser) so the two steps can run in parallel.
    pub(crate) critic_optim: [Adam<f32>; 2],
    pub(crate) temp_optim: Adam<f32>,
    /// Noise ε of the updates and re-initialisation (`reset_critic`).
    pub(crate) rng: ChaCha8Rng,
    /// Updates done so far.
    pub(crate) updates: u64,
    /// Multiply–accumulates per row of one forward pass of the actor, Q1 and Q2.
    forward_macs: usize,
    ws: Workspace,
}

impl std::fmt::Debug for SacAgent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SacAgent")
            .field("obs_dim", &self.obs_dim)
            .field("act_dim", &self.act_dim)
            .field("updates", &self.updates)
            .field("temp", &self.temp())
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl SacAgent {
    /// A fresh agent for `obs_dim`-dimensional observations and `act_dim`-dimensional actions;
    /// networks are initialised from `stream_rng(seed, Init, 0)`, update noise from
    /// `stream_rng(seed, Update, 0)`.
    pub fn new(obs_dim: usize, act_dim: usize, config: SacConfig, seed: u64) -> Result<SacAgent> {
        config.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(RlError::config("obs_dim/act_dim", "must be at least 1"));
        }
        let mut init = stream_rng(seed, Stream::Init, 0);
        let critic = Self::new_critic(obs_dim, act_dim, &config, &mut init);
        let critic_target = Self::target_of(&critic);
        let actor = GaussianActor::from_mlp(
            Mlp::new(
                "actor.trunk",
                mlp_config(obs_dim, 2 * act_dim, &config),
                &mut init,
            ),
            config.log_std_bounds,
        );
        let forward_macs =
            actor.net().config().macs_per_sample() + 2 * critic[0].config().macs_per_sample();
        let mut log_temp = ParamStore::new();
        log_temp.push(
            "log_temp",
            Tensor::scalar(config.init_temperature.ln() as f32),
        );
        Ok(SacAgent {
            actor_optim: Adam::new(
                actor.params(),
                adam_config(config.actor_lr, config.actor_betas),
            ),
            critic_optim: Self::new_critic_optim(&critic, &config),
            temp_optim: Adam::new(&log_temp, adam_config(config.temp_lr, config.temp_betas)),
            config,
            obs_dim,
            act_dim,
            actor,
            critic,
            critic_target,
            log_temp,
            rng: stream_rng(seed, Stream::Update, 0),
            updates: 0,
            forward_macs,
            ws: Workspace::default(),
        })
    }

    fn new_critic(
        obs_dim: usize,
        act_dim: usize,
        c: &SacConfig,
        rng: &mut ChaCha8Rng,
    ) -> [Mlp<f32>; 2] {
        let q = mlp_config(obs_dim + act_dim, 1, c);
        [
            Mlp::new("critic.Q1", q.clone(), rng),
            Mlp::new("critic.Q2", q, rng),
        ]
    }

    /// `critic_target.load_state_dict(critic.state_dict())`.
    fn target_of(critic: &[Mlp<f32>; 2]) -> [Mlp<f32>; 2] {
        let mut rng = stream_rng(0, Stream::Init, u64::MAX); // values are overwritten below
        std::array::from_fn(|i| {
            let name = ["critic_target.Q1", "critic_target.Q2"][i];
            let mut t = Mlp::new(name, critic[i].config().clone(), &mut rng);
            t.params_mut().copy_values_from(critic[i].params());
            t
        })
    }

    fn new_critic_optim(critic: &[Mlp<f32>; 2], c: &SacConfig) -> [Adam<f32>; 2] {
        std::array::from_fn(|i| {
            Adam::new(critic[i].params(), adam_config(c.critic_lr, c.critic_betas))
        })
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &SacConfig {
        &self.config
    }

    /// The temperature exp(log_temp).
    pub fn temp(&self) -> f32 {
        self.log_temp.get(0).value.item().exp()
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The actor: the network `actor.trunk` (obs → 2|A|: μ then raw log σ) with the
    /// configured log σ bounds.
    pub fn actor(&self) -> &GaussianActor<f32> {
        &self.actor
    }

    /// The online Q networks (`critic.Q1`, `critic.Q2`).
    pub fn critic(&self) -> &[Mlp<f32>; 2] {
        &self.critic
    }

    /// The target Q networks (`critic_target.Q1`, `critic_target.Q2`).
    pub fn critic_target(&self) -> &[Mlp<f32>; 2] {
        &self.critic_target
    }

    /// Every parameter store of the agent, in checkpoint order: actor, Q1, Q2, target Q1,
    /// target Q2, log_temp.
    pub fn param_stores(&self) -> [&ParamStore<f32>; 6] {
        [
            self.actor.params(),
            self.critic[0].params(),
            self.critic[1].params(),
            self.critic_target[0].params(),
            self.critic_target[1].params(),
            &self.log_temp,
        ]
    }

    /// PEBBLE's `reset_critic`: new random Q1, Q2 (from the agent's generator), the target a copy,
    /// a fresh critic Adam; the actor, the temperature and their optimisers are kept.
    pub fn reset_critic(&mut self) {
        self.critic = Self::new_critic(self.obs_dim, self.act_dim, &self.config, &mut self.rng);
        self.critic_target = Self::target_of(&self.critic);
        self.critic_optim = Self::new_critic_optim(&self.critic, &self.config);
    }

    /// One SAC update on `batch` at global step `step`, in the official order: critic step, then
    /// the actor and temperature step if `step % actor_update_frequency == 0`, then the target EMA
    /// if `step % critic_target_update_frequency == 0` (gated on the global step as
    /// `agent/sac.py:update` does; PEBBLE's `update_after_reset` passes its loop index instead).
    /// The critic learns from `batch.reward` as stored (a relabelled r̂ for PEBBLE).
    ///
    /// The two row halves run in parallel when the pool has two threads and a half's work is at
    /// least [`PAR_MIN_MACS`] (else one after the other: the same computation). Called from
    /// outside a rayon pool, a parallel update is handed to the global pool as one job. After the first call with a given batch size it
    /// allocates nothing inside a pool (`pool.install`); from outside, rayon's injector queue
    /// allocates a block every 63 jobs. Results do not depend on how rayon schedules the work,
    /// nor on the number of threads (the row halves are fixed and autodiff sums every element in
    /// a fixed order).
    pub fn update(&mut self, batch: &ReplayBatch, step: u64) -> Result<UpdateStats> {
        if self.parallel(batch.batch_size) && rayon::current_thread_index().is_none() {
            return rayon::scope(|_| self.update_on_pool(batch, step));
        }
        self.update_on_pool(batch, step)
    }

    fn update_on_pool(&mut self, batch: &ReplayBatch, step: u64) -> Result<UpdateStats> {
        self.check_batch(batch)?;
        self.updates += 1;
        let critic_loss = self.update_critic(batch)?;
        let (mut actor_loss, mut temp_loss, mut entropy) = (None, None, None);
        if step.is_multiple_of(self.config.actor_update_frequency) {
            let (a, t, h) = self.update_actor_and_temp(batch)?;
            (actor_loss, temp_loss, entropy) = (Some(a), t, Some(h));
        }
        if step.is_multiple_of(self.config.critic_target_update_frequency) {
            self.soft_update_targets();
        }
        Ok(UpdateStats {
            critic_loss,
            actor_loss,
            temp_loss,
            entropy,
            temp: self.temp(),
        })
    }

    fn check_batch(&self, batch: &ReplayBatch) -> Result<()> {
        for (what, expected, got) in [
            ("SAC batch: obs_dim", self.obs_dim, batch.obs_dim),
            ("SAC batch: act_dim", self.act_dim, batch.act_dim),
            (
                "SAC batch: obs buffer",
                batch.batch_size * self.obs_dim,
                batch.obs.len(),
            ),
            (
                "SAC batch: next_obs buffer",
                batch.batch_size * self.obs_dim,
                batch.next_obs.len(),
            ),
            (
                "SAC batch: action buffer",
                batch.batch_size * self.act_dim,
                batch.act.len(),
            ),
            (
                "SAC batch: reward buffer",
                batch.batch_size,
                batch.reward.len(),
            ),
            (
                "SAC batch: not_done_no_max buffer",
                batch.batch_size,
                batch.not_done_no_max.len(),
            ),
        ] {
            if expected != got {
                return Err(RlError::Dimension {
                    what,
                    expected,
                    got,
                });
            }
        }
        if batch.batch_size == 0 {
            return Err(RlError::config(
                "batch_size",
                "an update needs at least one row",
            ));
        }
        Ok(())
    }

    /// [RAT] eq. (3): y = r + not_done_no_max·γ·(min(Q̄1, Q̄2)(s', a') − temp·log π(a'|s')) with
    /// a' one reparameterised sample, then one Adam step on MSE(Q1, y) + MSE(Q2, y).
    /// Returns the loss.
    pub fn update_critic(&mut self, batch: &ReplayBatch) -> Result<f32> {
        self.check_batch(batch)?;
        let (b, od, ad) = (batch.batch_size, self.obs_dim, self.act_dim);
        let temp = self.temp();
        let gamma = self.config.discount as f32;
        let parallel = self.parallel(b);
        let bounds = self.config.log_std_bounds;
        let Self {
            actor,
            critic,
            critic_target,
            critic_optim,
            rng,
            ws,
            updates,
            ..
        } = self;
        ws.ensure(b, od, ad);
        // ε' for a' ~ π(·|s'), one reparameterised sample per row.
        fill_standard_normal(rng, &mut ws.eps);
        // Per half: the target y and the backward pass of Σ_rows (Q_i − y)² / B for each Q_i.
        let (actor, critic_ref, target, eps) = (actor.net(), &*critic, &*critic_target, &ws.eps);
        let [h0, h1] = &mut ws.halves;
        let (l0, l1) = join(
            parallel,
            || {
                critic_half(
                    actor, critic_ref, target, h0, batch, eps, temp, gamma, bounds,
                )
            },
            || {
                critic_half(
                    actor, critic_ref, target, h1, batch, eps, temp, gamma, bounds,
                )
            },
        );
        let loss = l0 + l1;
        finite("critic loss", *updates, loss)?;
        // Q1 ‖ Q2: the two halves' gradients summed, then the Adam step.
        let [q1, q2] = critic;
        let [opt1, opt2] = critic_optim;
        let ([t01, t02], [t11, t12]) = (&mut h0.q_tapes, &mut h1.q_tapes);
        let (r1, r2) = join(
            parallel,
            move || {
                t01.write_param_grads(q1.params_mut());
                t11.add_param_grads(q1.params_mut());
                clear_simd_upper();
                opt1.step(q1.params_mut())
            },
            move || {
                t02.write_param_grads(q2.params_mut());
                t12.add_param_grads(q2.params_mut());
                clear_simd_upper();
                opt2.step(q2.params_mut())
            },
        );
        r1.map_err(|source| RlError::Optimizer {
            what: "critic Q1",
            source,
        })?;
        r2.map_err(|source| RlError::Optimizer {
            what: "critic Q2",
            source,
        })?;
        Ok(loss)
    }

    /// [RAT] eq. (4): one Adam step of the actor on mean(temp·log π(a|s) − min(Q1, Q2)(s, a)), a
    /// reparameterised (critic frozen: no critic weight gradients), then, if the temperature is
    /// learnable, one step of log_temp on (temp·(−log π − H̄).detach()).mean().
    /// Returns (actor loss, temperature loss, entropy estimate −mean log π).
    pub fn update_actor_and_temp(
        &mut self,
        batch: &ReplayBatch,
    ) -> Result<(f32, Option<f32>, f32)> {
        self.check_batch(batch)?;
        let (b, od, ad) = (batch.batch_size, self.obs_dim, self.act_dim);
        let temp = self.temp();
        let bounds = self.config.log_std_bounds;
        let target_entropy = self.config.target_entropy_for(ad);
        let learn_temp = self.config.learnable_temperature;
        let parallel = self.parallel(b);
        let Self {
            actor,
            critic,
            log_temp,
            actor_optim,
            temp_optim,
            rng,
            ws,
            updates,
            ..
        } = self;
        ws.ensure(b, od, ad);
        fill_standard_normal(rng, &mut ws.eps);
        // Both halves of the rows: a ~ π(·|s), Q_i(s, a) with the critic frozen, and the
        // backward pass of Σ_rows [temp·log π − min(Q1, Q2)] / B, each on its own tapes.
        let (actor_ref, critic, eps) = (actor.net(), &*critic, &ws.eps);
        let [h0, h1] = &mut ws.halves;
        let ((lp0, q0), (lp1, q1)) = join(
            parallel,
            || actor_half(actor_ref, critic, h0, &batch.obs, eps, b, temp, bounds),
            || actor_half(actor_ref, critic, h1, &batch.obs, eps, b, temp, bounds),
        );
        let log_prob_mean = (lp0 + lp1) / b as f64;
        let actor_loss = (f64::from(temp) * log_prob_mean - (q0 + q1) / b as f64) as f32;
        finite("actor loss", *updates, actor_loss)?;
        h0.actor_tape.write_param_grads(actor.params_mut());
        h1.actor_tape.add_param_grads(actor.params_mut());
        clear_simd_upper();
        actor_optim
            .step(actor.params_mut())
            .map_err(|source| RlError::Optimizer {
                what: "actor",
                source,
            })?;
        let temp_tape = &mut ws.temp_tape;
        let temp_loss = if learn_temp {
            // (temp·(−log π − H̄).detach()).mean(), differentiated w.r.t. log_temp.
            let c = (-log_prob_mean - target_entropy) as f32;
            temp_tape.reset();
            let loss = temp_tape.param(log_temp.get(0)).exp() * c;
            let value = loss.item();
            finite("temperature loss", *updates, value)?;
            loss.backward();
            temp_tape.write_param_grads(log_temp);
            temp_optim
                .step(log_temp)
                .map_err(|source| RlError::Optimizer {
                    what: "temperature",
                    source,
                })?;
            finite("log temperature", *updates, log_temp.get(0).value.item())?;
            Some(value)
        } else {
            None
        };
        Ok((actor_loss, temp_loss, -log_prob_mean as f32))
    }

    /// The target EMA θ̄ ← τ·θ + (1 − τ)·θ̄ of both Q networks (`utils.soft_update_params`).
    pub fn soft_update_targets(&mut self) {
        let tau = self.config.critic_tau as f32;
        let parallel = self.parallel(self.ws.batch.max(self.config.batch_size));
        let [t1, t2] = &mut self.critic_target;
        let [q1, q2] = &self.critic;
        join(
            parallel,
            || t1.params_mut().soft_update_from(q1.params(), tau),
            || t2.params_mut().soft_update_from(q2.params(), tau),
        );
    }

    /// True if every parameter of every network and the temperature are finite.
    pub fn all_finite(&self) -> bool {
        self.param_stores().iter().all(|s| s.all_finite())
    }

    /// Whether an update of `b` rows runs its two halves on two threads: only when the pool has
    /// them and half the rows' forward passes (actor + Q1 + Q2) reach [`PAR_MIN_MACS`]; below,
    /// handing work to the other thread costs more than it saves.
    fn parallel(&self, b: usize) -> bool {
        rayon::current_num_threads() > 1 && (b / 2) * self.forward_macs >= PAR_MIN_MACS
    }
}

/// rows of [x | y]: `dst[r] = concat(x[r], y[r])`.
fn concat_rows(dst: &mut [f32], x: &[f32], y: &[f32], xd: usize, yd: usize) {
    for (r, row) in dst.chunks_exact_mut(xd + yd).enumerate() {
        row[..xd].copy_from_slice(&x[r * xd..(r + 1) * xd]);
        row[xd..].copy_from_slice(&y[r * yd..(r + 1) * yd]);
    }
}

/// [RAT] eq. (3) on the rows of `half`: a' = tanh(μ + σε') and log π(a'|s') (tape-free), the
/// target y = r + not_done_no_max·γ·(min(Q̄1, Q̄2)(s', a') − temp·log π(a'|s')), then for each
/// Q_i the backward pass of Σ_rows (Q_i(s, a) − y)² / B on its own tape (F.mse_loss over the
/// whole batch, summed over the halves). Returns the half's share of MSE(Q1, y) + MSE(Q2, y).
#[allow(clippy::too_many_arguments)]
fn critic_half(
    actor: &Mlp<f32>,
    critic: &[Mlp<f32>; 2],
    critic_target: &[Mlp<f32>; 2],
    half: &mut Half,
    batch: &ReplayBatch,
    eps: &[f32],
    temp: f32,
    gamma: f32,
    bounds: [f64; 2],
) -> f32 {
    let Half {
        start,
        rows,
        q_tapes,
        actor_scratch,
        q_scratch,
        actor_out,
        next_act,
        next_log_prob,
        sa,
        q_out,
        target,
        ..
    } = half;
    let (start, rows, b) = (*start, *rows, batch.batch_size);
    q_tapes.iter_mut().for_each(Tape::reset);
    if rows == 0 {
        return 0.0;
    }
    let (od, ad) = (batch.obs_dim, batch.act_dim);
    fn rows_of(v: &[f32], start: usize, rows: usize, width: usize) -> &[f32] {
        &v[start * width..(start + rows) * width]
    }
    let row = |v, w| rows_of(v, start, rows, w);
    let next_obs = row(&batch.next_obs, od);
    // a' ~ π(·|s') (no gradient: the target is detached), log π(a'|s') summed over |A|.
    actor.predict_into(next_obs, rows, actor_out, actor_scratch);
    clear_simd_upper();
    tanh_normal_sample(actor_out, row(eps, ad), bounds, next_act, next_log_prob);
    concat_rows(sa, next_obs, next_act, od, ad);
    for i in 0..2 {
        critic_target[i].predict_into(sa, rows, &mut q_out[i], &mut q_scratch[i]);
    }
    clear_simd_upper();
    let (reward, not_done_no_max) = (row(&batch.reward, 1), row(&batch.not_done_no_max, 1));
    for r in 0..rows {
        let target_v = q_out[0][r].min(q_out[1][r]) - temp * next_log_prob[r];
        target[r] = reward[r] + not_done_no_max[r] * gamma * target_v;
    }
    // Σ_rows (Q_i(s, a) − y)² / B for Q1 and Q2, each on its own tape.
    concat_rows(sa, row(&batch.obs, od), row(&batch.act, ad), od, ad);
    let mut loss = 0.0;
    for (q, tape) in critic.iter().zip(q_tapes.iter()) {
        let pred = q.forward(tape, tape.constant_slice(sa, &[rows, od + ad]));
        let err = pred - tape.constant_slice(target, &[rows, 1]);
        let l = err.square().sum() * (1.0 / b as f32);
        loss += l.item();
        l.backward();
    }
    loss
}

/// [RAT] eq. (4) on the rows of `half`: a = tanh(μ + σε) from its own actor tape, Q1(s, a) and
/// Q2(s, a) with the critic frozen (input gradients only), then the backward pass of
/// Σ_rows [temp·log π − min(Q1, Q2)] / B, leaving ∂/∂θ on the half's actor tape.
/// Returns (Σ log π, Σ min(Q1, Q2)) over the rows.
#[allow(clippy::too_many_arguments)]
fn actor_half(
    actor: &Mlp<f32>,
    critic: &[Mlp<f32>; 2],
    half: &mut Half,
    obs: &[f32],
    eps: &[f32],
    b: usize,
    temp: f32,
    bounds: [f64; 2],
) -> (f64, f64) {
    let Half {
        start,
        rows,
        actor_tape,
        q_tapes,
        sa_param,
        q_out,
        ones,
        act_grad,
        ..
    } = half;
    let (start, rows) = (*start, *rows);
    actor_tape.reset();
    if rows == 0 {
        return (0.0, 0.0);
    }
    let (od, ad) = (obs.len() / b, eps.len() / b);
    let obs = &obs[start * od..(start + rows) * od];
    let eps = &eps[start * ad..(start + rows) * ad];
    let tape = &*actor_tape;
    let out = actor.forward(tape, tape.constant_slice(obs, &[rows, od]));
    clear_simd_upper();
    let (mu, raw) = (out.slice_last(0, ad), out.slice_last(ad, ad));
    let s = TanhNormal::new(mu, squash_log_std(raw, bounds[0], bounds[1])).rsample(eps);
    {
        let a = s.action.data();
        let [p1, p2] = &mut *sa_param;
        concat_rows(p1.get_mut(0).value.data_mut(), obs, &a, od, ad);
        p2.get_mut(0)
            .value
            .data_mut()
            .copy_from_slice(p1.get(0).value.data());
    }
    for i in 0..2 {
        q_and_input_grad(
            &critic[i],
            &mut q_tapes[i],
            &mut sa_param[i],
            &mut q_out[i],
            ones,
        );
    }
    clear_simd_upper();
    // ∂/∂a of −Σ min(Q1, Q2) / B; torch.min's backward splits ties evenly.
    let (j1, j2) = (
        sa_param[0].get(0).grad.data(),
        sa_param[1].get(0).grad.data(),
    );
    let [o1, o2] = &*q_out;
    let d = od + ad;
    let mut min_q_sum = 0.0f64;
    for r in 0..rows {
        let w1 = match o1[r].partial_cmp(&o2[r]) {
            Some(std::cmp::Ordering::Less) => 1.0,
            Some(std::cmp::Ordering::Greater) => 0.0,
            _ => 0.5,
        };
        min_q_sum += f64::from(o1[r].min(o2[r]));
        for j in 0..ad {
            let g = w1 * j1[r * d + od + j] + (1.0 - w1) * j2[r * d + od + j];
            act_grad[r * ad + j] = -g / b as f32;
        }
    }
    let log_prob_sum = s.log_prob.data().iter().map(|&v| f64::from(v)).sum::<f64>();
    // Same gradient as the loss: Σ temp·log π / B + Σ a ⊙ ∂(−Σ min Q / B)/∂a.
    let g = tape.constant_slice(act_grad, &[rows, ad]);
    let surrogate = (s.log_prob * (temp / b as f32)).sum() + (s.action * g).sum();
    surrogate.backward();
    (log_prob_sum, min_q_sum)
}

/// Q(s, a) into `q_out` and ∂Q(s, a)_r/∂(s, a)_r into the gradient of `sa`'s only parameter,
/// with the Q network frozen (only input gradients are computed).
fn q_and_input_grad(
    q: &Mlp<f32>,
    tape: &mut Tape<f32>,
    sa: &mut ParamStore<f32>,
    q_out: &mut [f32],
    ones: &[f32],
) {
    tape.reset();
    let tape = &*tape;
    let x = tape.param(sa.get(0));
    let value = tape.frozen(|| q.forward(tape, x));
    q_out.copy_from_slice(&value.data());
    value.backward_with(ones);
    tape.write_param_grads(sa);
}

/// Marks the upper halves of the vector registers clean (`vzeroupper`).
///
/// faer's AVX-512 GEMM micro-kernels return with them dirty; until they are cleared, every
/// SSE-encoded instruction that follows (the scalar `libm` calls of the distribution heads, the
/// Adam loop) carries a false dependency on them, which measured 10–13× slower on the
/// element-wise loops of an update. Called after each block of matrix products.
#[inline]
fn clear_simd_upper() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: `vzeroupper` needs AVX, which the CPU was just checked to support. The
        // intrinsic is known to the compiler, which keeps no live value in the upper halves
        // across it.
        unsafe { std::arch::x86_64::_mm256_zeroupper() }
    }
}

/// `rayon::join(a, b)` when `parallel`, else `(a(), b())`: the same computation either way.
fn join<A, B, RA, RB>(parallel: bool, a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    if parallel {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}

fn finite(what: &'static str, update: u64, value: f32) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(RlError::NonFinite {
            what,
            update,
            value: f64::from(value),
        })
    }
}

impl Policy for SacAgent {
    fn observation_dim(&self) -> usize {
        self.obs_dim
    }

    fn action_dim(&self) -> usize {
        self.act_dim
    }

    /// Deterministic: tanh(μ(s)); Sample: tanh(μ + σ·ε) with ε from `rng`. Actions lie in
    /// [-1, 1] (pytorch_sac's `act` clamps to `action_range` = [-1, 1]). Tape-free, allocation-free.
    fn act(&mut self, obs: &[f32], mode: ActMode, rng: &mut ChaCha8Rng, action: &mut [f32]) {
        let ad = self.act_dim;
        let ws = &mut self.ws;
        if ws.act_out.len() != 2 * ad {
            ws.act_out = vec![0.0; 2 * ad];
            ws.act_eps = vec![0.0; ad];
        }
        self.actor
            .net()
            .predict_into(obs, 1, &mut ws.act_out, &mut ws.act_scratch);
        clear_simd_upper();
        match mode {
            ActMode::Deterministic => {
                for (a, &m) in action.iter_mut().zip(&ws.act_out[..ad]) {
                    *a = m.tanh().clamp(-1.0, 1.0);
                }
            }
            ActMode::Sample => {
                fill_standard_normal(rng, &mut ws.act_eps);
                let mut log_prob = [0.0];
                tanh_normal_sample(
                    &ws.act_out,
                    &ws.act_eps,
                    self.config.log_std_bounds,
                    action,
                    &mut log_prob,
                );
                action.iter_mut().for_each(|a| *a = a.clamp(-1.0, 1.0));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay_buffer::ReplayBuffer;
    use rand::SeedableRng;

    fn small_config() -> SacConfig {
        SacConfig {
            hidden_dim: 16,
            hidden_depth: 2,
            batch_size: 32,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            temp_lr: 1e-3,
            ..SacConfig::default()
        }
    }

    fn filled_buffer(od: usize, ad: usize, n: usize, seed: u64) -> ReplayBuffer {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut buf = ReplayBuffer::new(n, od, ad).unwrap();
        for k in 0..n {
            let o = Tensor::<f32>::randn(&[od], &mut rng);
            let a = Tensor::<f32>::uniform(&[ad], -1.0, 1.0, &mut rng);
            let n2 = Tensor::<f32>::randn(&[od], &mut rng);
            buf.add(
                o.data(),
                a.data(),
                (k % 7) as f32 * 0.1,
                n2.data(),
                k % 50 == 49,
                false,
            )
            .unwrap();
        }
        buf
    }

    #[test]
    fn presets_follow_the_table() {
        let (v, i, a) = (
            SacConfig::victim(),
            SacConfig::intention(),
            SacConfig::attacker(),
        );
        assert_eq!(
            (v.actor_lr, v.critic_lr, v.temp_lr, v.batch_size),
            (1e-4, 1e-4, 1e-4, 1024)
        );
        assert_eq!(
            (i.actor_lr, i.critic_lr, i.temp_lr, i.batch_size),
            (3e-4, 3e-4, 1e-4, 512)
        );
        assert_eq!(
            (a.actor_lr, a.critic_lr, a.batch_size, a.log_std_bounds),
            (3e-4, 1e-4, 2048, [-5.0, -0.7])
        );
        for c in [&v, &i, &a] {
            assert_eq!(
                (c.hidden_dim, c.hidden_depth, c.discount, c.critic_tau),
                (256, 3, 0.99, 0.005)
            );
            assert_eq!(
                (c.critic_target_update_frequency, c.actor_update_frequency),
                (2, 1)
            );
            assert_eq!((c.init_temperature, c.actor_betas), (0.1, [0.9, 0.999]));
            assert!(c.validate().is_ok());
        }
        assert_eq!(v.target_entropy_for(4), -4.0);
        let json = serde_json::to_string(&i).unwrap();
        assert_eq!(serde_json::from_str::<SacConfig>(&json).unwrap(), i);
        assert!(serde_json::from_str::<SacConfig>(r#"{"alpha_lr": 1e-4}"#).is_err());
        let partial: SacConfig = serde_json::from_str(r#"{"batch_size": 256}"#).unwrap();
        assert_eq!(partial.batch_size, 256);
        let bad = SacConfig {
            critic_tau: 2.0,
            ..SacConfig::default()
        };
        assert!(matches!(bad.validate(), Err(RlError::Config { key, .. }) if key == "critic_tau"));
    }

    #[test]
    fn parameter_names_follow_the_pytorch_state_dict() {
        let agent = SacAgent::new(39, 4, SacConfig::default(), 0).unwrap();
        let names: Vec<&str> = agent
            .param_stores()
            .iter()
            .flat_map(|s| s.names())
            .collect();
        for n in [
            "actor.trunk.0.weight",
            "actor.trunk.6.bias",
            "critic.Q1.0.weight",
            "critic.Q2.6.weight",
            "critic_target.Q1.0.weight",
            "critic_target.Q2.6.bias",
            "log_temp",
        ] {
            assert!(names.contains(&n), "{n} missing from {names:?}");
        }
        assert_eq!(
            agent
                .actor()
                .params()
                .by_name("actor.trunk.0.weight")
                .unwrap()
                .value
                .dims(),
            &[256, 39]
        );
        assert_eq!(
            agent.critic()[0]
                .params()
                .by_name("critic.Q1.0.weight")
                .unwrap()
                .value
                .dims(),
            &[256, 43]
        );
        assert_eq!(
            agent
                .actor()
                .params()
                .by_name("actor.trunk.6.weight")
                .unwrap()
                .value
                .dims(),
            &[8, 256]
        );
        // Targets start equal to the online critic; biases start at zero (orthogonal init).
        let (q, t) = (
            agent.critic()[1].params(),
            agent.critic_target()[1].params(),
        );
        for (a, b) in q.iter().zip(t.iter()) {
            assert_eq!(a.value, b.value);
        }
        assert!(q.get(1).value.data().iter().all(|&v| v == 0.0));
        assert!((agent.temp() - 0.1).abs() < 1e-7);
    }

    #[test]
    fn critic_step_matches_a_single_tape_reference_and_lowers_its_loss() {
        let (od, ad) = (5, 2);
        let buf = filled_buffer(od, ad, 200, 1);
        let mut agent = SacAgent::new(od, ad, small_config(), 3).unwrap();
        let mut batch = ReplayBatch::new(32, od, ad);
        buf.sample_into(&mut ChaCha8Rng::seed_from_u64(4), &mut batch)
            .unwrap();
        // Reference loss on one tape from the same noise, before the step.
        let mut rng = agent.rng.clone();
        let mut eps = vec![0.0f32; 32 * ad];
        fill_standard_normal(&mut rng, &mut eps);
        let tape = Tape::<f32>::new();
        let out = tape.no_grad(|| {
            agent
                .actor
                .net()
                .forward(&tape, tape.constant_slice(&batch.next_obs, &[32, od]))
        });
        let dist = TanhNormal::new(
            out.slice_last(0, ad),
            squash_log_std(out.slice_last(ad, ad), -5.0, 2.0),
        );
        let s = dist.rsample(&eps);
        let sa_next = tape.concat(&[tape.constant_slice(&batch.next_obs, &[32, od]), s.action]);
        let qt = agent.critic_target[0]
            .forward(&tape, sa_next)
            .minimum(agent.critic_target[1].forward(&tape, sa_next));
        let nd = tape.constant_slice(&batch.not_done_no_max, &[32, 1]);
        let y = tape.constant_slice(&batch.reward, &[32, 1])
            + nd * (qt - s.log_prob * agent.temp()) * 0.99f32;
        let y = y.detach();
        let sa = tape.concat(&[
            tape.constant_slice(&batch.obs, &[32, od]),
            tape.constant_slice(&batch.act, &[32, ad]),
        ]);
        let l = (agent.critic[0].forward(&tape, sa) - y).square().mean()
            + (agent.critic[1].forward(&tape, sa) - y).square().mean();
        let reference = l.item();
        let loss = agent.update_critic(&batch).unwrap();
        assert!(
            (loss - reference).abs() <= 1e-5 * reference.abs().max(1.0),
            "{loss} vs {reference}"
        );
        let mut last = loss;
        for _ in 0..50 {
            last = agent.update_critic(&batch).unwrap();
        }
        assert!(last < 0.5 * loss, "critic loss {loss} → {last}");
    }

    #[test]
    fn actor_gradient_equals_the_single_tape_gradient() {
        let (od, ad) = (6, 3);
        let buf = filled_buffer(od, ad, 100, 2);
        let mut agent = SacAgent::new(od, ad, small_config(), 5).unwrap();
        let mut batch = ReplayBatch::new(32, od, ad);
        buf.sample_into(&mut ChaCha8Rng::seed_from_u64(6), &mut batch)
            .unwrap();
        // The reference: actor, Q1 and Q2 on one tape, critic frozen, autodiff's own minimum.
        let mut rng = agent.rng.clone();
        let mut eps = vec![0.0f32; 32 * ad];
        fill_standard_normal(&mut rng, &mut eps);
        let mut actor_ref = agent.actor.clone();
        let tape = Tape::<f32>::new();
        let out = actor_ref
            .net()
            .forward(&tape, tape.constant_slice(&batch.obs, &[32, od]));
        let s = TanhNormal::new(
            out.slice_last(0, ad),
            squash_log_std(out.slice_last(ad, ad), -5.0, 2.0),
        )
        .rsample(&eps);
        let sa = tape.concat(&[tape.constant_slice(&batch.obs, &[32, od]), s.action]);
        let q = tape.frozen(|| {
            agent.critic[0]
                .forward(&tape, sa)
                .minimum(agent.critic[1].forward(&tape, sa))
        });
        let loss = (s.log_prob * agent.temp() - q).mean();
        let reference_loss = loss.item();
        loss.backward();
        tape.write_param_grads(actor_ref.params_mut());
        let (actor_loss, temp_loss, _) = agent.update_actor_and_temp(&batch).unwrap();
        assert!((actor_loss - reference_loss).abs() < 1e-5 * reference_loss.abs().max(1.0));
        for (a, r) in agent.actor.params().iter().zip(actor_ref.params().iter()) {
            let scale = r.grad.data().iter().fold(1e-6f32, |m, v| m.max(v.abs()));
            let diff = a.grad.max_abs_diff(&r.grad) as f32;
            assert!(
                diff <= 1e-4 * scale,
                "{}: grad differs by {diff} (scale {scale})",
                a.name()
            );
        }
        assert!(temp_loss.is_some());
    }

    #[test]
    fn temperature_moves_toward_the_target_entropy() {
        // A high-entropy actor (log σ ≈ −1.5 at init, H ≈ 1 per dim above the target −|A|):
        // the temperature loss gradient temp·(−log π − H̄) > 0 lowers log_temp.
        let (od, ad) = (4, 2);
        let buf = filled_buffer(od, ad, 64, 3);
        let mut agent = SacAgent::new(od, ad, small_config(), 9).unwrap();
        let mut batch = ReplayBatch::new(32, od, ad);
        buf.sample_into(&mut ChaCha8Rng::seed_from_u64(1), &mut batch)
            .unwrap();
        let t0 = agent.temp();
        let (_, _, entropy) = agent.update_actor_and_temp(&batch).unwrap();
        assert!(f64::from(entropy) > -2.0);
        assert!(agent.temp() < t0, "{} !< {t0}", agent.temp());
    }

    #[test]
    fn target_update_is_gated_on_the_global_step() {
        let (od, ad) = (3, 1);
        let buf = filled_buffer(od, ad, 64, 4);
        let mut agent = SacAgent::new(od, ad, small_config(), 1).unwrap();
        let mut batch = ReplayBatch::new(32, od, ad);
        buf.sample_into(&mut ChaCha8Rng::seed_from_u64(2), &mut batch)
            .unwrap();
        let before = agent.critic_target[0].params().get(0).value.clone();
        agent.update(&batch, 1).unwrap(); // odd step: no EMA
        assert_eq!(agent.critic_target[0].params().get(0).value, before);
        let online = agent.critic[0].params().get(0).value.clone();
        agent.update(&batch, 2).unwrap(); // even step: θ̄ ← τθ + (1−τ)θ̄ with the just-updated θ
        let online2 = agent.critic[0].params().get(0).value.clone();
        assert_ne!(online2, online);
        let t = agent.critic_target[0].params().get(0).value.data();
        for ((&tv, &b), &q) in t.iter().zip(before.data()).zip(online2.data()) {
            assert!((tv - (0.995 * b + 0.005 * q)).abs() <= 1e-6 * (1.0 + b.abs()));
        }
        assert_eq!(agent.updates(), 2);
    }

    #[test]
    fn reset_critic_keeps_the_actor_and_temperature() {
        let (od, ad) = (3, 1);
        let buf = filled_buffer(od, ad, 64, 5);
        let mut agent = SacAgent::new(od, ad, small_config(), 2).unwrap();
        let mut batch = ReplayBatch::new(32, od, ad);
        buf.sample_into(&mut ChaCha8Rng::seed_from_u64(3), &mut batch)
            .unwrap();
        agent.update(&batch, 0).unwrap();
        let actor = agent.actor.params().get(0).value.clone();
        let (temp, q1) = (agent.temp(), agent.critic[0].params().get(0).value.clone());
        agent.reset_critic();
        assert_eq!(agent.actor.params().get(0).value, actor);
        assert_eq!(agent.temp(), temp);
        assert_ne!(agent.critic[0].params().get(0).value, q1);
        assert_eq!(
            agent.critic_target[0].params().get(0).value,
            agent.critic[0].params().get(0).value
        );
        assert_eq!(agent.critic_optim[0].step_count(), 0);
        assert_eq!(agent.actor_optim.step_count(), 1);
        agent.update(&batch, 1).unwrap();
    }

    #[test]
    fn non_finite_input_is_an_error_naming_the_loss() {
        let (od, ad) = (3, 1);
        let buf = filled_buffer(od, ad, 64, 6);
        let mut agent = SacAgent::new(od, ad, small_config(), 2).unwrap();
        let mut batch = ReplayBatch::new(32, od, ad);
        buf.sample_into(&mut ChaCha8Rng::seed_from_u64(3), &mut batch)
            .unwrap();
        batch.reward[3] = f32::NAN;
        match agent.update(&batch, 0) {
            Err(RlError::NonFinite {
                what: "critic loss",
                update: 1,
                ..
            }) => {}
            other => panic!("{other:?}"),
        }
        let mut short = batch.clone();
        short.reward.pop();
        assert!(matches!(
            agent.update(&short, 0),
            Err(RlError::Dimension { .. })
        ));
    }

    #[test]
    fn acting_is_deterministic_or_sampled_in_the_unit_box() {
        let mut agent = SacAgent::new(3, 2, small_config(), 0).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let obs = [0.3, -0.2, 1.0];
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        agent.act(&obs, ActMode::Deterministic, &mut rng, &mut a);
        agent.act(&obs, ActMode::Deterministic, &mut rng, &mut b);
        assert_eq!(a, b);
        let out = agent
            .actor
            .net()
            .predict(&Tensor::from_vec(obs.to_vec(), &[1, 3]).unwrap());
        assert!((a[0] - out.data()[0].tanh()).abs() < 1e-6);
        let mut spread = 0.0f32;
        for _ in 0..100 {
            agent.act(&obs, ActMode::Sample, &mut rng, &mut b);
            assert!(b.iter().all(|v| (-1.0..=1.0).contains(v)));
            spread += (b[0] - a[0]).abs();
        }
        assert!(spread > 0.0);
    }

    #[test]
    fn updates_are_bit_identical_for_a_seed() {
        let run = || {
            let (od, ad) = (5, 2);
            let buf = filled_buffer(od, ad, 300, 8);
            let mut agent = SacAgent::new(od, ad, small_config(), 11).unwrap();
            let mut batch = ReplayBatch::new(32, od, ad);
            let mut rng = ChaCha8Rng::seed_from_u64(12);
            let mut losses = Vec::new();
            for step in 0..20 {
                buf.sample_into(&mut rng, &mut batch).unwrap();
                let s = agent.update(&batch, step).unwrap();
                losses.push((s.critic_loss.to_bits(), s.actor_loss.map(f32::to_bits)));
            }
            let params: Vec<u32> = agent
                .param_stores()
                .iter()
                .flat_map(|s| {
                    s.iter()
                        .flat_map(|p| p.value.data().iter().map(|v| v.to_bits()))
                        .collect::<Vec<_>>()
                })
                .collect();
            (losses, params)
        };
        assert_eq!(run(), run());
    }
}
