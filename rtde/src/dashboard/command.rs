//! Dashboard commands: one text line each, ending in `\n`.

use crate::error::{Error, Result};

/// The dashboard commands hpreach uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DashboardCommand {
    /// `power on`.
    PowerOn,
    /// `power off`.
    PowerOff,
    /// `brake release`.
    BrakeRelease,
    /// `play`: start the loaded program.
    Play,
    /// `stop`: stop the running program.
    Stop,
    /// `pause`.
    Pause,
    /// `robotmode`.
    RobotMode,
    /// `safetystatus` (e-Series; CB3 only knows `safetymode`).
    SafetyStatus,
    /// `safetymode`.
    SafetyMode,
    /// `programState`.
    ProgramState,
    /// `unlock protective stop`.
    UnlockProtectiveStop,
    /// `close safety popup`.
    CloseSafetyPopup,
    /// `is in remote control` (e-Series 5.6+).
    IsInRemoteControl,
    /// `PolyscopeVersion`.
    PolyscopeVersion,
    /// `get serial number`.
    GetSerialNumber,
}

impl DashboardCommand {
    /// Every command.
    pub const ALL: [DashboardCommand; 15] = [
        Self::PowerOn,
        Self::PowerOff,
        Self::BrakeRelease,
        Self::Play,
        Self::Stop,
        Self::Pause,
        Self::RobotMode,
        Self::SafetyStatus,
        Self::SafetyMode,
        Self::ProgramState,
        Self::UnlockProtectiveStop,
        Self::CloseSafetyPopup,
        Self::IsInRemoteControl,
        Self::PolyscopeVersion,
        Self::GetSerialNumber,
    ];

    /// The command text as the server expects it (no newline).
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::PowerOn => "power on",
            Self::PowerOff => "power off",
            Self::BrakeRelease => "brake release",
            Self::Play => "play",
            Self::Stop => "stop",
            Self::Pause => "pause",
            Self::RobotMode => "robotmode",
            Self::SafetyStatus => "safetystatus",
            Self::SafetyMode => "safetymode",
            Self::ProgramState => "programState",
            Self::UnlockProtectiveStop => "unlock protective stop",
            Self::CloseSafetyPopup => "close safety popup",
            Self::IsInRemoteControl => "is in remote control",
            Self::PolyscopeVersion => "PolyscopeVersion",
            Self::GetSerialNumber => "get serial number",
        }
    }

    /// The line to send, with its newline.
    pub fn to_line(self) -> String {
        format!("{}\n", self.as_str())
    }

    /// Parses a received line exactly (surrounding whitespace and `\r\n` ignored): what a
    /// server does. `None` for anything else.
    pub fn from_line(line: &str) -> Option<Self> {
        let l = line.trim();
        Self::ALL.into_iter().find(|c| c.as_str() == l)
    }

    /// Parses what a person types: case-insensitive, `-`/`_` as spaces
    /// (`power-on`, `robotmode`, `programstate`, `polyscope-version`).
    pub fn from_user(text: &str) -> Result<Self> {
        let norm = |s: &str| -> String {
            s.trim()
                .to_ascii_lowercase()
                .replace(['-', '_'], " ")
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
        };
        let want = norm(text);
        Self::ALL
            .into_iter()
            .find(|c| {
                let n = norm(c.as_str());
                n == want || n.replace(' ', "") == want.replace(' ', "")
            })
            .ok_or_else(|| Error::UnknownCommand(text.to_string()))
    }
}

impl std::fmt::Display for DashboardCommand {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
