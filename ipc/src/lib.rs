//! The iceoryx2 link between hpd and hp-learner: message types, service names, liveness,
//! and the `reach/step` client and server.
//!
//! # Layout
//! - [`RobotState`], [`StepRequest`], [`StepResponse`], [`Telemetry`]: the `#[repr(C)]`
//!   payloads, with explicit type names so both processes agree.
//! - [`Domain`]: the service-name prefix and iceoryx2 config both processes share
//!   ([`Domain::isolated`] for tests and parallel cells).
//! - [`PeerWatch`]: is the other process's node alive? Dead nodes are noticed at once
//!   (iceoryx2's file-lock node monitor) and cleaned up.
//! - [`StepClient`] (hpd) / [`StepServer`] (hp-learner): request-response with event
//!   wake-ups, cancellation by dropping the request, stale-request dropping.
//! - [`AsyncStepClient`]: the client on its own thread, for tokio.
//! - [`StatePublisher`] / [`StateSubscriber`], [`TelemetrySubscriber`]: publish-subscribe.
//!
//! Units are SI (rad, m, s).
//!
//! # Example
//! ```no_run
//! use std::sync::atomic::AtomicBool;
//! use std::time::Duration;
//! use hp_ipc::{Domain, StepClient, StepRequest, StepResponse, StepServer, StepStatus};
//!
//! let domain = Domain::new("hpreach")?;
//! // In hp-learner:
//! let server = StepServer::new(&domain)?;
//! let stop = AtomicBool::new(false);
//! std::thread::spawn(move || {
//!     server.run(|r: &StepRequest, _: &hp_ipc::CancelFlag| {
//!         StepResponse::no_motion(r, StepStatus::Converged)
//!     }, &stop)
//! });
//! // In hpd:
//! let mut client = StepClient::new(&domain)?;
//! let request = StepRequest { reach_id: 1, iteration: 1, ..Default::default() };
//! let response = client.step(&request, Duration::from_secs(1), || false)?;
//! # Ok::<(), hp_ipc::IpcError>(())
//! ```
#![deny(missing_docs)]

mod bridge;
mod domain;
mod error;
mod liveness;
mod messages;
mod signals;
mod state;
pub mod step;
mod telemetry;

pub use bridge::AsyncStepClient;
pub use domain::{names, Domain, Role, Svc};
pub use error::IpcError;
pub use liveness::{PeerState, PeerWatch};
pub use messages::{
    now_ns, RequestFault, RobotState, StepRequest, StepResponse, StepStatus, Strategy, Telemetry,
    UnknownStrategy,
};
pub use signals::{install_termination_handler, termination_flag};
pub use state::{StatePublisher, StateSubscriber};
pub use step::{CancelFlag, ServerStats, StepClient, StepHandler, StepServer, Wait};
pub use telemetry::{TelemetryPublisher, TelemetrySubscriber};
