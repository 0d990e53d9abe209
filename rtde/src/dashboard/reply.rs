//! Dashboard replies: the exact text lines a CB3 / e-Series dashboard server answers, parsed
//! into types and produced from them (the mock answers with [`DashboardReply::to_line`]).
//!
//! Texts: UR dashboard server manual; `Stopped` / `Starting program` / `URSoftware ...` / `20...`
//! as URCL's `dashboard_client_implementation_g5.cpp` expects them.

use super::command::DashboardCommand;
use crate::error::{Error, Result};
use crate::modes::{ProgramState, RobotMode, SafetyMode};

/// The line a dashboard server sends when a client connects.
pub const DASHBOARD_WELCOME: &str = "Connected: Universal Robots Dashboard Server";

/// The dashboard port.
pub const DASHBOARD_PORT: u16 = 29999;

const UNLOCK_TOO_EARLY: &str = "Cannot unlock protective stop until 5s after occurrence. Always inspect cause of protective stop before unlocking";

/// The PolyScope version line, e.g. `URSoftware 5.11.1.108318 (Aug 25 2021)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PolyscopeVersion {
    /// Major.
    pub major: u32,
    /// Minor.
    pub minor: u32,
    /// Bugfix.
    pub bugfix: u32,
    /// Build.
    pub build: u32,
    /// The whole line as received.
    pub text: String,
}

impl PolyscopeVersion {
    /// The line a controller of this version prints.
    pub fn new(major: u32, minor: u32, bugfix: u32, build: u32, date: &str) -> Self {
        Self {
            major,
            minor,
            bugfix,
            build,
            text: format!("URSoftware {major}.{minor}.{bugfix}.{build} ({date})"),
        }
    }

    fn parse(line: &str) -> Option<Self> {
        let rest = line.strip_prefix("URSoftware ")?;
        let num = rest.split_whitespace().next()?;
        let parts: Vec<u32> = num
            .split('.')
            .map(|p| p.parse().ok())
            .collect::<Option<_>>()?;
        match parts[..] {
            [major, minor, bugfix, build] => Some(Self {
                major,
                minor,
                bugfix,
                build,
                text: line.to_string(),
            }),
            _ => None,
        }
    }
}

/// A parsed dashboard reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DashboardReply {
    /// `Powering on`.
    PoweringOn,
    /// `Powering off`.
    PoweringOff,
    /// `Brake releasing`.
    BrakeReleasing,
    /// `Starting program`.
    StartingProgram,
    /// `Stopped`.
    Stopped,
    /// `Pausing program`.
    PausingProgram,
    /// `Protective stop releasing`.
    ProtectiveStopReleasing,
    /// `closing safety popup`.
    ClosingSafetyPopup,
    /// `Failed to execute: <command>` (play, stop, pause).
    Failed(DashboardCommand),
    /// `Cannot unlock protective stop until 5s after occurrence. ...`.
    UnlockTooEarly,
    /// `Robotmode: RUNNING`.
    RobotMode(RobotMode),
    /// `Safetymode: NORMAL`.
    SafetyMode(SafetyMode),
    /// `Safetystatus: NORMAL`.
    SafetyStatus(SafetyMode),
    /// `PLAYING my_program.urp` (state, then the loaded program's name).
    ProgramState {
        /// The state.
        state: ProgramState,
        /// The loaded program (may be empty).
        program: String,
    },
    /// `true` / `false`.
    RemoteControl(bool),
    /// `URSoftware 5.11.1.108318 (Aug 25 2021)`.
    PolyscopeVersion(PolyscopeVersion),
    /// The serial number, e.g. `20185500001`.
    SerialNumber(String),
    /// `could not understand: '<line>'`.
    NotUnderstood(String),
}

