//! PA-AD, the policy-adversarial actor–director attack (Sun et al., "Who Is the Strongest
//! Enemy? Towards Optimal and Efficient Evasion Attacks in Deep RL", ICLR 2022; code
//! `umd-huang-lab/paad_adv_rl`, `code_mujoco/trainer_atla`, mode `adv_pa_ppo`; spec:
//! docs/baselines.md §3.2, §3.5, §7 item 4), as BATTLE uses it (Table 4 settings, reward r̂_ψ).
//!
//! The **director** is a PPO agent (the same machinery as SA-RL) whose action is a target
//! direction d ∈ R^{dim A} in the victim's action space (unnormalised: only its direction
//! matters). The **actor** realises d inside the budget by gradient steps on the observation
//! through the victim: with Δ(δ) = π_ν(s + δ) − π_ν(s), it maximises
//!
//! J(δ) = CosSim(Δ(δ), d) + λ·‖Δ(δ)‖₂,  λ = 1 (the code's COEFF)  (PA-AD, actor objective)
//!
//! by projected steepest-ascent (PGD) steps, each mapped back onto the budget set.

use super::{PpoAttackConfig, PpoCore, load_checkpoint, save_checkpoint};
use crate::actor::Victim;
use crate::budget::{Budget, Norm};
use crate::error::AdversaryError;
use crate::interface::{
    Attack, AttackLosses, AttackStep, UpdateContext, check_state_config, put_error,
};
use crate::memory::{EpisodeHistory, HistoryBatch};
use autodiff::StateDict;
use autodiff::{Mlp, Tape, Tensor};
use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, GaussianPolicy, RolloutBuffer};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which way the actor moves along ∇J (docs/baselines.md §3.2 "sign quirk", §7 item 4).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PaAdSign {
    /// As the paper (and the Atari code): ascend J, i.e. move the victim's policy *along* d.
    #[default]
    Paper,
    /// As the MuJoCo code (`perturb_obs_fgsm`: δ = ε·sign ∇L with L = −J): descend J, i.e. push
    /// the victim's policy against d (the director can learn −d, but the ‖Δ‖ term then works
    /// against the attack).
    Code,
}

/// What the actor treats as the victim's "policy" π_ν(s).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyOutput {
    /// The deterministic action tanh(μ_ν(s)) of a Gaussian-tanh (SAC) victim (docs/baselines.md §3.5:
    /// BATTLE's Meta-World victims).
    #[default]
    TanhMean,
    /// The Gaussian mean μ_ν(s) before the squash (the MuJoCo code's PPO victims).
    Mean,
}

/// Where the actor's iterations start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RandomStart {
    /// δ₀ = 0 (Atari FGSM).
    None,
    /// δ₀ uniform in the box of half-width ε/K (K = `steps`), mapped into the budget; the
    /// iterations start from it (PGD with random initialisation, the Atari code's `rand_init`).
    #[default]
    Iterate,
    /// The first gradient is taken at such a random δ₀ but the iterations start from 0 (the
    /// MuJoCo code: u ~ U(−ε/K, ε/K), δ = ε·sign ∇_u L).
    GradientOnly,
}

/// The gradient-based actor of PA-AD (defaults: K = 10 steps of ε/K each from a random start of
/// half-width ε/K, λ = 1; docs/baselines.md §3.2–3.3: `attack_steps` K = 10, `COEFF` = 1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PaAdActorConfig {
    /// Gradient steps K (`attack_steps` 10; 1 = FGSM).
    pub steps: usize,
    /// Step length as a fraction of ε, measured in the budget's norm (1/K: K steps can cross the
    /// ball; the MuJoCo FGSM step is 1).
    pub step_size: f64,
    /// The start point.
    pub random_start: RandomStart,
    /// λ, the weight of ‖Δ‖₂ (`COEFF` 1).
    pub coeff: f64,
    /// Paper-faithful or code-faithful direction of the steps.
    pub sign: PaAdSign,
    /// The victim output the objective is measured on.
    pub output: PolicyOutput,
}

impl Default for PaAdActorConfig {
    fn default() -> Self {
        PaAdActorConfig {
            steps: 10,
            step_size: 0.1,
            random_start: RandomStart::Iterate,
            coeff: 1.0,
            sign: PaAdSign::Paper,
            output: PolicyOutput::TanhMean,
        }
    }
}

