//! The BATTLE attacker (\[RAT\] Alg. 1 lines 24–33): π_α trained on the inner loss (eq. (6)) every
//! `inner_frequency` steps, h_ω trained on the outer loss (eq. (7)) through the meta-gradient
//! (eqs. (10)–(12)) every `outer_frequency` steps, both on batches from the shared replay buffer.

use crate::actor::{Intention, Victim};
use crate::bilevel::{Bilevel, OuterGradient};
use crate::budget::{Budget, Mapping, Norm};
use crate::error::AdversaryError;
use crate::inner_loss::{InnerConfig, KlForm, PerturbationForm, inner_kl, inner_loss};
use crate::interface::{
    Attack, AttackLosses, AttackStep, UpdateContext, check_state_config, put_error, state_error,
};
use crate::memory::HistoryBatch;
use crate::weighting::WeightingNet;
use autodiff::{Adam, AdamConfig, MlpScratch, ParamStore, StateDict, Tape, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, ReplayBatch, fill_standard_normal};
use rl_core::{ActScratch, GaussianActor};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Where the outer step's look-ahead point α̂ comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LookAhead {
    /// \[RAT\] App. B: α̂ = α − η·∇_α L_att(α; ω) at the current α, one SGD step.
    #[default]
    OneStepSgd,
    /// As coded: α̂ = the attacker after this step's inner Adam steps, α = the one before them
    /// (`actor_old`, `train_RAT_mani.py:184-278`).
    InnerSteps,
}

/// Hyper-parameters of the BATTLE attacker (defaults: docs/algorithm.md §2, §4, §5 and §8).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BattleConfig {
    /// The budget set.
    pub budget: Budget,
    /// Inner-loss form.
    pub inner: InnerConfig,
    /// Per-sample (paper) or batch-mean (as coded) meta-gradient.
    pub outer_gradient: OuterGradient,
    /// Where α̂ comes from.
    pub look_ahead: LookAhead,
    /// Inner updates every this many env steps (`inner_frequency`, 100).
    pub inner_frequency: u64,
    /// Adam steps per inner update (`alter_update_num`, 10).
    pub inner_steps: usize,
    /// Outer updates every this many env steps (README: 1000 manipulation, 2000 opposite).
    pub outer_frequency: u64,
    /// Observations per inner and outer batch (2048).
    pub batch_size: usize,
    /// π_α's Adam learning rate (3e-4); also the look-ahead step η.
    pub attacker_lr: f64,
    /// π_α's hidden width (256).
    pub hidden_dim: usize,
    /// π_α's hidden layers (3).
    pub hidden_depth: usize,
    /// π_α's log-std bounds ([−5, −0.7]).
    pub log_std_bounds: [f64; 2],
}

impl Default for BattleConfig {
    fn default() -> Self {
        BattleConfig {
            budget: Budget::default(),
            inner: InnerConfig::default(),
            outer_gradient: OuterGradient::PerSample,
            look_ahead: LookAhead::OneStepSgd,
            inner_frequency: 100,
            inner_steps: 10,
            outer_frequency: 1000,
            batch_size: 2048,
            attacker_lr: 3e-4,
            hidden_dim: 256,
            hidden_depth: 3,
            log_std_bounds: [-5.0, -0.7],
        }
    }
}

impl BattleConfig {
    /// The official code's settings and quirks for the manipulation scenario: the as-coded KL,
    /// the unprojected ℓ∞ inner perturbation, the ℓ1 rescaling when acting and in the outer loss,
    /// the batch-mean meta-gradient and the inner-steps look-ahead (docs/algorithm.md §9 items 1–4).
    pub fn official_manipulation(eps: f64) -> Self {
        BattleConfig {
            budget: Budget {
                eps,
                norm: Norm::L1,
                mapping: Mapping::Rescale,
                scale: None,
            },
            inner: InnerConfig {
                kl: KlForm::AsCoded,
                perturbation: PerturbationForm::UnprojectedLinf,
            },
            outer_gradient: OuterGradient::BatchMean,
            look_ahead: LookAhead::InnerSteps,
            ..BattleConfig::default()
        }
    }

    /// As [`BattleConfig::official_manipulation`] for the opposite-behaviour scenario, whose code
    /// clips to an ℓ∞ ball (`hardtanh`) and runs outer updates every 2000 steps.
    pub fn official_opposite(eps: f64) -> Self {
        BattleConfig {
            budget: Budget::new(eps, Norm::Linf),
            outer_frequency: 2000,
            ..BattleConfig::official_manipulation(eps)
        }
    }

