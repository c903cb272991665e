//! The inner (attack) loss, \[RAT\] eq. (6): L_att(α; ω) = E_s[h(s; ω)·D_KL(π_{ν∘α}(s) ‖ π_θ(s))],
//! the h-weighted divergence between the perturbed victim and the intention policy.
//!
//! Default ([`KlForm::Gaussian`]): the true KL of the two pre-squash diagonal Gaussians — which is
//! also the KL of the tanh-squashed policies, since tanh is a bijection — with the victim's own
//! std, and the perturbation mapped into the budget set exactly as when acting. Preset
//! [`KlForm::AsCoded`] with [`PerturbationForm::UnprojectedLinf`] reproduces the official code
//! (`train_RAT_mani.py:202-225`, `utils.py:145-152`; docs/algorithm.md §9 items 1–3).

use crate::bilevel::Bilevel;
use autodiff::{Float, ParamStore, Tape, Tensor, Var};
use serde::{Deserialize, Serialize};

/// Which divergence the inner loss uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KlForm {
    /// KL(N(μ_ν, σ_ν) ‖ N(μ_θ, σ_θ)) of the pre-squash Gaussians, summed over action dims.
    #[default]
    Gaussian,
    /// The official code's formula: victim std forced to 1, post-tanh means against the
    /// intention's pre-tanh std, and (Δμ)²/σ₂ where the KL has (Δμ)²/σ₂².
    AsCoded,
}

/// How the attacker's mean direction becomes a perturbation inside the inner loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PerturbationForm {
    /// δ = budget.map(tanh(μ_α(s))): the same map as when acting.
    #[default]
    Budgeted,
    /// δ = ε·tanh(μ_α(s)) with no projection (an ℓ∞ ball), as coded (`train_RAT_mani.py:210`).
    UnprojectedLinf,
}

/// The inner loss's settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct InnerConfig {
    /// The divergence.
    pub kl: KlForm,
    /// The perturbation.
    pub perturbation: PerturbationForm,
}

/// Per-sample D_KL `[N]` from the victim's (μ₁, log σ₁) and the intention's (μ₂, log σ₂),
/// all `[N, d]` pre-squash.
pub fn kl_per_sample<'t, T: Float>(
    form: KlForm,
    victim: (Var<'t, T>, Var<'t, T>),
    intention: (Var<'t, T>, Var<'t, T>),
) -> Var<'t, T> {
    let ((mu1, ls1), (mu2, ls2)) = (victim, intention);
    let half = T::from_f64(0.5);
    let per_dim = match form {
        // log σ₂ − log σ₁ + (σ₁² + (μ₁ − μ₂)²) / (2σ₂²) − ½
        KlForm::Gaussian => {
            let var1 = ls1.scale(T::from_f64(2.0)).exp();
            let inv2var2 = ls2.scale(T::from_f64(-2.0)).exp() * half;
            ls2 - ls1 + (var1 + (mu1 - mu2).square()) * inv2var2 - half
        }
        // −½[2(log 1 − log σ₂) − 1/σ₂² − ((tanh μ₁ − tanh μ₂)² + 1e-8)/σ₂ + 1]  (utils.py:145-152)
        KlForm::AsCoded => {
            let dmu2 =
                (mu1.tanh().clamp(-T::ONE, T::ONE) - mu2.tanh()).square() + T::from_f64(1e-8);
            let inv_sigma2 = (-ls2).exp();
            ls2 + inv_sigma2.square() * half + dmu2 * inv_sigma2 * half - half
        }
    };
    let n = per_dim.shape().as_rows().0;
    per_dim.sum_axis(1, false).reshape(&[n])
}

