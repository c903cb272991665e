//! The crate's error type.

use std::path::PathBuf;

/// Errors of attacks: bad configuration, checkpoints, non-finite training values.
#[derive(Debug, thiserror::Error)]
pub enum AdversaryError {
    /// The budget is invalid.
    #[error(transparent)]
    Budget(#[from] crate::budget::BudgetError),
    /// A configuration value is out of range.
    #[error("invalid attack config `{key}`: {reason}")]
    Config {
        /// The key.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// A checkpoint could not be written or read.
    #[error("attack checkpoint {path}: {source}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: Box<autodiff::Error>,
    },
    /// A checkpoint's metadata is unreadable or belongs to another attack.
    #[error("attack checkpoint {path}: {reason}")]
    Metadata {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A loss or parameter became NaN or infinite.
    #[error("non-finite {what} in {attack} at step {step}")]
    NonFinite {
        /// The attack.
        attack: &'static str,
        /// Which value.
        what: &'static str,
        /// The environment step.
        step: u64,
    },
    /// An optimiser step failed (its state does not match the parameters).
    #[error("attack optimiser: {0}")]
    Optimizer(Box<autodiff::Error>),
    /// Sampling from the replay buffer (or another rl-core call) failed.
    #[error(transparent)]
    Rl(Box<rl_core::RlError>),
}

impl From<rl_core::RlError> for AdversaryError {
    fn from(e: rl_core::RlError) -> Self {
        AdversaryError::Rl(Box::new(e))
    }
}
