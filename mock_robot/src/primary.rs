//! The primary (30001) and secondary (30002) interfaces, on the rtde crate's codec.
//!
//! On connect: the VERSION message. Then ROBOT_STATE at 10 Hz (ROBOT_MODE_DATA, JOINT_DATA and
//! KINEMATICS_INFO with the mock's true DH: its "factory calibration"). The primary interface
//! also forwards robot messages (KEY PROGRAM_XXX_STARTED / STOPPED, RUNTIME_EXCEPTION,
//! ERROR_CODE, TEXT); the secondary sends state and VERSION only, as a controller does. Both
//! accept URScript as text: a `def`/`sec` block from its column-0 header to its column-0
//! `end`, or any other non-empty line as a one-line program.

use std::sync::Arc;
use std::time::Duration;

use hp_arm::RobotModel;
use hp_rtde::modes::RobotMode;
use hp_rtde::primary::{
    ErrorCodeMessage, JointData, JointState, KeyMessage, KinematicsInfo, PrimaryPackage,
    ReportLevel, RobotMessage, RobotMessageBody, RobotModeData, RobotState,
    RuntimeExceptionMessage, SubPackage, VersionMessage,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::broadcast::error::RecvError;

use crate::server::{Shared, Shutdown};
use crate::sim::modes::{ProgramState, SafetyMode};
use crate::sim::{self, Event, Snapshot};

/// Which of the two interfaces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interface {
    /// 30001: state, messages, scripts.
    Primary,
    /// 30002: state and VERSION only, scripts.
    Secondary,
}

/// The longest script line accepted (bytes); a longer one closes the connection.
pub const MAX_LINE: usize = 64 * 1024;
/// The largest program accepted (bytes).
pub const MAX_PROGRAM: usize = 1 << 20;

/// Splits a byte stream into programs, as a controller reads its script socket.
#[derive(Debug, Default)]
pub struct ScriptFramer {
    line: Vec<u8>,
    program: Option<String>,
}

/// Why a script stream was closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FramingError {
    /// A line longer than [`MAX_LINE`].
    LineTooLong,
    /// A program longer than [`MAX_PROGRAM`].
    ProgramTooLong,
}

impl ScriptFramer {
    /// Feeds bytes; complete programs are pushed to `programs`.
    pub fn feed(&mut self, bytes: &[u8], programs: &mut Vec<String>) -> Result<(), FramingError> {
        for &b in bytes {
            if b == b'\n' {
                let line = String::from_utf8_lossy(&self.line).into_owned();
                self.line.clear();
                self.take_line(line.trim_end_matches('\r'), programs)?;
            } else {
                if self.line.len() >= MAX_LINE {
                    return Err(FramingError::LineTooLong);
                }
                self.line.push(b);
            }
        }
        Ok(())
    }

    fn take_line(&mut self, line: &str, programs: &mut Vec<String>) -> Result<(), FramingError> {
        match self.program.as_mut() {
            Some(p) => {
                if p.len() + line.len() > MAX_PROGRAM {
                    self.program = None;
                    return Err(FramingError::ProgramTooLong);
                }
                p.push_str(line);
                p.push('\n');
                let first = line.split('#').next().unwrap_or("").trim_end();
                if first == "end" {
                    if let Some(done) = self.program.take() {
                        programs.push(done);
                    }
                }
            }
            None => {
                let t = line.trim();
                if t.is_empty() || t.starts_with('#') {
                    return Ok(());
                }
                if line.starts_with("def ") || line.starts_with("sec ") {
                    self.program = Some(format!("{line}\n"));
                } else {
                    programs.push(format!("{line}\n"));
                }
            }
        }
        Ok(())
    }
}

/// The script side of a connection on an interface that accepts URScript (primary,
/// secondary, realtime): what is read is framed into programs, each submitted to the
/// controller.
pub(crate) struct ScriptInput {
    framer: ScriptFramer,
    /// The buffer each read fills.
    pub(crate) chunk: Vec<u8>,
    programs: Vec<String>,
    interface: &'static str,
}

