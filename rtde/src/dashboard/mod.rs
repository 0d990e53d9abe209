//! The dashboard server (29999): a line-based text protocol. Commands, replies, and the exact
//! texts a controller prints. Bytes (lines) only: no sockets here.

mod command;
mod reply;

pub use command::DashboardCommand;
pub use reply::{DashboardReply, PolyscopeVersion, DASHBOARD_PORT, DASHBOARD_WELCOME};
