//! The bring-up check of a cell (`hpctl doctor`): one [`Check`] per step, each `ok`,
//! `warn`, `skip` or `FAIL`, with what was found and, when it is not ok, what a person
//! must do next.
//!
//! Two halves. [`robot_checks`] talks to the controller's ports directly (RTDE, primary,
//! dashboard), so it works while hpd is down; a host that does not answer ends them at
//! once with one failure naming the host, the port and the timeout, rather than waiting
//! the timeout on every port. [`hpd_report`] is hpd's own view, answered on the control
//! socket (`{"cmd":"doctor"}`): the camera it opens, the calibration it reads, the learner
//! it asks, the journal it writes and the limits its gate enforces, each checked as hpd's
//! user and through hpd's own parts. [`DoctorReport::assemble`] puts both in the order
//! the bring-up goes.

use std::sync::Arc;
use std::time::{Duration, Instant};

use hp_rtde::client::{DashboardClient, NotFoundPolicy, PrimaryClient, RtdeSession};
use hp_rtde::primary::KinematicsInfo;
use hp_rtde::rtde::{UrControlVersion, Value};
use hp_rtde::{RobotMode, SafetyMode};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::config::{BoxSpec, CameraSource, Config, LimitsConfig, RobotConfig};
use crate::journal::Journal;
use crate::protocol::StatusReport;
use crate::robot::StepSource;

/// The largest stereo RMS reprojection error a calibration may have (px): what
/// `hpctl calib stereo` accepts by default.
pub const MAX_STEREO_RMS_PX: f64 = 0.3;
/// The largest needle-tip residual a calibration may have (mm): what `hpctl calib tip`
/// accepts by default.
pub const MAX_TIP_RESIDUAL_MM: f64 = 0.2;
/// A camera below this share of the rate it is opened at fails: frames arrive late, so measurements wait
/// (a USB 2 port, a hub, a busy bus).
pub const MIN_FPS_SHARE: f64 = 0.8;
/// A speed slider at or above this fraction counts as 100 % (the pendant's steps).
pub const FULL_SPEED_FRACTION: f64 = 0.995;
/// Frames timed for the camera's frame rate, after the first one.
pub const CAMERA_PROBE_FRAMES: usize = 5;
/// Free space under the journal below which its check warns (bytes): a reach writes a few
/// kilobytes, so this is thousands of reaches, not a full disk tomorrow.
pub const MIN_JOURNAL_FREE_BYTES: u64 = 100 * 1024 * 1024;

/// How a check came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// As it must be.
    Ok,
    /// Works, but not as the cell expects (a slower slider, no checksum to compare).
    Warn,
    /// Not checked, and why is in the detail (a CB3 has no remote control mode).
    Skip,
    /// Must be fixed before reaching.
    Fail,
}

impl Status {
    /// The word printed in the first column: failures stand out in capitals.
    pub fn word(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Warn => "warn",
            Status::Skip => "skip",
            Status::Fail => "FAIL",
        }
    }
}

/// One step of the bring-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// Which step, e.g. `rtde`, `modes`, `camera`.
    pub name: String,
    /// How it came out.
    pub status: Status,
    /// What was found, with the numbers.
    pub detail: String,
    /// What a person must do next; `None` when nothing.
    pub fix: Option<String>,
}

impl Check {
    fn new(name: &str, status: Status, detail: String, fix: Option<String>) -> Self {
        Check {
            name: name.into(),
            status,
            detail,
            fix,
        }
    }

    fn ok(name: &str, detail: String) -> Self {
        Check::new(name, Status::Ok, detail, None)
    }

    fn skip(name: &str, detail: String) -> Self {
        Check::new(name, Status::Skip, detail, None)
    }

    fn warn(name: &str, detail: String, fix: String) -> Self {
        Check::new(name, Status::Warn, detail, Some(fix))
    }

    fn fail(name: &str, detail: String, fix: String) -> Self {
        Check::new(name, Status::Fail, detail, Some(fix))
    }
}

/// The whole bring-up: what `hpctl doctor --json` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DoctorReport {
    /// No check failed (warnings and skips allowed).
    pub ok: bool,
    /// Every check, in the order of the bring-up.
    pub checks: Vec<Check>,
}

/// Where the controller's ports are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotTarget {
    /// Host name or address.
    pub host: String,
    /// RTDE (30004).
    pub rtde_port: u16,
    /// Primary interface (30001).
    pub primary_port: u16,
    /// Dashboard server (29999).
    pub dashboard_port: u16,
}

impl From<&RobotConfig> for RobotTarget {
    fn from(r: &RobotConfig) -> Self {
        RobotTarget {
            host: r.host.clone(),
            rtde_port: r.rtde_port,
            primary_port: r.script_port,
            dashboard_port: r.dashboard_port,
        }
    }
}

/// What the robot's ports said: their checks, and the controller's KINEMATICS_INFO for
/// the comparison with the calibration (which needs hpd's view too).
#[derive(Debug, Clone)]
pub struct RobotFindings {
    /// The controller asked, `host:rtde_port`.
    robot: String,
    ports: Vec<Check>,
    remote: Check,
    modes: Check,
    speed: Check,
    /// The controller's kinematics, or why there are none.
    kinematics: Result<KinematicsInfo, String>,
}

/// hpd's answer to `doctor`: its own checks and what the assembly needs to know of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HpdReport {
    /// hpd's version.
    pub version: String,
    /// The controller hpd is configured for, `host:rtde_port`.
    pub robot: String,
    /// Whether hpd's RTDE stream is fresh (see [`StatusReport::robot_connected`]).
    pub robot_connected: bool,
    /// Age of hpd's newest robot state (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_age_s: Option<f64>,
    /// What hpd is doing.
    pub activity: String,
    /// The calibration file hpd reads, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<String>,
    /// camera, calibration, learner, journal, limits.
    pub checks: Vec<Check>,
    /// The calibration's sections made from flange poses, with the controller's
    /// KINEMATICS_INFO checksums they were made with: compared with the robot's.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub calibration_kinematics: Vec<SectionKinematics>,
}

