//! A URScript sender on the primary interface (30001) that reports what the controller says
//! back: VERSION on connect, KEY PROGRAM_XXX_STARTED / STOPPED, RUNTIME_EXCEPTION (line,
//! column, text), ERROR_CODE (code, level), TEXT. "Send and wait until the program started /
//! ended / failed, with a timeout" is [`PrimaryClient::run_program`].
//!
//! Listen on 30001: the secondary port 30002 sends no error, key or exception messages.

use std::time::{Duration, Instant};

use tokio::io::AsyncWriteExt;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};

use crate::connection::{connect_tcp, with_timeout, PackageReader};
use crate::error::{Error, Result};
use crate::primary::{
    self, JointData, KinematicsInfo, ParseMode, PrimaryPackage, RobotMessageBody, RobotModeData,
    VersionMessage, PROGRAM_STARTED, PROGRAM_STOPPED,
};
use crate::script::{ProgramKind, ScriptText};

/// How long [`PrimaryClient::run_program`] waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitFor {
    /// Until KEY PROGRAM_XXX_STARTED for the program.
    Started,
    /// Until KEY PROGRAM_XXX_STOPPED for the program.
    Ended,
}

/// What happened to a program.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProgramReport {
    /// Program name.
    pub name: String,
    /// Start seen.
    pub started: bool,
    /// End seen.
    pub ended: bool,
    /// TEXT messages (e.g. `textmsg`) received meanwhile.
    pub texts: Vec<String>,
    /// Time from sending to the last event.
    pub elapsed: Duration,
}

/// A connection to the primary interface.
#[derive(Debug)]
pub struct PrimaryClient {
    host: String,
    port: u16,
    reader: PackageReader<OwnedReadHalf>,
    writer: OwnedWriteHalf,
    mode: ParseMode,
    version: Option<VersionMessage>,
    robot_mode: Option<RobotModeData>,
    joints: Option<JointData>,
    kinematics: Option<KinematicsInfo>,
}

impl PrimaryClient {
    /// Connects and waits (at most `timeout`) for the VERSION message every controller sends
    /// first.
    pub async fn connect(host: &str, port: u16, timeout: Duration) -> Result<Self> {
        let stream = connect_tcp(host, port, timeout)
            .await
            .map_err(|e| e.at(host, port, "connect"))?;
        let (r, w) = stream.into_split();
        let mut c = Self {
            host: host.to_string(),
            port,
            reader: PackageReader::new(r, primary::check_primary),
            writer: w,
            mode: ParseMode::Lenient,
            version: None,
            robot_mode: None,
            joints: None,
            kinematics: None,
        };
        let deadline = Instant::now() + timeout;
        while c.version.is_none() {
            c.next_package_until(deadline, "wait for VERSION").await?;
        }
        if let Some(v) = &c.version {
            tracing::info!(host, port, version = %v, "primary interface connected");
        }
        Ok(c)
    }

    /// Decodes strictly from now on (for tests).
    pub fn set_strict(&mut self, strict: bool) {
        self.mode = if strict {
            ParseMode::Strict
        } else {
            ParseMode::Lenient
        };
    }

    /// The VERSION message received on connect.
    pub fn version(&self) -> Option<&VersionMessage> {
        self.version.as_ref()
    }

    /// The newest ROBOT_MODE_DATA seen.
    pub fn robot_mode_data(&self) -> Option<&RobotModeData> {
        self.robot_mode.as_ref()
    }

    /// The newest JOINT_DATA seen.
    pub fn joint_data(&self) -> Option<&JointData> {
        self.joints.as_ref()
    }

    /// Reads the next package, remembering VERSION and the ROBOT_STATE sub-packages.
    pub async fn next_package(&mut self, timeout: Duration) -> Result<PrimaryPackage> {
        self.next_package_until(Instant::now() + timeout, "read")
            .await
    }