    /// Checks every value.
    pub fn validate(&self, obs_dim: usize) -> Result<(), AdversaryError> {
        self.budget.validate(obs_dim)?;
        let bad = |key: &str, reason: &str| {
            Err(AdversaryError::Config {
                key: key.into(),
                reason: reason.into(),
            })
        };
        if self.inner_frequency == 0 {
            return bad("inner_frequency", "must be ≥ 1");
        }
        if self.outer_frequency == 0 {
            return bad("outer_frequency", "must be ≥ 1");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be ≥ 1");
        }
        if !(self.attacker_lr.is_finite() && self.attacker_lr > 0.0) {
            return bad("attacker_lr", "must be finite and > 0");
        }
        let [lo, hi] = self.log_std_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return bad("log_std_bounds", "must be finite with lo < hi");
        }
        if self.hidden_dim == 0 {
            return bad("hidden_dim", "must be ≥ 1");
        }
        Ok(())
    }
}

/// What one inner step of π_α measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InnerStats {
    /// L_att = mean h_ω(s)·KL (eq. (6)).
    pub loss: f64,
    /// The batch's mean KL, unweighted.
    pub kl_mean: f64,
    /// The batch's mean weight h_ω(s).
    pub h_mean: f64,
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64
}

/// The buffers the inner updates reuse, so that they allocate nothing once warm (a clone starts
/// empty: they hold no state).
#[derive(Default)]
struct InnerScratch {
    /// The inner step's graph, reset every step.
    tape: Tape<f32>,
    /// h_ω(s) of the batch.
    h: Vec<f32>,
    h_scratch: MlpScratch<f32>,
    /// The last batch's observation tensor, refilled by the next batch.
    spare_obs: Option<Tensor<f32>>,
}

impl Clone for InnerScratch {
    fn clone(&self) -> Self {
        InnerScratch::default()
    }
}

impl std::fmt::Debug for InnerScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InnerScratch").finish_non_exhaustive()
    }
}

/// The BATTLE attacker: π_α, h_ω and their optimisers.
#[derive(Clone, Debug)]
pub struct BattleAttack {
    config: BattleConfig,
    attacker: GaussianActor<f32>,
    attacker_optim: Adam<f32>,
    weighting: WeightingNet<f32>,
    scratch: ActScratch<f32>,
    noise: Vec<f32>,
    batch: ReplayBatch,
    /// What a victim with memory saw before each sample of the current batch.
    history: HistoryBatch<f32>,
    direction: Vec<f32>,
    work: InnerScratch,
}

