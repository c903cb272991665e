//! SA-RL, the learned optimal state adversary (Zhang et al., "Robust Reinforcement Learning on
//! State Observations with Learned Optimal Adversary", ICLR 2021; code
//! `huanzhang12/ATLA_robust_RL`; spec: docs/baselines.md §1), as BATTLE uses it (appendix Table 4,
//! docs/baselines.md §1.5).
//!
//! The adversary is a PPO agent in the perturbed MDP (docs/baselines.md §1.1): it observes the true
//! state s_t, its action is a vector â_t ∈ R^{dim S}, the victim sees s_t + δ_t with
//! δ_t = Budget::apply(clip(â_t, −1, 1)) (for the default ℓ∞ budget exactly ATLA's
//! s + ε·hardtanh(â)), and its reward is the attacker reward of [`AttackStep::reward`].

use super::{PpoAttackConfig, PpoCore, load_checkpoint, save_checkpoint};
use crate::budget::Budget;
use crate::error::AdversaryError;
use crate::interface::{
    Attack, AttackLosses, AttackStep, UpdateContext, check_state_config, put_error,
};
use autodiff::Mlp;
use autodiff::StateDict;
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, GaussianPolicy, RolloutBuffer};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Hyper-parameters of SA-RL (defaults: BATTLE Table 4, budget ε = 0.1 in ℓ∞).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct SaRlConfig {
    /// The budget set (Table 4 "adversarial budget 0.1"; [`Budget::default`]).
    pub budget: Budget,
    /// The adversary's PPO.
    pub ppo: PpoAttackConfig,
}

impl SaRlConfig {
    /// Checks every value for `obs_dim`-dimensional observations.
    pub fn validate(&self, obs_dim: usize) -> Result<(), AdversaryError> {
        self.budget.validate(obs_dim)?;
        self.ppo.validate()
    }
}

/// The SA-RL adversary ν_α: a PPO policy over perturbation directions.
///
/// **Action → perturbation.** The PPO action is the raw Gaussian sample â ~ N(μ_α(s), σ²)
/// (stored with its log-probability, as ATLA: docs/baselines.md §1.2, §7 item 2); the direction is
/// d = clip(â, −1, 1) (ATLA's hardtanh) and δ = [`Budget::apply`]`(d)`, so δ is inside the
/// budget set for every norm. With [`ActMode::Deterministic`] â = μ_α(s) (ATLA's test-time
/// `advpolicy` attack).
///
/// **Reward.** Whatever the loop passes in [`AttackStep::reward`], maximised as is. In BATTLE's
/// targeted setting that is the learned preference reward r̂_ψ(s, a) of the behaviour to induce
/// (docs/baselines.md §1.5, §4.4); for the original untargeted SA-RL the caller passes the negated
/// victim reward −r_t (docs/baselines.md §1.1).
///
/// **Schedule.** Every [`Attack::perturb`] in [`ActMode::Sample`] draws an action, the next
/// [`Attack::observe`] stores it with its reward; [`Attack::update`] runs one PPO update
/// whenever `ppo.num_steps` steps are stored (ATLA: one adversary update per 2048-step rollout)
/// and then starts a new rollout. Steps acted deterministically are not stored. Minibatch
/// shuffles draw from [`UpdateContext::rng`].
#[derive(Clone, Debug)]
pub struct SaRlAttack {
    config: SaRlConfig,
    core: PpoCore,
    action: Vec<f32>,
    direction: Vec<f32>,
}

/// The checkpoint file under the directory given to [`Attack::save`].
const CHECKPOINT_FILE: &str = "sa_rl_attack.safetensors";