    async fn next_package_until(
        &mut self,
        deadline: Instant,
        step: &'static str,
    ) -> Result<PrimaryPackage> {
        let (host, port) = (self.host.clone(), self.port);
        let left = deadline.saturating_duration_since(Instant::now());
        let pkg = with_timeout(left, self.reader.read_package())
            .await
            .map_err(|e| e.at(&host, port, step))?
            .ok_or(Error::Closed { mid_package: false })
            .map_err(|e| e.at(&host, port, step))?;
        let (frame, _) = primary::parse_primary(&pkg).map_err(|e| e.at(&host, port, step))?;
        let p = PrimaryPackage::decode(frame, self.mode).map_err(|e| e.at(&host, port, step))?;
        match &p {
            PrimaryPackage::RobotMessage(m) => {
                if let RobotMessageBody::Version(v) = &m.body {
                    self.version = Some(v.clone());
                }
            }
            PrimaryPackage::RobotState(s) => {
                if let Some(m) = s.robot_mode_data() {
                    self.robot_mode = Some(*m);
                }
                if let Some(j) = s.joint_data() {
                    self.joints = Some(*j);
                }
                if let Some(k) = s.kinematics_info() {
                    self.kinematics = Some(*k);
                }
            }
            PrimaryPackage::Unknown { .. } => {}
        }
        Ok(p)
    }

    /// The controller's calibrated DH table (KINEMATICS_INFO), waiting at most `timeout`.
    pub async fn kinematics(&mut self, timeout: Duration) -> Result<hp_arm::DhParams> {
        let deadline = Instant::now() + timeout;
        while self.kinematics.is_none() {
            self.next_package_until(deadline, "wait for KINEMATICS_INFO")
                .await?;
        }
        let (host, port) = (self.host.clone(), self.port);
        match &self.kinematics {
            Some(k) => k
                .dh_params()
                .map_err(|e| e.at(&host, port, "KINEMATICS_INFO")),
            None => {
                Err(Error::Timeout { after: timeout }.at(&host, port, "wait for KINEMATICS_INFO"))
            }
        }
    }

    /// Sends script text as is (it must end with a newline to run).
    pub async fn send_script(&mut self, text: &str) -> Result<()> {
        self.writer
            .write_all(text.as_bytes())
            .await
            .map_err(|e| Error::from(e).at(&self.host, self.port, "send script"))
    }

    /// Sends a program and waits until it started or ended (per `until`), or failed:
    /// RUNTIME_EXCEPTION → [`Error::RuntimeException`] with line and column, an ERROR_CODE of
    /// level VIOLATION / FAULT / CRITICAL_FAULT (C210: not in remote control) →
    /// [`Error::ControllerError`], nothing within `timeout` → [`Error::Timeout`].
    ///
    /// `sec` programs report no start or stop, so they return right after sending. A typed
    /// [`crate::script::Program`] is sent as `&ScriptText::from(&program)`, no parse needed.
    pub async fn run_program(
        &mut self,
        script: &ScriptText,
        until: WaitFor,
        timeout: Duration,
    ) -> Result<ProgramReport> {
        let t0 = Instant::now();
        let deadline = t0 + timeout;
        self.send_script(&script.text).await?;
        let mut report = ProgramReport {
            name: script.name.clone(),
            started: false,
            ended: false,
            texts: Vec::new(),
            elapsed: Duration::ZERO,
        };
        if script.kind == ProgramKind::Sec {
            return Ok(report);
        }
        let step = match until {
            WaitFor::Started => "wait for program start",
            WaitFor::Ended => "wait for program end",
        };
        loop {
            let p = self.next_package_until(deadline, step).await?;
            let PrimaryPackage::RobotMessage(m) = p else {
                continue;
            };
            match m.body {
                RobotMessageBody::Key(k) if k.text.trim() == script.name => {
                    if k.title == PROGRAM_STARTED {
                        report.started = true;
                        if until == WaitFor::Started {
                            report.elapsed = t0.elapsed();
                            return Ok(report);
                        }
                    } else if k.title == PROGRAM_STOPPED {
                        report.ended = true;
                        report.elapsed = t0.elapsed();
                        return Ok(report);
                    }
                }
                RobotMessageBody::RuntimeException(e) => {
                    return Err(Error::RuntimeException {
                        program: script.name.clone(),
                        line: e.line,
                        column: e.column,
                        text: e.text,
                    }
                    .at(&self.host, self.port, step))
                }
                RobotMessageBody::ErrorCode(e) if e.level.is_error() => {
                    return Err(Error::ControllerError {
                        code: e.code,
                        argument: e.argument,
                        level: e.level.name(),
                        text: e.text,
                    }
                    .at(&self.host, self.port, step))
                }
                RobotMessageBody::Text(t) => report.texts.push(t),
                _ => {}
            }
        }
    }
}
