//! [`Mlp`]: a multi-layer perceptron laid out like PyTorch's `nn.Sequential` of `nn.Linear`s.
//!
//! Linear layer j is named `<prefix>.<2j>.weight` / `.bias` (the activations sit at the odd
//! indices), with weights shaped [out, in], so an actor exported from the official PyTorch code
//! (`trunk.0.weight`, `trunk.2.weight`, …) loads unchanged.

use crate::float::Float;
use crate::kernels::{gemm_acc as gemm, gemv_rows, view};
use crate::nn::init::Init;
use crate::nn::params::ParamStore;
use crate::op::Activation;
use crate::ops::matmul::bias_act;
use crate::tape::{Acc, Tape, Var};
use crate::tensor::Tensor;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The architecture of an [`Mlp`]: `hidden_depth` hidden layers of `hidden_dim` units, as
/// pytorch_sac's `utils.mlp(input_dim, hidden_dim, output_dim, hidden_depth)`
/// (`hidden_depth = 0` is a single linear layer).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpConfig {
    /// Input features.
    pub input_dim: usize,
    /// Units per hidden layer.
    pub hidden_dim: usize,
    /// Number of hidden layers.
    pub hidden_depth: usize,
    /// Output features.
    pub output_dim: usize,
    /// Activation after every hidden layer.
    pub activation: Activation,
    /// Activation after the output layer.
    pub output_activation: Activation,
    /// Weight initialisation (with its bias policy).
    pub init: Init,
}

impl MlpConfig {
    /// A ReLU MLP with PyTorch's default init and no output activation.
    pub fn relu(
        input_dim: usize,
        hidden_dim: usize,
        hidden_depth: usize,
        output_dim: usize,
    ) -> Self {
        MlpConfig {
            input_dim,
            hidden_dim,
            hidden_depth,
            output_dim,
            activation: Activation::Relu,
            output_activation: Activation::Identity,
            init: Init::TorchDefault,
        }
    }

    /// (out, in) of every linear layer, first to last.
    pub fn layer_shapes(&self) -> Vec<(usize, usize)> {
        if self.hidden_depth == 0 {
            return vec![(self.output_dim, self.input_dim)];
        }
        let mut v = vec![(self.hidden_dim, self.input_dim)];
        v.extend((1..self.hidden_depth).map(|_| (self.hidden_dim, self.hidden_dim)));
        v.push((self.output_dim, self.hidden_dim));
        v
    }

    /// Multiply–accumulates per sample of one forward pass.
    pub fn macs_per_sample(&self) -> usize {
        self.layer_shapes().iter().map(|(o, i)| o * i).sum()
    }
}

/// A multi-layer perceptron owning its parameters (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct Mlp<T: Float> {
    config: MlpConfig,
    /// (out, in) per layer, cached so forward passes do not allocate.
    shapes: Vec<(usize, usize)>,
    params: ParamStore<T>,
}

/// Reusable buffers for [`Mlp::predict_into`] (no allocation once sized).
#[derive(Default, Clone, Debug)]
pub struct MlpScratch<T> {
    a: Vec<T>,
    b: Vec<T>,
}

impl<T: Float> Mlp<T> {
    /// A freshly initialised MLP whose parameters are named `<prefix>.<2j>.weight` / `.bias`.
    pub fn new<R: Rng + ?Sized>(prefix: &str, config: MlpConfig, rng: &mut R) -> Mlp<T> {
        let mut params = ParamStore::new();
        let shapes = config.layer_shapes();
        for (j, &(o, i)) in shapes.iter().enumerate() {
            let (w, b) = crate::nn::init::init_linear(config.init, o, i, rng);
            params.push(format!("{prefix}.{}.weight", 2 * j), w);
            params.push(format!("{prefix}.{}.bias", 2 * j), b);
        }
        Mlp {
            config,
            shapes,
            params,
        }
    }

    /// The architecture.
    pub fn config(&self) -> &MlpConfig {
        &self.config
    }

