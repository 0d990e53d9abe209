//! The UR protocols in Rust: RTDE codec and client, URScript, primary-interface messages,
//! dashboard client. Everything hpreach says to a UR controller goes through this crate, and
//! the mock UR3 serves with the same codec, so the wire format exists once.
//!
//! # Layout
//! - [`rtde`] (port 30004): [`rtde::check`]/[`rtde::parse`] split a byte buffer into packages
//!   by the size field ([`Error::Incomplete`] = "read more"); one type per package and
//!   direction (`RequestProtocolVersion` / `RequestProtocolVersionReply`, `GetUrControlVersion`
//!   / `UrControlVersion`, `TextMessage`, `SetupOutputs` / `SetupOutputsReply`, `SetupInputs` /
//!   `SetupInputsReply`, `Start` / `StartReply`, `Pause` / `PauseReply`, `DataPackage`), each
//!   with `encode` and `decode`; [`rtde::ClientPackage`] and [`rtde::ControllerPackage`]
//!   dispatch by type letter; [`rtde::FIELDS`] is the name → type table; [`rtde::Recipe`]
//!   decodes data packages into a caller's `[Value]` without allocating and encodes them.
//! - [`primary`] (ports 30001/30002): [`primary::check_primary`]/[`primary::parse_primary`],
//!   [`primary::PrimaryPackage`] = ROBOT_STATE ([`primary::RobotState`] with ROBOT_MODE_DATA,
//!   JOINT_DATA, KINEMATICS_INFO → [`hp_arm::DhParams`], unknown sub-packages skipped by length;
//!   lenient or strict) or ROBOT_MESSAGE ([`primary::RobotMessage`]: TEXT, VERSION, KEY,
//!   ERROR_CODE, RUNTIME_EXCEPTION). Encoders for all of them.
//! - [`dashboard`] (port 29999): [`dashboard::DashboardCommand`] (→ text line) and
//!   [`dashboard::DashboardReply`] (parsed from, and printed as, the controller's exact text).
//! - [`script`]: URScript programs ([`script::Program`], [`script::MoveJ`], registers 24–47
//!   by default via [`script::Register`]); only finite numbers and validated names are written;
//!   [`script::ScriptText`] is what the primary client sends: a typed program converts to it
//!   directly (`ScriptText::from(&program)`), a hand-written one is checked by
//!   `ScriptText::parse`.
//! - [`modes`]: robot mode, safety mode and program state shared by the three protocols.
//! - [`connection`]: [`connection::PackageReader`] splits a socket's byte stream by the
//!   protocol's length field (used by the clients and by the mock's servers); TCP_NODELAY.
//! - [`client`]: async tokio clients. [`client::RtdeSession`] = one connection and the named
//!   handshake steps; [`client::RtdeClient`] = streaming into a `watch` (newest wins, skipped
//!   counter), inputs, 2.5 s read timeout, reconnect with full re-initialisation;
//!   [`client::PrimaryClient`] = VERSION on connect, `run_program` (started / ended / failed
//!   with line and column, timeout), KINEMATICS_INFO; [`client::DashboardClient`].
//! - [`Error`]: the one error type; clients add host, port and step via [`Error::at`].
//!
//! The codec modules (`rtde`, `primary`, `dashboard`, `script`, `modes`) know bytes only; only
//! `connection` and `client` touch sockets.
//!
//! # Example
//! ```
//! use hp_rtde::rtde::{self, ControllerPackage, ProtocolVersion, Recipe, Value};
//!
//! // What a controller streams for a two-field recipe...
//! let recipe = Recipe::from_names(&["timestamp", "actual_q"]).unwrap();
//! let mut wire = Vec::new();
//! rtde::encode_data(Some(1), &recipe, &[Value::Double(41.0), Value::Vector6d([0.5; 6])], &mut wire)
//!     .unwrap();
//! // ...and how a client reads it back, split by the size field.
//! let (frame, used) = rtde::parse(&wire).unwrap();
//! assert_eq!(used, wire.len());
//! let ControllerPackage::Data(pkg) = ControllerPackage::decode(frame, ProtocolVersion::V2).unwrap()
//! else { unreachable!() };
//! let mut values = recipe.zero_values();
//! pkg.decode_values(&recipe, &mut values).unwrap();
//! assert_eq!(values[0], Value::Double(41.0));
//! ```
#![deny(missing_docs)]

pub mod client;
pub mod connection;
pub mod dashboard;
mod error;
#[doc(hidden)]
pub mod fuzz_entry;
pub mod modes;
pub mod primary;
pub mod rtde;
pub mod script;
mod wire;

pub use error::{Error, Result};
pub use modes::{ProgramState, RobotMode, RuntimeState, SafetyMode};
