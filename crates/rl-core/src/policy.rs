//! The [`Policy`] trait: anything that maps an observation to an action, for rollouts and
//! evaluation (SAC and PPO agents, scripted experts, attacked victims).

use rand_chacha::ChaCha8Rng;

/// How an action is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActMode {
    /// The distribution's mode (SAC: tanh(μ); PPO: μ), as in deterministic evaluation.
    Deterministic,
    /// A sample from the policy's distribution.
    Sample,
}

/// A policy acting on one observation at a time.
pub trait Policy {
    /// Observation length it expects.
    fn observation_dim(&self) -> usize;
    /// Action length it writes.
    fn action_dim(&self) -> usize;
    /// Writes the action for `obs` into `action` (no allocation on the hot path).
    fn act(&mut self, obs: &[f32], mode: ActMode, rng: &mut ChaCha8Rng, action: &mut [f32]);
    /// A new episode starts (called after each reset): a policy with memory forgets the last
    /// one (a Decision Transformer victim clears its context). Memoryless policies ignore it.
    fn episode_start(&mut self) {}
    /// The environment's reward for the step just taken with the last [`Policy::act`]'s action
    /// (a return-conditioned policy decrements its return-to-go). Memoryless policies ignore it.
    fn observe_reward(&mut self, _reward: f64) {}
}
