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

mod agent;
mod config;
mod learner;
mod loss;
mod train;

pub use agent::{PPO_AGENT_FORMAT, PpoAgent, PpoAgentMetadata};
pub use config::{PpoConfig, ValueOptimizer};
pub use learner::{PpoLearner, PpoStats};
pub use loss::{clipped_surrogate_loss, clipped_value_loss};
pub use train::{
    PPO_LEARNER_TENSORS, PPO_TRAINER_JSON, PpoEpisode, PpoProgress, PpoReport, PpoTrainer,
    RewardScaler, train_ppo,
};

/// ε added to the per-minibatch advantage std (ATLA `steps.py`, CleanRL: `std + 1e-8`).
pub const ADV_NORM_EPS: f64 = 1e-8;
/// ε inside the observation and reward normalisers' √(σ² + ε) (Gymnasium, CleanRL).
pub const NORM_EPS: f64 = 1e-8;
/// Prefix of the critic's parameters (CleanRL's `critic.<2j>.weight|bias`).
pub const CRITIC_PREFIX: &str = "critic";
/// Orthogonal gain of the critic's output layer (CleanRL `layer_init(.., std=1.0)`, ATLA
/// `ValueNet`).
pub const CRITIC_OUT_GAIN: f64 = 1.0;

#[cfg(test)]
mod test_util {
    /// |got − want| < 1e-6.
    pub(super) fn assert_close(got: f32, want: f64, what: &str) {
        assert!(
            (f64::from(got) - want).abs() < 1e-6,
            "{what}: {got} vs {want}"
        );
    }
}
