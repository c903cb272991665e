//! A small, fast tensor and automatic-differentiation library for MLP-sized deep RL, on faer.
//!
//! - [`Tensor`]: owned, contiguous, row-major, rank 0–4, generic over `f32`/`f64` ([`Float`]).
//! - [`Tape`] and [`Var`]: record operations once and get **reverse-mode** gradients
//!   ([`Var::backward`], [`Var::backward_with`] for vector–Jacobian products) and **forward-mode**
//!   tangents (Jacobian–vector products, computed in the same forward pass whenever an input or a
//!   parameter carries a tangent: [`Tape::variable_with_tangent`], [`Tape::set_param_tangent`]).
//! - Ops: element-wise `+ − × ÷` with NumPy broadcasting, `neg exp log log1p sqrt square powf tanh
//!   relu leaky_relu sigmoid softplus abs clamp minimum maximum`; `sum mean` (all or one axis),
//!   `max`, `logsumexp`, `log_softmax`, `softmax`; `concat`/`split_last` along the last axis,
//!   `gather_rows` (an embedding lookup), `reshape`, `detach`; `matmul` (2-D, batched, transposed)
//!   and the fused layer [`Var::linear`] = act(x·Wᵀ + b); the transformer pieces
//!   [`Var::layer_norm`], [`Var::masked_softmax`] and [`Var::gelu_tanh`]. Every op has its VJP
//!   and JVP beside its forward pass.
//! - [`nn`]: named [`ParamStore`]s (offset, cloned or Polyak-averaged for look-ahead and target
//!   networks), [`Linear`] and the [`Mlp`] builder with PyTorch `nn.Sequential` names and layouts, orthogonal and
//!   PyTorch-default initialisers, Adam/SGD with PyTorch's exact semantics, gradient clipping,
//!   and safetensors checkpoints compatible with a PyTorch `state_dict`.
//! - [`check`]: finite-difference and mode-against-mode derivative checks.
//!
//! Matrix products go to faer on row-major views (no copies). Large products are split by rows
//! over the threads of the current rayon pool, small ones run on one thread; batch-1 layers use a
//! SIMD matrix–vector kernel. A tape recycles its buffers on [`Tape::reset`], so a training step
//! that records the same graph allocates nothing after the first one.
//!
//! # Example: one gradient step of a small regression
//! ```
//! use autodiff::{Adam, AdamConfig, Mlp, MlpConfig, Tape, Tensor};
//! use rand::SeedableRng;
//!
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let mut net = Mlp::<f32>::new("trunk", MlpConfig::relu(3, 16, 2, 1), &mut rng);
//! let mut adam = Adam::new(net.params(), AdamConfig::with_lr(1e-3));
//! let x = Tensor::<f32>::randn(&[32, 3], &mut rng);
//! let y = Tensor::<f32>::randn(&[32, 1], &mut rng);
//!
//! let mut tape = Tape::new();
//! for _ in 0..3 {
//!     tape.reset();
//!     let pred = net.forward(&tape, tape.constant(&x));
//!     let loss = (pred - tape.constant(&y)).square().mean();
//!     loss.backward();
//!     tape.write_param_grads(net.params_mut());
//!     adam.step(net.params_mut()).unwrap();
//! }
//! ```
//!
//! # Example: a Jacobian–vector product in forward mode
//! ```
//! use autodiff::{Tape, Tensor};
//!
//! let tape = Tape::<f64>::new();
//! let x = Tensor::from_vec(vec![1.0, 2.0], &[2]).unwrap();
//! let v = Tensor::from_vec(vec![1.0, 0.0], &[2]).unwrap();
//! let y = tape.variable_with_tangent(&x, &v).square(); // y = x², J·v = 2x ⊙ v
//! assert_eq!(y.tangent().unwrap().data(), &[2.0, 0.0]);
//! ```
#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod check;
mod error;
mod float;
mod forward;
pub mod io;
pub mod kernels;
pub mod nn;
mod op;
mod ops;
mod reverse;
mod shape;
mod tape;
mod tensor;

pub use error::{Error, Result};
pub use float::Float;
pub use io::{read_regular_file, read_text_file};
pub use nn::checkpoint::{
    NamedTensors, TensorInfo, inspect, load_adam_into, load_params_into, load_params_into_prefixed,
    load_safetensors, load_sgd_into, save_adam, save_params, save_safetensors, save_sgd,
};
pub use nn::init::{BiasInit, Init, init_linear, init_linear_with_bias, orthogonal};
pub use nn::linear::Linear;
pub use nn::mlp::{Mlp, MlpConfig, MlpScratch};
pub use nn::optim::{
    Adam, AdamConfig, Sgd, SgdConfig, clip_grad_norm, clip_grad_norm_stores, clip_grad_value,
};
pub use nn::params::{Param, ParamId, ParamStore};
pub use nn::state::StateDict;
pub use op::{Activation, BinaryOp, UnaryOp};
pub use shape::{MAX_RANK, Shape};
pub use tape::{Tape, Var};
pub use tensor::Tensor;
