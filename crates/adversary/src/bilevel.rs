//! The bilevel problem of \[RAT\] eq. (5) and its meta-gradient, App. B eqs. (10)–(12).
//!
//! min_ω J_π(α̂(ω)) with the one-step look-ahead α̂(ω) = α − η·∇_α L_att(α; ω). With
//! L_att = (1/N) Σ_s h(s; ω)·KL_s(α), the chain rule gives
//!
//! ∇_ω J_π = −(η/N) Σ_s f(s)·∇_ω h(s; ω),   f(s) = ∇_α̂ J_π(α̂)ᵀ · ∇_α KL_s(α)   (eqs. (11), (12))
//!
//! (the paper writes Σ_s for the expectation; the 1/N is the same factor η absorbs). The exact
//! per-sample f(s) for the whole batch comes from **one forward-mode pass**: the Jacobian–vector
//! product of the per-sample KL vector along the direction ∇_α̂ J_π. [`OuterGradient::BatchMean`]
//! is the official code's approximation (`train_RAT_mani.py:253-278`, docs/algorithm.md §5): every h(s)
//! gets the batch mean f̄ instead of its own f(s).

use crate::actor::{Intention, Victim};
use crate::budget::Budget;
use crate::inner_loss::{InnerConfig, inner_kl, inner_loss};
use crate::memory::HistoryBatch;
use crate::outer_loss::outer_loss;
use crate::weighting::WeightingNet;
use autodiff::{Float, ParamStore, Tape, Tensor};
use rl_core::GaussianActor;
use serde::{Deserialize, Serialize};

/// How ∇_ω J_π is formed from f(s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum OuterGradient {
    /// \[RAT\] eq. (12): each ∇_ω h(s) weighted by its own f(s).
    #[default]
    PerSample,
    /// As coded: −η·f̄·∇_ω mean_s h(s), f̄ = ⟨∇_α̂ J, ∇_α mean_s KL_s⟩.
    BatchMean,
}

/// Everything the bilevel problem is posed over (the attacker's parameters are passed apart).
#[derive(Clone, Copy)]
pub struct Bilevel<'a, T: Float> {
    /// π_α (its architecture; parameters come separately).
    pub attacker: &'a GaussianActor<T>,
    /// h(s; ω).
    pub weighting: &'a WeightingNet<T>,
    /// π_ν.
    pub victim: &'a dyn Victim<T>,
    /// π_θ with its critic and temperature.
    pub intention: Intention<'a, T>,
    /// The budget set.
    pub budget: &'a Budget,
    /// Inner-loss settings.
    pub inner: InnerConfig,
    /// What a victim with memory saw before each sample of the batches the problem is evaluated
    /// on ([`HistoryBatch::empty`] for a Markov victim).
    pub history: &'a HistoryBatch<T>,
}

/// The result of one meta-gradient evaluation.
#[derive(Clone, Debug)]
pub struct MetaGradient<T: Float> {
    /// ∇_ω J_π, one tensor per parameter of ω, in order.
    pub omega_grads: Vec<Tensor<T>>,
    /// f(s) `[N]` (eq. (11)); for [`OuterGradient::BatchMean`] every entry is f̄.
    pub f: Vec<T>,
    /// J_π(α̂).
    pub outer_loss: f64,
}

/// The gradients of `store` on `tape` (zeros where unreached), in order.
fn grads_of<T: Float>(tape: &Tape<T>, store: &ParamStore<T>) -> Vec<Tensor<T>> {
    store
        .iter()
        .map(|p| {
            tape.param_grad(p)
                .unwrap_or_else(|| Tensor::zeros(p.value.dims()))
        })
        .collect()
}

impl<'a, T: Float> Bilevel<'a, T> {
    /// h(s; ω) `[N]` for the batch, without gradients.
    pub fn weights(&self, obs: &Tensor<T>) -> Vec<T> {
        self.weighting.predict(obs.data(), obs.shape().as_rows().0)
    }

    /// L_att(α; ω) and ∇_α L_att (eq. (6)) with h held fixed.
    pub fn inner_gradient(&self, alpha: &ParamStore<T>, obs: &Tensor<T>) -> (f64, Vec<Tensor<T>>) {
        let h = self.weights(obs);
        let tape = Tape::new();
        let kl = inner_kl(&tape, self, alpha, obs);
        let loss = inner_loss(kl, &h);
        loss.backward();
        (loss.item().to_f64(), grads_of(&tape, alpha))
    }

