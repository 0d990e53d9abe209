//! The one error type of the IPC crate.

use std::time::Duration;

/// What can go wrong between hpd and hp-learner.
///
/// iceoryx2's own errors are many small types; they are kept as text beside the step that
/// failed, so a log line says what was being done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {what} failed: {detail}")]
    Iceoryx {
        /// What was being done (e.g. "open service reach/step").
        what: String,
        /// iceoryx2's error, as text.
        detail: String,
    },
    /// A service prefix that cannot form iceoryx2 names.
    #[error("service prefix {prefix:?} is invalid: {reason}")]
    InvalidPrefix {
        /// The rejected prefix.
        prefix: String,
        /// Why.
        reason: String,
    },
    /// No live peer process (no hp-learner for hpd, or no hpd for the learner).
    #[error("{peer} is not running (no live node {node:?})")]
    PeerMissing {
        /// Which process ("hp-learner", "hpd").
        peer: &'static str,
        /// The iceoryx2 node name looked for.
        node: String,
    },
    /// The peer's node died while a request was in flight.
    #[error("{peer} died while step {iteration} of reach {reach_id} was in flight")]
    PeerDied {
        /// Which process.
        peer: &'static str,
        /// The reach id of the request.
        reach_id: u64,
        /// The iteration of the request.
        iteration: u32,
    },
    /// No response within the deadline.
    #[error("no response to step {iteration} of reach {reach_id} within {waited:?}")]
    Timeout {
        /// The reach id of the request.
        reach_id: u64,
        /// The iteration of the request.
        iteration: u32,
        /// How long we waited.
        waited: Duration,
    },
    /// The server dropped the request without a response.
    #[error("the learner dropped step {iteration} of reach {reach_id} without an answer")]
    Dropped {
        /// The reach id of the request.
        reach_id: u64,
        /// The iteration of the request.
        iteration: u32,
    },
    /// The caller gave up (cancelled the request).
    #[error("step {iteration} of reach {reach_id} was cancelled")]
    Cancelled {
        /// The reach id of the request.
        reach_id: u64,
        /// The iteration of the request.
        iteration: u32,
    },
    /// A response for another request arrived (protocol violation).
    #[error(
        "response for reach {got_reach}/{got_iteration}, expected {want_reach}/{want_iteration}"
    )]
    Mismatch {
        /// Expected reach id.
        want_reach: u64,
        /// Expected iteration.
        want_iteration: u32,
        /// Received reach id.
        got_reach: u64,
        /// Received iteration.
        got_iteration: u32,
    },
    /// The bridge thread is gone (its process is shutting down).
    #[error("the iceoryx2 bridge thread has stopped")]
    BridgeClosed,
}

impl IpcError {
    /// An [`IpcError::Iceoryx`] from any iceoryx2 error.
    pub(crate) fn iox(what: impl Into<String>, err: impl std::fmt::Debug) -> Self {
        IpcError::Iceoryx {
            what: what.into(),
            detail: format!("{err:?}"),
        }
    }
}