/// A calibration section that holds for one set of controller kinematics only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SectionKinematics {
    /// `"hand-eye"` or `"pivot tip"`.
    pub section: String,
    /// The checksums recorded with it (none when its capture did not record them).
    pub checksum: Option<[u32; 6]>,
}

/// The sections of the calibration at `path` that depend on the controller's kinematics
/// (the hand-eye, and a pivot tip), with the checksums they recorded; none when the file
/// cannot be read (the calibration check says why).
fn calibration_kinematics(path: &std::path::Path) -> Vec<SectionKinematics> {
    let Ok(file) = crate::camera::load_calibration(path) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    if let Some(h) = &file.hand_eye {
        out.push(SectionKinematics {
            section: "hand-eye".into(),
            checksum: h.kinematics_checksum,
        });
    }
    if let Some(t) = file.tip.as_ref().filter(|t| t.in_flange_m.is_some()) {
        out.push(SectionKinematics {
            section: "pivot tip".into(),
            checksum: t.kinematics_checksum,
        });
    }
    out
}

/// What hpctl knows of hpd: its report, or why there is none.
#[derive(Debug, Clone)]
pub enum HpdView {
    /// hpd answered on `socket`.
    Answered {
        /// The control socket.
        socket: String,
        /// Its report.
        report: HpdReport,
    },
    /// hpd did not answer on `socket`: `error` says how.
    Down {
        /// The control socket.
        socket: String,
        /// What went wrong, in words.
        error: String,
    },
}

/// The names of hpd's checks, in order: skipped by name when hpd is down.
const HPD_CHECKS: [&str; 5] = ["camera", "calibration", "learner", "journal", "limits"];

impl DoctorReport {
    /// The report of `checks`: ok when none failed.
    pub fn new(checks: Vec<Check>) -> Self {
        DoctorReport {
            ok: checks.iter().all(|c| c.status != Status::Fail),
            checks,
        }
    }

    /// The bring-up in its order: the robot's ports, remote control, modes, kinematics,
    /// speed slider, then hpd and its own checks.
    pub fn assemble(robot: RobotFindings, hpd: &HpdView) -> Self {
        let mut checks = robot.ports;
        checks.push(robot.remote);
        checks.push(robot.modes);
        checks.push(kinematics_check(&robot.kinematics, hpd));
        checks.push(robot.speed);
        match hpd {
            HpdView::Answered { socket, report } => {
                checks.push(hpd_check(socket, report, &robot.robot));
                checks.extend(report.checks.iter().cloned());
            }
            HpdView::Down { socket, error } => {
                checks.push(Check::fail(
                    "hpd",
                    format!("hpd does not answer on {socket}: {error}"),
                    "`systemctl status hpd` says whether it runs and why it stopped \
                     (`journalctl -u hpd -e` for its last lines); start it with \
                     `sudo systemctl start hpd`, or pass the socket it listens on (--socket)"
                        .into(),
                ));
                for name in HPD_CHECKS {
                    checks.push(Check::skip(
                        name,
                        "hpd is down: this check is hpd's own view".into(),
                    ));
                }
            }
        }
        DoctorReport::new(checks)
    }
}

fn hpd_check(socket: &str, r: &HpdReport, asked: &str) -> Check {
    let what = format!("hpd {} answers on {socket} ({})", r.version, r.activity);
    if r.robot_connected {
        let age = r
            .state_age_s
            .map(|a| format!(", {:.0} ms old", a * 1e3))
            .unwrap_or_default();
        let detail = format!("{what}; its robot state from {} is fresh{age}", r.robot);
        if r.robot == asked {
            Check::ok("hpd", detail)
        } else {
            Check::warn(
                "hpd",
                format!("{detail}, but the robot checks above asked {asked}"),
                "check the controller hpd drives: run `hpctl doctor` without --host and the \
                 port flags, or set [robot] host and ports in hpd.toml"
                    .into(),
            )
        }
    } else {
        let age = match r.state_age_s {
            Some(a) => format!("its newest state is {a:.1} s old"),
            None => "it has had none".into(),
        };
        Check::fail(
            "hpd",
            format!(
                "{what}, but has no fresh robot state from {}: {age}",
                r.robot
            ),
            "hpd's [robot] host and ports must be this controller's (`hpd --check-config` \
             prints them); `journalctl -u hpd -e` says why its RTDE link fails; then \
             `sudo systemctl restart hpd`"
                .into(),
        )
    }
}

fn secs(d: Duration) -> String {
    format!("{} s", d.as_secs_f64())
}

/// Whether `e` is a connection that never came about (nothing answered the connect).
fn no_answer(e: &hp_rtde::Error) -> bool {
    matches!(
        e,
        hp_rtde::Error::At {
            step: "connect",
            ..
        }
    )
}

/// "did not answer within 2 s (connection refused: …)".
fn unanswered(t: &RobotTarget, port: u16, timeout: Duration, e: &hp_rtde::Error) -> String {
    let why = match e.kind() {
        hp_rtde::Error::Timeout { .. } => "no reply to the connection".to_string(),
        hp_rtde::Error::Io(io) if io.kind() == std::io::ErrorKind::ConnectionRefused => {
            "connection refused: nothing listens on that port".to_string()
        }
        other => other.to_string(),
    };
    format!(
        "{}:{port} did not answer within {} ({why})",
        t.host,
        secs(timeout)
    )
}

fn unreachable_fix(t: &RobotTarget) -> String {
    format!(
        "check that the controller is on and on the network: `ping {}`; the cell PC needs a \
         static address on the robot's subnet and a direct cable; the robot's address is \
         [robot] host in hpd.toml (or --host), on the pendant under Settings > System > \
         Network; on an e-Series, Settings > Security > Services must leave the interfaces \
         on",
        t.host
    )
}

