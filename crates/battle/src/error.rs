//! The crate's one error type: config resolution (file, `--set`, `--seed`) and run-dir I/O.
//! Every variant names what went wrong where (file and line, key and value, path) so a CLI can print it as is.

use std::fmt;
use std::path::PathBuf;

/// Where a config value came from, so an error can point at it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// The `--config` file; `line` and `column` are 1-based, `None` when the parser gave no position.
    File {
        /// The config file as given on the command line.
        path: PathBuf,
        /// 1-based line of the offending text.
        line: Option<u32>,
        /// 1-based column (in characters) of the offending text.
        column: Option<u32>,
    },
    /// One `--set KEY=VALUE` argument, stored whole.
    Set(String),
    /// The `--seed N` argument.
    Seed(u64),
    /// A command's shorthand flag (e.g. `--budget 0.1`), as typed.
    Flag(String),
    /// The command's own defaults (a config struct that cannot be built from an empty table is a bug).
    Defaults,
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::File { path, line, column } => {
                write!(f, "config file `{}`", path.display())?;
                match (line, column) {
                    (Some(l), Some(c)) => write!(f, " at line {l}, column {c}"),
                    (Some(l), None) => write!(f, " at line {l}"),
                    _ => Ok(()),
                }
            }
            Self::Set(arg) => write!(f, "`--set {arg}`"),
            Self::Seed(n) => write!(f, "`--seed {n}`"),
            Self::Flag(shown) => write!(f, "`{shown}`"),
            Self::Defaults => write!(f, "the command's defaults"),
        }
    }
}

/// Everything that can go wrong in this crate's library code; the binary adds context with `anyhow`.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    // === Config errors ===
    /// The config file is not valid TOML at all.
    #[error("{at} is not valid TOML: {message}")]
    Parse {
        /// The file, with the line and column of the syntax error.
        at: Origin,
        /// The TOML parser's message.
        message: String,
    },
    /// A key that the command's config struct does not have.
    #[error("unknown config key `{key}` (value `{value}`) in {origin}: {message}")]
    UnknownKey {
        /// Dotted path of the key, e.g. `sac.lrr`.
        key: String,
        /// The value given for it, as written.
        value: String,
        /// Where it was given.
        origin: Origin,
        /// Serde's message, which lists the keys allowed at that level.
        message: String,
    },
    /// A known key whose value does not fit its type (or a table missing a required key).
    #[error("wrong type for config key `{key}` (value `{value}`) in {origin}: {message}")]
    WrongType {
        /// Dotted path of the key, e.g. `sac.lr`.
        key: String,
        /// The value given for it, as written.
        value: String,
        /// Where it was given.
        origin: Origin,
        /// Serde's message, which names the expected type, e.g. `expected f64`.
        message: String,
    },
    /// A value no key can take: a NaN or infinite number, or an integer beyond any size this
    /// program can run (`MAX_INTEGER`, 10¹²).
    #[error("bad value for config key `{key}` (value `{value}`) in {origin}: {reason}")]
    BadValue {
        /// Dotted path of the key.
        key: String,
        /// The value, as written.
        value: String,
        /// Where it was given.
        origin: Origin,
        /// What is wrong with it.
        reason: String,
    },
    /// A shorthand flag and a `--set` of the same key: which one was meant is not clear.
    #[error("`{flag}` and `--set {set}` both set `{key}`: give it once")]
    FlagConflict {
        /// The flag as typed.
        flag: String,
        /// The `--set` argument.
        set: String,
        /// The key both set.
        key: String,
    },
    /// A `--set` argument that is not `KEY=VALUE` with a dotted key, or that cannot be applied.
    #[error("bad override `--set {arg}`: {reason} (expected KEY=VALUE, e.g. `--set sac.lr=3e-4`)")]
    BadOverride {
        /// The whole argument.
        arg: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A value could not be serialised (a config to TOML, a summary to JSON).
    #[error("cannot serialise {what}: {message}")]
    Serialize {
        /// What was being serialised.
        what: String,
        /// The serialiser's message.
        message: String,
    },

    // === Run-dir errors ===
    /// A file-system operation failed.
    #[error("cannot {action} `{}`", path.display())]
    Io {
        /// What was being done, e.g. "read config file".
        action: &'static str,
        /// The path it was done to.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// `--out` names a directory that already holds a finished run (it has a `summary.json`).
    #[error(
        "run dir `{}` already holds a finished run (it has summary.json); choose another --out, or pass --force to replace it",
        path.display()
    )]
    RunFinished {
        /// The run dir.
        path: PathBuf,
    },
    /// `--out` names something that exists and is not a directory.
    #[error("run dir `{}` exists and is not a directory", path.display())]
    NotADirectory {
        /// The offending path.
        path: PathBuf,
    },
    /// Another process holds the run dir's lock (it is running a command into that dir).
    #[error(
        "run dir `{}` is in use by another battle process{}: wait for it to end, or choose another --out",
        path.display(),
        holder.map_or(String::new(), |pid| format!(" (pid {pid})"))
    )]
    RunDirLocked {
        /// The run dir.
        path: PathBuf,
        /// The holder's process id, as it wrote it into the lock file.
        holder: Option<u32>,
    },
    /// A run-dir file name that is empty, contains a path separator or is `.`/`..`.
    #[error("`{name}` is not a plain file name inside the run dir")]
    BadFileName {
        /// The offending name.
        name: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