impl BattleAttack {
    /// A fresh attacker for `obs_dim`-dimensional observations; networks initialised from `seed`.
    pub fn new(obs_dim: usize, config: BattleConfig, seed: u64) -> Result<Self, AdversaryError> {
        config.validate(obs_dim)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let attacker = GaussianActor::new(
            "attacker.trunk",
            obs_dim,
            obs_dim,
            config.hidden_dim,
            config.hidden_depth,
            config.log_std_bounds,
            &mut rng,
        );
        let attacker_optim = Adam::new(attacker.params(), AdamConfig::with_lr(config.attacker_lr));
        let weighting = WeightingNet::new(obs_dim, &mut rng);
        Ok(BattleAttack {
            batch: ReplayBatch::new(config.batch_size, obs_dim, 1),
            config,
            attacker,
            attacker_optim,
            weighting,
            scratch: ActScratch::default(),
            noise: vec![0.0; obs_dim],
            history: HistoryBatch::empty(),
            direction: vec![0.0; obs_dim],
            work: InnerScratch::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &BattleConfig {
        &self.config
    }

    /// π_α.
    pub fn attacker(&self) -> &GaussianActor<f32> {
        &self.attacker
    }

    /// h_ω.
    pub fn weighting(&self) -> &WeightingNet<f32> {
        &self.weighting
    }

    fn problem<'a>(
        &'a self,
        victim: &'a dyn Victim<f32>,
        intention: Intention<'a, f32>,
    ) -> Bilevel<'a, f32> {
        Bilevel {
            attacker: &self.attacker,
            weighting: &self.weighting,
            victim,
            intention,
            budget: &self.config.budget,
            inner: self.config.inner,
            history: &self.history,
        }
    }

    /// The histories the next [`BattleAttack::inner_step`] and [`BattleAttack::outer_step`] pair
    /// with their batch's rows (a victim with memory; [`Attack::update`] sets them from the
    /// replay's victim log).
    pub fn set_history(&mut self, history: HistoryBatch<f32>) {
        self.history = history;
    }

    /// One Adam step of π_α on L_att (eq. (6)) for a batch `[N, obs_dim]`; returns the loss, the
    /// unweighted mean KL and the mean weight h_ω(s) of the batch.
    pub fn inner_step(
        &mut self,
        victim: &dyn Victim<f32>,
        intention: Intention<'_, f32>,
        obs: &Tensor<f32>,
        step: u64,
    ) -> Result<InnerStats, AdversaryError> {
        let mut work = std::mem::take(&mut self.work);
        let stats = self.inner_step_with(&mut work, victim, intention, obs, step);
        self.work = work;
        stats
    }

    fn inner_step_with(
        &mut self,
        work: &mut InnerScratch,
        victim: &dyn Victim<f32>,
        intention: Intention<'_, f32>,
        obs: &Tensor<f32>,
        step: u64,
    ) -> Result<InnerStats, AdversaryError> {
        let n = obs.shape().as_rows().0;
        work.h.resize(n, 0.0);
        self.weighting
            .predict_into(obs.data(), n, &mut work.h, &mut work.h_scratch);
        work.tape.reset();
        let tape = &work.tape;
        let kl = inner_kl(
            tape,
            &self.problem(victim, intention),
            self.attacker.params(),
            obs,
        );
        let kl_mean = mean(&kl.data());
        let h_mean = mean(&work.h);
        let loss = inner_loss(kl, &work.h);
        loss.backward();
        let value = loss.item() as f64;
        if !value.is_finite() {
            return Err(AdversaryError::NonFinite {
                attack: "battle",
                what: "inner loss",
                step,
            });
        }
        tape.write_param_grads(self.attacker.params_mut());
        self.attacker_optim
            .step(self.attacker.params_mut())
            .map_err(|e| AdversaryError::Optimizer(Box::new(e)))?;
        Ok(InnerStats {
            loss: value,
            kl_mean,
            h_mean,
        })
    }

    /// One update of h_ω through the meta-gradient (eqs. (10)–(12)); `alpha_old` is the attacker
    /// before this step's inner updates (used by [`LookAhead::InnerSteps`]).
    #[allow(clippy::too_many_arguments)]
    pub fn outer_step(
        &mut self,
        victim: &dyn Victim<f32>,
        intention: Intention<'_, f32>,
        obs: &Tensor<f32>,
        noise: &[f32],
        alpha_old: Option<&ParamStore<f32>>,
        step: u64,
    ) -> Result<AttackLosses, AdversaryError> {
        let eta = self.config.attacker_lr;
        let mode = self.config.outer_gradient;
        let meta = {
            let p = self.problem(victim, intention);
            let current = self.attacker.params();
            match (self.config.look_ahead, alpha_old) {
                (LookAhead::InnerSteps, Some(old)) => {
                    p.meta_gradient(old, current, obs, noise, eta, mode)
                }
                _ => {
                    let alpha_hat = p.look_ahead(current, obs, eta);
                    p.meta_gradient(current, &alpha_hat, obs, noise, eta, mode)
                }
            }
        };
        if !meta.outer_loss.is_finite() || meta.omega_grads.iter().any(|g| !g.all_finite()) {
            return Err(AdversaryError::NonFinite {
                attack: "battle",
                what: "outer loss or meta-gradient",
                step,
            });
        }
        for (p, g) in self
            .weighting
            .params_mut()
            .iter_mut()
            .zip(&meta.omega_grads)
        {
            p.grad.data_mut().copy_from_slice(g.data());
        }
        self.weighting
            .step()
            .map_err(|e| AdversaryError::Optimizer(Box::new(e)))?;
        let f_mean = mean(&meta.f);
        let grad_norm = meta
            .omega_grads
            .iter()
            .flat_map(|g| g.data())
            .map(|&v| (v as f64) * (v as f64))
            .sum::<f64>()
            .sqrt();
        Ok(AttackLosses {
            values: vec![
                ("outer_loss", meta.outer_loss),
                ("f_mean", f_mean),
                ("meta_grad_norm", grad_norm),
            ],
        })
    }

    fn sample_obs(&mut self, ctx: &mut UpdateContext<'_>) -> Result<Tensor<f32>, AdversaryError> {
        if self.batch.act_dim != ctx.replay.act_dim() || self.batch.obs_dim != ctx.replay.obs_dim()
        {
            self.batch = ReplayBatch::new(
                self.config.batch_size,
                ctx.replay.obs_dim(),
                ctx.replay.act_dim(),
            );
        }
        ctx.replay.sample_into(ctx.rng, &mut self.batch)?;
        let window = ctx.victim.memory();
        if window > 0 {
            let log = ctx
                .victim_log
                .filter(|l| l.len() == ctx.replay.len() && l.position() == ctx.replay.position())
                .ok_or_else(|| AdversaryError::Config {
                    key: "victim".into(),
                    reason: "a victim with memory needs a victim log in step with the replay \
                             buffer (UpdateContext::victim_log)"
                        .into(),
                })?;
            let (actions, ad) = (ctx.replay.actions(), ctx.replay.act_dim());
            log.gather(&self.batch.indices, actions, ad, window, &mut self.history);
        }
        let dims = [self.config.batch_size, self.batch.obs_dim];
        let mut obs = match self.work.spare_obs.take() {
            Some(t) if t.dims() == dims => t,
            _ => Tensor::zeros(&dims),
        };
        obs.data_mut().copy_from_slice(&self.batch.obs);
        Ok(obs)
    }

    fn checkpoint_tensors(&self) -> Vec<(String, Tensor<f32>)> {
        let mut out: Vec<(String, Tensor<f32>)> = Vec::new();
        for p in self
            .attacker
            .params()
            .iter()
            .chain(self.weighting.params().iter())
        {
            out.push((p.name().to_string(), p.value.clone()));
        }
        for (n, t) in self.attacker_optim.state() {
            out.push((format!("attacker_optim.{n}"), t));
        }
        for (n, t) in self.weighting.optim().state() {
            out.push((format!("weighting_optim.{n}"), t));
        }
        out
    }
}

const CHECKPOINT_FILE: &str = "battle_attack.safetensors";

impl Attack for BattleAttack {
    fn name(&self) -> &'static str {
        "battle"
    }

