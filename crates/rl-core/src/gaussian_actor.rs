//! [`GaussianActor`]: the SAC actor head as pytorch_sac builds it (`agent/actor.py`): an MLP
//! observation → (μ, raw), log σ = lo + ½(hi − lo)(tanh(raw) + 1), action tanh(μ + σε). The SAC
//! agent's actor, the shipped victims π_ν, the intention π_θ and the BATTLE attacker π_α (whose
//! "action" is a perturbation direction) are all this one type.

use autodiff::{Float, Init, Mlp, MlpConfig, MlpScratch, ParamStore, Tape, Var};
use rand::Rng;

use crate::tanh_normal::{squash_log_std, squash_log_std_value};

/// An MLP policy head producing a diagonal Gaussian before a tanh squash.
#[derive(Clone, Debug)]
pub struct GaussianActor<T: Float> {
    net: Mlp<T>,
    act_dim: usize,
    log_std_bounds: [f64; 2],
}

/// Reusable buffers for tape-free acting.
#[derive(Clone, Debug, Default)]
pub struct ActScratch<T> {
    mlp: MlpScratch<T>,
    head: Vec<T>,
}

impl<T: Float> GaussianActor<T> {
    /// A fresh head: `hidden_depth` ReLU layers of `hidden_dim`, orthogonal init with zero biases
    /// (pytorch_sac's `weight_init`), parameters named `<prefix>.<2j>.weight|bias`.
    #[allow(clippy::too_many_arguments)]
    pub fn new<R: Rng + ?Sized>(
        prefix: &str,
        obs_dim: usize,
        act_dim: usize,
        hidden_dim: usize,
        hidden_depth: usize,
        log_std_bounds: [f64; 2],
        rng: &mut R,
    ) -> Self {
        let mut config = MlpConfig::relu(obs_dim, hidden_dim, hidden_depth, 2 * act_dim);
        config.init = Init::Orthogonal { gain: 1.0 };
        GaussianActor {
            net: Mlp::new(prefix, config, rng),
            act_dim,
            log_std_bounds,
        }
    }

    /// A head around an existing MLP with `2·act_dim` outputs (e.g. a trained SAC actor).
    #[track_caller]
    pub fn from_mlp(net: Mlp<T>, log_std_bounds: [f64; 2]) -> Self {
        let out = net.config().output_dim;
        assert!(
            out.is_multiple_of(2) && out > 0,
            "GaussianActor: the MLP must output 2·act_dim values, got {out}"
        );
        GaussianActor {
            act_dim: out / 2,
            net,
            log_std_bounds,
        }
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.net.config().input_dim
    }

    /// Action length.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// [lo, hi] of log σ.
    pub fn log_std_bounds(&self) -> [f64; 2] {
        self.log_std_bounds
    }

    /// The MLP.
    pub fn net(&self) -> &Mlp<T> {
        &self.net
    }

    /// The parameters.
    pub fn params(&self) -> &ParamStore<T> {
        self.net.params()
    }

    /// The parameters, mutable.
    pub fn params_mut(&mut self) -> &mut ParamStore<T> {
        self.net.params_mut()
    }

    /// (μ, log σ) `[N, act_dim]` each, before the squash, with the parameter values `params`.
    pub fn gaussian_with<'t>(
        &self,
        params: &ParamStore<T>,
        tape: &'t Tape<T>,
        obs: Var<'t, T>,
    ) -> (Var<'t, T>, Var<'t, T>) {
        let out = self.net.forward_with(params, tape, obs);
        let mu = out.slice_last(0, self.act_dim);
        let raw = out.slice_last(self.act_dim, self.act_dim);
        let [lo, hi] = self.log_std_bounds;
        (mu, squash_log_std(raw, lo, hi))
    }

    /// (μ, log σ) with the head's own parameters.
    pub fn gaussian<'t>(&self, tape: &'t Tape<T>, obs: Var<'t, T>) -> (Var<'t, T>, Var<'t, T>) {
        self.gaussian_with(self.params(), tape, obs)
    }

    /// The deterministic action tanh(μ(obs)) of one observation, without a tape.
    pub fn mean_action(&self, obs: &[T], action: &mut [T], scratch: &mut ActScratch<T>) {
        scratch.head.resize(2 * self.act_dim, T::ZERO);
        self.net
            .predict_into(obs, 1, &mut scratch.head, &mut scratch.mlp);
        for (a, &m) in action.iter_mut().zip(&scratch.head[..self.act_dim]) {
            *a = m.tanh();
        }
    }

    /// A sampled action tanh(μ + σ·ε) of one observation for the noise ε, without a tape.
    pub fn sample_action(
        &self,
        obs: &[T],
        eps: &[T],
        action: &mut [T],
        scratch: &mut ActScratch<T>,
    ) {
        scratch.head.resize(2 * self.act_dim, T::ZERO);
        self.net
            .predict_into(obs, 1, &mut scratch.head, &mut scratch.mlp);
        let (mu, raw) = scratch.head.split_at(self.act_dim);
        let [lo, hi] = self.log_std_bounds;
        for i in 0..self.act_dim {
            let log_std = squash_log_std_value(raw[i], lo, hi);
            action[i] = (mu[i] + log_std.exp() * eps[i]).tanh();
        }
    }
}
