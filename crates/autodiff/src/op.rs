//! The recorded operations: the computation graph as data ([`Op`]), one variant per primitive.
//!
//! Composite operations (mean, mse, softmax, KL of Gaussians, …) are built from these and need no
//! derivative code of their own. Every variant has its forward pass in `ops/*`, its
//! vector–Jacobian product in [`reverse`](crate::reverse) and its Jacobian–vector product in
//! [`forward`](crate::forward).

use crate::float::Float;
use serde::{Deserialize, Serialize};

/// An element-wise function of one tensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UnaryOp<T> {
    /// eˣ
    Exp,
    /// ln x
    Log,
    /// ln(1 + x)
    Log1p,
    /// √x
    Sqrt,
    /// x²
    Square,
    /// xᵖ for a constant p
    Pow(T),
    /// tanh x
    Tanh,
    /// max(x, 0)
    Relu,
    /// x for x > 0, slope·x otherwise
    LeakyRelu(T),
    /// 1 / (1 + e⁻ˣ)
    Sigmoid,
    /// ln(1 + eˣ), computed stably
    Softplus,
    /// |x|
    Abs,
    /// min(max(x, lo), hi)
    Clamp(T, T),
    /// GELU in GPT-2's tanh approximation (`gelu_new`):
    /// ½x(1 + tanh(√(2/π)(x + 0.044715x³)))
    GeluTanh,
}

/// An element-wise function of two tensors, with NumPy broadcasting.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinaryOp {
    /// a + b
    Add,
    /// a − b
    Sub,
    /// a · b
    Mul,
    /// a / b
    Div,
    /// min(a, b); at ties the gradient is split evenly, as PyTorch does
    Minimum,
    /// max(a, b); at ties the gradient is split evenly, as PyTorch does
    Maximum,
}

/// The activation fused into a linear layer (or applied between the layers of an MLP).
///
/// Each one's derivative is a function of its output, so the fused layer keeps only the activated
/// output for its backward pass.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// No activation.
    #[default]
    Identity,
    /// max(x, 0)
    Relu,
    /// LeakyReLU with the given negative slope (PyTorch's default is 0.01).
    LeakyRelu(f64),
    /// tanh
    Tanh,
    /// The logistic sigmoid.
    Sigmoid,
}

impl Activation {
    /// The activation's value at a pre-activation `x`.
    #[inline(always)]
    pub fn apply<T: Float>(self, x: T) -> T {
        match self {
            Activation::Identity => x,
            Activation::Relu => x.max(T::ZERO),
            Activation::LeakyRelu(s) => {
                if x > T::ZERO {
                    x
                } else {
                    T::from_f64(s) * x
                }
            }
            Activation::Tanh => x.tanh(),
            Activation::Sigmoid => sigmoid(x),
        }
    }

    /// The derivative, as a function of the activation's output `y`.
    #[inline(always)]
    pub fn derivative_from_output<T: Float>(self, y: T) -> T {
        match self {
            Activation::Identity => T::ONE,
            Activation::Relu => {
                if y > T::ZERO {
                    T::ONE
                } else {
                    T::ZERO
                }
            }
            Activation::LeakyRelu(s) => {
                // For a positive slope the output's sign is the input's sign.
                if y > T::ZERO { T::ONE } else { T::from_f64(s) }
            }
            Activation::Tanh => T::ONE - y * y,
            Activation::Sigmoid => y * (T::ONE - y),
        }
    }
}

/// 1 / (1 + e⁻ˣ), stable for large |x|.
#[inline(always)]
pub(crate) fn sigmoid<T: Float>(x: T) -> T {
    if x >= T::ZERO {
        T::ONE / (T::ONE + (-x).exp())
    } else {
        let e = x.exp();
        e / (T::ONE + e)
    }
}

/// One recorded operation; node ids index the tape, index ranges point into the tape's index arena.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Op<T> {
    /// A constant, an input variable or a bound parameter.
    Leaf,
    Unary {
        x: u32,
        f: UnaryOp<T>,
    },
    Binary {
        a: u32,
        b: u32,
        f: BinaryOp,
    },
    /// scale·x + shift (only the scale matters for derivatives)
    Affine {
        x: u32,
        scale: T,
    },
    /// op(a)·op(b), 2-D or batched 3-D, op = transpose when the flag is set.
    MatMul {
        a: u32,
        b: u32,
        ta: bool,
        tb: bool,
    },
    /// act(x·Wᵀ + b) with W shaped [out, in] (PyTorch's layout).
    Linear {
        x: u32,
        w: u32,
        b: Option<u32>,
        act: Activation,
    },
    SumAll {
        x: u32,
    },
    SumAxis {
        x: u32,
        axis: u8,
    },
    /// Max over all elements (the argmax is recomputed where needed).
    MaxAll {
        x: u32,
    },
    /// Max along an axis.
    MaxAxis {
        x: u32,
        axis: u8,
    },
    LogSumExp {
        x: u32,
        axis: u8,
    },
    LogSoftmax {
        x: u32,
        axis: u8,
    },
    /// Concatenation along the last axis; the input ids are arena[start..start+len].
    Concat {
        start: u32,
        len: u32,
    },
    /// x[..., start..start+len] along the last axis (len is the output's last dimension).
    SliceLast {
        x: u32,
        start: u32,
    },
    /// Rows of x (its first axis) picked by arena[start..start+len].
    GatherRows {
        x: u32,
        start: u32,
        len: u32,
    },
    Reshape {
        x: u32,
    },
    /// Layer normalisation over the last axis with an affine weight and bias `[last]`.
    LayerNorm {
        x: u32,
        w: u32,
        b: u32,
        eps: T,
    },
    /// Softmax over the last axis restricted to a constant mask's non-zero entries; the
    /// derivatives need only the output (masked entries are zero there).
    MaskedSoftmax {
        x: u32,
    },
}
