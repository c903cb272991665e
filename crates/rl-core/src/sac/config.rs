//! [`SacConfig`]: SAC's hyper-parameters, the paper's presets and their validation.

use crate::error::{Result, RlError};
use autodiff::{Activation, AdamConfig, Init, MlpConfig};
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

pub(super) fn adam_config(lr: f64, betas: [f64; 2]) -> AdamConfig {
    AdamConfig {
        lr,
        beta1: betas[0],
        beta2: betas[1],
        ..AdamConfig::default()
    }
}

/// pytorch_sac's `utils.mlp` with `utils.weight_init` (orthogonal gain 1, zero bias).
pub(super) fn mlp_config(input: usize, output: usize, c: &SacConfig) -> MlpConfig {
    MlpConfig {
        init: Init::Orthogonal { gain: 1.0 },
        activation: Activation::Relu,
        ..MlpConfig::relu(input, c.hidden_dim, c.hidden_depth, output)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
