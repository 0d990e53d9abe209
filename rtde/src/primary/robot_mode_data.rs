//! ROBOT_STATE sub-package 0, ROBOT_MODE_DATA (URCL `robot_mode_data.cpp`, CB3 3.x/e-Series).
//!
//! # Format
//! ```text
//! u64 timestamp | bool real_robot_connected | bool real_robot_enabled | bool robot_power_on
//! | bool emergency_stopped | bool protective_stopped | bool program_running
//! | bool program_paused | i8 robot_mode | u8 control_mode | f64 target_speed_fraction
//! | f64 speed_scaling | f64 target_speed_fraction_limit | [u8 reserved (e-Series)]
//! ```

use crate::error::Result;
use crate::modes::RobotMode;
use crate::wire::{put_f64, put_u64, Reader};

/// The robot's mode flags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotModeData {
    /// Controller time stamp (µs).
    pub timestamp: u64,
    /// A real arm is attached (false in URSim).
    pub real_robot_connected: bool,
    /// The real arm is enabled.
    pub real_robot_enabled: bool,
    /// Arm power is on.
    pub robot_power_on: bool,
    /// Emergency stop active.
    pub emergency_stopped: bool,
    /// Protective stop active.
    pub protective_stopped: bool,
    /// A program runs.
    pub program_running: bool,
    /// The program is paused.
    pub program_paused: bool,
    /// Robot mode.
    pub robot_mode: RobotMode,
    /// Control mode (0 position, 1 teach, 2 force, 3 torque).
    pub control_mode: u8,
    /// Target speed fraction (speed slider).
    pub target_speed_fraction: f64,
    /// Speed scaling.
    pub speed_scaling: f64,
    /// Target speed fraction limit.
    pub target_speed_fraction_limit: f64,
    /// The reserved byte e-Series controllers append; `None` on CB3.
    pub reserved: Option<u8>,
}

impl RobotModeData {
    /// Parses the sub-package body; returns the number of bytes not understood.
    pub(crate) fn decode(r: &mut Reader<'_>) -> Result<Self> {
        const W: &str = "ROBOT_MODE_DATA";
        let v = Self {
            timestamp: r.u64(W)?,
            real_robot_connected: r.bool(W)?,
            real_robot_enabled: r.bool(W)?,
            robot_power_on: r.bool(W)?,
            emergency_stopped: r.bool(W)?,
            protective_stopped: r.bool(W)?,
            program_running: r.bool(W)?,
            program_paused: r.bool(W)?,
            robot_mode: RobotMode::from_value(r.i8(W)? as i32),
            control_mode: r.u8(W)?,
            target_speed_fraction: r.f64(W)?,
            speed_scaling: r.f64(W)?,
            target_speed_fraction_limit: r.f64(W)?,
            reserved: if r.remaining() > 0 {
                Some(r.u8(W)?)
            } else {
                None
            },
        };
        Ok(v)
    }

    pub(crate) fn encode(&self, o: &mut Vec<u8>) {
        put_u64(o, self.timestamp);
        for b in [
            self.real_robot_connected,
            self.real_robot_enabled,
            self.robot_power_on,
            self.emergency_stopped,
            self.protective_stopped,
            self.program_running,
            self.program_paused,
        ] {
            o.push(b as u8);
        }
        o.push(self.robot_mode.value() as i8 as u8);
        o.push(self.control_mode);
        put_f64(o, self.target_speed_fraction);
        put_f64(o, self.speed_scaling);
        put_f64(o, self.target_speed_fraction_limit);
        if let Some(b) = self.reserved {
            o.push(b);
        }
    }
}
