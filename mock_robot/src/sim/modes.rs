//! Robot mode, safety mode and program state with the controller's wire numbers
//! (URCL `ur/datatypes.h`), and the status bit words RTDE reports.

/// Robot mode (RTDE `robot_mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RobotMode {
    /// 3: arm power off.
    PowerOff,
    /// 5: powered, brakes engaged.
    Idle,
    /// 7: brakes released, ready to move.
    Running,
}

impl RobotMode {
    /// The wire number.
    pub fn value(self) -> i32 {
        match self {
            RobotMode::PowerOff => 3,
            RobotMode::Idle => 5,
            RobotMode::Running => 7,
        }
    }

    /// The dashboard word.
    pub fn word(self) -> &'static str {
        match self {
            RobotMode::PowerOff => "POWER_OFF",
            RobotMode::Idle => "IDLE",
            RobotMode::Running => "RUNNING",
        }
    }
}

/// Safety mode (RTDE `safety_mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SafetyMode {
    /// 1.
    Normal,
    /// 3.
    ProtectiveStop,
    /// 7: the robot's emergency stop button.
    RobotEmergencyStop,
}

impl SafetyMode {
    /// The wire number.
    pub fn value(self) -> i32 {
        match self {
            SafetyMode::Normal => 1,
            SafetyMode::ProtectiveStop => 3,
            SafetyMode::RobotEmergencyStop => 7,
        }
    }

    /// The dashboard word.
    pub fn word(self) -> &'static str {
        match self {
            SafetyMode::Normal => "NORMAL",
            SafetyMode::ProtectiveStop => "PROTECTIVE_STOP",
            SafetyMode::RobotEmergencyStop => "ROBOT_EMERGENCY_STOP",
        }
    }

    /// RTDE `safety_status_bits`: bit 0 normal, 2 protective stopped, 6 robot e-stop,
    /// 7 emergency stopped, 10 stopped due to safety.
    pub fn status_bits(self) -> u32 {
        match self {
            SafetyMode::Normal => 1,
            SafetyMode::ProtectiveStop => (1 << 2) | (1 << 10),
            SafetyMode::RobotEmergencyStop => (1 << 6) | (1 << 7) | (1 << 10),
        }
    }
}

/// Program state (dashboard `programState`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ProgramState {
    /// No program running.
    Stopped,
    /// A program runs.
    Playing,
    /// A program is paused.
    Paused,
}

impl ProgramState {
    /// The dashboard word.
    pub fn word(self) -> &'static str {
        match self {
            ProgramState::Stopped => "STOPPED",
            ProgramState::Playing => "PLAYING",
            ProgramState::Paused => "PAUSED",
        }
    }

    /// RTDE `runtime_state`: 1 STOPPED, 2 PLAYING, 4 PAUSED.
    pub fn runtime_state(self) -> u32 {
        match self {
            ProgramState::Stopped => 1,
            ProgramState::Playing => 2,
            ProgramState::Paused => 4,
        }
    }
}
