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
    self, JointData, KinematicsInfo, ParseMode, PrimaryPackage, RobotMessage, RobotMessageBody,
    RobotModeData, VersionMessage, PROGRAM_STARTED, PROGRAM_STOPPED,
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

    /// The controller's KINEMATICS_INFO (its calibrated DH table and the checksums that
    /// change when it is recalibrated), waiting at most `timeout`.
    pub async fn kinematics_info(&mut self, timeout: Duration) -> Result<KinematicsInfo> {
        let deadline = Instant::now() + timeout;
        while self.kinematics.is_none() {
            self.next_package_until(deadline, "wait for KINEMATICS_INFO")
                .await?;
        }
        self.kinematics.ok_or_else(|| {
            Error::Timeout { after: timeout }.at(&self.host, self.port, "wait for KINEMATICS_INFO")
        })
    }

    /// The controller's calibrated DH table (KINEMATICS_INFO), waiting at most `timeout`.
    pub async fn kinematics(&mut self, timeout: Duration) -> Result<hp_arm::DhParams> {
        let k = self.kinematics_info(timeout).await?;
        k.dh_params()
            .map_err(|e| e.at(&self.host, self.port, "KINEMATICS_INFO"))
    }

    /// Sends script text as is (it must end with a newline to run).
    pub async fn send_script(&mut self, text: &str) -> Result<()> {
        self.writer
            .write_all(text.as_bytes())
            .await
            .map_err(|e| Error::from(e).at(&self.host, self.port, "send script"))
    }

    /// Reads and drops every package that has already arrived, without waiting: messages
    /// the controller sent before now answer nothing sent after now. Returns the robot
    /// messages dropped (a refusal of an earlier program, its end …), oldest first.
    ///
    /// The primary interface broadcasts every robot message to every client, so a
    /// connection that sat idle holds the answers to other connections' programs too.
    pub async fn drain_received(&mut self) -> Result<Vec<RobotMessage>> {
        let mut dropped = Vec::new();
        loop {
            // A zero deadline polls the read once: a package already buffered, or bytes
            // the socket already holds, come back at once; otherwise nothing is waiting.
            match self
                .next_package_until(Instant::now(), "drop what arrived before sending")
                .await
            {
                Ok(PrimaryPackage::RobotMessage(m)) => dropped.push(m),
                Ok(_) => {}
                Err(e) if matches!(e.kind(), Error::Timeout { .. }) => return Ok(dropped),
                Err(e) => return Err(e),
            }
        }
    }

    /// Sends a program and waits until it started or ended (per `until`), or failed:
    /// RUNTIME_EXCEPTION → [`Error::RuntimeException`] with line and column, an ERROR_CODE of
    /// level VIOLATION / FAULT / CRITICAL_FAULT (C210: not in remote control) →
    /// [`Error::ControllerError`], nothing within `timeout` → [`Error::Timeout`].
    ///
    /// Only an answer to this program counts: whatever arrived before sending is dropped
    /// ([`PrimaryClient::drain_received`]), KEY messages count for this program's name
    /// only, and an error whose text names another program (`Cannot start program
    /// hp_stop`, sent to every client) is not this program's. Give programs names unique
    /// per send (a sequence number) so that even a late end of an earlier run of the same
    /// program is not taken for this one's.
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
        for m in self.drain_received().await? {
            if let Some(what) = answer_text(&m.body) {
                tracing::debug!(
                    program = %script.name,
                    "dropped a message that arrived before the program was sent: {what}"
                );
            }
        }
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
                RobotMessageBody::RuntimeException(e)
                    if names_another_program(&e.text, &script.name) =>
                {
                    tracing::debug!(program = %script.name, "not this program's: {}", e.text);
                }
                RobotMessageBody::ErrorCode(e)
                    if e.level.is_error() && names_another_program(&e.text, &script.name) =>
                {
                    tracing::debug!(program = %script.name, "not this program's: C{}A{} {}", e.code, e.argument, e.text);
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

/// What a dropped message would have answered, for the log; `None` for chatter (state,
/// VERSION, unknown kinds).
fn answer_text(body: &RobotMessageBody) -> Option<String> {
    match body {
        RobotMessageBody::Key(k) => Some(format!("{} {}", k.title, k.text)),
        RobotMessageBody::ErrorCode(e) => Some(format!(
            "C{}A{} ({}) {}",
            e.code,
            e.argument,
            e.level.name(),
            e.text
        )),
        RobotMessageBody::RuntimeException(e) => Some(format!(
            "runtime exception at {}:{}: {}",
            e.line, e.column, e.text
        )),
        RobotMessageBody::Text(t) => Some(t.clone()),
        _ => None,
    }
}

/// Whether `text` names a program other than `ours`, as a refusal does:
/// `Cannot start program hp_stop_3: robot mode …` (the word after `program`, an
/// identifier, ending in a colon). A text naming no program may be anyone's and is kept.
fn names_another_program(text: &str, ours: &str) -> bool {
    let lower = text.to_ascii_lowercase();
    let mut from = 0;
    while let Some(at) = lower[from..].find("program ") {
        let start = from + at + "program ".len();
        let rest = &text[start..];
        let len = rest
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .unwrap_or(rest.len());
        let name = &rest[..len];
        let named = !name.is_empty()
            && !name.starts_with(|c: char| c.is_ascii_digit())
            && rest[len..].starts_with(':');
        if named && name != ours {
            return true;
        }
        from = start;
    }
    false
}

#[cfg(test)]
mod tests {
    use super::names_another_program;

    #[test]
    fn an_error_naming_another_program_is_not_this_ones() {
        let refusal =
            "Cannot start program hp_stop_3: robot mode RUNNING, safety mode PROTECTIVE_STOP";
        assert!(names_another_program(refusal, "hp_move_4"));
        assert!(!names_another_program(refusal, "hp_stop_3"));
        // No program named: it may be this one's.
        assert!(!names_another_program(
            "Socket is read-only: the robot is not in remote control",
            "hp_move_4"
        ));
        assert!(!names_another_program("the program stopped", "hp_move_4"));
    }
}
