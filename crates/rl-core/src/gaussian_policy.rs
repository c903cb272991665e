//! The diagonal-Gaussian policy with a state-independent log-std of PPO on continuous actions
//! (\[PPO\] Schulman et al. 2017, Sec. 6.1; CleanRL `ppo_continuous_action.py::Agent`; ATLA
//! `src/policy_gradients/models.py::CtsPolicy`): π(a|s) = N(μ_θ(s), diag(exp(2·log σ))).
//!
//! The mean is an [`Mlp`] (tanh hidden layers) and log σ one free parameter vector. The
//! log-density and entropy are recorded on a [`Tape`] with [`DiagGaussian`] for the PPO loss;
//! acting uses the tape-free [`Mlp::predict_into`].

use autodiff::{Activation, Init, Mlp, MlpConfig, MlpScratch, ParamStore, Tape, Tensor, Var};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::tanh_normal::{DiagGaussian, HALF_LN_2PI};

/// Orthogonal gain of the hidden layers, √2 (CleanRL `layer_init`, ATLA `initialization:
/// orthogonal`).
pub const HIDDEN_GAIN: f64 = std::f64::consts::SQRT_2;
/// Orthogonal gain of the mean layer (CleanRL `layer_init(.., std=0.01)`, ATLA `CtsPolicy`).
pub const MEAN_GAIN: f64 = 0.01;
/// Name of the log-std parameter, shaped `[1, act_dim]` (CleanRL's `actor_logstd`).
pub const LOG_STD_NAME: &str = "actor_logstd";
/// Prefix of the mean network's parameters (CleanRL's `actor_mean.<2j>.weight|bias`).
pub const MEAN_PREFIX: &str = "actor_mean";

/// A tanh MLP `input → hidden_depth × hidden_dim → output` initialised as CleanRL's
/// `layer_init`: orthogonal weights with gain √2 in the hidden layers and `output_gain` in the
/// last one, zero biases.
pub fn layer_init_mlp<R: Rng + ?Sized>(
    prefix: &str,
    input_dim: usize,
    hidden_dim: usize,
    hidden_depth: usize,
    output_dim: usize,
    output_gain: f64,
    rng: &mut R,
) -> Mlp<f32> {
    let config = MlpConfig {
        input_dim,
        hidden_dim,
        hidden_depth,
        output_dim,
        activation: Activation::Tanh,
        output_activation: Activation::Identity,
        init: Init::Orthogonal { gain: HIDDEN_GAIN },
    };
    let mut mlp = Mlp::new(prefix, config, rng);
    // orthogonal(gain g) = g·Q: rescaling the last √2-orthogonal weight gives gain `output_gain`
    // with the same distribution as drawing it afresh.
    let store = mlp.params_mut();
    let last_weight = store.len() - 2;
    let scale = (output_gain / HIDDEN_GAIN) as f32;
    store
        .get_mut(last_weight)
        .value
        .data_mut()
        .iter_mut()
        .for_each(|w| *w *= scale);
    mlp
}

/// The policy π_θ(a|s) = N(μ_θ(s), diag σ²) with σ = exp(log σ) independent of s.
#[derive(Clone, Debug)]
pub struct GaussianPolicy {
    mean: Mlp<f32>,
    log_std: ParamStore<f32>,
}

impl GaussianPolicy {
    /// A fresh policy: mean `obs_dim → hidden_depth × hidden_dim (tanh) → act_dim` with
    /// orthogonal init (gain √2 hidden, [`MEAN_GAIN`] = 0.01 for the mean layer, biases 0) and
    /// log σ = ln(`initial_std`) in every dimension (ATLA `initial_std`, CleanRL 1.0).
    pub fn new<R: Rng + ?Sized>(
        obs_dim: usize,
        act_dim: usize,
        hidden_dim: usize,
        hidden_depth: usize,
        initial_std: f64,
        rng: &mut R,
    ) -> Self {
        let mean = layer_init_mlp(
            MEAN_PREFIX,
            obs_dim,
            hidden_dim,
            hidden_depth,
            act_dim,
            MEAN_GAIN,
            rng,
        );
        let mut log_std = ParamStore::new();
        log_std.push(
            LOG_STD_NAME,
            Tensor::full(&[1, act_dim], initial_std.ln() as f32),
        );
        GaussianPolicy { mean, log_std }
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.mean.config().input_dim
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.mean.config().output_dim
    }