/// What one RTDE session read.
struct RtdeState {
    protocol: u16,
    controller: UrControlVersion,
    robot_mode: Option<RobotMode>,
    safety_mode: Option<SafetyMode>,
    speed_scaling: Option<f64>,
    speed_fraction: Option<f64>,
}

const RTDE_FIELDS: [&str; 4] = [
    "robot_mode",
    "safety_mode",
    "speed_scaling",
    "target_speed_fraction",
];

async fn read_rtde(t: &RobotTarget, timeout: Duration) -> Result<RtdeState, hp_rtde::Error> {
    let mut s = RtdeSession::connect(&t.host, t.rtde_port, timeout).await?;
    let protocol = s.negotiate_protocol_version().await?.as_u16();
    let controller = s.get_controller_version().await?;
    // A low rate: one package is all the check reads.
    let outputs = s
        .setup_outputs(&RTDE_FIELDS, Some(10.0), NotFoundPolicy::Drop)
        .await?;
    s.start().await?;
    let mut values = outputs.recipe.zero_values();
    s.next_data(&outputs, &mut values, timeout).await?;
    let value = |name: &str| {
        outputs
            .recipe
            .names()
            .position(|n| n == name)
            .map(|i| values[i])
    };
    let int = |name: &str| match value(name) {
        Some(Value::Int32(v)) => Some(v),
        _ => None,
    };
    let double = |name: &str| match value(name) {
        Some(Value::Double(v)) => Some(v),
        _ => None,
    };
    let state = RtdeState {
        protocol,
        controller,
        robot_mode: int("robot_mode").map(RobotMode::from_value),
        safety_mode: int("safety_mode").map(SafetyMode::from_value),
        speed_scaling: double("speed_scaling"),
        speed_fraction: double("target_speed_fraction"),
    };
    let _ = s.pause().await;
    Ok(state)
}

/// The controller's VERSION and its KINEMATICS_INFO (the latter within `timeout`).
async fn read_primary(
    t: &RobotTarget,
    timeout: Duration,
) -> Result<
    (
        hp_rtde::primary::VersionMessage,
        Result<KinematicsInfo, String>,
    ),
    hp_rtde::Error,
> {
    let mut c = PrimaryClient::connect(&t.host, t.primary_port, timeout).await?;
    let version = c
        .version()
        .cloned()
        .ok_or(hp_rtde::Error::Timeout { after: timeout })?;
    let kinematics = c
        .kinematics_info(timeout)
        .await
        .map_err(|e| format!("reading KINEMATICS_INFO: {e}"));
    Ok((version, kinematics))
}

/// What the dashboard said: its banner, PolyScope's version, remote control.
struct DashboardState {
    banner: String,
    polyscope: Option<String>,
    remote: Option<Result<bool, String>>,
}

async fn read_dashboard(
    t: &RobotTarget,
    timeout: Duration,
    e_series: Option<bool>,
) -> Result<DashboardState, hp_rtde::Error> {
    let mut d = DashboardClient::connect(&t.host, t.dashboard_port, timeout).await?;
    let banner = d.welcome().trim().to_string();
    let polyscope = d.polyscope_version().await.ok().map(|v| v.text);
    let remote = match e_series {
        Some(true) => Some(d.is_in_remote_control().await.map_err(|e| e.to_string())),
        _ => None,
    };
    Ok(DashboardState {
        banner,
        polyscope,
        remote,
    })
}

fn generation(major: u32) -> &'static str {
    if major < 5 {
        "CB3"
    } else {
        "e-Series"
    }
}

/// Checks the controller's ports and what they say, in the bring-up's order. A host that
/// does not answer on its first port (RTDE) fails once, naming host, port and timeout,
/// and the other robot checks are skipped.
pub async fn robot_checks(t: &RobotTarget, timeout: Duration) -> RobotFindings {
    let rtde = read_rtde(t, timeout).await;
    if let Err(e) = &rtde {
        if no_answer(e) {
            let skip =
                |name: &str| Check::skip(name, format!("{} did not answer: not checked", t.host));
            return RobotFindings {
                robot: format!("{}:{}", t.host, t.rtde_port),
                ports: vec![
                    Check::fail(
                        "rtde",
                        unanswered(t, t.rtde_port, timeout, e),
                        unreachable_fix(t),
                    ),
                    skip("primary"),
                    skip("dashboard"),
                ],
                remote: skip("remote-control"),
                modes: skip("modes"),
                speed: skip("speed-slider"),
                kinematics: Err(format!("{} did not answer", t.host)),
            };
        }
    }
    let mut ports = Vec::new();
    ports.push(match &rtde {
        Ok(s) => Check::ok(
            "rtde",
            format!(
                "{}:{}: protocol version {} negotiated; URControl {} ({}, up to {} Hz)",
                t.host,
                t.rtde_port,
                s.protocol,
                s.controller,
                generation(s.controller.major),
                s.controller.max_frequency()
            ),
        ),
        Err(e) => Check::fail(
            "rtde",
            format!("{}:{} answers, but RTDE failed: {e}", t.host, t.rtde_port),
            "the controller's log on the pendant says why; another RTDE client may hold the \
             inputs, or the controller is still booting: wait and run `hpctl doctor` again"
                .into(),
        ),
    });
    let primary = read_primary(t, timeout).await;
    let mut major = rtde.as_ref().ok().map(|s| s.controller.major);
    let kinematics = match &primary {
        Ok((version, kinematics)) => {
            major = major.or(Some(u32::from(version.major)));
            ports.push(Check::ok(
                "primary",
                format!(
                    "{}:{}: VERSION {} ({})",
                    t.host,
                    t.primary_port,
                    version,
                    generation(u32::from(version.major))
                ),
            ));
            kinematics.clone()
        }
        Err(e) => {
            let detail = if no_answer(e) {
                unanswered(t, t.primary_port, timeout, e)
            } else {
                format!("{}:{}: {e}", t.host, t.primary_port)
            };
            ports.push(Check::fail(
                "primary",
                detail,
                format!(
                    "hpd sends its programs on this port ([robot] script_port): {}",
                    unreachable_fix(t)
                ),
            ));
            Err("the primary interface did not answer".into())
        }
    };
    let e_series = major.map(|m| m >= 5);
    let dashboard = read_dashboard(t, timeout, e_series).await;
    let remote = match &dashboard {
        Ok(d) => {
            let polyscope = d
                .polyscope
                .as_ref()
                .map(|p| format!("; {p}"))
                .unwrap_or_default();
            ports.push(Check::ok(
                "dashboard",
                format!("{}:{}: {:?}{polyscope}", t.host, t.dashboard_port, d.banner),
            ));
            remote_check(major, d.remote.as_ref())
        }
        Err(e) => {
            let detail = if no_answer(e) {
                unanswered(t, t.dashboard_port, timeout, e)
            } else {
                format!("{}:{}: {e}", t.host, t.dashboard_port)
            };
            ports.push(Check::fail(
                "dashboard",
                detail,
                format!(
                    "hpd powers the arm on and unlocks stops through it: {}",
                    unreachable_fix(t)
                ),
            ));
            Check::skip(
                "remote-control",
                "the dashboard did not answer: not checked".into(),
            )
        }
    };
    let (modes, speed) = match &rtde {
        Ok(s) => (modes_check(s), speed_check(s)),
        Err(_) => (
            Check::skip("modes", "RTDE gave no state: not checked".into()),
            Check::skip("speed-slider", "RTDE gave no state: not checked".into()),
        ),
    };
    RobotFindings {
        robot: format!("{}:{}", t.host, t.rtde_port),
        ports,
        remote,
        modes,
        speed,
        kinematics,
    }
}

