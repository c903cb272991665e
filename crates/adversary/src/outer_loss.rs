//! The outer loss, \[RAT\] eq. (7): the intention's SAC policy loss (eq. (4)) evaluated for the
//! perturbed victim, J_π(α) = E_{s, δ∼π_α(s)}[temp_θ·log π_α(δ|s) − Q_θ(s, π_ν(s + δ))], with δ a
//! reparameterised sample mapped into the budget set and π_ν's deterministic mean action
//! (`train_RAT_mani.py:231-251`).

use crate::actor::{Intention, Victim};
use crate::budget::Budget;
use autodiff::{Float, ParamStore, Tape, Tensor, Var};
use rl_core::GaussianActor;
use rl_core::TanhNormal;

/// J_π (a scalar) for attacker parameters `attacker_params`, observations `[N, obs_dim]` and the
/// reparameterisation noise ε `[N·obs_dim]` (fixed, so J is a deterministic function of α).
#[allow(clippy::too_many_arguments)]
pub fn outer_loss<'t, T: Float>(
    tape: &'t Tape<T>,
    attacker: &GaussianActor<T>,
    attacker_params: &ParamStore<T>,
    victim: &dyn Victim<T>,
    intention: &Intention<'_, T>,
    budget: &Budget,
    obs: &Tensor<T>,
    noise: &[T],
) -> Var<'t, T> {
    let s = tape.constant(obs);
    let (mu, log_std) = attacker.gaussian_with(attacker_params, tape, s);
    let sample = TanhNormal::new(mu, log_std).rsample(noise);
    let perturbed = budget.perturb(tape, s, sample.action);
    let (mu_v, _) = victim.gaussian(tape, perturbed);
    let a_v = mu_v.tanh(); // the victim's deterministic action
    let q = intention.min_q(tape, s, a_v);
    (sample.log_prob * intention.temp - q).mean()
}
