//! The one error type of hpd's library.

use crate::safety::SafetyError;

/// What can go wrong in hpd. Variants carry the values, so a message says which and by how much.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DaemonError {
    /// A configuration value is invalid.
    #[error("config key {key} = {value:?}: {reason}")]
    Config {
        /// The TOML key, e.g. `motion.speed_deg_s`.
        key: String,
        /// The rejected value, as written.
        value: String,
        /// What is allowed.
        reason: String,
    },
    /// A file or socket operation failed.
    #[error("{what}: {detail}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        detail: String,
    },
    /// The safety gate refused a motion; nothing moved.
    #[error("refused by the safety gate: {0}")]
    Safety(#[from] SafetyError),
    /// A request from the control socket is malformed.
    #[error("bad request: {0}")]
    BadRequest(String),
    /// Another reach or motion is running.
    #[error("busy: {0}")]
    Busy(String),
    /// No live learner before a reach: refused, nothing moved.
    #[error("hp-learner is not running: {0}; no motion without a live learner")]
    NoLearner(String),
    /// The learner is missing, died, or failed.
    #[error("learner: {0}")]
    Learner(#[from] hp_ipc::IpcError),
    /// The robot connection failed or the robot did not do what was asked.
    #[error("robot: {0}")]
    Robot(String),
    /// The target cannot be measured or reached.
    #[error("unreachable target: {0}")]
    Unreachable(String),
    /// A reach that had already moved the arm ended early (e.g. the gate refused a later
    /// step); the arm is stopped.
    #[error("reach aborted after it moved: {0}")]
    Aborted(String),
    /// The camera could not measure (target or tip not seen, ambiguous, outside the
    /// overlap of the two views, camera down); the reach ends, the arm is stopped.
    #[error("camera: {0}")]
    Camera(String),
    /// The operation was stopped (hpctl stop, shutdown).
    #[error("stopped: {0}")]
    Stopped(String),
}

impl DaemonError {
    /// An [`DaemonError::Io`] from an OS error.
    pub fn io(what: impl Into<String>, err: std::io::Error) -> Self {
        DaemonError::Io {
            what: what.into(),
            detail: err.to_string(),
        }
    }

    /// Short machine-readable kind, for the control socket's `"code"` field.
    pub fn code(&self) -> &'static str {
        match self {
            DaemonError::Config { .. } => "config",
            DaemonError::Io { .. } => "io",
            DaemonError::Safety(_) => "refused",
            DaemonError::BadRequest(_) => "bad_request",
            DaemonError::Busy(_) => "busy",
            DaemonError::NoLearner(_) => "no_learner",
            DaemonError::Learner(_) => "learner",
            DaemonError::Robot(_) => "robot",
            DaemonError::Unreachable(_) => "unreachable",
            DaemonError::Aborted(_) => "aborted",
            DaemonError::Camera(_) => "camera",
            DaemonError::Stopped(_) => "stopped",
        }
    }

    /// Whether the request was refused before anything moved (hpctl exit code 2).
    pub fn is_refusal(&self) -> bool {
        matches!(
            self,
            DaemonError::Safety(_)
                | DaemonError::BadRequest(_)
                | DaemonError::Busy(_)
                | DaemonError::Unreachable(_)
                | DaemonError::NoLearner(_)
                | DaemonError::Config { .. }
        )
    }
}