    /// The one-step look-ahead α̂ = α − η·∇_α L_att(α; ω).
    pub fn look_ahead(&self, alpha: &ParamStore<T>, obs: &Tensor<T>, eta: f64) -> ParamStore<T> {
        let (_, g) = self.inner_gradient(alpha, obs);
        let refs: Vec<&Tensor<T>> = g.iter().collect();
        alpha.offset(&refs, T::from_f64(-eta))
    }

    /// J_π(α̂) and ∇_α̂ J_π (eq. (7)).
    pub fn outer_gradient(
        &self,
        alpha_hat: &ParamStore<T>,
        obs: &Tensor<T>,
        noise: &[T],
    ) -> (f64, Vec<Tensor<T>>) {
        let tape = Tape::new();
        let j = outer_loss(&tape, self, alpha_hat, obs, noise);
        j.backward();
        (j.item().to_f64(), grads_of(&tape, alpha_hat))
    }

    /// f(s) = ⟨g, ∇_α KL_s(α)⟩ for every s at once: a forward-mode pass with tangent g on α.
    pub fn per_sample_f(&self, alpha: &ParamStore<T>, g: &[Tensor<T>], obs: &Tensor<T>) -> Vec<T> {
        let tape = Tape::new();
        let refs: Vec<&Tensor<T>> = g.iter().collect();
        tape.set_store_tangents(alpha, &refs);
        let kl = tape.no_grad(|| inner_kl(&tape, self, alpha, obs));
        let n = obs.shape().as_rows().0;
        kl.tangent()
            .map_or_else(|| vec![T::ZERO; n], |t| t.into_vec())
    }

    /// f̄ = ⟨g, ∇_α mean_s KL_s(α)⟩ by reverse mode, as the official code computes it.
    pub fn mean_f(&self, alpha: &ParamStore<T>, g: &[Tensor<T>], obs: &Tensor<T>) -> T {
        let tape = Tape::new();
        let kl = inner_kl(&tape, self, alpha, obs);
        kl.mean().backward();
        let g_kl = grads_of(&tape, alpha);
        let dot: f64 = g
            .iter()
            .zip(&g_kl)
            .map(|(a, b)| {
                a.data()
                    .iter()
                    .zip(b.data())
                    .map(|(x, y)| x.to_f64() * y.to_f64())
                    .sum::<f64>()
            })
            .sum();
        T::from_f64(dot)
    }

    /// ∇_ω J_π (eq. (12)) given the look-ahead point α̂ and the point α where ∇KL is taken.
    ///
    /// For the paper's method pass `alpha_hat = self.look_ahead(alpha, obs, eta)`; the official
    /// schedule passes the attacker after its inner Adam steps as α̂ and the one before as α.
    #[allow(clippy::too_many_arguments)]
    pub fn meta_gradient(
        &self,
        alpha: &ParamStore<T>,
        alpha_hat: &ParamStore<T>,
        obs: &Tensor<T>,
        noise: &[T],
        eta: f64,
        mode: OuterGradient,
    ) -> MetaGradient<T> {
        let n = obs.shape().as_rows().0;
        let (j, g_out) = self.outer_gradient(alpha_hat, obs, noise);
        let f = match mode {
            OuterGradient::PerSample => self.per_sample_f(alpha, &g_out, obs),
            OuterGradient::BatchMean => vec![self.mean_f(alpha, &g_out, obs); n],
        };
        // ∇_ω = −(η/N) Σ_s f(s)·∇_ω h(s; ω): a vector–Jacobian product of h with cotangent −η·f/N.
        let scale = T::from_f64(-eta / n as f64);
        let cotangent: Vec<T> = f.iter().map(|&v| scale * v).collect();
        let tape = Tape::new();
        let h = self.weighting.forward(&tape, tape.constant(obs));
        h.backward_with(&cotangent);
        MetaGradient {
            omega_grads: grads_of(&tape, self.weighting.params()),
            f,
            outer_loss: j,
        }
    }
}
