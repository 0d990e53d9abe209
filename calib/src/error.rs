//! The one error type of hp-calib.

use std::path::PathBuf;

/// Everything that can go wrong in a calibration. Variants carry the numbers.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibError {
    /// From the stereo crate (files, detection, rectification).
    #[error(transparent)]
    Stereo(#[from] hp_stereo::StereoError),
    /// An OpenCV call failed.
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    /// A dataset file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A dataset is malformed.
    #[error("{path}: {reason}")]
    BadDataset {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Not enough usable views or poses.
    #[error("{what}: {got} usable, at least {need} needed")]
    TooFew {
        /// What was counted.
        what: &'static str,
        /// Usable count.
        got: usize,
        /// Minimum.
        need: usize,
    },
    /// The solution is degenerate (e.g. all rotations about one axis).
    #[error("degenerate {what}: {reason}")]
    Degenerate {
        /// Which calibration.
        what: &'static str,
        /// Why.
        reason: String,
    },
}

/// Result alias of the crate.
pub type Result<T, E = CalibError> = std::result::Result<T, E>;
