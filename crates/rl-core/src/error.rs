//! [`RlError`]: the one error type of the crate, for input that comes from outside the program
//! (checkpoints, configurations, environments) and for training that diverged.
//!
//! Shape mismatches between the crate's own buffers are programming errors and panic with the
//! names and sizes involved (as `autodiff` does); everything a user can cause is a variant here.

use std::path::PathBuf;

/// Everything that can go wrong in the RL building blocks.
#[derive(Debug, thiserror::Error)]
pub enum RlError {
    // === Checkpoints ===
    /// Reading or writing a checkpoint tensor file failed (I/O, corrupt file, missing tensor, …).
    #[error("checkpoint {path}: {source}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// The cause, from the tensor library (boxed to keep `RlError` small).
        source: Box<autodiff::Error>,
    },
    /// Reading or writing a checkpoint's side file (JSON metadata, directory) failed.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A checkpoint file is readable but its content is not what this crate writes (bad JSON,
    /// missing or inconsistent metadata, wrong algorithm).
    #[error("checkpoint {path}: {reason}")]
    CheckpointFormat {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A checkpoint tensor has another shape than the task and configuration need (e.g. an agent
    /// trained on another task).
    #[error(
        "checkpoint {path}: tensor `{tensor}` has shape {found:?}, expected {expected:?} \
         (task spaces: {spaces})"
    )]
    CheckpointShape {
        /// The file.
        path: PathBuf,
        /// The tensor's name, e.g. `actor.trunk.0.weight`.
        tensor: String,
        /// The shape the task and configuration need.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
        /// The task's spaces, e.g. `observation dim 3, action dim 1`.
        spaces: String,
    },
    /// A checkpoint was written for another task: its recorded dimensions disagree with the
    /// environment's spaces.
    #[error(
        "checkpoint {path}: {what} is {found} in the checkpoint (task `{task}`) but {expected} in \
         the environment (task spaces: {spaces})"
    )]
    TaskMismatch {
        /// The metadata file.
        path: PathBuf,
        /// Which dimension (`obs_dim`, `act_dim`).
        what: &'static str,
        /// The task recorded in the checkpoint.
        task: String,
        /// The environment's value.
        expected: usize,
        /// The checkpoint's value.
        found: usize,
        /// The environment's spaces, e.g. `observation dim 3, action dim 1`.
        spaces: String,
    },

    /// A model's `config.json` has a key of the wrong type or out of range.
    #[error("model config {path}: key `{key}`: {reason}")]
    ModelConfig {
        /// The file.
        path: PathBuf,
        /// The key, e.g. `n_head` (`(file)` when the file itself is not a JSON object).
        key: String,
        /// What is wrong with its value.
        reason: String,
    },
    /// A model checkpoint in PyTorch's pickle format, which this crate does not execute.
    #[error(
        "{path} is a PyTorch pickle checkpoint; convert it to safetensors once, e.g. \
         `python -c \"from transformers import DecisionTransformerModel as M; \
         M.from_pretrained('DIR').save_pretrained('DIR', safe_serialization=True)\"` \
         (or `safetensors.torch.save_file(torch.load(path), 'model.safetensors')`)"
    )]
    PickleCheckpoint {
        /// The file.
        path: PathBuf,
    },

    // === Training ===
    /// A loss (or a parameter) became NaN or infinite: training stops instead of continuing on
    /// garbage.
    #[error("non-finite {what} at update {update} (value {value})")]
    NonFinite {
        /// Which quantity: `critic loss`, `actor loss`, `temperature loss`, `parameters`, ….
        what: &'static str,
        /// The index of the update (the agent's update counter) where it happened.
        update: u64,
        /// The offending value (the first non-finite one for a tensor).
        value: f64,
    },

    /// An optimiser refused a step because its state does not fit the parameters.
    #[error("optimiser of the {what}: {source}")]
    Optimizer {
        /// Which network (`actor`, `critic Q1`, …).
        what: &'static str,
        /// The cause.
        source: autodiff::Error,
    },

    // === Environments and input ===
    /// An environment call failed.
    #[error("environment: {0}")]
    Env(#[from] envs::EnvError),
    /// A configuration value is out of its domain.
    #[error("invalid configuration `{key}`: {reason}")]
    Config {
        /// The configuration key, e.g. `batch_size`.
        key: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A model input is out of its domain (e.g. a timestep past the model's table).
    #[error("{what}: {reason}")]
    ModelInput {
        /// Which input.
        what: &'static str,
        /// Why it is rejected.
        reason: String,
    },
    /// A buffer passed to the crate has the wrong length.
    #[error("{what}: expected length {expected}, got {got}")]
    Dimension {
        /// What was being checked.
        what: &'static str,
        /// The required length.
        expected: usize,
        /// The length that was passed.
        got: usize,
    },
}

impl RlError {
    /// A [`RlError::Config`] for `key`.
    pub fn config(key: impl Into<String>, reason: impl Into<String>) -> RlError {
        RlError::Config {
            key: key.into(),
            reason: reason.into(),
        }
    }

    /// Wraps a tensor-library error about the file `path`.
    pub fn checkpoint(path: impl Into<PathBuf>, source: autodiff::Error) -> RlError {
        RlError::Checkpoint {
            path: path.into(),
            source: Box::new(source),
        }
    }
}

/// `Result` with [`RlError`].
pub type Result<T, E = RlError> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_cause() {
        let e = RlError::NonFinite {
            what: "critic loss",
            update: 17,
            value: f64::NAN,
        };
        assert_eq!(
            e.to_string(),
            "non-finite critic loss at update 17 (value NaN)"
        );
        let e = RlError::CheckpointShape {
            path: "a/agent.safetensors".into(),
            tensor: "actor.trunk.0.weight".into(),
            expected: vec![256, 3],
            found: vec![256, 39],
            spaces: "observation dim 3, action dim 1".into(),
        };
        let m = e.to_string();
        assert!(
            m.contains("actor.trunk.0.weight") && m.contains("[256, 39]"),
            "{m}"
        );
        assert!(m.contains("observation dim 3"), "{m}");
        let e: RlError = envs::EnvError::ResetNeeded.into();
        assert!(e.to_string().starts_with("environment: "));
        assert!(
            RlError::config("batch_size", "must be ≥ 1")
                .to_string()
                .contains("`batch_size`")
        );
    }
}