fn remote_check(major: Option<u32>, remote: Option<&Result<bool, String>>) -> Check {
    const NAME: &str = "remote-control";
    match (major, remote) {
        (Some(m), _) if m < 5 => Check::skip(
            NAME,
            format!(
                "a CB3 (URControl {m}.x) has no remote control mode: it runs programs from \
                 the network in any mode"
            ),
        ),
        (_, Some(Ok(true))) => Check::ok(
            NAME,
            "is in remote control: the controller runs programs from the network".into(),
        ),
        (_, Some(Ok(false))) => Check::fail(
            NAME,
            "in LOCAL control: the controller refuses hpd's programs".into(),
            "switch the pendant to Remote Control (the local/remote icon at its top right; \
             Settings > System > Remote Control must be enabled first)"
                .into(),
        ),
        (_, Some(Err(e))) => Check::fail(
            NAME,
            format!("the dashboard does not answer `is in remote control`: {e}"),
            "an e-Series answers it from PolyScope 5.6 on: update PolyScope, or check the \
             remote control mode on the pendant by eye"
                .into(),
        ),
        (_, None) => Check::skip(
            NAME,
            "the controller's generation is unknown (neither RTDE nor the primary interface \
             said): not checked"
                .into(),
        ),
    }
}

fn modes_check(s: &RtdeState) -> Check {
    const NAME: &str = "modes";
    let (Some(robot), Some(safety)) = (s.robot_mode, s.safety_mode) else {
        return Check::fail(
            NAME,
            "RTDE did not give robot_mode and safety_mode".into(),
            "the controller's RTDE lacks fields every UR has: check the controller's \
             software on the pendant"
                .into(),
        );
    };
    let detail = format!(
        "robot mode {robot} ({}): {}; safety mode {safety} ({}): {}",
        robot.value(),
        robot.describe(),
        safety.value(),
        safety.describe()
    );
    match crate::recovery::person_must(robot, safety) {
        None => Check::ok(NAME, detail),
        Some(what) => Check::fail(NAME, detail, what),
    }
}

fn speed_check(s: &RtdeState) -> Check {
    const NAME: &str = "speed-slider";
    let scaling = s
        .speed_scaling
        .map(|v| format!(" (speed scaling {:.0} %)", v * 100.0))
        .unwrap_or_default();
    match s.speed_fraction {
        Some(f) if f >= FULL_SPEED_FRACTION => {
            Check::ok(NAME, format!("the speed slider is at 100 %{scaling}"))
        }
        Some(f) => Check::warn(
            NAME,
            format!(
                "the speed slider is at {:.0} %{scaling}: reaches are slower, and hpd's \
                 motion timing budgets assume 100 %",
                f * 100.0
            ),
            "set the speed slider to 100 % on the pendant (the bar at the bottom of the Run \
             and Move screens)"
                .into(),
        ),
        None => Check::skip(
            NAME,
            "RTDE did not give target_speed_fraction: not checked".into(),
        ),
    }
}

fn checksum_words(c: &[u32; 6]) -> String {
    let words: Vec<String> = c.iter().map(|v| format!("{v:#x}")).collect();
    format!("[{}]", words.join(", "))
}

