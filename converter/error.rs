use std::path::PathBuf;
use thiserror::Error;

/// Everything the converter can refuse; every variant names the file.
#[derive(Debug, Error)]
pub enum ConvertError {
    #[error("{path}: cannot read: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: at byte {offset}: expected {expected}, found {found}")]
    Malformed {
        path: PathBuf,
        offset: u64,
        expected: String,
        found: String,
    },
    #[error("{path}: line {line}: {message}")]
    Parse { path: PathBuf, line: usize, message: String },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{path}: not supported: {message}")]
    Unsupported { path: PathBuf, message: String },
    #[error("{path}: cannot write: {message}")]
    Write { path: PathBuf, message: String },
    /// An optional component this output needs is not installed (e.g. usd-core for USD).
    #[error("{path}: {message}")]
    MissingDependency { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Rig { path: PathBuf, source: rigmo::RigError },
}

/// Process exit codes, documented in the README and `rigmo --help`.
pub mod exit_code {
    pub const OK: i32 = 0;
    /// Something unexpected (a bug): please report it.
    pub const INTERNAL: i32 = 1;
    pub const BAD_ARGUMENTS: i32 = 2;
    pub const UNREADABLE_INPUT: i32 = 3;
    pub const INVALID_INPUT: i32 = 4;
    pub const WRITE_FAILED: i32 = 5;
    /// Batch mode: some inputs converted, at least one failed.
    pub const SOME_FAILED: i32 = 6;
    /// An output needs a component that is not installed (usd-core for USD output).
    pub const MISSING_DEPENDENCY: i32 = 7;
}

impl ConvertError {
    pub fn exit_code(&self) -> i32 {
        match self {
            ConvertError::Io { .. } => exit_code::UNREADABLE_INPUT,
            ConvertError::Malformed { .. }
            | ConvertError::Parse { .. }
            | ConvertError::Invalid { .. }
            | ConvertError::Unsupported { .. } => exit_code::INVALID_INPUT,
            ConvertError::Rig { source, .. } => match source {
                rigmo::RigError::InvalidOption { .. } => exit_code::BAD_ARGUMENTS,
                _ => exit_code::INVALID_INPUT,
            },
            ConvertError::Write { .. } => exit_code::WRITE_FAILED,
            ConvertError::MissingDependency { .. } => exit_code::MISSING_DEPENDENCY,
        }
    }

    pub fn invalid(path: &std::path::Path, message: impl Into<String>) -> Self {
        ConvertError::Invalid {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }

    pub fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        ConvertError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