impl DashboardReply {
    /// The exact line a controller sends (without newline).
    pub fn to_line(&self) -> String {
        match self {
            Self::PoweringOn => "Powering on".into(),
            Self::PoweringOff => "Powering off".into(),
            Self::BrakeReleasing => "Brake releasing".into(),
            Self::StartingProgram => "Starting program".into(),
            Self::Stopped => "Stopped".into(),
            Self::PausingProgram => "Pausing program".into(),
            Self::ProtectiveStopReleasing => "Protective stop releasing".into(),
            Self::ClosingSafetyPopup => "closing safety popup".into(),
            Self::Failed(c) => format!("Failed to execute: {}", c.as_str()),
            Self::UnlockTooEarly => UNLOCK_TOO_EARLY.into(),
            Self::RobotMode(m) => format!("Robotmode: {m}"),
            Self::SafetyMode(m) => format!("Safetymode: {m}"),
            Self::SafetyStatus(m) => format!("Safetystatus: {m}"),
            Self::ProgramState { state, program } if program.is_empty() => state.to_string(),
            Self::ProgramState { state, program } => format!("{state} {program}"),
            Self::RemoteControl(b) => b.to_string(),
            Self::PolyscopeVersion(v) => v.text.clone(),
            Self::SerialNumber(s) => s.clone(),
            Self::NotUnderstood(l) => format!("could not understand: '{l}'"),
        }
    }

    /// True for replies that mean the command did not do what was asked.
    pub fn is_failure(&self) -> bool {
        matches!(
            self,
            Self::Failed(_) | Self::UnlockTooEarly | Self::NotUnderstood(_)
        )
    }

