//! [`Linear`]: one fully connected layer act(x·Wᵀ + b), PyTorch's `nn.Linear` (+ activation).

use crate::float::Float;
use crate::nn::init::Init;
use crate::nn::params::ParamStore;
use crate::op::Activation;
use crate::tape::{Tape, Var};
use rand::Rng;

/// A fully connected layer with weight `<prefix>.weight` `[out, in]` and optional bias
/// `<prefix>.bias` `[out]`, followed by a fused activation.
#[derive(Clone, Debug)]
pub struct Linear<T: Float> {
    params: ParamStore<T>,
    has_bias: bool,
    activation: Activation,
}

impl<T: Float> Linear<T> {
    /// A layer drawn with `init` (and its bias policy).
    pub fn new<R: Rng + ?Sized>(
        prefix: &str,
        in_features: usize,
        out_features: usize,
        bias: bool,
        activation: Activation,
        init: Init,
        rng: &mut R,
    ) -> Linear<T> {
        let (w, b) = crate::nn::init::init_linear(init, out_features, in_features, rng);
        let mut params = ParamStore::new();
        params.push(format!("{prefix}.weight"), w);
        if bias {
            params.push(format!("{prefix}.bias"), b);
        }
        Linear {
            params,
            has_bias: bias,
            activation,
        }
    }

    /// (out, in).
    pub fn shape(&self) -> (usize, usize) {
        let d = self.params.get(0).value.dims();
        (d[0], d[1])
    }

    /// The parameters (weight, then bias if any).
    pub fn params(&self) -> &ParamStore<T> {
        &self.params
    }

    /// The parameters, mutable.
    pub fn params_mut(&mut self) -> &mut ParamStore<T> {
        &mut self.params
    }

    /// act(x·Wᵀ + b) for x `[..., in]`.
    pub fn forward<'t>(&self, tape: &'t Tape<T>, x: Var<'t, T>) -> Var<'t, T> {
        self.forward_with(&self.params, tape, x)
    }

    /// The same layer with another store of the same layout.
    pub fn forward_with<'t>(
        &self,
        params: &ParamStore<T>,
        tape: &'t Tape<T>,
        x: Var<'t, T>,
    ) -> Var<'t, T> {
        let w = tape.param(params.get(0));
        let b = self.has_bias.then(|| tape.param(params.get(1)));
        x.linear(w, b, self.activation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensor::Tensor;
    use rand::SeedableRng;

    #[test]
    fn linear_matches_definition_and_names_params_like_torch() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let layer = Linear::<f64>::new(
            "fc",
            3,
            2,
            true,
            Activation::Tanh,
            Init::TorchDefault,
            &mut rng,
        );
        assert_eq!(layer.params().names(), vec!["fc.weight", "fc.bias"]);
        assert_eq!(layer.shape(), (2, 3));
        let x = Tensor::<f64>::randn(&[4, 3], &mut rng);
        let tape = Tape::new();
        let y = layer.forward(&tape, tape.constant(&x)).value();
        let (w, b) = (&layer.params().get(0).value, &layer.params().get(1).value);
        for r in 0..4 {
            for o in 0..2 {
                let pre: f64 = b.data()[o]
                    + (0..3)
                        .map(|i| x.data()[r * 3 + i] * w.data()[o * 3 + i])
                        .sum::<f64>();
                assert!((y.data()[r * 2 + o] - pre.tanh()).abs() < 1e-12);
            }
        }
        let no_bias = Linear::<f64>::new(
            "fc",
            3,
            2,
            false,
            Activation::Identity,
            Init::Orthogonal { gain: 1.0 },
            &mut rng,
        );
        assert_eq!(no_bias.params().len(), 1);
    }
}
