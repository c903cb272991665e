//! The outer loss, \[RAT\] eq. (7): the intention's SAC policy loss (eq. (4)) evaluated for the
//! perturbed victim, J_π(α) = E_{s, δ∼π_α(s)}[temp_θ·log π_α(δ|s) − Q_θ(s, π_ν(s + δ))], with δ a
//! reparameterised sample mapped into the budget set and π_ν's deterministic mean action
//! (`train_RAT_mani.py:231-251`).

use crate::bilevel::Bilevel;
use autodiff::{Float, ParamStore, Tape, Tensor, Var};
use rl_core::TanhNormal;

/// J_π (a scalar) for attacker parameters `attacker_params`, observations `[N, obs_dim]` and the
/// reparameterisation noise ε `[N·obs_dim]` (fixed, so J is a deterministic function of α); π_α's
/// architecture, π_ν, π_θ with its critic and the budget come from `problem`.
pub fn outer_loss<'t, T: Float>(
    tape: &'t Tape<T>,
    problem: &Bilevel<'_, T>,
    attacker_params: &ParamStore<T>,
    obs: &Tensor<T>,
    noise: &[T],
) -> Var<'t, T> {
    let intention = &problem.intention;
    let s = tape.constant(obs);
    let (mu, log_std) = problem.attacker.gaussian_with(attacker_params, tape, s);
    let sample = TanhNormal::new(mu, log_std).rsample(noise);
    let perturbed = problem.budget.perturb(tape, s, sample.action);
    let (mu_v, _) = problem.victim.gaussian_in(tape, perturbed, problem.history);
    let a_v = mu_v.tanh(); // the victim's deterministic action
    let q = intention.min_q(tape, s, a_v);
    (sample.log_prob * intention.temp - q).mean()
}