fn kinematics_check(controller: &Result<KinematicsInfo, String>, hpd: &HpdView) -> Check {
    const NAME: &str = "kinematics";
    let k = match controller {
        Ok(k) => k,
        Err(why) => return Check::skip(NAME, format!("{why}: not checked")),
    };
    let found = format!(
        "the controller's KINEMATICS_INFO checksum is {} (calibration status {})",
        checksum_words(&k.checksum),
        k.calibration_status
    );
    match hpd {
        HpdView::Down { .. } => Check::skip(
            NAME,
            format!("{found}; hpd is down, so its calibration is not known"),
        ),
        HpdView::Answered { report, .. } => {
            let Some(path) = &report.calibration else {
                return Check::skip(
                    NAME,
                    format!("{found}; hpd has no calibration to compare it with"),
                );
            };
            let sections = &report.calibration_kinematics;
            if sections.is_empty() {
                return Check::ok(
                    NAME,
                    format!(
                        "{found}; the calibration {path} has no section made from flange \
                         poses, so nothing depends on it"
                    ),
                );
            }
            let changed: Vec<String> = sections
                .iter()
                .filter_map(|s| match s.checksum {
                    Some(c) if c != k.checksum => Some(format!(
                        "the {} calibration was made with {}",
                        s.section,
                        checksum_words(&c)
                    )),
                    _ => None,
                })
                .collect();
            let unknown: Vec<&str> = sections
                .iter()
                .filter(|s| s.checksum.is_none())
                .map(|s| s.section.as_str())
                .collect();
            let redo = "after a change of the robot's kinematics (a new joint, a recalibration \
                        at UR) record the hand-eye again, `hpctl calib handeye --live --dir \
                        NEW_FOLDER` (and a pivot tip from new poses)";
            if !changed.is_empty() {
                Check::fail(
                    NAME,
                    format!(
                        "{found}, but {} in {path}: the robot's kinematics changed since, so \
                         the camera's pose on the flange no longer holds",
                        changed.join(" and ")
                    ),
                    redo.into(),
                )
            } else if !unknown.is_empty() {
                Check::warn(
                    NAME,
                    format!(
                        "{found}; the {} calibration in {path} does not record the checksums \
                         it was made with (recorded offline or by an older hpctl), so a \
                         change of the robot's kinematics since is not seen",
                        unknown.join(" and ")
                    ),
                    redo.into(),
                )
            } else {
                let names: Vec<&str> = sections.iter().map(|s| s.section.as_str()).collect();
                Check::ok(
                    NAME,
                    format!(
                        "{found}, the checksums the {} calibration in {path} was made with",
                        names.join(" and ")
                    ),
                )
            }
        }
    }
}

/// What hpd's own checks need of it.
pub(crate) struct HpdParts<'a> {
    pub config: &'a Config,
    pub camera: Option<Arc<Camera>>,
    pub learner: &'a dyn StepSource,
    pub journal: &'a tokio::sync::Mutex<Journal>,
    pub status: StatusReport,
}

/// hpd's answer to `doctor`: its view of the camera, the calibration, the learner, the
/// journal and the limits.
pub(crate) async fn hpd_report(p: HpdParts<'_>) -> HpdReport {
    let camera = camera_check(p.config, p.camera, &p.status.activity).await;
    let journal_path = p.journal.lock().await.path().to_path_buf();
    let checks = vec![
        camera,
        calibration_check(p.config),
        learner_check(p.learner, &p.config.ipc.prefix),
        journal_check(&journal_path),
        limits_check(&p.config.limits),
    ];
    HpdReport {
        version: p.status.version.clone(),
        robot: format!("{}:{}", p.config.robot.host, p.config.robot.rtde_port),
        robot_connected: p.status.robot_connected,
        state_age_s: p.status.state_age_s,
        activity: p.status.activity.clone(),
        calibration: p
            .config
            .camera
            .calibration
            .as_ref()
            .map(|c| c.display().to_string()),
        checks,
        calibration_kinematics: p
            .config
            .camera
            .calibration
            .as_deref()
            .map(calibration_kinematics)
            .unwrap_or_default(),
    }
}

/// The camera's frames, timed: the size of one eye and the frames per second.
struct Probe {
    width: u32,
    height: u32,
    fps: f64,
    elapsed_s: f64,
}

fn probe(camera: &Camera, n: usize) -> Result<Probe, crate::DaemonError> {
    // The first frame opens the link (a V4L2 device takes its time): not timed.
    camera.grab(0, 1)?;
    let start = Instant::now();
    let frames = camera.grab(0, n)?;
    let elapsed_s = start.elapsed().as_secs_f64();
    let first = frames.first().ok_or(crate::camera::CameraError::NoFrame)?;
    Ok(Probe {
        width: first.width,
        height: first.height,
        fps: frames.len() as f64 / elapsed_s.max(1e-9),
        elapsed_s,
    })
}

async fn camera_check(config: &Config, camera: Option<Arc<Camera>>, activity: &str) -> Check {
    const NAME: &str = "camera";
    let (Some(source), Some(camera)) = (config.camera.source.clone(), camera) else {
        return Check::skip(
            NAME,
            "no camera is configured (camera.address or camera.device): blind reaches only".into(),
        );
    };
    if activity != "idle" {
        return Check::skip(
            NAME,
            format!("hpd is busy ({activity}): the camera is not probed while hpd works"),
        );
    }
    let (what, fix) = match &source {
        CameraSource::Mock(a) => (
            format!("the mock ZED Mini at {a}"),
            "is the frame server there (mock-ur3 prints its camera port)? camera.address \
             in hpd.toml (or hpd --camera) must name it"
                .to_string(),
        ),
        CameraSource::V4l2(n) => (
            format!("the ZED on /dev/video{n}"),
            format!(
                "plug the ZED into a USB 3 port (blue) directly, not through a hub; \
                 `ls -l /dev/video{n}`: hpd's user must be in its group (video); then \
                 `sudo systemctl restart hpd`"
            ),
        ),
    };
    let expected = match camera.eye_size() {
        Ok(s) => s,
        Err(e) => return Check::fail(NAME, format!("{what}: {e}"), fix),
    };
    let probed = {
        let camera = Arc::clone(&camera);
        tokio::task::spawn_blocking(move || probe(&camera, CAMERA_PROBE_FRAMES)).await
    };
    let p = match probed {
        Ok(Ok(p)) => p,
        Ok(Err(e)) => return Check::fail(NAME, format!("{what} gives no frames: {e}"), fix),
        Err(e) => return Check::fail(NAME, format!("{what}: camera task: {e}"), fix),
    };
    let size = format!("{}x{} per eye", p.width, p.height);
    let whose = if config.camera.calibration.is_some() {
        "the calibration's mode"
    } else {
        "the mode hpd opens it at without a calibration"
    };
    if (p.width, p.height) != expected {
        return Check::fail(
            NAME,
            format!(
                "{what} gives frames of {size}; hpd expects {}x{} ({whose})",
                expected.0, expected.1
            ),
            "calibrate at the camera's mode (`hpctl calib stereo --live`), or set the camera \
             to the calibration's mode"
                .into(),
        );
    }
    let rate = format!(
        "{} frames in {:.2} s = {:.1} fps",
        CAMERA_PROBE_FRAMES, p.elapsed_s, p.fps
    );
    // The rate the camera is opened at: a ZED mode's, the configured one, or none (the
    // device's own default, which hpd cannot know).
    let wanted_fps = crate::camera::uvc_mode(expected, config.camera.fps)
        .ok()
        .and_then(|m| m.fps);
    match source {
        CameraSource::Mock(_) => Check::ok(
            NAME,
            format!(
                "{what} streams {size}, {whose}; {rate} (the mock renders each frame on \
                 request, so it holds no frame rate)"
            ),
        ),
        CameraSource::V4l2(_) => match wanted_fps {
            None => Check::ok(
                NAME,
                format!("{what} streams {size}, {whose}; {rate} (the device's own rate)"),
            ),
            Some(want) if p.fps >= MIN_FPS_SHARE * want => Check::ok(
                NAME,
                format!("{what} streams {size}, {whose}; {rate} of {want}"),
            ),
            Some(want) => Check::fail(
                NAME,
                format!(
                    "{what} streams {size} but only {rate}, below {:.0} % of its {want}",
                    MIN_FPS_SHARE * 100.0
                ),
                fix,
            ),
        },
    }
}