impl ScriptInput {
    /// The script input of `interface` (its name in the logs).
    pub(crate) fn new(interface: &'static str) -> Self {
        Self {
            framer: ScriptFramer::default(),
            chunk: vec![0u8; 8192],
            programs: Vec::new(),
            interface,
        }
    }

    /// Takes the result of one read into [`ScriptInput::chunk`] and submits the programs it
    /// completes. `false` when the connection is to be closed: the peer went away, or sent a
    /// line or a program too long.
    pub(crate) fn take(&mut self, read: std::io::Result<usize>, shared: &Shared) -> bool {
        let n = match read {
            Ok(0) | Err(_) => return false,
            Ok(n) => n,
        };
        if let Err(e) = self.framer.feed(&self.chunk[..n], &mut self.programs) {
            tracing::warn!(interface = self.interface, ?e, "closing script connection");
            return false;
        }
        for p in self.programs.drain(..) {
            tracing::info!(
                interface = self.interface,
                bytes = p.len(),
                "script received"
            );
            shared.command(|c| c.submit_script(&p));
        }
        true
    }
}

fn version_message(model: RobotModel) -> PrimaryPackage {
    let v = crate::server::urcontrol_version(model);
    PrimaryPackage::RobotMessage(RobotMessage::new(RobotMessageBody::Version(
        VersionMessage {
            project_name: "URControl".into(),
            major: v.major as u8,
            minor: v.minor as u8,
            bugfix: v.bugfix as i32,
            build: v.build as i32,
            build_date: "12-12-2026, 12:00:00".into(),
        },
    )))
}

fn robot_state(s: &Snapshot, kinematics: &KinematicsInfo) -> PrimaryPackage {
    let mode = RobotModeData {
        timestamp: (s.timestamp * 1e6) as u64,
        real_robot_connected: true,
        real_robot_enabled: true,
        robot_power_on: s.robot_mode != RobotMode::PowerOff,
        emergency_stopped: s.safety_mode == SafetyMode::RobotEmergencyStop,
        protective_stopped: s.safety_mode == SafetyMode::ProtectiveStop,
        program_running: s.program_state == ProgramState::Playing,
        program_paused: s.program_state == ProgramState::Paused,
        robot_mode: s.robot_mode,
        control_mode: 0,
        target_speed_fraction: s.io.speed_slider_fraction,
        speed_scaling: 1.0,
        target_speed_fraction_limit: 1.0,
        reserved: None,
    };
    let jm = s.joint_mode();
    let joints = std::array::from_fn(|i| JointState {
        q_actual: s.actual_q[i],
        q_target: s.target_q[i],
        qd_actual: s.actual_qd[i],
        current: 0.0,
        voltage: 47.6,
        motor_temperature: 31.0,
        micro_temperature: 35.0,
        joint_mode: jm[i] as u8,
    });
    PrimaryPackage::RobotState(RobotState {
        sub_packages: vec![
            SubPackage::RobotModeData(mode),
            SubPackage::JointData(JointData { joints }),
            SubPackage::KinematicsInfo(*kinematics),
        ],
    })
}

fn robot_message(e: &Event, timestamp: f64) -> Option<PrimaryPackage> {
    let body = match e {
        Event::ProgramStarted(name) => RobotMessageBody::Key(KeyMessage::program_started(name)),
        Event::ProgramStopped(name) => RobotMessageBody::Key(KeyMessage::program_stopped(name)),
        Event::RuntimeException { line, column, text } => {
            RobotMessageBody::RuntimeException(RuntimeExceptionMessage {
                line: *line,
                column: *column,
                text: text.clone(),
            })
        }
        Event::Text(t) => RobotMessageBody::Text(t.clone()),
        Event::Error {
            code,
            argument,
            level,
            text,
        } => RobotMessageBody::ErrorCode(ErrorCodeMessage {
            code: *code,
            argument: *argument,
            level: match level {
                sim::ReportLevel::Warning => ReportLevel::Warning,
                sim::ReportLevel::Violation => ReportLevel::Violation,
            },
            data_type: 0,
            data: 0,
            text: text.clone(),
        }),
        Event::SafetyMode(_) => return None,
    };
    let mut m = RobotMessage::new(body);
    m.timestamp = (timestamp * 1e6) as u64;
    Some(PrimaryPackage::RobotMessage(m))
}

