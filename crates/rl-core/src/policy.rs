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
}