    /// The parameters (weights and biases of each layer, in order).
    pub fn params(&self) -> &ParamStore<T> {
        &self.params
    }

    /// The parameters, mutable (for optimisers and loading).
    pub fn params_mut(&mut self) -> &mut ParamStore<T> {
        &mut self.params
    }

    fn act_of(&self, layer: usize, n_layers: usize) -> Activation {
        if layer + 1 == n_layers {
            self.config.output_activation
        } else {
            self.config.activation
        }
    }

    /// The forward pass on a tape: x is [..., input_dim], the result [..., output_dim].
    pub fn forward<'t>(&self, tape: &'t Tape<T>, x: Var<'t, T>) -> Var<'t, T> {
        self.forward_with(&self.params, tape, x)
    }

    /// The forward pass with another store of the same layout (e.g. a look-ahead θ − η·g from
    /// [`ParamStore::offset`], or a target network's values).
    #[track_caller]
    pub fn forward_with<'t>(
        &self,
        params: &ParamStore<T>,
        tape: &'t Tape<T>,
        x: Var<'t, T>,
    ) -> Var<'t, T> {
        let n = params.len() / 2;
        assert_eq!(
            n,
            self.shapes.len(),
            "forward_with: store has {} tensors",
            params.len()
        );
        let mut h = x;
        for j in 0..n {
            let w = tape.param(params.get(2 * j));
            let b = tape.param(params.get(2 * j + 1));
            h = h.linear(w, Some(b), self.act_of(j, n));
        }
        h
    }

    /// Inference without a tape: `x` holds `rows` inputs back to back, `out` receives
    /// `rows × output_dim` values. Batch 1 uses a matrix–vector kernel; no allocation once
    /// `scratch` has grown to size.
    #[track_caller]
    pub fn predict_into(&self, x: &[T], rows: usize, out: &mut [T], scratch: &mut MlpScratch<T>) {
        let shapes = &self.shapes;
        assert_eq!(
            x.len(),
            rows * self.config.input_dim,
            "predict_into: input length"
        );
        assert_eq!(
            out.len(),
            rows * self.config.output_dim,
            "predict_into: output length"
        );
        let n = shapes.len();
        let widest = shapes.iter().map(|s| s.0).max().unwrap_or(0) * rows;
        if scratch.a.len() < widest {
            scratch.a.resize(widest, T::ZERO);
            scratch.b.resize(widest, T::ZERO);
        }
        let MlpScratch { a, b } = scratch;
        let (mut src, mut dst): (&mut Vec<T>, &mut Vec<T>) = (a, b);
        for (j, &(o, i)) in shapes.iter().enumerate() {
            let w = self.params.get(2 * j).value.data();
            let bias = self.params.get(2 * j + 1).value.data();
            let input: &[T] = if j == 0 { x } else { &src[..rows * i] };
            let last = j + 1 == n;
            let y: &mut [T] = if last {
                &mut *out
            } else {
                &mut dst[..rows * o]
            };
            if rows <= 4 {
                for r in 0..rows {
                    gemv_rows(w, &input[r * i..(r + 1) * i], &mut y[r * o..(r + 1) * o]);
                }
            } else {
                gemm(
                    y,
                    rows,
                    o,
                    Acc::Replace,
                    view(input, rows, i, false),
                    view(w, o, i, true),
                );
            }
            bias_act(y, Some(bias), self.act_of(j, n), o);
            std::mem::swap(&mut src, &mut dst);
        }
    }

    /// Inference on a tensor [..., input_dim] (allocating; see [`Mlp::predict_into`]).
    pub fn predict(&self, x: &Tensor<T>) -> Tensor<T> {
        let (rows, _) = x.shape().as_rows();
        let mut out = vec![T::ZERO; rows * self.config.output_dim];
        self.predict_into(x.data(), rows, &mut out, &mut MlpScratch::default());
        Tensor::from_shape_vec(x.shape().with_last(self.config.output_dim), out)
    }
}
