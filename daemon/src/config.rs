//! hpd's configuration: one TOML file, every value validated at start with an error that
//! names its key. With no file at the default path, the defaults drive the mock UR3 on
//! localhost.

use std::path::{Path, PathBuf};

use hp_arm::{Resolution, RobotModel, DEFAULT_LEVER_M};
use hp_ipc::Strategy;
use serde::Deserialize;

use crate::DaemonError;

/// Where hpd looks for its configuration when no `--config` is given.
pub const DEFAULT_CONFIG_PATH: &str = "/etc/hpreach/hpd.toml";

/// Every setting of hpd, validated. Build with [`Config::load`] or [`Config::from_toml`].
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The robot controller.
    pub robot: RobotConfig,
    /// Motion limits of the safety gate.
    pub motion: MotionConfig,
    /// The reach controller.
    pub reach: ReachConfig,
    /// The iceoryx2 link to hp-learner.
    pub ipc: IpcConfig,
    /// The control socket.
    pub control: ControlConfig,
    /// The reach journal.
    pub journal: JournalConfig,
    /// The stereo camera (stereo mode needs a source and a calibration).
    pub camera: CameraConfig,
}

/// Where frames come from.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSource {
    /// The mock ZED Mini's frame server, `host:port`.
    Mock(String),
    /// A ZED on V4L2, `/dev/videoN` (the number).
    V4l2(i32),
}

/// The stereo camera.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    /// Where frames come from; `None` = no camera (blind only).
    pub source: Option<CameraSource>,
    /// The calibration file (stereo and hand-eye sections, as `hpctl calib` writes it).
    pub calibration: Option<PathBuf>,
    /// Frames averaged per measurement.
    pub frames: usize,
    /// Frames thrown away before measuring (stale buffers queued during the motion).
    pub discard: usize,
    /// Radius around the expected target position the cross mark is looked for in (m).
    pub search_radius_m: f64,
    /// Connect and frame timeout (s).
    pub timeout_s: f64,
}

impl CameraConfig {
    /// Whether stereo mode is available (a source and a calibration).
    pub fn enabled(&self) -> bool {
        self.source.is_some() && self.calibration.is_some()
    }

    /// Checks the combination: a calibration without a source is an error naming the
    /// missing key. A source without a calibration is allowed: hpd then serves captures for
    /// `hpctl calib` and reaches blind only.
    pub fn validate(&self) -> Result<(), DaemonError> {
        match (&self.source, &self.calibration) {
            (None, Some(c)) => Err(bad(
                "camera.address",
                c.display(),
                "camera.calibration is set but no camera.address or camera.device",
            )),
            _ => Ok(()),
        }
    }
}

/// Parses `host:port` of a camera frame server.
pub fn parse_camera_address(key: &str, v: &str) -> Result<CameraSource, DaemonError> {
    let ok = v
        .rsplit_once(':')
        .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok_and(|p| p != 0));
    if !ok || v.chars().any(char::is_whitespace) {
        return Err(bad(key, v, "must be host:port with a port in 1..=65535"));
    }
    Ok(CameraSource::Mock(v.to_string()))
}

/// Parses `/dev/videoN`.
pub fn parse_camera_device(key: &str, v: &str) -> Result<CameraSource, DaemonError> {
    v.strip_prefix("/dev/video")
        .and_then(|n| n.parse::<i32>().ok())
        .filter(|n| (0..=255).contains(n))
        .map(CameraSource::V4l2)
        .ok_or_else(|| bad(key, v, "must be a V4L2 device /dev/videoN"))
}

/// The robot controller's address and start-up.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotConfig {
    /// Controller host name or address.
    pub host: String,
    /// RTDE port (30004).
    pub rtde_port: u16,
    /// Port URScript programs are sent to (30001, the primary interface: it reports program
    /// start, end and errors back).
    pub script_port: u16,
    /// Dashboard server port (29999).
    pub dashboard_port: u16,
    /// Robot model, for nominal kinematics.
    pub model: RobotModel,
    /// RTDE output frequency (Hz): at most 125 on CB3, 500 on e-Series.
    pub rtde_frequency_hz: f64,
    /// Power on and release the brakes through the dashboard at start.
    pub startup_sequence: bool,
}