/// D_KL(π_ν(s + δ_α(s)) ‖ π_θ(s)) `[N]` for a batch of observations, with the attacker's
/// parameters `attacker_params` (bound on the tape, so gradients or tangents w.r.t. them flow) and
/// the rest of the problem (π_α's architecture, π_ν, π_θ, the budget, the inner-loss form) from
/// `problem`.
pub fn inner_kl<'t, T: Float>(
    tape: &'t Tape<T>,
    problem: &Bilevel<'_, T>,
    attacker_params: &ParamStore<T>,
    obs: &Tensor<T>,
) -> Var<'t, T> {
    let (config, budget) = (problem.inner, problem.budget);
    let s = tape.constant(obs);
    let (mu_a, _) = problem.attacker.gaussian_with(attacker_params, tape, s);
    let direction = mu_a.tanh(); // the deterministic squashed mean, as in the official inner loss
    let perturbed = match config.perturbation {
        PerturbationForm::Budgeted => budget.perturb(tape, s, direction),
        PerturbationForm::UnprojectedLinf => s + direction.scale(T::from_f64(budget.eps)),
    };
    let v = problem.victim.gaussian_in(tape, perturbed, problem.history);
    let target = tape.no_grad(|| problem.intention.actor.gaussian(tape, s));
    kl_per_sample(config.kl, v, target)
}

/// L_att = mean_s h(s)·KL_s with the weights `h` `[N]` held fixed (\[RAT\] eq. (6)).
#[track_caller]
pub fn inner_loss<'t, T: Float>(kl: Var<'t, T>, h: &[T]) -> Var<'t, T> {
    let n = kl.shape().numel();
    assert_eq!(
        h.len(),
        n,
        "inner_loss: {} weights for {n} samples",
        h.len()
    );
    (kl * kl.tape().constant_slice(h, &[n])).mean()
}

#[cfg(test)]
mod tests {
    use super::*;
    use autodiff::check::check_gradients;

    #[test]
    fn gaussian_kl_matches_the_closed_form() {
        // KL(N(0.3, 0.5²) ‖ N(−0.2, 1.5²)) = ln(1.5/0.5) + (0.25 + 0.25)/(2·2.25) − ½
        let tape = Tape::<f64>::new();
        let c = |v: f64| tape.constant_slice(&[v], &[1, 1]);
        let kl = kl_per_sample(
            KlForm::Gaussian,
            (c(0.3), c(0.5f64.ln())),
            (c(-0.2), c(1.5f64.ln())),
        );
        let expected = 3f64.ln() + 0.5 / 4.5 - 0.5;
        assert!((kl.item() - expected).abs() < 1e-14);
        // Two dims sum; identical distributions give zero.
        let m = tape.constant_slice(&[0.1, -0.4], &[1, 2]);
        let s = tape.constant_slice(&[-1.0, 0.2], &[1, 2]);
        assert!(kl_per_sample(KlForm::Gaussian, (m, s), (m, s)).item().abs() < 1e-15);
    }

    #[test]
    fn as_coded_kl_matches_the_official_formula() {
        // σ₁ = 1: log σ₂ + 1/(2σ₂²) + ((tanh μ₁ − tanh μ₂)² + 1e-8)/(2σ₂) − ½
        let tape = Tape::<f64>::new();
        let c = |v: f64| tape.constant_slice(&[v], &[1, 1]);
        let (mu1, mu2, ls2) = (0.7, -0.1, 0.4f64.ln());
        let kl = kl_per_sample(KlForm::AsCoded, (c(mu1), c(123.0)), (c(mu2), c(ls2)));
        let s2 = 0.4;
        let d = (mu1.tanh() - mu2.tanh()).powi(2) + 1e-8;
        let expected = s2.ln() + 1.0 / (2.0 * s2 * s2) + d / (2.0 * s2) - 0.5;
        assert!(
            (kl.item() - expected).abs() < 1e-14,
            "{} vs {expected}",
            kl.item()
        );
    }

    #[test]
    fn kl_gradients_match_finite_differences() {
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        let inputs: Vec<Tensor<f64>> = (0..4)
            .map(|_| Tensor::uniform(&[3, 2], -0.8, 0.8, &mut rng))
            .collect();
        for form in [KlForm::Gaussian, KlForm::AsCoded] {
            check_gradients(
                move |_, v| kl_per_sample(form, (v[0], v[1]), (v[2], v[3])).sum(),
                &inputs,
                1e-6,
            )
            .assert_within(1e-6, &format!("{form:?}"));
        }
    }
}