/// The KINEMATICS_INFO of a controller calibrated to `dh`. A real controller's checksums
/// change when the arm is recalibrated or a joint replaced; the mock's are a hash of each
/// joint's DH row (FNV-1a over the bytes of θ, a, d, α), so that another calibration (another
/// `--seed` or `--calibration-error-mm`) sends other checksums, as a real one would.
pub fn kinematics_info(dh: &hp_arm::DhParams) -> KinematicsInfo {
    let mut k = KinematicsInfo::from_dh(dh);
    for (j, c) in k.checksum.iter_mut().enumerate() {
        let mut h: u32 = 0x811c_9dc5;
        for v in [k.dh_theta[j], k.dh_a[j], k.dh_d[j], k.dh_alpha[j]] {
            for b in v.to_le_bytes() {
                h ^= u32::from(b);
                h = h.wrapping_mul(0x0100_0193);
            }
        }
        *c = h;
    }
    k
}

/// Serves one primary or secondary connection.
pub(crate) async fn serve(
    stream: TcpStream,
    shared: Arc<Shared>,
    mut shutdown: Shutdown,
    interface: Interface,
) {
    let (mut rd, mut wr) = stream.into_split();
    let kinematics = kinematics_info(&shared.controller().true_dh());
    let mut events = shared.events.subscribe();
    let mut out = Vec::with_capacity(2048);
    if version_message(shared.model).encode(&mut out).is_err() || wr.write_all(&out).await.is_err()
    {
        return;
    }
    let mut state_timer = tokio::time::interval(Duration::from_millis(100));
    state_timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut scripts = ScriptInput::new(match interface {
        Interface::Primary => "primary",
        Interface::Secondary => "secondary",
    });
    loop {
        out.clear();
        tokio::select! {
            _ = shutdown.requested() => break,
            n = rd.read(&mut scripts.chunk) => {
                if !scripts.take(n, &shared) {
                    break;
                }
            }
            _ = state_timer.tick() => {
                let s = *shared.state.borrow();
                if let Err(e) = robot_state(&s, &kinematics).encode(&mut out) {
                    tracing::error!(error = %e, "encoding ROBOT_STATE");
                }
            }
            ev = events.recv(), if interface == Interface::Primary => {
                match ev {
                    Ok(e) => {
                        let t = shared.state.borrow().timestamp;
                        if let Some(p) = robot_message(&e, t) {
                            if let Err(e) = p.encode(&mut out) {
                                tracing::error!(error = %e, "encoding a robot message");
                            }
                        }
                    }
                    Err(RecvError::Lagged(n)) => tracing::warn!(n, "primary client missed messages"),
                    Err(RecvError::Closed) => break,
                }
            }
        }
        if !out.is_empty() {
            match tokio::time::timeout(Duration::from_secs(5), wr.write_all(&out)).await {
                Ok(Ok(())) => {}
                _ => break,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(chunks: &[&[u8]]) -> Vec<String> {
        let mut f = ScriptFramer::default();
        let mut out = Vec::new();
        for c in chunks {
            f.feed(c, &mut out).unwrap();
        }
        out
    }

    #[test]
    fn programs_end_at_their_column_zero_end() {
        let p = frame(&[
            b"def a():\n  if True:\n    sync()\n  end\n",
            b"end\n",
            b"movej([0,0,0,0,0,0])\n",
        ]);
        assert_eq!(p.len(), 2);
        assert!(p[0].starts_with("def a():") && p[0].ends_with("end\n"));
        assert_eq!(p[1], "movej([0,0,0,0,0,0])\n");
    }

    #[test]
    fn split_reads_blank_lines_and_crlf() {
        let p = frame(&[b"\r\n# comment\nsec s", b"():\r\n  sync()\r\nen", b"d\r\n"]);
        assert_eq!(p, vec!["sec s():\n  sync()\nend\n".to_string()]);
    }

    #[test]
    fn huge_lines_are_refused() {
        let mut f = ScriptFramer::default();
        let mut out = Vec::new();
        let big = vec![b'x'; MAX_LINE + 1];
        assert_eq!(f.feed(&big, &mut out), Err(FramingError::LineTooLong));
    }
}
