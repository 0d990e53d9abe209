//! Robot mode, safety mode and program state (the rtde crate's types, shared by the three
//! protocols), and the status words RTDE derives from them.

pub use hp_rtde::modes::{ProgramState, RobotMode, SafetyMode};

/// RTDE `safety_status_bits`: bit 0 normal, 2 protective stopped, 6 robot e-stop,
/// 7 emergency stopped, 10 stopped due to safety.
pub fn safety_status_bits(mode: SafetyMode) -> u32 {
    match mode {
        SafetyMode::Normal => 1,
        SafetyMode::ProtectiveStop => (1 << 2) | (1 << 10),
        SafetyMode::RobotEmergencyStop => (1 << 6) | (1 << 7) | (1 << 10),
        _ => 1 << 10,
    }
}

/// RTDE `runtime_state`: 1 STOPPED, 2 PLAYING, 4 PAUSED.
pub fn runtime_state(state: ProgramState) -> u32 {
    match state {
        ProgramState::Playing => 2,
        ProgramState::Paused => 4,
        _ => 1,
    }
}