/// Limits every motion must respect.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionConfig {
    /// The joint grid the controller executes on.
    pub resolution: Resolution,
    /// The largest move of one joint in one motion (rad); at most 10°.
    pub max_step_rad: f64,
    /// Joint speed of movej (rad/s).
    pub speed_rad_s: f64,
    /// Joint acceleration of movej (rad/s²).
    pub acceleration_rad_s2: f64,
    /// The highest speed the gate lets through (rad/s).
    pub max_speed_rad_s: f64,
    /// The highest acceleration the gate lets through (rad/s²).
    pub max_acceleration_rad_s2: f64,
    /// How long a motion may take before it is stopped as failed (s).
    pub motion_timeout_s: f64,
    /// Joint positions of `hpctl home` (rad), inside the working ranges.
    pub home_rad: [f64; 6],
}

/// How reaches are run.
#[derive(Debug, Clone, PartialEq)]
pub struct ReachConfig {
    /// Lever of the minimum displacement (m): the default threshold is resolution × lever.
    pub lever_m: f64,
    /// Fine-loop iteration budget.
    pub max_iterations: u32,
    /// Learner time budget per step (s).
    pub step_time_budget_s: f64,
    /// Strategy asked of the learner.
    pub strategy: Strategy,
    /// Blind mode by default (the model kinematics close the loop, no camera).
    pub blind: bool,
    /// Coarse approach: bring the target within this distance of the tip (m).
    pub coarse_distance_m: f64,
    /// Stereo mode: moves still tried once the measured residual is below the threshold,
    /// when the learner predicts a gain of at least [`Self::polish_min_gain`]. The threshold
    /// says when a reach succeeded, not how close a camera-measured grid point can come; a
    /// polish that measures worse returns to the best pose measured.
    pub polish_steps: u32,
    /// The least predicted gain that is worth a polish move, as a fraction of the minimum
    /// displacement. At 1° the learner's predictions came within 0.05 mm of the camera's
    /// next measurement for half the moves and within 0.12 mm for nine in ten (50 moves of
    /// up to 10°, 40 targets); 0.04 × 2.91 mm = 0.12 mm. A polish that measures worse only
    /// costs the way back to the best pose.
    pub polish_min_gain: f64,
}

/// The iceoryx2 link.
#[derive(Debug, Clone, PartialEq)]
pub struct IpcConfig {
    /// Service-name prefix shared with hp-learner.
    pub prefix: String,
    /// iceoryx2 root directory; `None` = iceoryx2's default.
    pub root_dir: Option<PathBuf>,
    /// Poll for the learner's answer instead of sleeping on its event: a step's round trip
    /// in tens of microseconds instead of hundreds, for a CPU kept busy while a step is out.
    pub busy_poll: bool,
}

/// The control socket.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlConfig {
    /// Path of the Unix socket hpctl connects to.
    pub socket: PathBuf,
}

/// The reach journal.
#[derive(Debug, Clone, PartialEq)]
pub struct JournalConfig {
    /// Append-only JSON-lines file.
    pub path: PathBuf,
}

/// The control socket path when nothing else is configured.
pub const DEFAULT_SOCKET: &str = "/run/hpreach/hpd.sock";
/// The journal path when nothing else is configured.
pub const DEFAULT_JOURNAL: &str = "/var/lib/hpreach/reach-journal.jsonl";

