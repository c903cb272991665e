//! The crate's error type, for bad input (files, shapes of user data, configuration).

use std::path::PathBuf;

/// Errors from loading data, checkpoints or user-supplied tensors.
///
/// Shape mismatches *inside* a computation are programming errors and panic with the op name and
/// shapes (as faer does); this type covers input that comes from outside the program.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A buffer's length does not match the shape it was given.
    #[error("data of length {len} does not fit shape {shape:?} ({numel} elements)")]
    DataShape {
        /// Length of the data.
        len: usize,
        /// The requested shape.
        shape: Vec<usize>,
        /// Elements the shape holds.
        numel: usize,
    },
    /// A shape with more dimensions than supported.
    #[error("shape {0:?} has more than 4 dimensions")]
    Rank(Vec<usize>),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a valid safetensors file (truncated, corrupt header, bad offsets, ...).
    #[error("{path}: not a valid safetensors file: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A tensor the model needs is absent from the file.
    #[error("{path}: missing tensor `{name}`")]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
    },
    /// A tensor in the file has another shape than the model's.
    #[error("{path}: tensor `{name}` has shape {found:?}, expected {expected:?}")]
    TensorShape {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// Shape in the file.
        found: Vec<usize>,
        /// Shape the model needs.
        expected: Vec<usize>,
    },
    /// A tensor in the file has a dtype that cannot be loaded.
    #[error("{path}: tensor `{name}` has dtype {found}, expected {expected}")]
    TensorDtype {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// Dtype in the file.
        found: String,
        /// Dtype expected.
        expected: String,
    },
    /// Optimiser state does not match the parameters it is loaded for.
    #[error("optimiser state mismatch: {0}")]
    OptimState(String),
    /// A non-finite value where finite values are required.
    #[error("non-finite value in {0}")]
    NonFinite(String),
    /// A configuration value is out of range (e.g. a negative learning rate).
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// A value of a [`crate::StateDict`] is missing or does not parse.
    #[error("{path}: state `{key}`: {reason}")]
    StateValue {
        /// The file (or `<state>` for a state not read from a file).
        path: PathBuf,
        /// The value's full name.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A tensor name that cannot be written (duplicate, or the reserved `__metadata__`).
    #[error("{path}: cannot write tensor `{name}`: {reason}")]
    TensorName {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// Why the name is refused.
        reason: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