    fn budget(&self) -> &Budget {
        &self.config.budget
    }

    fn perturb(&mut self, obs: &[f32], mode: ActMode, rng: &mut ChaCha8Rng, delta: &mut [f32]) {
        match mode {
            ActMode::Deterministic => {
                self.attacker
                    .mean_action(obs, &mut self.direction, &mut self.scratch)
            }
            ActMode::Sample => {
                fill_standard_normal(rng, &mut self.noise);
                self.attacker.sample_action(
                    obs,
                    &self.noise,
                    &mut self.direction,
                    &mut self.scratch,
                );
            }
        }
        self.config.budget.apply(&self.direction, delta);
    }

    fn observe(&mut self, _step: &AttackStep<'_>) {}

    fn needs_intention(&self, step: u64) -> bool {
        step.is_multiple_of(self.config.inner_frequency)
            || step.is_multiple_of(self.config.outer_frequency)
    }

    fn update(
        &mut self,
        ctx: &mut UpdateContext<'_>,
    ) -> Result<Option<AttackLosses>, AdversaryError> {
        let Some(intention) = ctx.intention else {
            return Ok(None);
        };
        let (inner_due, outer_due) = (
            ctx.step.is_multiple_of(self.config.inner_frequency),
            ctx.step.is_multiple_of(self.config.outer_frequency),
        );
        if (!inner_due && !outer_due)
            || ctx.replay.len() < self.config.batch_size.min(ctx.replay.capacity())
            || ctx.replay.is_empty()
        {
            return Ok(None);
        }
        let mut losses = AttackLosses::default();
        let alpha_old = (outer_due && self.config.look_ahead == LookAhead::InnerSteps)
            .then(|| self.attacker.params().clone());
        if inner_due {
            let mut total = InnerStats::default();
            for _ in 0..self.config.inner_steps {
                let obs = self.sample_obs(ctx)?;
                let s = self.inner_step(ctx.victim, intention, &obs, ctx.step);
                self.work.spare_obs = Some(obs);
                let s = s?;
                total.loss += s.loss;
                total.kl_mean += s.kl_mean;
                total.h_mean += s.h_mean;
            }
            let n = self.config.inner_steps.max(1) as f64;
            losses.values.extend([
                ("inner_loss", total.loss / n),
                ("inner_kl", total.kl_mean / n),
                ("h_mean", total.h_mean / n),
            ]);
        }
        if outer_due {
            let obs = self.sample_obs(ctx)?;
            let mut noise = vec![0f32; obs.numel()];
            fill_standard_normal(ctx.rng, &mut noise);
            let outer = self.outer_step(
                ctx.victim,
                intention,
                &obs,
                &noise,
                alpha_old.as_ref(),
                ctx.step,
            );
            self.work.spare_obs = Some(obs);
            losses.values.extend(outer?.values);
        }
        Ok(Some(losses))
    }

    fn save(&self, dir: &Path) -> Result<(), AdversaryError> {
        let path = dir.join(CHECKPOINT_FILE);
        let tensors = self.checkpoint_tensors();
        let named: Vec<(&str, &Tensor<f32>)> =
            tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let mut meta = BTreeMap::new();
        meta.insert("attack".to_string(), "battle".to_string());
        meta.insert(
            "config".to_string(),
            serde_json::to_string(&self.config).map_err(|e| AdversaryError::Metadata {
                path: path.clone(),
                reason: e.to_string(),
            })?,
        );
        autodiff::save_safetensors(&path, &named, &meta).map_err(|source| {
            AdversaryError::Checkpoint {
                path,
                source: Box::new(source),
            }
        })
    }

    fn save_state(&self, state: &mut StateDict) -> Result<(), AdversaryError> {
        let err = put_error;
        state.put_value("config", &self.config).map_err(err)?;
        state.put_params(self.attacker.params()).map_err(err)?;
        state.put_params(self.weighting.params()).map_err(err)?;
        state
            .put_adam("attacker_optim.", &self.attacker_optim)
            .map_err(err)?;
        state
            .put_adam("weighting_optim.", self.weighting.optim())
            .map_err(err)
    }

    fn load_state(&mut self, state: &mut StateDict) -> Result<(), AdversaryError> {
        check_state_config(state, &self.config)?;
        let mut fresh = self.clone();
        let mut load = |state: &mut StateDict| -> autodiff::Result<()> {
            state.load_params(fresh.attacker.params_mut())?;
            state.load_params(fresh.weighting.params_mut())?;
            state.load_adam("attacker_optim.", &mut fresh.attacker_optim)?;
            state.load_adam("weighting_optim.", fresh.weighting.optim_mut())
        };
        load(state).map_err(state_error(state))?;
        *self = fresh;
        Ok(())
    }

    fn load(&mut self, dir: &Path) -> Result<(), AdversaryError> {
        let path = dir.join(CHECKPOINT_FILE);
        let (tensors, meta) = autodiff::load_safetensors::<f32>(&path).map_err(|source| {
            AdversaryError::Checkpoint {
                path: path.clone(),
                source: Box::new(source),
            }
        })?;
        if meta.get("attack").map(String::as_str) != Some("battle") {
            return Err(AdversaryError::Metadata {
                path,
                reason: "not a BATTLE attack checkpoint (metadata `attack` ≠ battle)".into(),
            });
        }
        let mut fresh = self.clone();
        let find = |name: &str| tensors.iter().find(|(n, _)| n == name).map(|(_, t)| t);
        for p in fresh
            .attacker
            .params_mut()
            .iter_mut()
            .chain(fresh.weighting.params_mut().iter_mut())
        {
            let t = find(p.name()).ok_or_else(|| AdversaryError::Checkpoint {
                path: path.clone(),
                source: Box::new(autodiff::Error::MissingTensor {
                    path: path.clone(),
                    name: p.name().to_string(),
                }),
            })?;
            if t.shape() != p.value.shape() {
                return Err(AdversaryError::Checkpoint {
                    path: path.clone(),
                    source: Box::new(autodiff::Error::TensorShape {
                        path: path.clone(),
                        name: p.name().to_string(),
                        found: t.dims().to_vec(),
                        expected: p.value.dims().to_vec(),
                    }),
                });
            }
            p.value = t.clone();
        }
        let strip = |prefix: &str| -> Vec<(String, Tensor<f32>)> {
            tensors
                .iter()
                .filter_map(|(n, t)| n.strip_prefix(prefix).map(|s| (s.to_string(), t.clone())))
                .collect()
        };
        let err = |source| AdversaryError::Checkpoint {
            path: path.clone(),
            source: Box::new(source),
        };
        fresh
            .attacker_optim
            .load_state(&strip("attacker_optim."))
            .map_err(err)?;
        fresh
            .weighting
            .optim_mut()
            .load_state(&strip("weighting_optim."))
            .map_err(err)?;
        *self = fresh;
        Ok(())
    }
}