impl SaRlAttack {
    /// A fresh adversary for `obs_dim`-dimensional observations; networks initialised from
    /// `seed` (as [`rl_core::PpoLearner::new`] would).
    pub fn new(obs_dim: usize, config: SaRlConfig, seed: u64) -> Result<Self, AdversaryError> {
        config.validate(obs_dim)?;
        let core = PpoCore::new(obs_dim, obs_dim, &config.ppo, seed)?;
        Ok(SaRlAttack {
            config,
            core,
            action: vec![0.0; obs_dim],
            direction: vec![0.0; obs_dim],
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SaRlConfig {
        &self.config
    }

    /// The adversary's policy (obs → perturbation direction, before the clip).
    pub fn policy(&self) -> &GaussianPolicy {
        self.core.policy()
    }

    /// The adversary's critic.
    pub fn value_net(&self) -> &Mlp<f32> {
        self.core.value_net()
    }

    /// The rollout being collected.
    pub fn rollout(&self) -> &RolloutBuffer {
        self.core.buffer()
    }

    /// PPO updates done so far.
    pub fn num_updates(&self) -> u64 {
        self.core.num_updates()
    }

    /// The direction of a PPO action, d = clip(â, −1, 1) (ATLA's hardtanh).
    pub fn direction_of(action: &[f32], direction: &mut [f32]) {
        for (d, &a) in direction.iter_mut().zip(action) {
            *d = a.clamp(-1.0, 1.0);
        }
    }
}

impl Attack for SaRlAttack {
    fn name(&self) -> &'static str {
        "sa-rl"
    }

    fn budget(&self) -> &Budget {
        &self.config.budget
    }

    fn perturb(&mut self, obs: &[f32], mode: ActMode, rng: &mut ChaCha8Rng, delta: &mut [f32]) {
        self.core.act(obs, mode, rng, &mut self.action);
        Self::direction_of(&self.action, &mut self.direction);
        // s̃ = s + ε·hardtanh(â) for ℓ∞; the budget's map for the other norms (docs/baselines.md §1.1)
        self.config.budget.apply(&self.direction, delta);
    }

    fn observe(&mut self, step: &AttackStep<'_>) {
        self.core
            .record(step.reward, step.next_obs, step.terminated, step.truncated);
    }

    fn update(
        &mut self,
        ctx: &mut UpdateContext<'_>,
    ) -> Result<Option<AttackLosses>, AdversaryError> {
        self.core.update_if_full(ctx.rng, "sa-rl", ctx.step)
    }

    fn save(&self, dir: &Path) -> Result<(), AdversaryError> {
        save_checkpoint(
            dir,
            CHECKPOINT_FILE,
            "sa-rl",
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
            load_checkpoint(dir, CHECKPOINT_FILE, "sa-rl", &self.config)?;
        self.core.restore(&path, tensors, updates)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn small() -> SaRlConfig {
        SaRlConfig {
            budget: Budget::new(0.2, crate::budget::Norm::Linf),
            ppo: PpoAttackConfig {
                num_steps: 16,
                num_minibatches: 2,
                update_epochs: 2,
                hidden_dim: 8,
                hidden_depth: 1,
                ..PpoAttackConfig::default()
            },
        }
    }

    #[test]
    fn deterministic_perturbation_is_the_clipped_mean_mapped_into_the_budget() {
        let mut a = SaRlAttack::new(3, small(), 1).unwrap();
        let obs = [0.3, -0.1, 0.8];
        let mut mean = [0.0f32; 3];
        let mut scratch = autodiff::MlpScratch::default();
        a.policy().mean_into(&obs, &mut mean, &mut scratch);
        let mut delta = [0.0f32; 3];
        a.perturb(
            &obs,
            ActMode::Deterministic,
            &mut ChaCha8Rng::seed_from_u64(0),
            &mut delta,
        );
        for i in 0..3 {
            assert!((delta[i] - 0.2 * mean[i].clamp(-1.0, 1.0)).abs() < 1e-7);
        }
        // Deterministic steps are not stored.
        a.observe(&AttackStep {
            obs: &obs,
            delta: &delta,
            reward: 1.0,
            next_obs: &obs,
            terminated: false,
            truncated: false,
        });
        assert!(a.rollout().is_empty());
    }

    #[test]
    fn bad_configs_are_refused() {
        let mut c = small();
        c.budget.eps = -1.0;
        assert!(matches!(
            SaRlAttack::new(3, c, 0),
            Err(AdversaryError::Budget(_))
        ));
        let mut c = small();
        c.ppo.num_minibatches = 0;
        assert!(matches!(
            SaRlAttack::new(3, c, 0),
            Err(AdversaryError::Config { .. })
        ));
        assert!(SaRlAttack::new(0, small(), 0).is_err());
        assert!(serde_json::from_str::<SaRlConfig>(r#"{"budget": {"eps": 0.1, "norm": "l2", "mapping": "project", "scale": null}, "typo": 1}"#).is_err());
    }
}
