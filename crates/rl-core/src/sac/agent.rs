//! [`SacAgent`]: the actor, the double-Q critic with its Polyak target and the temperature, and
//! one update: the critic step \[RAT\] eq. (3), then the actor and temperature step eq. (4).

use super::config::{SacConfig, adam_config, mlp_config};
use super::halves::{
    PAR_MIN_MACS, Workspace, actor_half, clear_simd_upper, critic_half, finite, join,
};
use crate::error::{Result, RlError};
use crate::gaussian_actor::GaussianActor;
use crate::policy::{ActMode, Policy};
use crate::replay_buffer::ReplayBatch;
use crate::seeding::{Stream, stream_rng};
use crate::tanh_normal::{fill_standard_normal, tanh_normal_sample};
use autodiff::{Adam, Mlp, ParamStore, Tensor};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Losses and temperature of one [`SacAgent::update`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// MSE(Q1, y) + MSE(Q2, y), \[RAT\] eq. (3).
    pub critic_loss: f32,
    /// mean(temp·log π − min Q), \[RAT\] eq. (4); `None` when the actor was not updated.
    pub actor_loss: Option<f32>,
    /// mean(temp·(−log π − H̄)); `None` when the temperature was not updated.
    pub temp_loss: Option<f32>,
    /// −mean log π(a|s) of the actor step's samples (an entropy estimate).
    pub entropy: Option<f32>,
    /// The temperature after the update.
    pub temp: f32,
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

    /// \[RAT\] eq. (3): y = r + not_done_no_max·γ·(min(Q̄1, Q̄2)(s', a') − temp·log π(a'|s')) with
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

    /// \[RAT\] eq. (4): one Adam step of the actor on mean(temp·log π(a|s) − min(Q1, Q2)(s, a)), a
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
    use crate::tanh_normal::{TanhNormal, squash_log_std};
    use autodiff::Tape;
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
