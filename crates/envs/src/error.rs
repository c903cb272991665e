//! The one error type of the crate: bad input to the public API, never a bug inside it.

use thiserror::Error;

/// Everything that can go wrong when building or driving an environment.
///
/// Each variant names the offending input, so a message is enough to find the caller's mistake.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EnvError {
    // === Registry ===
    /// [`make`](crate::make) was asked for a task it does not know.
    #[error("unknown task `{name}`; known tasks: {}", .known.join(", "))]
    UnknownTask {
        /// The name that was asked for.
        name: String,
        /// Every name the registry knows: the built-in tasks in registry order, then the
        /// registered ones by name.
        known: Vec<String>,
    },
    /// [`register`](crate::register) was given a name that is taken or malformed.
    #[error("cannot register task `{name}`: {reason}")]
    TaskName {
        /// The name.
        name: String,
        /// Why it was refused.
        reason: String,
    },

    // === Step / reset input ===
    /// The action slice does not have the action space's dimension.
    #[error("action has length {got}, the action space has dimension {expected}")]
    ActionLength {
        /// The action space's dimension.
        expected: usize,
        /// The length that was passed.
        got: usize,
    },
    /// An action component is NaN or infinite.
    #[error("action component {index} is not finite ({value})")]
    NonFiniteAction {
        /// Index of the first non-finite component.
        index: usize,
        /// Its value.
        value: f32,
    },
    /// The observation buffer does not have the observation space's dimension.
    #[error("observation buffer has length {got}, the observation space has dimension {expected}")]
    ObservationLength {
        /// The observation space's dimension.
        expected: usize,
        /// The buffer length that was passed.
        got: usize,
    },
    /// `step` was called before the first `reset`, or after an episode ended
    /// (`terminated` or `truncated`) without a `reset` in between.
    #[error("step called before reset or after the episode ended; call reset first")]
    ResetNeeded,

    // === Construction / configuration ===
    /// Two slices that must have the same length do not (spaces, statistics, states).
    #[error("{what}: expected length {expected}, got {got}")]
    DimensionMismatch {
        /// What was being checked.
        what: &'static str,
        /// The required length.
        expected: usize,
        /// The length that was passed.
        got: usize,
    },
    /// A space bound is NaN, or `low > high`.
    #[error("invalid bounds at index {index}: low = {low}, high = {high}")]
    InvalidBounds {
        /// Index of the first bad dimension.
        index: usize,
        /// Its lower bound.
        low: f32,
        /// Its upper bound.
        high: f32,
    },
    /// An operation needs finite bounds (e.g. action rescaling) but a dimension is unbounded.
    #[error("dimension {index} of the space is unbounded ([{low}, {high}])")]
    UnboundedSpace {
        /// Index of the first unbounded dimension.
        index: usize,
        /// Its lower bound.
        low: f32,
        /// Its upper bound.
        high: f32,
    },
    /// A configuration value or a restored state is out of its domain.
    #[error("invalid {what}: {reason}")]
    InvalidArgument {
        /// Which argument.
        what: &'static str,
        /// Why it is rejected.
        reason: String,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_task_message_lists_known_names() {
        let err = EnvError::UnknownTask {
            name: "nope".into(),
            known: vec!["a".into(), "b-c".into()],
        };
        assert_eq!(err.to_string(), "unknown task `nope`; known tasks: a, b-c");
    }

    #[test]
    fn messages_name_the_values() {
        let err = EnvError::NonFiniteAction {
            index: 2,
            value: f32::NAN,
        };
        assert_eq!(err.to_string(), "action component 2 is not finite (NaN)");
        let err = EnvError::ActionLength {
            expected: 1,
            got: 3,
        };
        assert!(err.to_string().contains("length 3"));
    }
}
