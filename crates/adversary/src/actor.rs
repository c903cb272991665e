//! The roles a [`GaussianActor`] (rl-core's SAC actor head) plays in an attack: the fixed victim
//! π_ν ([`Victim`]), the intention's KL target ([`IntentionPolicy`]) and π_θ with its critic
//! ([`Intention`]).

use crate::memory::{EpisodeHistory, HistoryBatch};
use autodiff::{Float, Mlp, Tape, Var};
use rl_core::{ActScratch, GaussianActor};

/// A fixed victim π_ν with a differentiable (pre-squash) Gaussian action distribution.
///
/// The victim is never updated: its parameters enter the tape as constants while gradients and
/// tangents flow through it to the (perturbed) observations.
pub trait Victim<T: Float> {
    /// Observation length.
    fn obs_dim(&self) -> usize;
    /// Action length.
    fn act_dim(&self) -> usize;
    /// (μ, log σ) `[N, act_dim]` of π_ν(·|obs) before the tanh squash, obs `[N, obs_dim]`.
    fn gaussian<'t>(&self, tape: &'t Tape<T>, obs: Var<'t, T>) -> (Var<'t, T>, Var<'t, T>);
    /// The victim's deterministic action for one observation.
    fn act(&self, obs: &[T], action: &mut [T], scratch: &mut ActScratch<T>);
    /// Earlier steps of its episode the victim's action depends on (0: a Markov victim, the
    /// default; a Decision Transformer: K − 1). See [`crate::memory`].
    fn memory(&self) -> usize {
        0
    }
    /// [`Victim::gaussian`] where row i of `obs` is preceded by row i of `history` (the rest of
    /// the context is fixed: gradients flow to `obs` only). Markov victims ignore `history`.
    fn gaussian_in<'t>(
        &self,
        tape: &'t Tape<T>,
        obs: Var<'t, T>,
        _history: &HistoryBatch<T>,
    ) -> (Var<'t, T>, Var<'t, T>) {
        self.gaussian(tape, obs)
    }
    /// [`Victim::act`] after the steps of its episode in `history`. Markov victims ignore it.
    fn act_in(
        &self,
        _history: &EpisodeHistory,
        obs: &[T],
        action: &mut [T],
        scratch: &mut ActScratch<T>,
    ) {
        self.act(obs, action, scratch)
    }
}

impl<T: Float> Victim<T> for GaussianActor<T> {
    fn obs_dim(&self) -> usize {
        GaussianActor::obs_dim(self)
    }

    fn act_dim(&self) -> usize {
        GaussianActor::act_dim(self)
    }

    fn gaussian<'t>(&self, tape: &'t Tape<T>, obs: Var<'t, T>) -> (Var<'t, T>, Var<'t, T>) {
        tape.frozen(|| GaussianActor::gaussian(self, tape, obs))
    }

    fn act(&self, obs: &[T], action: &mut [T], scratch: &mut ActScratch<T>) {
        self.mean_action(obs, action, scratch)
    }
}

/// The intention's action distribution, the inner loss's KL target (\[RAT\] eq. (6)): π_θ's
/// Gaussian actor, or a scripted controller seen as a Gaussian around its action.
pub trait IntentionPolicy<T: Float>: Sync {
    /// (μ, log σ) `[N, act_dim]` before the tanh squash for obs `[N, obs_dim]`; used without
    /// gradients.
    fn gaussian<'t>(&self, tape: &'t Tape<T>, obs: Var<'t, T>) -> (Var<'t, T>, Var<'t, T>);
}

impl<T: Float> IntentionPolicy<T> for GaussianActor<T> {
    fn gaussian<'t>(&self, tape: &'t Tape<T>, obs: Var<'t, T>) -> (Var<'t, T>, Var<'t, T>) {
        GaussianActor::gaussian(self, tape, obs)
    }
}

/// The intention policy π_θ as the attack sees it: its actor (the KL target), its double-Q
/// critic on concat(obs, act) and its temperature (the outer loss, \[RAT\] eq. (7)).
#[derive(Clone, Copy)]
pub struct Intention<'a, T: Float> {
    /// π_θ's actor (or a scripted intention's Gaussian).
    pub actor: &'a dyn IntentionPolicy<T>,
    /// Q₁, Q₂ (the intention's online critic).
    pub critics: [&'a Mlp<T>; 2],
    /// The SAC temperature of π_θ (used detached).
    pub temp: T,
}

impl<'a, T: Float> Intention<'a, T> {
    /// min(Q₁, Q₂)(obs, act) `[N, 1]` with the critic's parameters frozen.
    pub fn min_q<'t>(&self, tape: &'t Tape<T>, obs: Var<'t, T>, act: Var<'t, T>) -> Var<'t, T> {
        tape.frozen(|| {
            let sa = tape.concat(&[obs, act]);
            let q1 = self.critics[0].forward(tape, sa);
            let q2 = self.critics[1].forward(tape, sa);
            q1.minimum(q2)
        })
    }
}