    /// The mean network μ_θ.
    pub fn mean_net(&self) -> &Mlp<f32> {
        &self.mean
    }

    /// The mean network, mutable (optimiser steps, loading).
    pub fn mean_net_mut(&mut self) -> &mut Mlp<f32> {
        &mut self.mean
    }

    /// The store holding log σ (one parameter [`LOG_STD_NAME`], `[1, act_dim]`).
    pub fn log_std(&self) -> &ParamStore<f32> {
        &self.log_std
    }

    /// The log σ store, mutable.
    pub fn log_std_mut(&mut self) -> &mut ParamStore<f32> {
        &mut self.log_std
    }

    /// log σ as a slice `[act_dim]`.
    pub fn log_std_values(&self) -> &[f32] {
        self.log_std.get(0).value.data()
    }

    /// True if every parameter is finite.
    pub fn all_finite(&self) -> bool {
        self.mean.params().all_finite() && self.log_std.all_finite()
    }

    /// Records log π(x|s) `[n]` and the mean entropy (a scalar; the same for every state) for
    /// observations `obs` `[n, obs_dim]` and actions `x` `[n, act_dim]`; gradients reach the mean
    /// network and log σ.
    pub fn log_prob_and_entropy<'t>(
        &self,
        tape: &'t Tape<f32>,
        obs: Var<'t, f32>,
        x: Var<'t, f32>,
    ) -> (Var<'t, f32>, Var<'t, f32>) {
        let mean = self.mean.forward(tape, obs);
        let n = mean.shape().dim(0);
        // log σ [1, d] broadcast to [n, d] (DiagGaussian wants equal shapes) by adding a detached
        // 0·μ: no allocation, and the gradient of log σ is summed over the rows.
        let log_std = tape.param(self.log_std.get(0)) + mean.detach().scale(0.0);
        let pi = DiagGaussian::new(mean, log_std);
        (pi.log_prob(x).reshape(&[n]), pi.entropy().mean())
    }

    /// The mean network and the log σ store, both mutable (one optimiser step each).
    pub fn nets_mut(&mut self) -> (&mut ParamStore<f32>, &mut ParamStore<f32>) {
        (self.mean.params_mut(), &mut self.log_std)
    }

    /// Writes μ_θ(obs) into `mean` without a tape (no allocation once `scratch` is sized).
    pub fn mean_into(&self, obs: &[f32], mean: &mut [f32], scratch: &mut MlpScratch<f32>) {
        self.mean.predict_into(obs, 1, mean, scratch);
    }

    /// Draws x = μ_θ(obs) + σ ⊙ ε, ε ~ N(0, I), into `action` and returns log π(x|obs) (off the
    /// tape, summed in f64: Σ_j −½ε_j² − log σ_j − ½ ln 2π).
    pub fn sample_into<R: Rng + ?Sized>(
        &self,
        obs: &[f32],
        rng: &mut R,
        action: &mut [f32],
        scratch: &mut MlpScratch<f32>,
    ) -> f32 {
        self.mean_into(obs, action, scratch);
        let mut log_prob = 0.0_f64;
        for (a, &ls) in action.iter_mut().zip(self.log_std_values()) {
            let eps: f32 = StandardNormal.sample(rng);
            *a += ls.exp() * eps;
            log_prob += -0.5 * f64::from(eps).powi(2) - f64::from(ls) - HALF_LN_2PI;
        }
        log_prob as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn log_prob_and_entropy_match_closed_form() {
        // d = 2, log σ = (0, ln 2), μ = 0 (the mean net's parameters are zeroed).
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut pi = GaussianPolicy::new(1, 2, 4, 1, 1.0, &mut rng);
        pi.mean_net_mut()
            .params_mut()
            .iter_mut()
            .for_each(|p| p.value.fill(0.0));
        pi.log_std_mut().get_mut(0).value.data_mut()[1] = 2f32.ln();
        let tape = Tape::<f32>::new();
        let obs = tape.constant_slice(&[0.5, -0.5], &[2, 1]);
        let x = tape.constant_slice(&[1.0, 0.0, 0.0, 4.0], &[2, 2]);
        let (lp, h) = pi.log_prob_and_entropy(&tape, obs, x);
        // row 0: z = (1, 0): −½ − 0 − c  +  −0 − ln 2 − c
        // row 1: z = (0, 2): −0 − 0 − c  +  −2 − ln 2 − c
        let (c, ln2) = (HALF_LN_2PI, 2f64.ln());
        let want = [-0.5 - ln2 - 2.0 * c, -2.0 - ln2 - 2.0 * c];
        assert_eq!(lp.dims(), [2]);
        for (g, w) in lp.data().iter().zip(want) {
            assert!((f64::from(*g) - w).abs() < 1e-6, "{g} vs {w}");
        }
        // H = Σ_j ½ ln(2πe) + ln σ_j
        assert!((f64::from(h.item()) - (2.0 * (0.5 + c) + ln2)).abs() < 1e-6);
        // ∂H/∂ log σ_j = 1 and reaches the [1, d] parameter through the broadcast.
        h.backward();
        tape.write_param_grads(pi.log_std_mut());
        assert_eq!(pi.log_std().get(0).grad.data(), &[1.0, 1.0]);
    }

    #[test]
    fn init_follows_cleanrl_layer_init() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let pi = GaussianPolicy::new(6, 2, 64, 2, 1.0, &mut rng);
        let names: Vec<&str> = pi.mean_net().params().names();
        assert_eq!(
            names,
            [
                "actor_mean.0.weight",
                "actor_mean.0.bias",
                "actor_mean.2.weight",
                "actor_mean.2.bias",
                "actor_mean.4.weight",
                "actor_mean.4.bias"
            ]
        );
        // Last layer [2, 64] has orthonormal rows scaled by 0.01: W Wᵀ = 1e-4 I.
        let w = &pi.mean_net().params().get(4).value;
        for i in 0..2 {
            for j in 0..2 {
                let dot: f64 = (0..64)
                    .map(|k| f64::from(w.data()[i * 64 + k]) * f64::from(w.data()[j * 64 + k]))
                    .sum();
                let want = if i == j { 1e-4 } else { 0.0 };
                assert!((dot - want).abs() < 1e-8, "({i},{j}) {dot}");
            }
        }
        // Hidden [64, 64] is √2-orthogonal: row norms² = 2.
        let h = &pi.mean_net().params().get(2).value;
        let n0: f64 = h.row(0).iter().map(|v| f64::from(*v).powi(2)).sum();
        assert!((n0 - 2.0).abs() < 1e-4);
        assert!(
            pi.mean_net()
                .params()
                .get(5)
                .value
                .data()
                .iter()
                .all(|b| *b == 0.0)
        );
        assert_eq!(pi.log_std_values(), &[0.0, 0.0]);
    }

    #[test]
    fn sampled_log_prob_matches_tape_log_prob() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pi = GaussianPolicy::new(3, 2, 8, 2, 0.5, &mut rng);
        let obs = [0.3, -0.2, 0.9];
        let mut a = [0.0; 2];
        let mut scratch = MlpScratch::default();
        let lp = pi.sample_into(&obs, &mut rng, &mut a, &mut scratch);
        let tape = Tape::new();
        let (lp_tape, _) = pi.log_prob_and_entropy(
            &tape,
            tape.constant_slice(&obs, &[1, 3]),
            tape.constant_slice(&a, &[1, 2]),
        );
        assert!(
            (lp - lp_tape.item()).abs() < 1e-5,
            "{lp} vs {}",
            lp_tape.item()
        );
    }
}
