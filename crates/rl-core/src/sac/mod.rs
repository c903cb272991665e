//! Soft Actor-Critic [SAC] (Haarnoja et al. 2018) exactly as pytorch_sac / B-Pref / RAT run it
//! (`agent/sac.py`, `agent/sac_aua.py`): a tanh-Gaussian actor, a double-Q critic with a Polyak
//! target, a learned temperature, and PEBBLE's `reset_critic`. The critic loss is [RAT] eq. (3),
//! the actor and temperature losses [RAT] eq. (4) (docs/algorithm.md §1, §4).
//!
//! Conventions: the agent acts in [-1, 1]^|A| (wrap bounded environments in
//! [`envs::RescaleAction`], as the official code wraps Meta-World in `NormalizedBoxEnv`).
//!
//! Reading order: [`SacConfig`] (the hyper-parameters) → [`SacAgent`] (`agent.rs`: the critic step
//! [RAT] eq. (3), the actor and temperature step eq. (4), the Polyak target) → `halves.rs`, the
//! two-core plumbing each step runs on.

mod agent;
mod config;
mod halves;

pub use agent::{SacAgent, UpdateStats};
pub use config::SacConfig;
pub use halves::PAR_MIN_MACS;
