//! The dashboard server (29999): the welcome line, then one reply line per command line, with
//! the controller's texts from the rtde crate. Commands drive the power / brake / safety state
//! machine of the simulated controller.

use std::sync::Arc;
use std::time::Duration;

use hp_arm::RobotModel;
use hp_rtde::dashboard::{DashboardCommand, DashboardReply, PolyscopeVersion, DASHBOARD_WELCOME};
use tokio::io::{AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

use crate::server::{next_line, NextLine, Shared, Shutdown};
use crate::sim::Controller;

/// The longest command line accepted; a longer one closes the connection.
const MAX_LINE: u64 = 4096;

/// The serial number the mock reports (UR serials start with the year).
pub const SERIAL_NUMBER: &str = "2026550001";

/// The PolyScope version line of a model.
pub fn polyscope_version(model: RobotModel) -> PolyscopeVersion {
    let v = crate::server::urcontrol_version(model);
    PolyscopeVersion::new(v.major, v.minor, v.bugfix, v.build, "Dec 12 2026")
}

/// The reply line to one command line (without newline), and whether to close afterwards.
pub fn answer(c: &mut Controller, model: RobotModel, line: &str) -> (String, bool) {
    let Some(cmd) = DashboardCommand::from_line(line) else {
        // Commands outside the rtde crate's set that clients commonly send.
        return match line.trim() {
            "quit" => ("Disconnected".into(), true),
            "get robot model" => (
                match model {
                    RobotModel::Ur3 | RobotModel::Ur3e => "UR3".into(),
                },
                false,
            ),
            "running" => (
                format!(
                    "Program running: {}",
                    c.program_state() == crate::sim::modes::ProgramState::Playing
                ),
                false,
            ),
            other => (
                DashboardReply::NotUnderstood(other.to_string()).to_line(),
                false,
            ),
        };
    };
    use DashboardCommand as C;
    let failed = |cmd| DashboardReply::Failed(cmd);
    let reply = match cmd {
        C::PowerOn => match c.power_on() {
            Ok(()) => DashboardReply::PoweringOn,
            Err(_) => failed(cmd),
        },
        C::PowerOff => {
            c.power_off();
            DashboardReply::PoweringOff
        }
        C::BrakeRelease => match c.brake_release() {
            Ok(()) => DashboardReply::BrakeReleasing,
            Err(_) => failed(cmd),
        },
        C::Play => match c.play() {
            Ok(()) => DashboardReply::StartingProgram,
            Err(_) => failed(cmd),
        },
        C::Stop => match c.stop_program() {
            Ok(()) => DashboardReply::Stopped,
            Err(_) => failed(cmd),
        },
        C::Pause => match c.pause() {
            Ok(()) => DashboardReply::PausingProgram,
            Err(_) => failed(cmd),
        },
        C::RobotMode => DashboardReply::RobotMode(c.robot_mode()),
        C::SafetyStatus => DashboardReply::SafetyStatus(c.safety_mode()),
        C::SafetyMode => DashboardReply::SafetyMode(c.safety_mode()),
        C::ProgramState => DashboardReply::ProgramState {
            state: c.program_state(),
            program: c.program_name().to_string(),
        },
        C::UnlockProtectiveStop => {
            // Without a protective stop the controller answers the same and does nothing.
            let _ = c.unlock_protective_stop();
            DashboardReply::ProtectiveStopReleasing
        }
        C::CloseSafetyPopup => DashboardReply::ClosingSafetyPopup,
        C::IsInRemoteControl => DashboardReply::RemoteControl(c.remote_control()),
        C::PolyscopeVersion => DashboardReply::PolyscopeVersion(polyscope_version(model)),
        C::GetSerialNumber => DashboardReply::SerialNumber(SERIAL_NUMBER.into()),
    };
    (reply.to_line(), false)
}

/// Serves one dashboard connection.
pub(crate) async fn serve(stream: TcpStream, shared: Arc<Shared>, mut shutdown: Shutdown) {
    let (rd, mut wr) = stream.into_split();
    let mut rd = BufReader::new(rd);
    if wr
        .write_all(format!("{DASHBOARD_WELCOME}\n").as_bytes())
        .await
        .is_err()
    {
        return;
    }
    let mut line = Vec::new();
    loop {
        let text = match next_line(&mut rd, &mut line, MAX_LINE, &mut shutdown).await {
            NextLine::Line(text) => text,
            NextLine::Closed => break,
            NextLine::TooLong => {
                tracing::warn!("dashboard line too long or unterminated; closing");
                break;
            }
        };
        let (reply, close) = shared.command(|c| answer(c, shared.model, &text));
        let reply = format!("{reply}\n");
        let write = wr.write_all(reply.as_bytes());
        match tokio::time::timeout(Duration::from_secs(5), write).await {
            Ok(Ok(())) => {}
            _ => break,
        }
        if close {
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::SimConfig;

    #[test]
    fn power_brake_and_protective_stop_dialogue() {
        let mut config = SimConfig::new(RobotModel::Ur3e);
        config.start_running = false;
        let mut c = Controller::new(&config).unwrap();
        let mut ask = |l: &str| answer(&mut c, RobotModel::Ur3e, l).0;
        assert_eq!(ask("robotmode\n"), "Robotmode: POWER_OFF");
        assert_eq!(ask("power on\n"), "Powering on");
        assert_eq!(ask("robotmode"), "Robotmode: IDLE");
        assert_eq!(ask("brake release\n"), "Brake releasing");
        assert_eq!(ask("robotmode\r\n"), "Robotmode: RUNNING");
        assert_eq!(ask("safetystatus\n"), "Safetystatus: NORMAL");
        assert_eq!(ask("unlock protective stop\n"), "Protective stop releasing");
        assert_eq!(ask("safetystatus\n"), "Safetystatus: NORMAL");
        assert_eq!(ask("programState\n"), "STOPPED");
        assert_eq!(ask("stop\n"), "Failed to execute: stop");
        assert_eq!(ask("is in remote control\n"), "true");
        assert!(ask("PolyscopeVersion\n").starts_with("URSoftware 5.11.1.108318"));
        assert_eq!(ask("get serial number\n"), SERIAL_NUMBER);
        assert_eq!(ask("fly\n"), "could not understand: 'fly'");
        c.protective_stop("test");
        let mut ask = |l: &str| answer(&mut c, RobotModel::Ur3e, l).0;
        assert_eq!(ask("safetymode\n"), "Safetymode: PROTECTIVE_STOP");
        assert_eq!(ask("unlock protective stop\n"), "Protective stop releasing");
        // Releasing takes a few hundred milliseconds of controller time.
        assert_eq!(ask("safetymode\n"), "Safetymode: PROTECTIVE_STOP");
        for _ in 0..(crate::sim::UNLOCK_RELEASE_S / c.period_s()) as usize + 1 {
            c.step();
        }
        let mut ask = |l: &str| answer(&mut c, RobotModel::Ur3e, l).0;
        assert_eq!(ask("safetymode\n"), "Safetymode: NORMAL");
        assert!(answer(&mut c, RobotModel::Ur3e, "quit\n").1);
    }

    #[test]
    fn replies_parse_with_the_client_parser() {
        let mut c = Controller::new(&SimConfig::new(RobotModel::Ur3)).unwrap();
        for cmd in DashboardCommand::ALL {
            let (line, _) = answer(&mut c, RobotModel::Ur3, &cmd.to_line());
            assert!(DashboardReply::parse(cmd, &line).is_ok(), "{cmd}: {line}");
        }
    }
}