impl PaAdActorConfig {
    /// The MuJoCo code's actor exactly: one FGSM step of size ε from the gradient at a random
    /// point, the code's sign, on the Gaussian mean (docs/baselines.md §3.2).
    pub fn mujoco_code() -> Self {
        PaAdActorConfig {
            steps: 1,
            step_size: 1.0,
            random_start: RandomStart::GradientOnly,
            coeff: 1.0,
            sign: PaAdSign::Code,
            output: PolicyOutput::Mean,
        }
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<(), AdversaryError> {
        let bad = |key: &str, reason: &str| {
            Err(AdversaryError::Config {
                key: format!("actor.{key}"),
                reason: reason.into(),
            })
        };
        if self.steps == 0 {
            return bad("steps", "must be ≥ 1");
        }
        if !(self.step_size.is_finite() && self.step_size > 0.0) {
            return bad("step_size", "must be finite and > 0");
        }
        if !(self.coeff.is_finite() && self.coeff >= 0.0) {
            return bad("coeff", "must be finite and ≥ 0");
        }
        Ok(())
    }
}

/// Added under the square root of ‖Δ‖₂ so that J and its gradient stay finite at Δ = 0.
const NORM_TINY: f32 = 1e-12;

/// PA-AD's actor: realises action-space directions as observation perturbations inside a budget
/// (see the module docs).
///
/// Each step works in the budget's unit coordinates u (δ = ε·s ⊙ u, ‖u‖_p ≤ 1): g = ∇_u J,
/// u ← m(u ± η·N_p(g)) with η = `step_size`, m the budget's map onto the unit ball
/// ([`Budget::apply`] with ε = 1) and N_p the steepest-ascent normalisation of the norm —
/// sign(g) for ℓ∞ (FGSM/PGD), g/‖g‖₂ for ℓ2, g/‖g‖₁ for ℓ1 (PA-AD's ℓ1-normalised gradients) —
/// so every step has length η in the budget's norm and every iterate lies in the set.
pub struct PaAdActor {
    config: PaAdActorConfig,
    tape: Tape<f32>,
    u: Vec<f32>,
    start: Vec<f32>,
    grad: Vec<f32>,
    base: Vec<f32>,
    unit_dir: Vec<f32>,
    j_rows: Vec<f64>,
    row: Vec<f32>,
    trace: Vec<f64>,
    /// The context of a victim with memory for the rows being realised (empty otherwise).
    history: HistoryBatch<f32>,
}

impl Clone for PaAdActor {
    fn clone(&self) -> Self {
        PaAdActor::new(self.config.clone())
    }
}

impl std::fmt::Debug for PaAdActor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PaAdActor")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl PaAdActor {
    /// An actor with these settings (validate them with [`PaAdActorConfig::validate`]).
    pub fn new(config: PaAdActorConfig) -> Self {
        PaAdActor {
            config,
            tape: Tape::new(),
            u: Vec::new(),
            start: Vec::new(),
            grad: Vec::new(),
            base: Vec::new(),
            unit_dir: Vec::new(),
            j_rows: Vec::new(),
            row: Vec::new(),
            trace: Vec::new(),
            history: HistoryBatch::empty(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &PaAdActorConfig {
        &self.config
    }

    /// The mean objective J over the rows of the last [`PaAdActor::realise`] at each iterate
    /// (the start point, then after each of the K steps; empty when ε = 0).
    pub fn objective_trace(&self) -> &[f64] {
        &self.trace
    }

    /// The objective J per row of perturbations `delta` `[rows, obs_dim]` for observations
    /// `obs` and directions `directions` `[rows, act_dim]`.
    pub fn objective<V: Victim<f32> + ?Sized>(
        &mut self,
        victim: &V,
        obs: &[f32],
        directions: &[f32],
        delta: &[f32],
        rows: usize,
    ) -> Vec<f64> {
        let n = victim.obs_dim();
        self.prepare(victim, obs, directions, rows);
        let ones = vec![1.0f32; n];
        self.evaluate(victim, obs, &ones, delta, rows, false);
        self.j_rows.clone()
    }

    /// The victim's output at `obs` and the unit directions d/‖d‖ (0 for d = 0).
    fn prepare<V: Victim<f32> + ?Sized>(
        &mut self,
        victim: &V,
        obs: &[f32],
        directions: &[f32],
        rows: usize,
    ) {
        let (n, m) = (victim.obs_dim(), victim.act_dim());
        assert_eq!(
            obs.len(),
            rows * n,
            "PaAdActor: observations must be [rows, obs_dim]"
        );
        assert_eq!(
            directions.len(),
            rows * m,
            "PaAdActor: directions must be [rows, act_dim]"
        );
        self.tape.reset();
        let t = &self.tape;
        let (mu, _) = victim.gaussian_in(t, t.constant_slice(obs, &[rows, n]), &self.history);
        let out = match self.config.output {
            PolicyOutput::TanhMean => mu.tanh(),
            PolicyOutput::Mean => mu,
        };
        self.base.clear();
        self.base.extend_from_slice(&out.data());
        self.unit_dir.clear();
        self.unit_dir.extend_from_slice(directions);
        for r in self.unit_dir.chunks_mut(m) {
            let norm = r.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>().sqrt();
            let inv = if norm > 0.0 && norm.is_finite() {
                (1.0 / norm) as f32
            } else {
                0.0
            };
            r.iter_mut().for_each(|v| *v *= inv);
        }
    }

    /// J per row at s + scale ⊙ u into `j_rows`, and ∇_u Σ J into `grad` when asked.
    fn evaluate<V: Victim<f32> + ?Sized>(
        &mut self,
        victim: &V,
        obs: &[f32],
        scale: &[f32],
        u: &[f32],
        rows: usize,
        with_grad: bool,
    ) {
        let (n, m) = (victim.obs_dim(), victim.act_dim());
        self.tape.reset();
        let t = &self.tape;
        let uv = t.variable(
            &Tensor::from_vec(u.to_vec(), &[rows, n]).expect("PaAdActor: u is [rows, obs_dim]"),
        );
        let x = t.constant_slice(obs, &[rows, n]) + uv * t.constant_slice(scale, &[n]);
        let (mu, _) = victim.gaussian_in(t, x, &self.history);
        let out = match self.config.output {
            PolicyOutput::TanhMean => mu.tanh(),
            PolicyOutput::Mean => mu,
        };
        // Δ = π_ν(s + δ) − π_ν(s)
        let diff = out - t.constant_slice(&self.base, &[rows, m]);
        let norm = (diff.square().sum_axis(1, true) + NORM_TINY).sqrt();
        // J = CosSim(Δ, d) + λ‖Δ‖₂
        let cos = (diff * t.constant_slice(&self.unit_dir, &[rows, m])).sum_axis(1, true) / norm;
        let j = cos + norm * self.config.coeff as f32;
        self.j_rows.clear();
        self.j_rows.extend(j.data().iter().map(|&v| f64::from(v)));
        if with_grad {
            j.sum().backward();
            let g = uv.grad().expect("u is a variable");
            self.grad.clear();
            self.grad.extend_from_slice(g.data());
        }
    }

    /// Writes perturbations `delta` `[rows, obs_dim]` inside `budget` that move the victim's
    /// policy at `obs` `[rows, obs_dim]` along `directions` `[rows, act_dim]` (see the type
    /// docs); `rng` draws the random start.
    ///
    /// # Panics
    /// If a slice has the wrong length (caller bug).
    #[allow(clippy::too_many_arguments)]
    pub fn realise<V: Victim<f32> + ?Sized, R: Rng + ?Sized>(
        &mut self,
        victim: &V,
        budget: &Budget,
        obs: &[f32],
        directions: &[f32],
        rows: usize,
        rng: &mut R,
        delta: &mut [f32],
    ) {
        let n = victim.obs_dim();
        assert_eq!(
            delta.len(),
            rows * n,
            "PaAdActor: delta must be [rows, obs_dim]"
        );
        self.trace.clear();
        if budget.eps == 0.0 {
            delta.iter_mut().for_each(|d| *d = 0.0);
            return;
        }
        self.prepare(victim, obs, directions, rows);
        let unit = Budget {
            eps: 1.0,
            scale: None,
            ..budget.clone()
        };
        let scale: Vec<f32> = (0..n)
            .map(|i| (budget.eps * budget.scale.as_ref().map_or(1.0, |s| s[i])) as f32)
            .collect();
        let k = self.config.steps;
        let eta = self.config.step_size as f32;
        let sign = match self.config.sign {
            PaAdSign::Paper => 1.0f32,
            PaAdSign::Code => -1.0,
        };
        // u₀: 0 or uniform in [−1/K, 1/K]ⁿ mapped onto the unit ball (δ₀ ~ U(−ε/K, ε/K))
        self.start.clear();
        self.start.resize(rows * n, 0.0);
        if self.config.random_start != RandomStart::None {
            let half = 1.0 / k as f32;
            self.row.resize(n, 0.0);
            for r in self.start.chunks_mut(n) {
                self.row
                    .iter_mut()
                    .for_each(|v| *v = rng.random_range(-half..=half));
                unit.apply(&self.row, r);
            }
        }
        self.u.clear();
        self.u.extend_from_slice(&self.start);
        let mut u = std::mem::take(&mut self.u);
        for step in 0..k {
            self.evaluate(victim, obs, &scale, &u, rows, true);
            self.trace
                .push(self.j_rows.iter().sum::<f64>() / rows as f64);
            if step == 0 && self.config.random_start == RandomStart::GradientOnly {
                // The MuJoCo code steps from 0 with the gradient taken at the random point.
                u.iter_mut().for_each(|v| *v = 0.0);
            }
            self.row.resize(n, 0.0);
            for (ur, gr) in u.chunks_mut(n).zip(self.grad.chunks(n)) {
                // u ← m(u ± η·N_p(g)): steepest ascent (or descent) in the budget's norm
                let g_norm = match budget.norm {
                    Norm::Linf => 1.0,
                    Norm::L2 => gr.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>().sqrt(),
                    Norm::L1 => gr.iter().map(|v| f64::from(v.abs())).sum::<f64>(),
                };
                for ((o, &ui), &gi) in self.row.iter_mut().zip(ur.iter()).zip(gr) {
                    let step = match budget.norm {
                        Norm::Linf => {
                            if gi > 0.0 {
                                1.0
                            } else if gi < 0.0 {
                                -1.0
                            } else {
                                0.0
                            }
                        }
                        _ if g_norm > 0.0 && g_norm.is_finite() => (f64::from(gi) / g_norm) as f32,
                        _ => 0.0,
                    };
                    *o = ui + sign * eta * step;
                }
                unit.apply(&self.row, ur);
            }
        }
        self.evaluate(victim, obs, &scale, &u, rows, false);
        self.trace
            .push(self.j_rows.iter().sum::<f64>() / rows as f64);
        // δ = ε·s ⊙ u, through the budget's map so that it lies in the set exactly
        for (ur, dr) in u.chunks(n).zip(delta.chunks_mut(n)) {
            budget.apply(ur, dr);
        }
        self.u = u;
    }
}

/// Hyper-parameters of PA-AD (BATTLE: "identical hyper-parameter values to SA-RL", Table 4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct PaAdConfig {
    /// The budget set (Table 4: ε = 0.1, ℓ∞).
    pub budget: Budget,
    /// The director's PPO.
    pub ppo: PpoAttackConfig,
    /// The actor.
    pub actor: PaAdActorConfig,
}

impl PaAdConfig {
    /// Checks every value for `obs_dim`-dimensional observations.
    pub fn validate(&self, obs_dim: usize) -> Result<(), AdversaryError> {
        self.budget.validate(obs_dim)?;
        self.ppo.validate()?;
        self.actor.validate()
    }
}

/// The PA-AD attack against the victim `V` it holds (the actor needs the victim at every
/// [`Attack::perturb`]).
///
/// **Director.** PPO on the true state s with a Gaussian action d ∈ R^{dim A}, used raw (not
/// clipped or normalised; docs/baselines.md §3.2); [`ActMode::Sample`] draws d and records it for
/// training, [`ActMode::Deterministic`] uses the mean (the code's `paadvpolicy` test attack).
/// The actor's random start draws from the `rng` of `perturb` in both modes.
///
/// **Reward** and **schedule**: as [`super::SaRlAttack`] — the attacker reward of
/// [`AttackStep::reward`] (r̂_ψ for BATTLE's targeted setting, −r for the untargeted attack),
/// one PPO update per full rollout of `ppo.num_steps` sampled steps.
#[derive(Debug)]
pub struct PaAdAttack<V> {
    config: PaAdConfig,
    victim: V,
    core: PpoCore,
    actor: PaAdActor,
    direction: Vec<f32>,
}

/// The checkpoint file under the directory given to [`Attack::save`].
const CHECKPOINT_FILE: &str = "pa_ad_attack.safetensors";

impl<V: Victim<f32>> PaAdAttack<V> {
    /// A fresh attack on `victim`; the director is initialised from `seed`.
    pub fn new(victim: V, config: PaAdConfig, seed: u64) -> Result<Self, AdversaryError> {
        let (obs_dim, act_dim) = (victim.obs_dim(), victim.act_dim());
        config.validate(obs_dim)?;
        let core = PpoCore::new(obs_dim, act_dim, &config.ppo, seed)?;
        Ok(PaAdAttack {
            actor: PaAdActor::new(config.actor.clone()),
            config,
            victim,
            core,
            direction: vec![0.0; act_dim],
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PaAdConfig {
        &self.config
    }

    /// The victim.
    pub fn victim(&self) -> &V {
        &self.victim
    }

    /// The director's policy (obs → action-space direction).
    pub fn director(&self) -> &GaussianPolicy {
        self.core.policy()
    }

    /// The director's critic.
    pub fn value_net(&self) -> &Mlp<f32> {
        self.core.value_net()
    }

    /// The actor.
    pub fn actor(&self) -> &PaAdActor {
        &self.actor
    }

    /// The rollout being collected.
    pub fn rollout(&self) -> &RolloutBuffer {
        self.core.buffer()
    }

    /// PPO updates done so far.
    pub fn num_updates(&self) -> u64 {
        self.core.num_updates()
    }

    /// The direction d the director chose at the last [`Attack::perturb`].
    pub fn last_direction(&self) -> &[f32] {
        &self.direction
    }
}

impl<V: Victim<f32>> Attack for PaAdAttack<V> {
    fn name(&self) -> &'static str {
        "pa-ad"
    }

    fn budget(&self) -> &Budget {
        &self.config.budget
    }

    fn perturb(&mut self, obs: &[f32], mode: ActMode, rng: &mut ChaCha8Rng, delta: &mut [f32]) {
        self.core.act(obs, mode, rng, &mut self.direction);
        self.actor.realise(
            &self.victim,
            &self.config.budget,
            obs,
            &self.direction,
            1,
            rng,
            delta,
        );
    }

    /// The actor differentiates the victim's action w.r.t. the newest observation with the rest
    /// of its context (`history`) fixed; the director still sees the true state only.
    fn perturb_in(
        &mut self,
        obs: &[f32],
        history: &EpisodeHistory,
        mode: ActMode,
        rng: &mut ChaCha8Rng,
        delta: &mut [f32],
    ) {
        if history.window() == 0 {
            return self.perturb(obs, mode, rng, delta);
        }
        self.actor.history.set_episode(history);
        self.perturb(obs, mode, rng, delta);
        self.actor.history.rows = 0;
    }

    fn observe(&mut self, step: &AttackStep<'_>) {
        self.core
            .record(step.reward, step.next_obs, step.terminated, step.truncated);
    }

    fn update(
        &mut self,
        ctx: &mut UpdateContext<'_>,
    ) -> Result<Option<AttackLosses>, AdversaryError> {
        self.core.update_if_full(ctx.rng, "pa-ad", ctx.step)
    }

    fn save(&self, dir: &Path) -> Result<(), AdversaryError> {
        save_checkpoint(
            dir,
            CHECKPOINT_FILE,
            "pa-ad",
            &self.config,
            self.core.num_updates(),
            &self.core.checkpoint_tensors()?,
        )
    }

    fn save_state(&self, state: &mut StateDict) -> Result<(), AdversaryError> {
        state.put_value("config", &self.config).map_err(put_error)?;
        self.core.save_state(state)
    }

    fn load_state(&mut self, state: &mut StateDict) -> Result<(), AdversaryError> {
        check_state_config(state, &self.config)?;
        self.core.load_state(state)
    }

    fn load(&mut self, dir: &Path) -> Result<(), AdversaryError> {
        let (path, tensors, updates) =
            load_checkpoint(dir, CHECKPOINT_FILE, "pa-ad", &self.config)?;
        self.core.restore(&path, tensors, updates)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::budget::Mapping;
    use rand::SeedableRng;
    use rl_core::fill_standard_normal;
    use rl_core::{ActScratch, GaussianActor};

    const ROWS: usize = 64;

    fn victim() -> GaussianActor<f32> {
        GaussianActor::new(
            "victim",
            4,
            2,
            32,
            2,
            [-5.0, 2.0],
            &mut ChaCha8Rng::seed_from_u64(11),
        )
    }

    fn batch(seed: u64) -> (Vec<f32>, Vec<f32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut obs = vec![0.0f32; ROWS * 4];
        let mut dirs = vec![0.0f32; ROWS * 2];
        fill_standard_normal(&mut rng, &mut obs);
        fill_standard_normal(&mut rng, &mut dirs);
        (obs, dirs)
    }

    /// Mean over rows of ⟨a(s + δ) − a(s), d/‖d‖⟩ and of the cosine, a = tanh μ_ν.
    fn movement(v: &GaussianActor<f32>, obs: &[f32], dirs: &[f32], delta: &[f32]) -> (f64, f64) {
        let mut scratch = ActScratch::default();
        let (mut proj, mut cos) = (0.0, 0.0);
        for r in 0..ROWS {
            let s = &obs[r * 4..(r + 1) * 4];
            let x: Vec<f32> = s
                .iter()
                .zip(&delta[r * 4..(r + 1) * 4])
                .map(|(a, b)| a + b)
                .collect();
            let (mut a0, mut a1) = ([0.0f32; 2], [0.0f32; 2]);
            v.act(s, &mut a0, &mut scratch);
            v.act(&x, &mut a1, &mut scratch);
            let d = &dirs[r * 2..(r + 1) * 2];
            let dn = d.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>().sqrt();
            let diff: Vec<f64> = (0..2).map(|i| f64::from(a1[i] - a0[i])).collect();
            let p = (0..2).map(|i| diff[i] * f64::from(d[i])).sum::<f64>() / dn;
            let diff_n = diff.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
            proj += p;
            cos += p / diff_n;
        }
        (proj / ROWS as f64, cos / ROWS as f64)
    }

    fn budgets() -> Vec<Budget> {
        let mut v = Vec::new();
        for norm in [Norm::Linf, Norm::L2, Norm::L1] {
            for mapping in [Mapping::Project, Mapping::Rescale] {
                for scale in [None, Some(vec![0.5, 1.0, 2.0, 1.5])] {
                    v.push(Budget {
                        eps: 0.3,
                        norm,
                        mapping,
                        scale,
                    });
                }
            }
        }
        v
    }

    #[test]
    fn actor_moves_the_victim_along_the_requested_direction() {
        let v = victim();
        let (obs, dirs) = batch(1);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for budget in budgets() {
            let mut actor = PaAdActor::new(PaAdActorConfig::default());
            let mut delta = vec![0.0f32; ROWS * 4];
            actor.realise(&v, &budget, &obs, &dirs, ROWS, &mut rng, &mut delta);
            let (proj, cos) = movement(&v, &obs, &dirs, &delta);
            // A random δ of the same budget, for comparison.
            let mut random = vec![0.0f32; ROWS * 4];
            for r in random.chunks_mut(4) {
                let d: Vec<f32> = (0..4).map(|_| rng.random_range(-1.0f32..=1.0)).collect();
                budget.apply(&d, r);
            }
            let (rproj, rcos) = movement(&v, &obs, &dirs, &random);
            assert!(
                proj > 0.0 && proj > rproj,
                "{budget:?}: projection {proj} vs random {rproj}"
            );
            assert!(
                cos > 0.7 && cos > rcos + 0.5,
                "{budget:?}: mean cosine {cos} vs random {rcos}"
            );
            // The code's sign pushes against d.
            let mut code = PaAdActor::new(PaAdActorConfig {
                sign: PaAdSign::Code,
                ..PaAdActorConfig::default()
            });
            code.realise(&v, &budget, &obs, &dirs, ROWS, &mut rng, &mut delta);
            let (cproj, ccos) = movement(&v, &obs, &dirs, &delta);
            assert!(
                cproj < 0.0 && ccos < -0.5,
                "{budget:?}: code-sign projection {cproj}, cosine {ccos}"
            );
        }
    }

    #[test]
    fn pgd_objective_rises_and_iterates_stay_in_the_set() {
        let v = victim();
        let (obs, dirs) = batch(3);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for budget in budgets() {
            for random_start in [
                RandomStart::None,
                RandomStart::Iterate,
                RandomStart::GradientOnly,
            ] {
                let mut actor = PaAdActor::new(PaAdActorConfig {
                    random_start,
                    ..PaAdActorConfig::default()
                });
                let mut delta = vec![0.0f32; ROWS * 4];
                actor.realise(&v, &budget, &obs, &dirs, ROWS, &mut rng, &mut delta);
                let trace = actor.objective_trace().to_vec();
                assert_eq!(trace.len(), 11);
                // Monotone up to the zig-zag of fixed-length steps near the optimum: it ends well
                // above its start, the second half beats the first, and no step loses more than
                // a quarter of the total gain.
                let best = trace.iter().copied().fold(f64::MIN, f64::max);
                let worst_drop = trace.windows(2).map(|w| w[0] - w[1]).fold(0.0, f64::max);
                let half = |r: std::ops::Range<usize>| trace[r].iter().sum::<f64>() / 5.0;
                assert!(
                    trace[10] > trace[0] + 0.1,
                    "{budget:?} {random_start:?}: {trace:?}"
                );
                assert!(
                    half(6..11) > half(1..6),
                    "{budget:?} {random_start:?}: {trace:?}"
                );
                assert!(
                    worst_drop <= 0.25 * (best - trace[0]),
                    "{budget:?} {random_start:?}: drop {worst_drop} in {trace:?}"
                );
                for r in delta.chunks(4) {
                    assert!(
                        budget.contains(r, 1e-5),
                        "{budget:?}: ‖δ‖ = {}",
                        budget.norm_of(r)
                    );
                }
                // The trace's last value is the objective of the returned δ.
                let j = actor.objective(&v, &obs, &dirs, &delta, ROWS);
                let mean = j.iter().sum::<f64>() / ROWS as f64;
                assert!((mean - trace[10]).abs() < 1e-4, "{mean} vs {}", trace[10]);
            }
        }
    }

    #[test]
    fn mujoco_fgsm_is_a_vertex_of_the_linf_ball_and_zero_budget_is_zero() {
        let v = victim();
        let (obs, dirs) = batch(5);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let budget = Budget::new(0.2, Norm::Linf);
        let mut actor = PaAdActor::new(PaAdActorConfig::mujoco_code());
        let mut delta = vec![0.0f32; ROWS * 4];
        actor.realise(&v, &budget, &obs, &dirs, ROWS, &mut rng, &mut delta);
        assert!(
            delta.iter().all(|d| (d.abs() - 0.2).abs() < 1e-6),
            "δ = −ε·sign ∇J"
        );
        let zero = Budget::new(0.0, Norm::L2);
        actor.realise(&v, &zero, &obs, &dirs, ROWS, &mut rng, &mut delta);
        assert!(delta.iter().all(|d| *d == 0.0));
    }

    #[test]
    fn bad_actor_configs_are_refused() {
        for c in [
            PaAdActorConfig {
                steps: 0,
                ..PaAdActorConfig::default()
            },
            PaAdActorConfig {
                step_size: f64::NAN,
                ..PaAdActorConfig::default()
            },
            PaAdActorConfig {
                coeff: -1.0,
                ..PaAdActorConfig::default()
            },
        ] {
            let config = PaAdConfig {
                actor: c,
                ..PaAdConfig::default()
            };
            assert!(matches!(
                PaAdAttack::new(victim(), config, 0),
                Err(AdversaryError::Config { .. })
            ));
        }
    }
}
