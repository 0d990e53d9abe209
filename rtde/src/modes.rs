//! Controller modes shared by RTDE (`robot_mode`, `safety_mode`), the primary interface
//! (ROBOT_MODE_DATA) and the dashboard (`robotmode`, `safetystatus`).
//!
//! Numbers from URCL `ur/datatypes.h`; words as the dashboard server prints them.

macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident : $repr:ty { $($(#[$vm:meta])* $v:ident = $n:expr, $word:expr;)* }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vm])* $v,)*
            /// A value this crate does not know, kept as received.
            Unknown($repr),
        }

        impl $name {
            /// From the wire number.
            pub fn from_value(v: $repr) -> Self {
                match v {
                    $($n => Self::$v,)*
                    v => Self::Unknown(v),
                }
            }

            /// The wire number.
            pub fn value(self) -> $repr {
                match self {
                    $(Self::$v => $n,)*
                    Self::Unknown(v) => v,
                }
            }

            /// The word the dashboard server uses; `None` for unknown values.
            pub fn word(self) -> Option<&'static str> {
                match self {
                    $(Self::$v => Some($word),)*
                    Self::Unknown(_) => None,
                }
            }

            /// From the dashboard word.
            pub fn from_word(w: &str) -> Option<Self> {
                match w {
                    $($word => Some(Self::$v),)*
                    _ => None,
                }
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                match self.word() {
                    Some(w) => f.write_str(w),
                    None => write!(f, "{}", self.value()),
                }
            }
        }
    };
}

wire_enum! {
    /// Robot mode (RTDE `robot_mode`, dashboard `robotmode`).
    RobotMode: i32 {
        /// -1.
        NoController = -1, "NO_CONTROLLER";
        /// 0.
        Disconnected = 0, "DISCONNECTED";
        /// 1.
        ConfirmSafety = 1, "CONFIRM_SAFETY";
        /// 2.
        Booting = 2, "BOOTING";
        /// 3.
        PowerOff = 3, "POWER_OFF";
        /// 4.
        PowerOn = 4, "POWER_ON";
        /// 5.
        Idle = 5, "IDLE";
        /// 6.
        Backdrive = 6, "BACKDRIVE";
        /// 7: brakes released, ready to move.
        Running = 7, "RUNNING";
        /// 8.
        UpdatingFirmware = 8, "UPDATING_FIRMWARE";
    }
}

wire_enum! {
    /// Safety mode (RTDE `safety_mode`, dashboard `safetymode` / `safetystatus`).
    SafetyMode: i32 {
        /// 1: the only mode in which hpreach moves the arm.
        Normal = 1, "NORMAL";
        /// 2.
        Reduced = 2, "REDUCED";
        /// 3.
        ProtectiveStop = 3, "PROTECTIVE_STOP";
        /// 4.
        Recovery = 4, "RECOVERY";
        /// 5.
        SafeguardStop = 5, "SAFEGUARD_STOP";
        /// 6.
        SystemEmergencyStop = 6, "SYSTEM_EMERGENCY_STOP";
        /// 7.
        RobotEmergencyStop = 7, "ROBOT_EMERGENCY_STOP";
        /// 8.
        Violation = 8, "VIOLATION";
        /// 9.
        Fault = 9, "FAULT";
        /// 10.
        ValidateJointId = 10, "VALIDATE_JOINT_ID";
        /// 11.
        Undefined = 11, "UNDEFINED_SAFETY_MODE";
        /// 12.
        AutomaticModeSafeguardStop = 12, "AUTOMATIC_MODE_SAFEGUARD_STOP";
        /// 13.
        SystemThreePositionEnablingStop = 13, "SYSTEM_THREE_POSITION_ENABLING_STOP";
    }
}

wire_enum! {
    /// Program runtime state (RTDE `runtime_state`).
    RuntimeState: i32 {
        /// 0.
        Stopping = 0, "STOPPING";
        /// 1: no program running.
        Stopped = 1, "STOPPED";
        /// 2.
        Playing = 2, "PLAYING";
        /// 3.
        Pausing = 3, "PAUSING";
        /// 4.
        Paused = 4, "PAUSED";
        /// 5.
        Resuming = 5, "RESUMING";
    }
}

