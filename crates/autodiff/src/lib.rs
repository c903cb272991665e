//! autodiff (work in progress)
#![warn(missing_docs)]

pub mod check;
mod error;
mod float;
mod forward;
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
pub use nn::params::{Param, ParamId, ParamStore};
pub use op::{Activation, BinaryOp, UnaryOp};
pub use shape::{MAX_RANK, Shape};
pub use tape::{Tape, Var};
pub use tensor::Tensor;
