//! The crate's error type: bad user input (labels files, teacher specs, configs) and training
//! failures (non-finite losses), each naming its cause.

use std::path::PathBuf;

/// Everything that can go wrong in `pbrl` outside programming errors.
#[derive(Debug, thiserror::Error)]
pub enum PbrlError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A file teacher waiting for labels was asked to stop (a signal): the round is not done.
    #[error(
        "stopped by {reason} while waiting for labels ({answered}/{total} of round {round} answered in `{}`)",
        .labels.display()
    )]
    LabelWaitStopped {
        /// What asked it to stop, e.g. `SIGTERM`.
        reason: String,
        /// The round's queries answered so far.
        answered: usize,
        /// The round's queries.
        total: usize,
        /// The 0-based feedback round.
        round: usize,
        /// The labels file.
        labels: PathBuf,
    },
    /// A line of a labels file (JSONL `{"query_id": .., "label": 0|1|"equal"|"skip"}`) is malformed.
    #[error("{path}:{line}: malformed label: {reason}")]
    MalformedLabel {
        /// The labels file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// A teacher spec string (`scripted`, `noisy:<model>[=value]`, `file:PATH`) was not understood.
    #[error("unknown teacher spec `{spec}`: {reason}")]
    UnknownTeacher {
        /// The spec as given.
        spec: String,
        /// Why it was refused (lists the valid forms).
        reason: String,
    },
    /// A configuration value is out of range.
    #[error("invalid config `{key}`: {reason}")]
    Config {
        /// The field.
        key: String,
        /// Why it is invalid.
        reason: String,
    },
    /// A reward-model checkpoint is corrupt, of another format or does not fit its config.
    #[error("{path}: bad reward-model checkpoint: {reason}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A loss or a reward became NaN or infinite.
    #[error("non-finite {what} ({value}) at {context}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
        /// Its value.
        value: f64,
        /// Where (epoch, round, step).
        context: String,
    },
    /// The replay buffer or the SAC agent failed (boxed: `RlError` is large).
    #[error(transparent)]
    Rl(Box<rl_core::RlError>),
    /// The environment failed.
    #[error(transparent)]
    Env(Box<envs::EnvError>),
    /// A loop hook failed (e.g. an attacker's update in BATTLE's Algorithm 1).
    #[error("{what}: {source}")]
    Hook {
        /// Which hook, e.g. `attack update`.
        what: &'static str,
        /// The hook's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The optimiser failed (e.g. a non-finite gradient).
    #[error(transparent)]
    Autodiff(Box<autodiff::Error>),
}

impl From<rl_core::RlError> for PbrlError {
    fn from(e: rl_core::RlError) -> Self {
        PbrlError::Rl(Box::new(e))
    }
}

impl From<envs::EnvError> for PbrlError {
    fn from(e: envs::EnvError) -> Self {
        PbrlError::Env(Box::new(e))
    }
}

impl From<autodiff::Error> for PbrlError {
    fn from(e: autodiff::Error) -> Self {
        PbrlError::Autodiff(Box::new(e))
    }
}

impl PbrlError {
    /// A [`PbrlError::Checkpoint`] for `path`.
    pub fn checkpoint(path: &std::path::Path, reason: impl Into<String>) -> PbrlError {
        PbrlError::Checkpoint {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }

    /// A [`PbrlError::Config`] for `key`.
    pub fn config(key: impl Into<String>, reason: impl Into<String>) -> PbrlError {
        PbrlError::Config {
            key: key.into(),
            reason: reason.into(),
        }
    }
}

/// `Result<T, PbrlError>`.
pub type Result<T> = std::result::Result<T, PbrlError>;