fn calibration_check(config: &Config) -> Check {
    const NAME: &str = "calibration";
    let Some(path) = &config.camera.calibration else {
        return Check::skip(
            NAME,
            "no camera.calibration: blind reaches only, with the nominal needle".into(),
        );
    };
    let file = match crate::camera::load_calibration(path) {
        Ok(f) => f,
        Err(e) => {
            return Check::fail(
                NAME,
                format!("hpd cannot read it now: {e}"),
                format!(
                    "hpd reads it as its own user: check the owner and mode of {} \
                     (`ls -l`), or record it again with `hpctl calib`",
                    path.display()
                ),
            )
        }
    };
    let mut found = Vec::new();
    let mut fails = Vec::new();
    let mut warns = Vec::new();
    match &file.stereo {
        Some(s) => {
            found.push(format!(
                "stereo RMS {:.3} px over {} views (limit {MAX_STEREO_RMS_PX})",
                s.rms_px, s.views
            ));
            if !(s.rms_px.is_finite() && s.rms_px <= MAX_STEREO_RMS_PX) {
                fails.push(format!(
                    "the stereo RMS is above {MAX_STEREO_RMS_PX} px: `hpctl calib stereo --live` \
                     with the board sharp and well lit"
                ));
            }
        }
        None => fails.push("it has no stereo section: run `hpctl calib stereo --live`".into()),
    }
    match &file.hand_eye {
        Some(h) => {
            found.push(format!(
                "hand-eye ({}) from {} of {} poses, spread {:.3} mm, {:.3}°",
                h.method,
                h.poses_used,
                h.poses_offered,
                h.residual_translation_mm,
                h.residual_rotation_deg
            ));
            if h.disagreement {
                fails.push(
                    "the hand-eye methods disagree beyond their limits: `hpctl calib handeye` \
                     with more, more varied poses"
                        .into(),
                );
            }
        }
        None => fails.push("it has no hand-eye section: run `hpctl calib handeye`".into()),
    }
    match &file.tip {
        Some(t) => {
            let worst_m = [t.camera_residual_m, t.pivot_residual_m]
                .into_iter()
                .flatten()
                .fold(0.0, f64::max);
            found.push(format!(
                "tip residual {:.3} mm (limit {MAX_TIP_RESIDUAL_MM})",
                worst_m * 1e3
            ));
            if !(worst_m.is_finite() && worst_m * 1e3 <= MAX_TIP_RESIDUAL_MM) {
                fails.push(format!(
                    "the tip residual is above {MAX_TIP_RESIDUAL_MM} mm: `hpctl calib tip --live` \
                     with the needle clean and in view"
                ));
            }
        }
        None => warns.push(
            "it has no tip section, so hpd's model carries the nominal needle: \
             `hpctl calib tip --live`"
                .to_string(),
        ),
    }
    let detail = format!("{}: {}", path.display(), found.join("; "));
    if !fails.is_empty() {
        fails.extend(warns);
        Check::fail(NAME, detail, fails.join("; "))
    } else if !warns.is_empty() {
        Check::warn(NAME, detail, warns.join("; "))
    } else {
        Check::ok(NAME, detail)
    }
}

fn learner_check(learner: &dyn StepSource, prefix: &str) -> Check {
    const NAME: &str = "learner";
    let fix = || {
        "`systemctl status hp-learner` (its model path is in its unit); the learner and hpd \
         must share ipc.prefix and the iceoryx2 root"
            .to_string()
    };
    match learner.alive() {
        Ok(true) => Check::ok(
            NAME,
            format!(
                "hp-learner is alive on ipc prefix {prefix:?}, with its model (it serves only \
                 once the model is loaded)"
            ),
        ),
        Ok(false) => Check::fail(
            NAME,
            format!("no live hp-learner on ipc prefix {prefix:?}: reaches cannot ask for steps"),
            fix(),
        ),
        Err(e) => Check::fail(
            NAME,
            format!("hpd cannot tell whether hp-learner lives: {e}"),
            fix(),
        ),
    }
}

/// Free bytes for unprivileged users on the file system of `path`.
fn free_bytes(path: &std::path::Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    // SAFETY: statvfs writes into the struct we own; `c` is a valid C string.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    // The field types differ between targets.
    #[allow(clippy::useless_conversion)]
    Some(u64::from(st.f_bavail).saturating_mul(u64::from(st.f_frsize)))
}

