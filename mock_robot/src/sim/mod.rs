//! The simulated arm and controller, stepped tick by tick without sockets.

mod controller;
pub mod drive;
pub mod linear;
pub mod modes;
pub mod motion;

pub use controller::{
    controller_rate_hz, datasheet_repeatability_m, pose_isometry, pose_vector, Controller, Event,
    Io, Refused, Registers, ReportLevel, SimConfig, Snapshot, Truth, REGISTER_COUNT, START_TIME_S,
    UNLOCK_RELEASE_S,
};

#[cfg(test)]
mod control_tests;
#[cfg(test)]
mod tests;
