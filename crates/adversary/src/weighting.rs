//! The weighting function h(s; ω) of \[RAT\] §4 (the official code's `Controller`,
//! `utils.py:320-331`): Linear(obs, 64) → ReLU → Linear(64, 64) → ReLU → Linear(64, 1) → Tanh,
//! plus 1, so h ∈ (0, 2); PyTorch's default init; its own Adam (lr 1e-3).

use autodiff::{
    Activation, Adam, AdamConfig, Float, Init, Mlp, MlpConfig, MlpScratch, ParamStore, Tape, Var,
};
use rand::Rng;

/// Hidden width of h (`Controller(obs_dim, 64, 1, 2)`).
pub const WEIGHTING_HIDDEN: usize = 64;
/// Learning rate of h's Adam (hard-coded in the official code).
pub const WEIGHTING_LR: f64 = 1e-3;

/// h(s; ω) with its optimiser.
#[derive(Clone, Debug)]
pub struct WeightingNet<T: Float> {
    net: Mlp<T>,
    optim: Adam<T>,
}

impl<T: Float> WeightingNet<T> {
    /// A fresh h for `obs_dim`-dimensional observations.
    pub fn new<R: Rng + ?Sized>(obs_dim: usize, rng: &mut R) -> Self {
        let config = MlpConfig {
            input_dim: obs_dim,
            hidden_dim: WEIGHTING_HIDDEN,
            hidden_depth: 2,
            output_dim: 1,
            activation: Activation::Relu,
            output_activation: Activation::Tanh,
            init: Init::TorchDefault,
        };
        let net = Mlp::new("controller.trunk", config, rng);
        let optim = Adam::new(net.params(), AdamConfig::with_lr(WEIGHTING_LR));
        WeightingNet { net, optim }
    }

    /// The parameters ω.
    pub fn params(&self) -> &ParamStore<T> {
        self.net.params()
    }

    /// The parameters ω, mutable.
    pub fn params_mut(&mut self) -> &mut ParamStore<T> {
        self.net.params_mut()
    }

    /// The optimiser.
    pub fn optim(&self) -> &Adam<T> {
        &self.optim
    }

    /// The optimiser, mutable (for checkpoint loading).
    pub fn optim_mut(&mut self) -> &mut Adam<T> {
        &mut self.optim
    }

    /// h(s; ω) `[N]` for observations `[N, obs_dim]`.
    pub fn forward<'t>(&self, tape: &'t Tape<T>, obs: Var<'t, T>) -> Var<'t, T> {
        self.forward_with(self.net.params(), tape, obs)
    }

    /// h with other parameter values of the same layout.
    pub fn forward_with<'t>(
        &self,
        params: &ParamStore<T>,
        tape: &'t Tape<T>,
        obs: Var<'t, T>,
    ) -> Var<'t, T> {
        let n = obs.shape().as_rows().0;
        (self.net.forward_with(params, tape, obs) + T::ONE).reshape(&[n])
    }

    /// h for a batch, without a tape.
    pub fn predict(&self, obs: &[T], rows: usize) -> Vec<T> {
        let mut out = vec![T::ZERO; rows];
        self.predict_into(obs, rows, &mut out, &mut MlpScratch::default());
        out
    }

    /// h for a batch into `out` `[rows]`, without a tape; no allocation once `scratch` has
    /// grown to size.
    pub fn predict_into(&self, obs: &[T], rows: usize, out: &mut [T], scratch: &mut MlpScratch<T>) {
        self.net.predict_into(obs, rows, out, scratch);
        out.iter_mut().for_each(|v| *v += T::ONE);
    }

    /// One Adam step on the gradients currently in ω's `grad` fields.
    pub fn step(&mut self) -> autodiff::Result<()> {
        self.optim.step(self.net.params_mut())
    }
}