wire_enum! {
    /// Program state as the dashboard's `programState` reports it.
    ProgramState: i32 {
        /// No program running.
        Stopped = 0, "STOPPED";
        /// A program is running.
        Playing = 1, "PLAYING";
        /// A program is paused.
        Paused = 2, "PAUSED";
    }
}

impl RobotMode {
    /// What the mode means, in words for the operator (the word and number stay in
    /// [`RobotMode::word`] and [`RobotMode::value`]).
    pub fn describe(self) -> String {
        match self {
            Self::NoController => "no controller: the control box is not running".into(),
            Self::Disconnected => "disconnected: the controller does not reach the arm".into(),
            Self::ConfirmSafety => {
                "waiting for the safety configuration to be confirmed on the pendant".into()
            }
            Self::Booting => "booting: the arm is powering up".into(),
            Self::PowerOff => "powered off: the arm has no power and its brakes hold".into(),
            Self::PowerOn => "powering on".into(),
            Self::Idle => "powered on with the brakes engaged".into(),
            Self::Backdrive => {
                "backdrive: the brakes are released for moving the arm by hand".into()
            }
            Self::Running => "running: powered, brakes released, ready to move".into(),
            Self::UpdatingFirmware => "updating the joint firmware".into(),
            Self::Unknown(v) => format!("robot mode {v}, unknown to hpreach"),
        }
    }
}

impl SafetyMode {
    /// What the mode means, in words for the operator: what stopped the arm, if anything.
    pub fn describe(self) -> String {
        match self {
            Self::Normal => "normal: no stop is active".into(),
            Self::Reduced => "reduced: the safety system limits speed and force".into(),
            Self::ProtectiveStop => "protective stop: the arm stopped itself (a collision, a \
                 joint or tool limit, or a stop from a program) and refuses programs until \
                 the stop is unlocked"
                .into(),
            Self::Recovery => "recovery: a joint is outside its safety limits; move it back \
                 by hand on the pendant"
                .into(),
            Self::SafeguardStop => "safeguard stop: a safeguard input (a door, a light \
                 curtain) is open"
                .into(),
            Self::SystemEmergencyStop => {
                "system emergency stop: an emergency stop of the cell is pressed".into()
            }
            Self::RobotEmergencyStop => {
                "robot emergency stop: the emergency stop button on the pendant is pressed".into()
            }
            Self::Violation => "safety violation: the safety system found an inconsistency \
                 and stopped the arm"
                .into(),
            Self::Fault => "safety fault: the safety system stopped the arm on a fault".into(),
            Self::ValidateJointId => "validating the joint ids".into(),
            Self::Undefined => "undefined safety mode".into(),
            Self::AutomaticModeSafeguardStop => {
                "automatic-mode safeguard stop: a safeguard input of automatic mode is open".into()
            }
            Self::SystemThreePositionEnablingStop => {
                "three-position enabling stop: the enabling device is not held".into()
            }
            Self::Unknown(v) => format!("safety mode {v}, unknown to hpreach"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_and_words_round_trip() {
        for v in -2..15 {
            let m = RobotMode::from_value(v);
            assert_eq!(m.value(), v);
            if let Some(w) = m.word() {
                assert_eq!(RobotMode::from_word(w), Some(m));
            }
            let s = SafetyMode::from_value(v);
            assert_eq!(s.value(), v);
        }
        assert_eq!(RobotMode::from_value(7), RobotMode::Running);
        assert_eq!(SafetyMode::from_value(3).to_string(), "PROTECTIVE_STOP");
        assert_eq!(RobotMode::Unknown(42).to_string(), "42");
        assert_eq!(RuntimeState::from_value(2), RuntimeState::Playing);
        assert_eq!(RuntimeState::from_value(6), RuntimeState::Unknown(6));
    }

    #[test]
    fn every_mode_has_words_that_are_not_its_number() {
        for v in -2..15 {
            let r = RobotMode::from_value(v).describe();
            let s = SafetyMode::from_value(v).describe();
            assert!(r.len() > 8 && s.len() > 8, "{v}: {r} / {s}");
        }
        assert!(SafetyMode::ProtectiveStop.describe().contains("unlocked"));
        assert!(SafetyMode::RobotEmergencyStop
            .describe()
            .contains("pendant"));
    }
}
