//! The one error type of the learner.

use std::path::PathBuf;

/// What can go wrong in the learner: model files, inputs, settings.
///
/// Variants carry the numbers and names, so the message says what did not match.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LearnError {
    /// Reading or writing a model file failed at the OS level.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a readable safetensors file (truncated, corrupt, wrong dtype).
    #[error("{path}: not a valid model file: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// The file is a model, but not one this code can use as it stands.
    #[error("{path}: model {field} is {found}, but this build expects {expected}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The field that differs (e.g. "architecture").
        field: &'static str,
        /// The file's value.
        found: String,
        /// What the code expects.
        expected: String,
    },
    /// A request value that must be finite was not.
    #[error("{what} is not finite ({value})")]
    NotFinite {
        /// Which value.
        what: &'static str,
        /// The value.
        value: f64,
    },
    /// A setting or argument outside its valid range.
    #[error("invalid {what}: {value} ({rule})")]
    Invalid {
        /// Which setting.
        what: &'static str,
        /// The value given.
        value: String,
        /// What it must satisfy.
        rule: &'static str,
    },
    /// Serialising a model failed.
    #[error("cannot serialise model: {0}")]
    Serialise(String),
}