fn journal_check(path: &std::path::Path) -> Check {
    const NAME: &str = "journal";
    let fix = format!(
        "hpd's user must append to {} and create files in its folder: check their owner and \
         mode (`ls -l`); then `sudo systemctl restart hpd`",
        path.display()
    );
    // Opened for appending and synced, as hpd writes it; nothing is written.
    let opened = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .and_then(|f| f.sync_all());
    if let Err(e) = opened {
        return Check::fail(
            NAME,
            format!("hpd cannot append to {}: {e}", path.display()),
            fix,
        );
    }
    match free_bytes(path) {
        Some(free) if free < MIN_JOURNAL_FREE_BYTES => Check::warn(
            NAME,
            format!(
                "{} is writable by hpd, but only {:.0} MB are free there",
                path.display(),
                free as f64 / 1e6
            ),
            "free space on that file system: a full disk stops every reach".into(),
        ),
        Some(free) => Check::ok(
            NAME,
            format!(
                "{} is writable by hpd ({:.1} GB free)",
                path.display(),
                free as f64 / 1e9
            ),
        ),
        None => Check::ok(NAME, format!("{} is writable by hpd", path.display())),
    }
}

/// A figure to 0.1, without "-0" in what people read.
fn round1(v: f64) -> String {
    let r = (v * 10.0).round() / 10.0;
    format!("{}", if r == 0.0 { 0.0 } else { r })
}

/// Metres as millimetres to 0.1.
fn mm(v: f64) -> String {
    round1(v * 1e3)
}

fn box_words(b: &BoxSpec) -> String {
    let c: Vec<String> = b.center_m.iter().map(|v| mm(*v)).collect();
    let s: Vec<String> = b.size_m.iter().map(|v| mm(*v)).collect();
    format!(
        "{} (centre [{}] mm, size [{}] mm, yaw {}°)",
        b.name,
        c.join(", "),
        s.join(", "),
        round1(b.yaw_rad.to_degrees())
    )
}