    /// Parses the reply line to `command`; anything unexpected is an error that quotes it.
    pub fn parse(command: DashboardCommand, line: &str) -> Result<Self> {
        use DashboardCommand as C;
        let l = line.trim_end_matches(['\r', '\n']).trim();
        if let Some(rest) = l.strip_prefix("could not understand: ") {
            return Ok(Self::NotUnderstood(
                rest.trim_start_matches('\'')
                    .trim_end_matches('\'')
                    .to_string(),
            ));
        }
        let failed = format!("Failed to execute: {}", command.as_str());
        let parsed = match command {
            C::PowerOn => (l == "Powering on").then_some(Self::PoweringOn),
            C::PowerOff => (l == "Powering off").then_some(Self::PoweringOff),
            C::BrakeRelease => (l == "Brake releasing").then_some(Self::BrakeReleasing),
            C::Play | C::Stop | C::Pause if l == failed => Some(Self::Failed(command)),
            C::Play => (l == "Starting program").then_some(Self::StartingProgram),
            C::Stop => (l == "Stopped").then_some(Self::Stopped),
            C::Pause => (l == "Pausing program").then_some(Self::PausingProgram),
            C::UnlockProtectiveStop if l == "Protective stop releasing" => {
                Some(Self::ProtectiveStopReleasing)
            }
            C::UnlockProtectiveStop => l
                .starts_with("Cannot unlock protective stop")
                .then_some(Self::UnlockTooEarly),
            C::CloseSafetyPopup => l
                .eq_ignore_ascii_case("closing safety popup")
                .then_some(Self::ClosingSafetyPopup),
            C::RobotMode => l
                .strip_prefix("Robotmode: ")
                .and_then(|w| RobotMode::from_word(w.trim()))
                .map(Self::RobotMode),
            C::SafetyMode => l
                .strip_prefix("Safetymode: ")
                .and_then(|w| SafetyMode::from_word(w.trim()))
                .map(Self::SafetyMode),
            C::SafetyStatus => l
                .strip_prefix("Safetystatus: ")
                .and_then(|w| SafetyMode::from_word(w.trim()))
                .map(Self::SafetyStatus),
            C::ProgramState => {
                let (word, program) = l.split_once(' ').unwrap_or((l, ""));
                ProgramState::from_word(word).map(|state| Self::ProgramState {
                    state,
                    program: program.trim().to_string(),
                })
            }
            C::IsInRemoteControl => match l {
                "true" => Some(Self::RemoteControl(true)),
                "false" => Some(Self::RemoteControl(false)),
                _ => None,
            },
            C::PolyscopeVersion => PolyscopeVersion::parse(l).map(Self::PolyscopeVersion),
            C::GetSerialNumber => (!l.is_empty() && l.bytes().all(|b| b.is_ascii_digit()))
                .then(|| Self::SerialNumber(l.to_string())),
        };
        parsed.ok_or_else(|| Error::UnexpectedReply {
            command: command.as_str().to_string(),
            reply: l.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_reply_texts() {
        use DashboardCommand as C;
        let cases = [
            (C::PowerOn, "Powering on"),
            (C::PowerOff, "Powering off"),
            (C::BrakeRelease, "Brake releasing"),
            (C::Play, "Starting program"),
            (C::Play, "Failed to execute: play"),
            (C::Stop, "Stopped"),
            (C::Stop, "Failed to execute: stop"),
            (C::Pause, "Pausing program"),
            (C::Pause, "Failed to execute: pause"),
            (C::RobotMode, "Robotmode: RUNNING"),
            (C::RobotMode, "Robotmode: POWER_OFF"),
            (C::SafetyMode, "Safetymode: NORMAL"),
            (C::SafetyStatus, "Safetystatus: PROTECTIVE_STOP"),
            (C::ProgramState, "PLAYING hpreach.urp"),
            (C::ProgramState, "STOPPED"),
            (C::UnlockProtectiveStop, "Protective stop releasing"),
            (C::UnlockProtectiveStop, UNLOCK_TOO_EARLY),
            (C::CloseSafetyPopup, "closing safety popup"),
            (C::IsInRemoteControl, "true"),
            (C::IsInRemoteControl, "false"),
            (
                C::PolyscopeVersion,
                "URSoftware 5.11.1.108318 (Aug 25 2021)",
            ),
            (C::GetSerialNumber, "20185500001"),
            (
                C::IsInRemoteControl,
                "could not understand: 'is in remote control'",
            ),
        ];
        for (cmd, line) in cases {
            let r = DashboardReply::parse(cmd, &format!("{line}\n")).unwrap();
            assert_eq!(r.to_line(), line, "{cmd}");
        }
        let v = DashboardReply::parse(
            C::PolyscopeVersion,
            "URSoftware 3.15.7.106331 (Jan 01 2022)",
        )
        .unwrap();
        assert!(matches!(
            v,
            DashboardReply::PolyscopeVersion(PolyscopeVersion {
                major: 3,
                minor: 15,
                bugfix: 7,
                build: 106331,
                ..
            })
        ));
        assert_eq!(
            PolyscopeVersion::new(5, 11, 1, 108318, "Aug 25 2021").text,
            "URSoftware 5.11.1.108318 (Aug 25 2021)"
        );
    }

    #[test]
    fn unexpected_reply_is_quoted() {
        let err = DashboardReply::parse(DashboardCommand::Stop, "Starting program").unwrap_err();
        assert_eq!(
            err.to_string(),
            "unexpected dashboard reply to \"stop\": \"Starting program\""
        );
        assert!(DashboardReply::parse(DashboardCommand::RobotMode, "Robotmode: FLYING").is_err());
        assert!(DashboardReply::parse(DashboardCommand::GetSerialNumber, "").is_err());
    }

    #[test]
    fn commands_as_lines_and_from_users() {
        for c in DashboardCommand::ALL {
            assert_eq!(DashboardCommand::from_line(&c.to_line()), Some(c));
            assert_eq!(DashboardCommand::from_user(c.as_str()).unwrap(), c);
        }
        assert_eq!(
            DashboardCommand::from_user("power-on").unwrap(),
            DashboardCommand::PowerOn
        );
        assert_eq!(
            DashboardCommand::from_user("programstate").unwrap(),
            DashboardCommand::ProgramState
        );
        assert!(DashboardCommand::from_user("explode").is_err());
        assert_eq!(DashboardCommand::from_line("Play"), None);
    }
}
