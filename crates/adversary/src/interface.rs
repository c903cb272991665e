//! The [`Attack`] trait: one interface through which the BATTLE loop drives every attack — BATTLE
//! itself, SA-RL, PA-AD and the random floor — the same way.

use crate::actor::{Intention, Victim};
use crate::budget::Budget;
use crate::error::AdversaryError;
use crate::memory::{EpisodeHistory, VictimLog};
use autodiff::StateDict;
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, ReplayBuffer};
use std::path::Path;

/// One environment step as an attack sees it (for on-policy attacks that learn from rollouts).
#[derive(Clone, Copy, Debug)]
pub struct AttackStep<'a> {
    /// s (unperturbed).
    pub obs: &'a [f32],
    /// The perturbation δ that was applied.
    pub delta: &'a [f32],
    /// The attacker's reward for this step (e.g. the learned preference reward r̂).
    pub reward: f32,
    /// s'.
    pub next_obs: &'a [f32],
    /// The episode ended by termination.
    pub terminated: bool,
    /// The episode ended by the time limit.
    pub truncated: bool,
}

/// What an attack may use when it updates.
pub struct UpdateContext<'a> {
    /// The global environment step.
    pub step: u64,
    /// The shared replay buffer (BATTLE samples its batches from it).
    pub replay: &'a ReplayBuffer,
    /// The fixed victim.
    pub victim: &'a dyn Victim<f32>,
    /// What a victim with memory saw at each replay row ([`crate::memory`]); `None` for a
    /// Markov victim.
    pub victim_log: Option<&'a VictimLog>,
    /// The intention policy, where the attack has one (BATTLE).
    pub intention: Option<Intention<'a, f32>>,
    /// The run's RNG stream for this attack's updates.
    pub rng: &'a mut ChaCha8Rng,
}

/// Named losses and statistics of one update, for logging.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AttackLosses {
    /// (name, value) pairs, e.g. `("inner_loss", 0.31)`.
    pub values: Vec<(&'static str, f64)>,
}

impl AttackLosses {
    /// The value of `name`, if reported.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.values
            .iter()
            .find(|(n, _)| *n == name)
            .map(|&(_, v)| v)
    }
}

/// An observation attack against a fixed victim.
pub trait Attack {
    /// Short name (`battle`, `sa-rl`, `pa-ad`, `random`).
    fn name(&self) -> &'static str;
    /// The budget set every perturbation lies in.
    fn budget(&self) -> &Budget;
    /// Writes the perturbation δ for `obs` (always inside the budget set).
    fn perturb(&mut self, obs: &[f32], mode: ActMode, rng: &mut ChaCha8Rng, delta: &mut [f32]);
    /// [`Attack::perturb`] against a victim with memory, `history` being what the victim saw of
    /// this episode before `obs` (attacks that look through the victim, PA-AD's actor, use it;
    /// the default ignores it).
    fn perturb_in(
        &mut self,
        obs: &[f32],
        _history: &EpisodeHistory,
        mode: ActMode,
        rng: &mut ChaCha8Rng,
        delta: &mut [f32],
    ) {
        self.perturb(obs, mode, rng, delta)
    }
    /// Records one environment step (on-policy attacks collect their rollouts here).
    fn observe(&mut self, step: &AttackStep<'_>);
    /// Whether [`Attack::update`] at `step` will use [`UpdateContext::intention`] (so a loop can
    /// skip assembling π_θ on the other steps). Attacks without an intention return `false`.
    fn needs_intention(&self, _step: u64) -> bool {
        false
    }
    /// Runs whatever updates the attack's schedule calls for at `ctx.step`; returns their losses
    /// when it updated.
    fn update(
        &mut self,
        ctx: &mut UpdateContext<'_>,
    ) -> Result<Option<AttackLosses>, AdversaryError>;
    /// Writes the attack's full state under `dir` (safetensors + JSON, atomically).
    fn save(&self, dir: &Path) -> Result<(), AdversaryError>;
    /// Restores the state written by [`Attack::save`].
    fn load(&mut self, dir: &Path) -> Result<(), AdversaryError>;
    /// Writes the attack's full state into `state` (under its current prefix) for a resumable
    /// checkpoint: everything [`Attack::load_state`] needs so that the attack goes on exactly as
    /// if it had not been interrupted (on-policy attacks: the rollout being collected too). The
    /// default refuses: an attack must opt in.
    fn save_state(&self, _state: &mut StateDict) -> Result<(), AdversaryError> {
        Err(AdversaryError::Config {
            key: "checkpoint".into(),
            reason: format!("the `{}` attack cannot be checkpointed", self.name()),
        })
    }
    /// Restores a state written by [`Attack::save_state`] by an attack of the same configuration
    /// (the default refuses, as [`Attack::save_state`]'s).
    fn load_state(&mut self, _state: &mut StateDict) -> Result<(), AdversaryError> {
        Err(AdversaryError::Config {
            key: "checkpoint".into(),
            reason: format!("the `{}` attack cannot be checkpointed", self.name()),
        })
    }
}

/// Wraps an error of a [`StateDict`] read from `state`'s file.
pub(crate) fn state_error(state: &StateDict) -> impl Fn(autodiff::Error) -> AdversaryError + '_ {
    |e| AdversaryError::Checkpoint {
        path: state.origin().to_path_buf(),
        source: Box::new(e),
    }
}

/// Wraps an error of writing into a [`StateDict`] (a duplicate name: a bug of the attack).
pub(crate) fn put_error(e: autodiff::Error) -> AdversaryError {
    AdversaryError::Checkpoint {
        path: "<state>".into(),
        source: Box::new(e),
    }
}

/// Checks that the `config` value of `state` equals `config` (an attack of another shape or
/// budget would silently change the run).
pub(crate) fn check_state_config<C>(state: &StateDict, config: &C) -> Result<(), AdversaryError>
where
    C: serde::Serialize + serde::de::DeserializeOwned + PartialEq,
{
    let saved: C = state.value("config").map_err(state_error(state))?;
    if &saved != config {
        return Err(AdversaryError::Metadata {
            path: state.origin().to_path_buf(),
            reason: "the checkpoint was written by an attack of another configuration".into(),
        });
    }
    Ok(())
}