fn limits_check(l: &LimitsConfig) -> Check {
    const NAME: &str = "limits";
    let planes: Vec<String> = l
        .planes
        .iter()
        .map(|p| {
            let n: Vec<String> = p.normal.iter().map(|v| format!("{v}")).collect();
            format!(
                "{} (normal [{}], offset {} mm)",
                p.name,
                n.join(", "),
                mm(p.offset_m)
            )
        })
        .collect();
    let none = || "none".to_string();
    let list = |v: Vec<String>| if v.is_empty() { none() } else { v.join(", ") };
    let detail = format!(
        "planes: {}; keep-in: {}; keep-out: {}; tool spheres: {}; margin {} mm",
        list(planes),
        l.keep_in.as_ref().map(box_words).unwrap_or_else(none),
        list(l.keep_out.iter().map(box_words).collect()),
        list(l.spheres.iter().map(|s| s.name.clone()).collect()),
        mm(l.margin_m)
    );
    if l.planes.is_empty() && l.keep_in.is_none() {
        Check::fail(
            NAME,
            detail,
            "nothing bounds where the tool goes: set [limits] planes (the table at least) and \
             a keep_in box in hpd.toml, then `sudo systemctl restart hpd`"
                .into(),
        )
    } else if *l == LimitsConfig::default() {
        Check::warn(
            NAME,
            format!("{detail} (the built-in default: the gate knows only the table)"),
            "describe this cell in [limits] of hpd.toml: keep_out boxes for the blocks and \
             fixtures, a keep_in box around the reach (examples in the file)"
                .into(),
        )
    } else {
        Check::ok(NAME, detail)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(r: &DoctorReport) -> Vec<&str> {
        r.checks.iter().map(|c| c.name.as_str()).collect()
    }

    #[tokio::test]
    async fn a_port_nobody_listens_on_fails_once_naming_host_port_and_timeout() {
        let port = {
            let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap().port()
        };
        let t = RobotTarget {
            host: "127.0.0.1".into(),
            rtde_port: port,
            primary_port: port,
            dashboard_port: port,
        };
        let robot = robot_checks(&t, Duration::from_millis(500)).await;
        let hpd = HpdView::Down {
            socket: "/nowhere/hpd.sock".into(),
            error: "cannot reach hpd".into(),
        };
        let r = DoctorReport::assemble(robot, &hpd);
        assert!(!r.ok);
        assert_eq!(
            names(&r),
            [
                "rtde",
                "primary",
                "dashboard",
                "remote-control",
                "modes",
                "kinematics",
                "speed-slider",
                "hpd",
                "camera",
                "calibration",
                "learner",
                "journal",
                "limits"
            ]
        );
        let fails: Vec<&Check> = r
            .checks
            .iter()
            .filter(|c| c.status == Status::Fail)
            .collect();
        assert_eq!(fails.len(), 2, "{fails:?}");
        assert_eq!(
            fails[0].detail,
            format!(
                "127.0.0.1:{port} did not answer within 0.5 s (connection refused: nothing \
                 listens on that port)"
            )
        );
        assert!(fails[0].fix.as_deref().unwrap().contains("ping 127.0.0.1"));
        assert_eq!(fails[1].name, "hpd");
    }

    #[test]
    fn limits_say_what_bounds_the_tool_and_warn_on_the_bare_default() {
        let default = limits_check(&LimitsConfig::default());
        assert_eq!(default.status, Status::Warn);
        assert!(
            default.detail.starts_with(
                "planes: table (normal [0, 0, 1], offset 0 mm); keep-in: none; keep-out: none"
            ),
            "{}",
            default.detail
        );
        let mut cell = LimitsConfig::default();
        cell.keep_out.push(BoxSpec {
            name: "block-b".into(),
            center_m: [0.1883, -0.3472, 0.08855],
            size_m: [0.04, 0.04, 0.1771],
            yaw_rad: 15f64.to_radians(),
        });
        let c = limits_check(&cell);
        assert_eq!(c.status, Status::Ok);
        assert!(
            c.detail.contains(
                "keep-out: block-b (centre [188.3, -347.2, 88.6] mm, size [40, 40, 177.1] mm, yaw 15°)"
            ),
            "{}",
            c.detail
        );
        let bare = LimitsConfig {
            planes: Vec::new(),
            ..LimitsConfig::default()
        };
        assert_eq!(limits_check(&bare).status, Status::Fail);
    }

    #[test]
    fn modes_other_than_running_and_normal_fail_with_the_way_back() {
        let state = |robot, safety| RtdeState {
            protocol: 2,
            controller: UrControlVersion {
                major: 3,
                minor: 15,
                bugfix: 7,
                build: 1,
            },
            robot_mode: Some(robot),
            safety_mode: Some(safety),
            speed_scaling: Some(1.0),
            speed_fraction: Some(0.5),
        };
        let ok = modes_check(&state(RobotMode::Running, SafetyMode::Normal));
        assert_eq!(ok.status, Status::Ok, "{ok:?}");
        let stop = modes_check(&state(RobotMode::Running, SafetyMode::ProtectiveStop));
        assert_eq!(stop.status, Status::Fail);
        assert!(stop.detail.contains("PROTECTIVE_STOP"), "{}", stop.detail);
        assert!(stop.fix.unwrap().contains("hpctl recover --unlock"));
        let off = modes_check(&state(RobotMode::PowerOff, SafetyMode::Normal));
        assert!(off.fix.unwrap().contains("hpctl recover --power-on"));
        let slow = speed_check(&state(RobotMode::Running, SafetyMode::Normal));
        assert_eq!(slow.status, Status::Warn);
        assert!(slow.detail.starts_with("the speed slider is at 50 %"));
    }

    #[test]
    fn a_cb3_has_no_remote_control_to_check_and_an_e_series_in_local_fails() {
        assert_eq!(remote_check(Some(3), None).status, Status::Skip);
        assert_eq!(remote_check(Some(5), Some(&Ok(true))).status, Status::Ok);
        let local = remote_check(Some(5), Some(&Ok(false)));
        assert_eq!(local.status, Status::Fail);
        assert!(local.fix.unwrap().contains("Remote Control"));
    }

    #[test]
    fn hpd_on_another_controller_than_the_one_checked_is_a_warning() {
        let report = HpdReport {
            version: "0.1.0".into(),
            robot: "192.168.1.10:30004".into(),
            robot_connected: true,
            state_age_s: Some(0.002),
            activity: "idle".into(),
            calibration: None,
            checks: Vec::new(),
            calibration_kinematics: Vec::new(),
        };
        let same = hpd_check("/run/hpreach/hpd.sock", &report, "192.168.1.10:30004");
        assert_eq!(same.status, Status::Ok, "{same:?}");
        assert!(
            same.detail.ends_with("is fresh, 2 ms old"),
            "{}",
            same.detail
        );
        let other = hpd_check("/run/hpreach/hpd.sock", &report, "127.0.0.1:30004");
        assert_eq!(other.status, Status::Warn);
        assert!(other
            .detail
            .ends_with("but the robot checks above asked 127.0.0.1:30004"));
        let stale = HpdReport {
            robot_connected: false,
            state_age_s: None,
            ..report
        };
        let c = hpd_check("/run/hpreach/hpd.sock", &stale, "192.168.1.10:30004");
        assert_eq!(c.status, Status::Fail);
        assert!(c.detail.ends_with("it has had none"), "{}", c.detail);
    }

    #[test]
    fn kinematics_that_changed_since_the_hand_eye_fail_and_unrecorded_ones_warn() {
        let robot = KinematicsInfo {
            checksum: [11, 12, 13, 14, 15, 16],
            ..KinematicsInfo::from_dh(&hp_arm::DhParams::ur3())
        };
        let hpd = |sections: Vec<SectionKinematics>| HpdView::Answered {
            socket: "hpd.sock".into(),
            report: HpdReport {
                version: "0.1.0".into(),
                robot: "127.0.0.1:30004".into(),
                robot_connected: true,
                state_age_s: Some(0.002),
                activity: "idle".into(),
                calibration: Some("calibration.json".into()),
                checks: Vec::new(),
                calibration_kinematics: sections,
            },
        };
        let section = |name: &str, checksum| SectionKinematics {
            section: name.into(),
            checksum,
        };
        let same = kinematics_check(
            &Ok(robot),
            &hpd(vec![section("hand-eye", Some(robot.checksum))]),
        );
        assert_eq!(same.status, Status::Ok, "{same:?}");
        assert!(
            same.detail.contains("the hand-eye calibration"),
            "{}",
            same.detail
        );
        let changed = kinematics_check(
            &Ok(robot),
            &hpd(vec![
                section("hand-eye", Some([11, 12, 13, 14, 15, 17])),
                section("pivot tip", Some(robot.checksum)),
            ]),
        );
        assert_eq!(changed.status, Status::Fail, "{changed:?}");
        assert!(
            changed
                .detail
                .contains("the hand-eye calibration was made with [0xb, 0xc, 0xd, 0xe, 0xf, 0x11]"),
            "{}",
            changed.detail
        );
        assert!(!changed.detail.contains("pivot"), "{}", changed.detail);
        assert!(changed.fix.unwrap().contains("hpctl calib handeye --live"));
        let unknown = kinematics_check(&Ok(robot), &hpd(vec![section("hand-eye", None)]));
        assert_eq!(unknown.status, Status::Warn, "{unknown:?}");
        // Nothing made from flange poses: nothing to compare.
        assert_eq!(
            kinematics_check(&Ok(robot), &hpd(Vec::new())).status,
            Status::Ok
        );
        // No answer from the controller: not checked.
        let none = kinematics_check(&Err("no answer".into()), &hpd(Vec::new()));
        assert_eq!(none.status, Status::Skip);
    }

    #[test]
    fn the_json_has_every_field_of_every_check() {
        let r = DoctorReport::new(vec![Check::skip("camera", "none".into())]);
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"ok": true, "checks": [
                {"name": "camera", "status": "skip", "detail": "none", "fix": null}
            ]})
        );
    }
}
