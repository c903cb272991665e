//! [`PpoConfig`]: the hyper-parameters of PPO and their validation.

use serde::{Deserialize, Serialize};

use crate::error::RlError;
use crate::rollout_buffer::GaeBootstrap;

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
