//! Gaussian policy heads as pytorch_sac builds them (`agent/actor.py`): an MLP observation →
//! (μ, raw), log σ = lo + ½(hi − lo)(tanh(raw) + 1), action tanh(μ + σε). The victim π_ν, the
//! intention π_θ and the attacker π_α (whose "action" is a perturbation direction) are all this.

use autodiff::{Float, Init, Mlp, MlpConfig, MlpScratch, ParamStore, Tape, Var};
use rand::Rng;
use rl_core::squash_log_std;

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
            let log_std = rl_core::squash_log_std_value(raw[i], lo, hi);
            action[i] = (mu[i] + log_std.exp() * eps[i]).tanh();
        }
    }
}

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
}

impl<T: Float> Victim<T> for GaussianActor<T> {
    fn obs_dim(&self) -> usize {
        GaussianActor::obs_dim(self)
    }

    fn act_dim(&self) -> usize {
        self.act_dim
    }

    fn gaussian<'t>(&self, tape: &'t Tape<T>, obs: Var<'t, T>) -> (Var<'t, T>, Var<'t, T>) {
        tape.frozen(|| GaussianActor::gaussian(self, tape, obs))
    }

    fn act(&self, obs: &[T], action: &mut [T], scratch: &mut ActScratch<T>) {
        self.mean_action(obs, action, scratch)
    }
}

/// The intention's action distribution, the inner loss's KL target ([RAT] eq. (6)): π_θ's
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
/// critic on concat(obs, act) and its temperature (the outer loss, [RAT] eq. (7)).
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