// ---- the file format (everything optional, unknown keys refused) ----

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawConfig {
    robot: RawRobot,
    motion: RawMotion,
    reach: RawReach,
    ipc: RawIpc,
    control: RawControl,
    journal: RawJournal,
    camera: RawCamera,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawCamera {
    address: Option<String>,
    device: Option<String>,
    calibration: Option<PathBuf>,
    frames: Option<u32>,
    discard: Option<u32>,
    search_radius_mm: Option<f64>,
    timeout_s: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawRobot {
    host: Option<String>,
    rtde_port: Option<u16>,
    script_port: Option<u16>,
    dashboard_port: Option<u16>,
    model: Option<String>,
    rtde_frequency_hz: Option<f64>,
    startup_sequence: Option<bool>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawMotion {
    resolution_deg: Option<f64>,
    max_step_deg: Option<f64>,
    speed_deg_s: Option<f64>,
    acceleration_deg_s2: Option<f64>,
    max_speed_deg_s: Option<f64>,
    max_acceleration_deg_s2: Option<f64>,
    motion_timeout_s: Option<f64>,
    home_deg: Option<Vec<f64>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawReach {
    lever_mm: Option<f64>,
    max_iterations: Option<u32>,
    step_time_budget_s: Option<f64>,
    strategy: Option<String>,
    blind: Option<bool>,
    coarse_distance_mm: Option<f64>,
    polish_steps: Option<u32>,
    polish_min_gain: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawIpc {
    prefix: Option<String>,
    root_dir: Option<PathBuf>,
    busy_poll: Option<bool>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawControl {
    socket: Option<PathBuf>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawJournal {
    path: Option<PathBuf>,
}

/// The dotted key and the value text of the TOML line holding byte `at` (where a parse
/// error points), so that a wrong type is reported like any other bad value: by its key.
fn key_at(text: &str, at: usize) -> (String, String) {
    let at = at.min(text.len());
    let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[at..].find('\n').map_or(text.len(), |i| at + i);
    let line = &text[line_start..line_end];
    let section = text[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('[') && l.ends_with(']'))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
    match line.split_once('=') {
        Some((k, v)) => {
            let k = k.trim();
            let key = match section {
                Some(sec) if !sec.is_empty() => format!("{sec}.{k}"),
                _ => k.to_string(),
            };
            (key, v.trim().to_string())
        }
        None => ("<file>".into(), line.trim().to_string()),
    }
}
fn bad(key: &str, value: impl std::fmt::Display, reason: &str) -> DaemonError {
    DaemonError::Config {
        key: key.to_string(),
        value: value.to_string(),
        reason: reason.to_string(),
    }
}

/// A finite number in (lo, hi].
fn in_range(key: &str, v: f64, lo: f64, hi: f64) -> Result<f64, DaemonError> {
    if !v.is_finite() {
        return Err(bad(key, v, "must be a finite number"));
    }
    if v <= lo || v > hi {
        return Err(bad(key, v, &format!("must be in ({lo}, {hi}]")));
    }
    Ok(v)
}

impl Default for Config {
    fn default() -> Self {
        Config::from_toml("").expect("the defaults are valid")
    }
}

impl Config {
    /// The UR3's rated joint speed (rad/s): 180°/s on the base and shoulder joints.
    pub const UR3_MAX_SPEED_RAD_S: f64 = std::f64::consts::PI;
    /// The highest joint acceleration hpd will ever command (rad/s²).
    pub const UR3_MAX_ACCELERATION_RAD_S2: f64 = 15.0;

    /// Loads `path`; when `path` is `None`, [`DEFAULT_CONFIG_PATH`] if it exists, else the
    /// defaults. An explicit path that cannot be read is an error.
    pub fn load(path: Option<&Path>) -> Result<(Self, Option<PathBuf>), DaemonError> {
        let (path, explicit) = match path {
            Some(p) => (p.to_path_buf(), true),
            None => (PathBuf::from(DEFAULT_CONFIG_PATH), false),
        };
        match std::fs::read_to_string(&path) {
            Ok(text) => Ok((Config::from_toml(&text)?, Some(path))),
            Err(e) if !explicit && e.kind() == std::io::ErrorKind::NotFound => {
                Ok((Config::default(), None))
            }
            Err(e) => Err(DaemonError::io(
                format!("read config {}", path.display()),
                e,
            )),
        }
    }

    /// Parses and validates a TOML document.
    pub fn from_toml(text: &str) -> Result<Self, DaemonError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| {
            let (key, value) = e
                .span()
                .map(|span| key_at(text, span.start))
                .unwrap_or_else(|| ("<file>".into(), String::new()));
            DaemonError::Config {
                key,
                value,
                reason: e.message().to_string(),
            }
        })?;
        Config::validate(raw)
    }

    fn validate(raw: RawConfig) -> Result<Self, DaemonError> {
        let r = raw.robot;
        let host = r.host.unwrap_or_else(|| "127.0.0.1".into());
        if host.is_empty() || host.len() > 253 || host.chars().any(|c| c.is_whitespace()) {
            return Err(bad("robot.host", &host, "must be a host name or address"));
        }
        let port = |key: &str, v: Option<u16>, default: u16| match v.unwrap_or(default) {
            0 => Err(bad(key, 0, "must be a port in 1..=65535")),
            p => Ok(p),
        };
        let model_name = r.model.unwrap_or_else(|| "ur3".into());
        let model = model_name
            .parse::<RobotModel>()
            .map_err(|_| bad("robot.model", &model_name, "must be \"ur3\" or \"ur3e\""))?;
        let max_hz = match model {
            RobotModel::Ur3 => 125.0,
            RobotModel::Ur3e => 500.0,
        };
        let robot = RobotConfig {
            rtde_port: port("robot.rtde_port", r.rtde_port, 30004)?,
            script_port: port("robot.script_port", r.script_port, 30001)?,
            dashboard_port: port("robot.dashboard_port", r.dashboard_port, 29999)?,
            rtde_frequency_hz: in_range(
                "robot.rtde_frequency_hz",
                r.rtde_frequency_hz.unwrap_or(max_hz),
                0.0,
                max_hz,
            )?,
            startup_sequence: r.startup_sequence.unwrap_or(false),
            model,
            host,
        };

        let m = raw.motion;
        let res_deg = m.resolution_deg.unwrap_or(1.0);
        let resolution = Resolution::from_deg(res_deg)
            .map_err(|e| bad("motion.resolution_deg", res_deg, &e.to_string()))?;
        let max_step_deg = in_range(
            "motion.max_step_deg",
            m.max_step_deg.unwrap_or(10.0),
            0.0,
            10.0,
        )?;
        let max_speed = in_range(
            "motion.max_speed_deg_s",
            m.max_speed_deg_s.unwrap_or(60.0),
            0.0,
            Self::UR3_MAX_SPEED_RAD_S.to_degrees(),
        )?;
        let max_acc = in_range(
            "motion.max_acceleration_deg_s2",
            m.max_acceleration_deg_s2.unwrap_or(80.0),
            0.0,
            Self::UR3_MAX_ACCELERATION_RAD_S2.to_degrees(),
        )?;
        let speed = in_range(
            "motion.speed_deg_s",
            m.speed_deg_s.unwrap_or(30.0),
            0.0,
            max_speed,
        )?;
        let acc = in_range(
            "motion.acceleration_deg_s2",
            m.acceleration_deg_s2.unwrap_or(60.0),
            0.0,
            max_acc,
        )?;
        let home_deg = m
            .home_deg
            .unwrap_or_else(|| vec![-45.0, -135.0, -45.0, -90.0, 90.0, 135.0]);
        let home_deg: [f64; 6] = home_deg.as_slice().try_into().map_err(|_| {
            bad(
                "motion.home_deg",
                format!("{home_deg:?}"),
                "must hold 6 joint angles",
            )
        })?;
        let home_rad = hp_arm::joints_from_deg(&home_deg);
        hp_arm::JointLimits::working_range()
            .check(&home_rad)
            .map_err(|e| bad("motion.home_deg", format!("{home_deg:?}"), &e.to_string()))?;
        if !resolution.is_on_grid(&home_rad, 1e-9) {
            return Err(bad(
                "motion.home_deg",
                format!("{home_deg:?}"),
                &format!("must lie on the {resolution} grid"),
            ));
        }
        let motion = MotionConfig {
            resolution,
            max_step_rad: max_step_deg.to_radians(),
            speed_rad_s: speed.to_radians(),
            acceleration_rad_s2: acc.to_radians(),
            max_speed_rad_s: max_speed.to_radians(),
            max_acceleration_rad_s2: max_acc.to_radians(),
            motion_timeout_s: in_range(
                "motion.motion_timeout_s",
                m.motion_timeout_s.unwrap_or(30.0),
                0.0,
                600.0,
            )?,
            home_rad,
        };

        let re = raw.reach;
        let strategy_name = re.strategy.unwrap_or_else(|| "parallel+lattice".into());
        let strategy = Strategy::from_name(&strategy_name)
            .ok_or_else(|| {
                bad(
                    "reach.strategy",
                    &strategy_name,
                    "must be one of baseline-no-update, basic, strategy1, strategy2, parallel, parallel+lattice",
                )
            })?;
        let max_iterations = re.max_iterations.unwrap_or(30);
        if max_iterations == 0 || max_iterations > 1000 {
            return Err(bad(
                "reach.max_iterations",
                max_iterations,
                "must be in 1..=1000",
            ));
        }
        let reach = ReachConfig {
            lever_m: in_range(
                "reach.lever_mm",
                re.lever_mm.unwrap_or(DEFAULT_LEVER_M * 1e3),
                0.0,
                1000.0,
            )? / 1e3,
            max_iterations,
            step_time_budget_s: in_range(
                "reach.step_time_budget_s",
                re.step_time_budget_s.unwrap_or(2.0),
                0.0,
                hp_ipc::StepRequest::MAX_TIME_BUDGET_S,
            )?,
            strategy,
            blind: re.blind.unwrap_or(false),
            coarse_distance_m: in_range(
                "reach.coarse_distance_mm",
                re.coarse_distance_mm.unwrap_or(150.0),
                0.0,
                220.0,
            )? / 1e3,
            polish_steps: match re.polish_steps.unwrap_or(2) {
                n @ 0..=20 => n,
                n => return Err(bad("reach.polish_steps", n, "must be in 0..=20")),
            },
            polish_min_gain: in_range(
                "reach.polish_min_gain",
                re.polish_min_gain.unwrap_or(0.04),
                0.0,
                1.0,
            )?,
        };

        let prefix = raw
            .ipc
            .prefix
            .unwrap_or_else(|| hp_ipc::Domain::DEFAULT_PREFIX.into());
        hp_ipc::Domain::new(&prefix).map_err(|e| bad("ipc.prefix", &prefix, &e.to_string()))?;
        if let Some(root) = &raw.ipc.root_dir {
            if !root.is_absolute() {
                return Err(bad(
                    "ipc.root_dir",
                    root.display(),
                    "must be an absolute path",
                ));
            }
        }
        let ipc = IpcConfig {
            prefix,
            root_dir: raw.ipc.root_dir,
            busy_poll: raw.ipc.busy_poll.unwrap_or(false),
        };
        let control = ControlConfig {
            socket: absolute("control.socket", raw.control.socket, DEFAULT_SOCKET)?,
        };
        let journal = JournalConfig {
            path: absolute("journal.path", raw.journal.path, DEFAULT_JOURNAL)?,
        };
        let c = raw.camera;
        let source = match (&c.address, &c.device) {
            (Some(_), Some(d)) => {
                return Err(bad(
                    "camera.device",
                    d,
                    "give camera.address or camera.device, not both",
                ))
            }
            (Some(a), None) => Some(parse_camera_address("camera.address", a)?),
            (None, Some(d)) => Some(parse_camera_device("camera.device", d)?),
            (None, None) => None,
        };
        if let Some(p) = &c.calibration {
            if !p.is_absolute() {
                return Err(bad(
                    "camera.calibration",
                    p.display(),
                    "must be an absolute path",
                ));
            }
        }
        let count = |key: &str, v: Option<u32>, default: u32, lo: u32| {
            let v = v.unwrap_or(default);
            if v < lo || v > 100 {
                Err(bad(key, v, &format!("must be in {lo}..=100")))
            } else {
                Ok(v as usize)
            }
        };
        let camera = CameraConfig {
            source,
            calibration: c.calibration,
            frames: count("camera.frames", c.frames, 5, 1)?,
            discard: count("camera.discard", c.discard, 2, 0)?,
            search_radius_m: in_range(
                "camera.search_radius_mm",
                c.search_radius_mm.unwrap_or(25.0),
                0.0,
                200.0,
            )? / 1e3,
            timeout_s: in_range("camera.timeout_s", c.timeout_s.unwrap_or(5.0), 0.0, 60.0)?,
        };
        camera.validate()?;
        Ok(Config {
            robot,
            motion,
            reach,
            ipc,
            control,
            journal,
            camera,
        })
    }

    /// The iceoryx2 domain of this configuration.
    pub fn domain(&self) -> Result<hp_ipc::Domain, DaemonError> {
        let d = match &self.ipc.root_dir {
            Some(root) => hp_ipc::Domain::isolated(&self.ipc.prefix, root),
            None => hp_ipc::Domain::new(&self.ipc.prefix),
        };
        d.map_err(|e| bad("ipc", &self.ipc.prefix, &e.to_string()))
    }
}

fn absolute(key: &str, v: Option<PathBuf>, default: &str) -> Result<PathBuf, DaemonError> {
    let p = v.unwrap_or_else(|| PathBuf::from(default));
    if !p.is_absolute() {
        return Err(bad(key, p.display(), "must be an absolute path"));
    }
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key_of(text: &str) -> String {
        match Config::from_toml(text) {
            Err(DaemonError::Config { key, .. }) => key,
            other => panic!("expected a config error for {text:?}, got {other:?}"),
        }
    }

    #[test]
    fn no_file_means_the_mock_on_localhost() {
        let c = Config::default();
        assert_eq!(c.robot.host, "127.0.0.1");
        assert_eq!(
            (
                c.robot.rtde_port,
                c.robot.script_port,
                c.robot.dashboard_port
            ),
            (30004, 30001, 29999)
        );
        assert_eq!(c.motion.resolution.step_deg(), 1.0);
        assert_eq!(c.ipc.prefix, "hpreach");
        assert!(!c.ipc.busy_poll, "sleeping on events by default");
        assert_eq!(c.control.socket, PathBuf::from(DEFAULT_SOCKET));
        assert!(!c.camera.enabled(), "no camera by default: blind only");
    }

    #[test]
    fn the_example_file_of_the_systemd_folder_is_valid() {
        let c = Config::from_toml(include_str!("../../systemd/hpd.toml")).unwrap();
        assert!(!c.camera.enabled());
    }

    #[test]
    fn busy_polling_is_asked_for_by_name_and_a_wrong_type_names_the_key() {
        let c = Config::from_toml("[ipc]\nbusy_poll = true\n").unwrap();
        assert!(c.ipc.busy_poll);
        assert_eq!(key_of("[ipc]\nbusy_poll = \"yes\"\n"), "ipc.busy_poll");
        // Any value of a wrong type is named by its key, as out-of-range values are.
        assert_eq!(
            key_of("[robot]\nhost = \"ur3\"\n\n[motion]\nspeed_deg_s = \"fast\"\n"),
            "motion.speed_deg_s"
        );
    }

    #[test]
    fn a_camera_section_is_read() {
        let c = Config::from_toml(
            "[camera]\naddress = \"127.0.0.1:30030\"\ncalibration = \"/etc/hpreach/calibration.json\"\nframes = 3\ndiscard = 0\n",
        )
        .unwrap();
        assert!(c.camera.enabled());
        assert_eq!(
            c.camera.source,
            Some(CameraSource::Mock("127.0.0.1:30030".into()))
        );
        assert_eq!((c.camera.frames, c.camera.discard), (3, 0));
        let c =
            Config::from_toml("[camera]\ndevice = \"/dev/video2\"\ncalibration = \"/c.json\"\n")
                .unwrap();
        assert_eq!(c.camera.source, Some(CameraSource::V4l2(2)));
    }

    #[test]
    fn a_full_file_is_read() {
        let c = Config::from_toml(
            r#"
            [robot]
            host = "10.0.0.2"
            model = "ur3e"
            rtde_frequency_hz = 500
            [motion]
            resolution_deg = 0.1
            speed_deg_s = 20
            [reach]
            strategy = "strategy2"
            blind = true
            [ipc]
            prefix = "cell-2"
            root_dir = "/run/hpreach-ipc"
            [control]
            socket = "/tmp/x.sock"
            "#,
        )
        .unwrap();
        assert_eq!(c.robot.model, RobotModel::Ur3e);
        assert!((c.motion.resolution.step_deg() - 0.1).abs() < 1e-12);
        assert_eq!(c.reach.strategy, Strategy::Strategy2);
        assert!(c.reach.blind);
        assert_eq!(c.ipc.root_dir, Some(PathBuf::from("/run/hpreach-ipc")));
    }

    #[test]
    fn every_bad_value_names_its_key() {
        assert_eq!(key_of("[robot]\nrtde_port = 0"), "robot.rtde_port");
        assert_eq!(key_of("[robot]\nmodel = \"ur5\""), "robot.model");
        assert_eq!(
            key_of("[robot]\nrtde_frequency_hz = 500"),
            "robot.rtde_frequency_hz"
        );
        assert_eq!(key_of("[robot]\nhost = \"\""), "robot.host");
        assert_eq!(
            key_of("[motion]\nresolution_deg = 0"),
            "motion.resolution_deg"
        );
        assert_eq!(
            key_of("[motion]\nresolution_deg = nan"),
            "motion.resolution_deg"
        );
        assert_eq!(key_of("[motion]\nmax_step_deg = 11"), "motion.max_step_deg");
        assert_eq!(
            key_of("[motion]\nspeed_deg_s = 1e308"),
            "motion.speed_deg_s"
        );
        assert_eq!(
            key_of("[motion]\nmax_speed_deg_s = 500"),
            "motion.max_speed_deg_s"
        );
        assert_eq!(
            key_of("[motion]\nacceleration_deg_s2 = -1"),
            "motion.acceleration_deg_s2"
        );
        assert_eq!(key_of("[motion]\nhome_deg = [0, 0, 0]"), "motion.home_deg");
        assert_eq!(
            key_of("[motion]\nhome_deg = [0, 0, 0, 0, 0, 0]"),
            "motion.home_deg"
        );
        assert_eq!(
            key_of("[motion]\nhome_deg = [-45.5, -135, -45, -90, 90, 135]"),
            "motion.home_deg"
        );
        assert_eq!(
            key_of("[motion]\nmotion_timeout_s = inf"),
            "motion.motion_timeout_s"
        );
        assert_eq!(key_of("[reach]\nstrategy = \"lattice\""), "reach.strategy");
        assert_eq!(
            key_of("[reach]\npolish_min_gain = 1.5"),
            "reach.polish_min_gain"
        );
        assert_eq!(key_of("[reach]\npolish_steps = 21"), "reach.polish_steps");
        assert_eq!(
            key_of("[reach]\nmax_iterations = 0"),
            "reach.max_iterations"
        );
        assert_eq!(
            key_of("[reach]\nstep_time_budget_s = 61"),
            "reach.step_time_budget_s"
        );
        assert_eq!(
            key_of("[reach]\ncoarse_distance_mm = 300"),
            "reach.coarse_distance_mm"
        );
        assert_eq!(key_of("[ipc]\nprefix = \"a b\""), "ipc.prefix");
        assert_eq!(key_of("[ipc]\nroot_dir = \"rel\""), "ipc.root_dir");
        assert_eq!(key_of("[control]\nsocket = \"hpd.sock\""), "control.socket");
        assert_eq!(key_of("[journal]\npath = \"j.jsonl\""), "journal.path");
        assert_eq!(
            key_of("[camera]\naddress = \"localhost\""),
            "camera.address"
        );
        assert_eq!(key_of("[camera]\naddress = \"h:0\""), "camera.address");
        assert_eq!(key_of("[camera]\ndevice = \"video0\""), "camera.device");
        assert_eq!(
            key_of("[camera]\naddress = \"h:1\"\ndevice = \"/dev/video0\""),
            "camera.device"
        );
        assert_eq!(
            key_of("[camera]\ncalibration = \"/c.json\""),
            "camera.address"
        );
        // A camera without a calibration serves captures for `hpctl calib`.
        let c = Config::from_toml("[camera]\naddress = \"h:1\"").unwrap();
        assert!(c.camera.source.is_some() && !c.camera.enabled());
        assert_eq!(
            key_of("[camera]\naddress = \"h:1\"\ncalibration = \"c.json\""),
            "camera.calibration"
        );
        assert_eq!(key_of("[camera]\nframes = 0"), "camera.frames");
        assert_eq!(key_of("[camera]\ndiscard = 101"), "camera.discard");
        assert_eq!(
            key_of("[camera]\nsearch_radius_mm = nan"),
            "camera.search_radius_mm"
        );
        assert_eq!(key_of("[camera]\ntimeout_s = 0"), "camera.timeout_s");
    }

    #[test]
    fn unknown_keys_and_syntax_errors_are_refused() {
        let err = Config::from_toml("[robot]\nhots = \"x\"")
            .unwrap_err()
            .to_string();
        assert!(err.contains("hots"), "{err}");
        assert!(Config::from_toml("[robot").is_err());
    }

    #[test]
    fn a_missing_explicit_file_is_an_error_but_a_missing_default_is_not() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("none.toml");
        assert!(Config::load(Some(&missing)).is_err());
        let path = dir.path().join("hpd.toml");
        std::fs::write(&path, "[reach]\nblind = true\n").unwrap();
        let (c, used) = Config::load(Some(&path)).unwrap();
        assert!(c.reach.blind);
        assert_eq!(used, Some(path));
    }
}
