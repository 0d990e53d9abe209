//! ROBOT_STATE sub-package 1, JOINT_DATA: six joints of 41 bytes each (URCL `joint_data.cpp`).
//!
//! # Format (per joint)
//! ```text
//! f64 q_actual | f64 q_target | f64 qd_actual | f32 current | f32 voltage
//! | f32 motor_temperature | f32 micro_temperature (obsolete) | u8 joint_mode
//! ```

use crate::error::Result;
use crate::wire::{put_f32, put_f64, Reader};

/// One joint's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointState {
    /// Actual position (rad).
    pub q_actual: f64,
    /// Target position (rad).
    pub q_target: f64,
    /// Actual speed (rad/s).
    pub qd_actual: f64,
    /// Current (A).
    pub current: f32,
    /// Voltage (V).
    pub voltage: f32,
    /// Motor temperature (°C).
    pub motor_temperature: f32,
    /// Micro-controller temperature (obsolete field, °C).
    pub micro_temperature: f32,
    /// Joint mode (253 = running).
    pub joint_mode: u8,
}

/// The six joints.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointData {
    /// Base to wrist 3.
    pub joints: [JointState; 6],
}

impl JointData {
    /// The actual joint positions (rad).
    pub fn q_actual(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.joints[i].q_actual)
    }

    pub(crate) fn decode(r: &mut Reader<'_>) -> Result<Self> {
        const W: &str = "JOINT_DATA";
        let mut joints = [JointState::default(); 6];
        for j in &mut joints {
            *j = JointState {
                q_actual: r.f64(W)?,
                q_target: r.f64(W)?,
                qd_actual: r.f64(W)?,
                current: r.f32(W)?,
                voltage: r.f32(W)?,
                motor_temperature: r.f32(W)?,
                micro_temperature: r.f32(W)?,
                joint_mode: r.u8(W)?,
            };
        }
        Ok(Self { joints })
    }

    pub(crate) fn encode(&self, o: &mut Vec<u8>) {
        for j in &self.joints {
            put_f64(o, j.q_actual);
            put_f64(o, j.q_target);
            put_f64(o, j.qd_actual);
            put_f32(o, j.current);
            put_f32(o, j.voltage);
            put_f32(o, j.motor_temperature);
            put_f32(o, j.micro_temperature);
            o.push(j.joint_mode);
        }
    }
}
