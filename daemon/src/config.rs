//! hpd's configuration: one TOML file, every value validated at start with an error that
//! names its key. With no file at the default path, the defaults drive the mock UR3 on
//! localhost.
//!
//! # The model
//! Each `[section]` of the file is one struct below: its `Default` impl holds the defaults,
//! its `validate` the allowed values, and serde maps it to the file (every key optional,
//! unknown keys refused). Fields hold SI units; a key written in another unit says so
//! (`speed_deg_s`), and a serde adapter (`deg`, `mm`) converts. A value that can be of
//! the wrong kind (a model name, a strategy, a camera address) is refused while parsing;
//! numbers are checked by `validate`, in SI units, and shown in the key's unit. Every error
//! is a [`DaemonError::Config`] naming the key as the file writes it.
//!
//! `systemd/hpd.toml` lists every key with its default; a test keeps it in step.

use std::fmt::Display;
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use hp_arm::{Resolution, RobotModel, DEFAULT_LEVER_M};
use hp_ipc::{StepRequest, Strategy};
use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::DaemonError;

/// Where hpd looks for its configuration when no `--config` is given.
pub const DEFAULT_CONFIG_PATH: &str = "/etc/hpreach/hpd.toml";
/// The control socket path when nothing else is configured.
pub const DEFAULT_SOCKET: &str = "/run/hpreach/hpd.sock";
/// The journal path when nothing else is configured.
pub const DEFAULT_JOURNAL: &str = "/var/log/hpreach/reach-journal.jsonl";
/// Where reach recordings go when nothing else is configured.
pub const DEFAULT_RECORDINGS: &str = "/var/log/hpreach/recordings";
/// The named targets' file when nothing else is configured: hpd's own state.
pub const DEFAULT_TARGETS: &str = "/var/lib/hpreach/targets.toml";

/// Every setting of hpd. Build with [`Config::load`] or [`Config::from_toml`], which
/// validate; the default is valid.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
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
    /// Where the tool may go: safety planes, keep-in and keep-out boxes.
    pub limits: LimitsConfig,
    /// Reach recordings (MCAP for Foxglove).
    pub record: RecordConfig,
    /// The named targets.
    pub targets: TargetsConfig,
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
            Ok(text) => match Config::from_toml(&text) {
                Ok(c) => Ok((c, Some(path))),
                Err(DaemonError::Config { key, value, reason }) => Err(DaemonError::ConfigFile {
                    line: line_of(&text, &key),
                    file: path,
                    key,
                    value,
                    reason,
                }),
                Err(e) => Err(e),
            },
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
        let parse_error = |e: toml::de::Error| {
            let (key, value) = e
                .span()
                .map(|span| key_at(text, span.start))
                .unwrap_or_else(|| ("<file>".into(), String::new()));
            DaemonError::Config {
                key,
                value,
                reason: e.message().trim().replace('\n', " "),
            }
        };
        let mut config: Config = toml::from_str(text).map_err(parse_error)?;
        // Two rules the parsed values cannot tell, as they depend on which keys are given.
        let doc: toml::Table = text.parse().map_err(parse_error)?;
        let given = |section: &str, key: &str| doc.get(section).and_then(|s| s.get(key));
        if let (Some(_), Some(device)) = (given("camera", "address"), given("camera", "device")) {
            return Err(bad(
                "camera.device",
                device.as_str().unwrap_or_default(),
                "give camera.address or camera.device, not both",
            ));
        }
        if given("robot", "rtde_frequency_hz").is_none() {
            config.robot.rtde_frequency_hz = max_rtde_frequency_hz(config.robot.model);
        }
        config.validate()?;
        Ok(config)
    }

    /// Checks every section; the first value out of range is the error.
    pub fn validate(&self) -> Result<(), DaemonError> {
        self.robot.validate()?;
        self.motion.validate()?;
        self.reach.validate()?;
        self.ipc.validate()?;
        self.control.validate()?;
        absolute("journal.path", &self.journal.path)?;
        absolute("targets.path", &self.targets.path)?;
        self.camera.validate()?;
        self.limits.validate()?;
        self.record.validate()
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

/// `[robot]`: the controller's address and start-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Controller host name or address.
    pub host: String,
    /// RTDE port.
    pub rtde_port: u16,
    /// Port URScript programs are sent to (the primary interface: it reports program start,
    /// end and errors back).
    pub script_port: u16,
    /// Dashboard server port.
    pub dashboard_port: u16,
    /// Robot model, for nominal kinematics.
    #[serde(with = "model")]
    pub model: RobotModel,
    /// RTDE output frequency (Hz); a file that does not give it gets the model's highest.
    pub rtde_frequency_hz: f64,
    /// Power on and release the brakes through the dashboard at start.
    pub startup_sequence: bool,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            host: "127.0.0.1".into(),
            rtde_port: 30004,
            script_port: 30001,
            dashboard_port: 29999,
            model: RobotModel::Ur3,
            rtde_frequency_hz: max_rtde_frequency_hz(RobotModel::Ur3),
            startup_sequence: false,
        }
    }
}

/// The highest RTDE output rate of a model (Hz): 125 on CB3, 500 on e-Series.
fn max_rtde_frequency_hz(model: RobotModel) -> f64 {
    match model {
        RobotModel::Ur3 => 125.0,
        RobotModel::Ur3e => 500.0,
    }
}

impl RobotConfig {
    fn validate(&self) -> Result<(), DaemonError> {
        let host = &self.host;
        if host.is_empty() || host.len() > 253 || host.chars().any(char::is_whitespace) {
            return Err(bad("robot.host", host, "must be a host name or address"));
        }
        within("robot.rtde_port", self.rtde_port, 1..=u16::MAX)?;
        within("robot.script_port", self.script_port, 1..=u16::MAX)?;
        within("robot.dashboard_port", self.dashboard_port, 1..=u16::MAX)?;
        let max_hz = max_rtde_frequency_hz(self.model);
        Unit::Si.up_to("robot.rtde_frequency_hz", self.rtde_frequency_hz, max_hz)
    }
}

/// `[motion]`: limits every motion must respect.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionConfig {
    /// The joint grid the controller executes on.
    #[serde(rename = "resolution_deg", with = "resolution_deg")]
    pub resolution: Resolution,
    /// The largest move of one joint in one motion (rad); at most 10°.
    #[serde(rename = "max_step_deg", with = "deg")]
    pub max_step_rad: f64,
    /// Joint speed of movej (rad/s).
    #[serde(rename = "speed_deg_s", with = "deg")]
    pub speed_rad_s: f64,
    /// Joint acceleration of movej (rad/s²).
    #[serde(rename = "acceleration_deg_s2", with = "deg")]
    pub acceleration_rad_s2: f64,
    /// The highest speed the gate lets through (rad/s).
    #[serde(rename = "max_speed_deg_s", with = "deg")]
    pub max_speed_rad_s: f64,
    /// The highest acceleration the gate lets through (rad/s²).
    #[serde(rename = "max_acceleration_deg_s2", with = "deg")]
    pub max_acceleration_rad_s2: f64,
    /// How long a motion may take before it is stopped as failed (s).
    pub motion_timeout_s: f64,
    /// Joint positions of `hpctl home` (rad), inside the working ranges, on the grid.
    #[serde(rename = "home_deg", with = "deg")]
    pub home_rad: [f64; 6],
}

impl Default for MotionConfig {
    fn default() -> Self {
        let deg = |v: f64| Unit::Deg.to_si(v);
        MotionConfig {
            resolution: Resolution::from_deg(1.0).expect("1° is a resolution"),
            max_step_rad: deg(10.0),
            speed_rad_s: deg(30.0),
            acceleration_rad_s2: deg(60.0),
            max_speed_rad_s: deg(60.0),
            max_acceleration_rad_s2: deg(80.0),
            motion_timeout_s: 30.0,
            home_rad: [-45.0, -135.0, -45.0, -90.0, 90.0, 135.0].map(deg),
        }
    }
}

impl MotionConfig {
    fn validate(&self) -> Result<(), DaemonError> {
        use Unit::{Deg, Si};
        let (speed, max_speed) = (self.speed_rad_s, self.max_speed_rad_s);
        let (acc, max_acc) = (self.acceleration_rad_s2, self.max_acceleration_rad_s2);
        let ur3_speed = Config::UR3_MAX_SPEED_RAD_S;
        let ur3_acc = Config::UR3_MAX_ACCELERATION_RAD_S2;
        Deg.up_to("motion.max_step_deg", self.max_step_rad, Deg.to_si(10.0))?;
        Deg.up_to("motion.max_speed_deg_s", max_speed, ur3_speed)?;
        Deg.up_to("motion.max_acceleration_deg_s2", max_acc, ur3_acc)?;
        Deg.up_to("motion.speed_deg_s", speed, max_speed)?;
        Deg.up_to("motion.acceleration_deg_s2", acc, max_acc)?;
        let home = || format!("{:?}", self.home_rad.map(|v| Deg.as_written(v)));
        hp_arm::JointLimits::working_range()
            .check(&self.home_rad)
            .map_err(|e| bad("motion.home_deg", home(), &e.to_string()))?;
        if !self.resolution.is_on_grid(&self.home_rad, 1e-9) {
            let why = format!("must lie on the {} grid", self.resolution);
            return Err(bad("motion.home_deg", home(), &why));
        }
        Si.up_to("motion.motion_timeout_s", self.motion_timeout_s, 600.0)
    }
}

/// `[reach]`: how reaches are run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReachConfig {
    /// Lever of the minimum displacement (m): the default threshold is resolution × lever.
    #[serde(rename = "lever_mm", with = "mm")]
    pub lever_m: f64,
    /// Fine-loop iteration budget.
    pub max_iterations: u32,
    /// Learner time budget per step (s).
    pub step_time_budget_s: f64,
    /// Strategy asked of the learner.
    #[serde(with = "strategy")]
    pub strategy: Strategy,
    /// Blind mode by default (the model kinematics close the loop, no camera).
    pub blind: bool,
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

impl Default for ReachConfig {
    fn default() -> Self {
        ReachConfig {
            lever_m: DEFAULT_LEVER_M,
            max_iterations: 30,
            step_time_budget_s: 2.0,
            strategy: Strategy::ParallelLattice,
            blind: false,
            polish_steps: 2,
            polish_min_gain: 0.04,
        }
    }
}

impl ReachConfig {
    fn validate(&self) -> Result<(), DaemonError> {
        use Unit::{Mm, Si};
        within("reach.max_iterations", self.max_iterations, 1..=1000)?;
        Mm.up_to("reach.lever_mm", self.lever_m, Mm.to_si(1000.0))?;
        let (budget, max_budget) = (self.step_time_budget_s, StepRequest::MAX_TIME_BUDGET_S);
        Si.up_to("reach.step_time_budget_s", budget, max_budget)?;
        within("reach.polish_steps", self.polish_steps, 0..=20)?;
        Si.up_to("reach.polish_min_gain", self.polish_min_gain, 1.0)
    }
}

/// `[limits]`: where the tool may go, in the robot base frame, checked by the safety gate
/// for every motion along its whole joint path (see [`crate::limits`]).
///
/// The tool is modelled as points and spheres fixed to the flange: the needle tip, points
/// along the needle every [`Self::needle_step_m`] back to the flange, and
/// [`Self::spheres`] (the flange and the camera). Every one stays on the allowed side of
/// every safety plane and outside every keep-out box; the tip also stays inside the
/// keep-in box. Between the samples the gate checks, a point may cross a limit by at most
/// [`Self::margin_m`]: put the planes and boxes that much inside what must not be touched.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LimitsConfig {
    /// The most a point of the tool may cross a limit between the gate's samples (m).
    #[serde(rename = "margin_mm", with = "mm")]
    pub margin_m: f64,
    /// Safety planes: every point and sphere of the tool stays where normal · p ≥ offset.
    pub planes: Vec<PlaneSpec>,
    /// A box the needle tip stays inside; `None`: no keep-in box.
    pub keep_in: Option<BoxSpec>,
    /// Boxes no part of the tool enters (the blocks on the table), but for the needle at
    /// the reach target (see [`Self::target_radius_m`]).
    pub keep_out: Vec<BoxSpec>,
    /// Spheres fixed to the flange (flange frame) that bound the flange and the camera.
    pub spheres: Vec<SphereSpec>,
    /// Spacing of the points checked along the needle, from the tip back to the flange (m).
    #[serde(rename = "needle_step_mm", with = "mm")]
    pub needle_step_m: f64,
    /// How far above the target, back along the needle, a coarse approach that must come
    /// down onto a face stops before it descends (m).
    #[serde(rename = "approach_mm", with = "mm")]
    pub approach_m: f64,
    /// The needle may enter a keep-out box only within this distance of the reach target
    /// (m), and only when the target is this close to the box: the mark is on its face.
    #[serde(rename = "target_radius_mm", with = "mm")]
    pub target_radius_m: f64,
    /// ... and no deeper than this below the box's surface (m).
    #[serde(rename = "face_depth_mm", with = "mm")]
    pub face_depth_m: f64,
}

impl Default for LimitsConfig {
    fn default() -> Self {
        let mm = |v: f64| Unit::Mm.to_si(v);
        // The nominal ZED Mini mount of hp_stereo::default_hand_eye: the camera body
        // (124.5 × 30.5 × 26.5 mm) centred 54.3 mm off the needle, 8.8 mm below the flange,
        // in three spheres of 29 mm along its width.
        let camera = |name: &str, x_mm: f64| SphereSpec {
            name: name.into(),
            center_m: [mm(x_mm), mm(-54.3), mm(8.8)],
            radius_m: mm(29.0),
        };
        LimitsConfig {
            margin_m: mm(1.0),
            planes: vec![PlaneSpec {
                name: "table".into(),
                normal: [0.0, 0.0, 1.0],
                offset_m: 0.0,
            }],
            keep_in: None,
            keep_out: Vec::new(),
            spheres: vec![
                SphereSpec {
                    name: "flange".into(),
                    center_m: [0.0, 0.0, 0.0],
                    radius_m: mm(40.0),
                },
                camera("camera-left", -41.5),
                camera("camera-middle", 0.0),
                camera("camera-right", 41.5),
            ],
            needle_step_m: mm(20.0),
            approach_m: mm(30.0),
            target_radius_m: mm(10.0),
            face_depth_m: mm(3.0),
        }
    }
}

impl LimitsConfig {
    fn validate(&self) -> Result<(), DaemonError> {
        use Unit::Mm;
        Mm.up_to("limits.margin_mm", self.margin_m, Mm.to_si(10.0))?;
        Mm.up_to("limits.needle_step_mm", self.needle_step_m, Mm.to_si(100.0))?;
        Mm.up_to("limits.approach_mm", self.approach_m, Mm.to_si(200.0))?;
        Mm.up_to(
            "limits.target_radius_mm",
            self.target_radius_m,
            Mm.to_si(50.0),
        )?;
        Mm.up_to("limits.face_depth_mm", self.face_depth_m, Mm.to_si(20.0))?;
        for p in &self.planes {
            p.validate("limits.planes")?;
        }
        if let Some(b) = &self.keep_in {
            b.validate("limits.keep_in")?;
        }
        for b in &self.keep_out {
            b.validate("limits.keep_out")?;
        }
        for s in &self.spheres {
            s.validate("limits.spheres")?;
        }
        Ok(())
    }
}

/// A safety plane: the allowed side is where `normal · p ≥ offset` (base frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlaneSpec {
    /// Its name, in refusals.
    pub name: String,
    /// The normal toward the allowed side (any length but zero; it is normalised).
    pub normal: [f64; 3],
    /// The plane's offset along the unit normal (m).
    #[serde(rename = "offset_mm", with = "mm", default)]
    pub offset_m: f64,
}

impl PlaneSpec {
    fn validate(&self, key: &str) -> Result<(), DaemonError> {
        let n = self.normal;
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if !(len.is_finite() && len > 1e-9) {
            return Err(bad(
                &format!("{key}.normal"),
                format!("{n:?}"),
                "must be a finite, non-zero vector",
            ));
        }
        finite_values(&format!("{key}.offset_mm"), &[self.offset_m])
    }
}

/// A box, base frame: its centre, its size along its own axes, turned about the base z axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Its name, in refusals.
    pub name: String,
    /// Centre (m).
    #[serde(rename = "center_mm", with = "mm")]
    pub center_m: [f64; 3],
    /// Extent along its x, y, z (m), all positive.
    #[serde(rename = "size_mm", with = "mm")]
    pub size_m: [f64; 3],
    /// Rotation about the base z axis (rad).
    #[serde(rename = "yaw_deg", with = "deg", default)]
    pub yaw_rad: f64,
}

impl BoxSpec {
    fn validate(&self, key: &str) -> Result<(), DaemonError> {
        let key = format!("{key}.{}", self.name);
        finite_values(&format!("{key}.center_mm"), &self.center_m)?;
        finite_values(&format!("{key}.yaw_deg"), &[self.yaw_rad])?;
        for s in self.size_m {
            Unit::Mm.up_to(&format!("{key}.size_mm"), s, Unit::Mm.to_si(10_000.0))?;
        }
        Ok(())
    }
}

/// A sphere fixed to the flange (flange frame): a part of the tool that must stay clear.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereSpec {
    /// Its name, in refusals.
    pub name: String,
    /// Centre in the flange frame (m).
    #[serde(rename = "center_mm", with = "mm")]
    pub center_m: [f64; 3],
    /// Radius (m).
    #[serde(rename = "radius_mm", with = "mm")]
    pub radius_m: f64,
}

impl SphereSpec {
    fn validate(&self, key: &str) -> Result<(), DaemonError> {
        let key = format!("{key}.{}", self.name);
        finite_values(&format!("{key}.center_mm"), &self.center_m)?;
        Unit::Mm.up_to(
            &format!("{key}.radius_mm"),
            self.radius_m,
            Unit::Mm.to_si(500.0),
        )
    }
}

fn finite_values(key: &str, values: &[f64]) -> Result<(), DaemonError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(bad(key, v, "must be a finite number")),
        None => Ok(()),
    }
}

/// `[ipc]`: the iceoryx2 link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IpcConfig {
    /// Service-name prefix shared with hp-learner.
    pub prefix: String,
    /// iceoryx2 root directory; `None` = iceoryx2's default.
    pub root_dir: Option<PathBuf>,
    /// Poll for the learner's answer instead of sleeping on its event: a step's round trip
    /// in tens of microseconds instead of hundreds, for a CPU kept busy while a step is out.
    pub busy_poll: bool,
}

impl Default for IpcConfig {
    fn default() -> Self {
        IpcConfig {
            prefix: hp_ipc::Domain::DEFAULT_PREFIX.into(),
            root_dir: None,
            busy_poll: false,
        }
    }
}

impl IpcConfig {
    fn validate(&self) -> Result<(), DaemonError> {
        hp_ipc::Domain::new(&self.prefix)
            .map_err(|e| bad("ipc.prefix", &self.prefix, &e.to_string()))?;
        match &self.root_dir {
            Some(root) => absolute("ipc.root_dir", root),
            None => Ok(()),
        }
    }
}

/// `[control]`: the control socket.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Path of the Unix socket hpctl connects to (absolute). Its stop socket lies next to
    /// it ([`crate::protocol::stop_socket_path`]).
    pub socket: PathBuf,
    /// Connections open at once on the control socket; more are refused. Far below the
    /// unit's `LimitNOFILE`, so that hpd keeps descriptors for the robot, the camera, the
    /// journal and the stop socket whatever clients do.
    pub max_connections: u32,
    /// Connections one user (uid, by `SO_PEERCRED`) may hold open at once: one account
    /// cannot take every connection from the others.
    pub max_connections_per_uid: u32,
    /// A connection that sends no request for this long while no command of it runs is
    /// closed (s), and so is one whose replies are not read for this long.
    pub idle_timeout_s: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            socket: DEFAULT_SOCKET.into(),
            max_connections: 256,
            max_connections_per_uid: 32,
            idle_timeout_s: 120.0,
        }
    }
}

impl ControlConfig {
    /// The most connections [`ControlConfig::max_connections`] may allow: a quarter of the
    /// unit's `LimitNOFILE=4096`.
    pub const MAX_CONNECTIONS: u32 = 1024;

    fn validate(&self) -> Result<(), DaemonError> {
        absolute("control.socket", &self.socket)?;
        within(
            "control.max_connections",
            self.max_connections,
            1..=Self::MAX_CONNECTIONS,
        )?;
        within(
            "control.max_connections_per_uid",
            self.max_connections_per_uid,
            1..=self.max_connections,
        )?;
        Unit::Si.up_to("control.idle_timeout_s", self.idle_timeout_s, 86_400.0)
    }
}

/// `[journal]`: the reach journal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JournalConfig {
    /// Append-only JSON-lines file (absolute).
    pub path: PathBuf,
}

impl Default for JournalConfig {
    fn default() -> Self {
        JournalConfig {
            path: DEFAULT_JOURNAL.into(),
        }
    }
}

/// `[record]`: reach recordings, one MCAP file per reach named by its reach id
/// ([`crate::record`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordConfig {
    /// Record every reach, not only those whose request asks for it.
    pub enabled: bool,
    /// The folder the recordings go to (absolute; made at the first recording).
    pub dir: PathBuf,
    /// The mock UR3's control address (`host:port`): its truth (tip, target) is recorded
    /// beside hpd's own view. Only a simulated cell has one; hpd's control path never reads
    /// it.
    pub truth: Option<String>,
    /// Serve the live view: the recordings' channels over Foxglove's WebSocket protocol,
    /// as they happen (off by default).
    pub live: bool,
    /// Where the live view listens (`ip:port`; port 0 = any free port, which hpd logs and
    /// `hpctl status` reports). Loopback unless configured: any other address lets
    /// whoever reaches it watch the cell, and hpd warns naming it.
    pub live_bind: std::net::SocketAddr,
}

/// Where the live view listens when nothing else is configured.
pub const DEFAULT_LIVE_BIND: std::net::SocketAddr = std::net::SocketAddr::V4(
    std::net::SocketAddrV4::new(std::net::Ipv4Addr::LOCALHOST, 8765),
);

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig {
            enabled: false,
            dir: DEFAULT_RECORDINGS.into(),
            truth: None,
            live: false,
            live_bind: DEFAULT_LIVE_BIND,
        }
    }
}

/// `[targets]`: the named targets (`hpctl target add`, `hpctl reach NAME`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetsConfig {
    /// The file hpd keeps them in (absolute); hpd writes it, atomically.
    pub path: PathBuf,
}

impl Default for TargetsConfig {
    fn default() -> Self {
        TargetsConfig {
            path: DEFAULT_TARGETS.into(),
        }
    }
}

impl RecordConfig {
    fn validate(&self) -> Result<(), DaemonError> {
        absolute("record.dir", &self.dir)?;
        if let Some(t) = &self.truth {
            if std::net::ToSocketAddrs::to_socket_addrs(t.as_str()).is_err() {
                return Err(bad(
                    "record.truth",
                    t,
                    "must be the mock's control address as host:port",
                ));
            }
        }
        Ok(())
    }
}

/// `[camera]`: the stereo camera. The file gives the source as one of two keys (`address`
/// or `device`) where this struct holds one value, so serde reads and writes this section
/// through `CameraFile`, the file's shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "CameraFile", into = "CameraFile")]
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
    /// Frame rate asked of a V4L2 camera (Hz); `None`: a ZED mode's default rate, or
    /// another camera's own default.
    pub fps: Option<f64>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            source: None,
            calibration: None,
            frames: 5,
            discard: 2,
            search_radius_m: Unit::Mm.to_si(25.0),
            timeout_s: 5.0,
            fps: None,
        }
    }
}

impl CameraConfig {
    /// Whether stereo mode is available (a source and a calibration).
    pub fn enabled(&self) -> bool {
        self.source.is_some() && self.calibration.is_some()
    }

    /// Checks the values and their combination: a calibration without a source is an error
    /// naming the missing key. A source without a calibration is allowed: hpd then serves
    /// captures for `hpctl calib` and reaches blind only.
    pub fn validate(&self) -> Result<(), DaemonError> {
        if let Some(c) = &self.calibration {
            absolute("camera.calibration", c)?;
        }
        within("camera.frames", self.frames, 1..=100)?;
        within("camera.discard", self.discard, 0..=100)?;
        let radius_max = Unit::Mm.to_si(200.0);
        Unit::Mm.up_to("camera.search_radius_mm", self.search_radius_m, radius_max)?;
        Unit::Si.up_to("camera.timeout_s", self.timeout_s, 60.0)?;
        if let Some(fps) = self.fps {
            Unit::Si.up_to("camera.fps", fps, 240.0)?;
        }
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

/// Where frames come from.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSource {
    /// The mock ZED Mini's frame server, `host:port`.
    Mock(String),
    /// A ZED on V4L2, `/dev/videoN` (the number).
    V4l2(i32),
}

impl CameraSource {
    fn from_address(v: &str) -> Result<Self, &'static str> {
        let ok = v
            .rsplit_once(':')
            .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok_and(|p| p != 0));
        if !ok || v.chars().any(char::is_whitespace) {
            return Err("must be host:port with a port in 1..=65535");
        }
        Ok(CameraSource::Mock(v.to_string()))
    }

    fn from_device(v: &str) -> Result<Self, &'static str> {
        v.strip_prefix("/dev/video")
            .and_then(|n| n.parse::<i32>().ok())
            .filter(|n| (0..=255).contains(n))
            .map(CameraSource::V4l2)
            .ok_or("must be a V4L2 device /dev/videoN")
    }
}

/// As the file writes it: `host:port` or `/dev/videoN`.
impl Display for CameraSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CameraSource::Mock(address) => f.write_str(address),
            CameraSource::V4l2(n) => write!(f, "/dev/video{n}"),
        }
    }
}

impl Serialize for CameraSource {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// Parses `host:port` of a camera frame server; errors name `key`.
pub fn parse_camera_address(key: &str, v: &str) -> Result<CameraSource, DaemonError> {
    CameraSource::from_address(v).map_err(|why| bad(key, v, why))
}

/// Parses `/dev/videoN`; errors name `key`.
pub fn parse_camera_device(key: &str, v: &str) -> Result<CameraSource, DaemonError> {
    CameraSource::from_device(v).map_err(|why| bad(key, v, why))
}

/// The `[camera]` section as the file writes it, defaults and all from [`CameraConfig`].
/// Giving both `address` and `device` is refused by [`Config::from_toml`].
#[derive(Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct CameraFile {
    #[serde(deserialize_with = "camera_address")]
    address: Option<CameraSource>,
    #[serde(deserialize_with = "camera_device")]
    device: Option<CameraSource>,
    calibration: Option<PathBuf>,
    frames: usize,
    discard: usize,
    #[serde(rename = "search_radius_mm", with = "mm")]
    search_radius_m: f64,
    timeout_s: f64,
    fps: Option<f64>,
}

impl Default for CameraFile {
    fn default() -> Self {
        CameraConfig::default().into()
    }
}

impl From<CameraConfig> for CameraFile {
    fn from(c: CameraConfig) -> Self {
        let (address, device) = match c.source {
            Some(s @ CameraSource::Mock(_)) => (Some(s), None),
            Some(s @ CameraSource::V4l2(_)) => (None, Some(s)),
            None => (None, None),
        };
        CameraFile {
            address,
            device,
            calibration: c.calibration,
            frames: c.frames,
            discard: c.discard,
            search_radius_m: c.search_radius_m,
            timeout_s: c.timeout_s,
            fps: c.fps,
        }
    }
}

impl From<CameraFile> for CameraConfig {
    fn from(f: CameraFile) -> Self {
        CameraConfig {
            source: f.address.or(f.device),
            calibration: f.calibration,
            frames: f.frames,
            discard: f.discard,
            search_radius_m: f.search_radius_m,
            timeout_s: f.timeout_s,
            fps: f.fps,
        }
    }
}

fn camera_address<'de, D: Deserializer<'de>>(d: D) -> Result<Option<CameraSource>, D::Error> {
    let v = String::deserialize(d)?;
    CameraSource::from_address(&v)
        .map(Some)
        .map_err(D::Error::custom)
}

fn camera_device<'de, D: Deserializer<'de>>(d: D) -> Result<Option<CameraSource>, D::Error> {
    let v = String::deserialize(d)?;
    CameraSource::from_device(&v)
        .map(Some)
        .map_err(D::Error::custom)
}

// ---- units and checks ----

/// The unit a key is written in, for the SI value its field holds.
#[derive(Debug, Clone, Copy)]
enum Unit {
    /// The file's unit is the field's (s, Hz, a count).
    Si,
    /// Degrees in the file, radians in the field.
    Deg,
    /// Millimetres in the file, metres in the field.
    Mm,
}

impl Unit {
    fn to_si(self, v: f64) -> f64 {
        match self {
            Unit::Si => v,
            Unit::Deg => v.to_radians(),
            Unit::Mm => v / 1e3,
        }
    }

    /// Back to the file's unit, to 12 significant digits: the conversions' last-bit noise
    /// would show 30° as 29.999999999999996.
    fn as_written(self, v: f64) -> f64 {
        significant(match self {
            Unit::Si => v,
            Unit::Deg => v.to_degrees(),
            Unit::Mm => v * 1e3,
        })
    }

    /// Checks that the SI value `v` of `key` is finite, positive and at most `max`; the
    /// error shows them in this unit.
    fn up_to(self, key: &str, v: f64, max: f64) -> Result<(), DaemonError> {
        let shown = self.as_written(v);
        if !v.is_finite() {
            return Err(bad(key, shown, "must be a finite number"));
        }
        if v <= 0.0 || v > max {
            let why = format!("must be in (0, {}]", self.as_written(max));
            return Err(bad(key, shown, &why));
        }
        Ok(())
    }
}

/// `v` to 12 significant digits, as a person wrote it: unit conversions' last-bit noise
/// would show 1.5° as 1.5000000000000002.
pub(crate) fn significant(v: f64) -> f64 {
    format!("{v:.11e}").parse().unwrap_or(v)
}

/// A field value a [`Unit`] converts: one number, or the six joints of a pose.
trait Scaled: Sized + Serialize + for<'de> Deserialize<'de> {
    fn scaled(&self, f: impl Fn(f64) -> f64) -> Self;
}

impl Scaled for f64 {
    fn scaled(&self, f: impl Fn(f64) -> f64) -> Self {
        f(*self)
    }
}

impl Scaled for [f64; 3] {
    fn scaled(&self, f: impl Fn(f64) -> f64) -> Self {
        self.map(f)
    }
}

impl Scaled for [f64; 6] {
    fn scaled(&self, f: impl Fn(f64) -> f64) -> Self {
        self.map(f)
    }
}

/// `#[serde(with = "deg")]`: a field in radians, written in degrees.
mod deg {
    use super::{Scaled, Unit};

    pub fn serialize<T: Scaled, S: serde::Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
        v.scaled(|v| Unit::Deg.as_written(v)).serialize(s)
    }

    pub fn deserialize<'de, T: Scaled, D: serde::Deserializer<'de>>(d: D) -> Result<T, D::Error> {
        Ok(T::deserialize(d)?.scaled(|v| Unit::Deg.to_si(v)))
    }
}

/// `#[serde(with = "mm")]`: a field in metres, written in millimetres.
mod mm {
    use super::{Scaled, Unit};

    pub fn serialize<T: Scaled, S: serde::Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
        v.scaled(|v| Unit::Mm.as_written(v)).serialize(s)
    }

    pub fn deserialize<'de, T: Scaled, D: serde::Deserializer<'de>>(d: D) -> Result<T, D::Error> {
        Ok(T::deserialize(d)?.scaled(|v| Unit::Mm.to_si(v)))
    }
}

/// `motion.resolution_deg`: the grid step in degrees.
mod resolution_deg {
    use super::*;

    pub fn serialize<S: Serializer>(r: &Resolution, s: S) -> Result<S::Ok, S::Error> {
        Unit::Deg.as_written(r.step_rad()).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Resolution, D::Error> {
        Resolution::from_deg(f64::deserialize(d)?).map_err(D::Error::custom)
    }
}

/// `robot.model`: `"ur3"` or `"ur3e"`, in any case.
mod model {
    use super::*;

    pub fn serialize<S: Serializer>(m: &RobotModel, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(m.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<RobotModel, D::Error> {
        let name = String::deserialize(d)?;
        name.parse()
            .map_err(|_| D::Error::custom("must be \"ur3\" or \"ur3e\""))
    }
}

/// `reach.strategy`: a strategy by its name.
mod strategy {
    use super::*;

    pub fn serialize<S: Serializer>(st: &Strategy, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(st.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Strategy, D::Error> {
        let name = String::deserialize(d)?;
        Strategy::from_name(&name).ok_or_else(|| {
            let names: Vec<_> = Strategy::ALL.iter().map(|s| s.name()).collect();
            D::Error::custom(format!("must be one of {}", names.join(", ")))
        })
    }
}

fn bad(key: &str, value: impl Display, reason: &str) -> DaemonError {
    DaemonError::Config {
        key: key.to_string(),
        value: value.to_string(),
        reason: reason.to_string(),
    }
}

/// A count or port in `range`.
fn within<T: PartialOrd + Display>(
    key: &str,
    v: T,
    range: RangeInclusive<T>,
) -> Result<(), DaemonError> {
    if !range.contains(&v) {
        let why = format!("must be in {}..={}", range.start(), range.end());
        return Err(bad(key, v, &why));
    }
    Ok(())
}

fn absolute(key: &str, p: &Path) -> Result<(), DaemonError> {
    if !p.is_absolute() {
        return Err(bad(key, p.display(), "must be an absolute path"));
    }
    Ok(())
}

/// The dotted key and the value text of the TOML line holding byte `at` (where a parse
/// error points), so that a wrong type is reported like any other bad value: by its key.
/// The line (1-based) where `key` (`section.name`) is written in `text`.
fn line_of(text: &str, key: &str) -> Option<usize> {
    let (section, name) = key.rsplit_once('.').unwrap_or(("", key));
    let mut current = String::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.starts_with('[') && l.ends_with(']') {
            current = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        } else if let Some((k, _)) = l.split_once('=') {
            let k = k.trim();
            if (current == section && k == name) || (current.is_empty() && k == key) {
                return Some(i + 1);
            }
        }
    }
    // A section given as a whole (`[limits]` with a bad table) or a dotted key.
    let header = format!("[{key}]");
    text.lines().position(|l| l.trim() == header).map(|i| i + 1)
}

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
            (key, written(v.trim()))
        }
        None => ("<file>".into(), line.trim().to_string()),
    }
}

/// A value's text as written, without a trailing comment; a string without its quotes.
fn written(text: &str) -> String {
    let value = |v: &str| format!("v = {v}").parse::<toml::Table>().ok()?.remove("v");
    match value(text) {
        Some(toml::Value::String(s)) => s,
        Some(_) => match text.split_once('#') {
            Some((v, _)) if value(v).is_some() => v.trim().to_string(),
            _ => text.to_string(),
        },
        None => text.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_file_is_named_with_the_line_and_the_key_in_one_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("hpd.toml");
        for (text, line, key) in [
            (
                "[robot]\nmodel = \"ur3\"\nhots = \"192.168.1.10\"\n",
                3,
                "robot.hots = 192.168.1.10",
            ),
            ("[robot]\nhost = \"192.168.1.10\n", 2, "robot.host"),
            (
                "# x\n[motion]\nspeed_deg_s = -5\n",
                3,
                "motion.speed_deg_s = -5",
            ),
        ] {
            std::fs::write(&path, text).unwrap();
            let e = Config::load(Some(&path)).unwrap_err().to_string();
            let want = format!("{}:{line}: {key}", path.display());
            assert!(e.starts_with(&want), "{e:?} does not start with {want:?}");
            assert_eq!(e.lines().count(), 1, "{e:?}");
            assert!(!e.contains("\\\""), "{e:?}");
        }
    }

    /// The key, value and reason of the error `text` gives.
    fn error_of(text: &str) -> [String; 3] {
        match Config::from_toml(text) {
            Err(DaemonError::Config { key, value, reason }) => [key, value, reason],
            other => panic!("expected a config error for {text:?}, got {other:?}"),
        }
    }

    fn key_of(text: &str) -> String {
        let [key, ..] = error_of(text);
        key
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
    fn the_live_view_is_off_and_on_loopback_unless_configured() {
        let c = Config::default();
        assert!(!c.record.live);
        assert!(c.record.live_bind.ip().is_loopback());
        assert_eq!(c.record.live_bind.port(), 8765);
        let c = Config::from_toml("[record]\nlive = true\nlive_bind = \"127.0.0.1:0\"").unwrap();
        assert!(c.record.live && c.record.live_bind.port() == 0);
        let [key, value, _] = error_of("[record]\nlive_bind = \"localhost\"");
        assert_eq!(
            (key.as_str(), value.as_str()),
            ("record.live_bind", "localhost")
        );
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
        assert_eq!(c.camera.fps, None);
        let c = Config::from_toml("[camera]\ndevice = \"/dev/video2\"\nfps = 60.0\n").unwrap();
        assert_eq!(c.camera.fps, Some(60.0));
        for bad in ["fps = 0.0", "fps = 1000.0", "fps = nan"] {
            let err = Config::from_toml(&format!("[camera]\n{bad}\n")).unwrap_err();
            assert!(err.to_string().contains("camera.fps"), "{bad}: {err}");
        }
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

    #[test]
    fn the_defaults_are_what_an_empty_file_gives_and_they_are_valid() {
        assert_eq!(Config::from_toml("").unwrap(), Config::default());
        Config::default().validate().unwrap();
    }

    #[test]
    fn keys_in_other_units_are_held_in_si_units() {
        let c = Config::from_toml(
            "[motion]\nspeed_deg_s = 20\nhome_deg = [0, -90, -90, -90, 90, 90]\n\
             [reach]\nlever_mm = 100\n[camera]\nsearch_radius_mm = 10\n",
        )
        .unwrap();
        assert_eq!(c.motion.speed_rad_s, 20f64.to_radians());
        assert_eq!(c.motion.home_rad[1], (-90f64).to_radians());
        assert_eq!(c.reach.lever_m, 0.1);
        assert_eq!(c.camera.search_radius_m, 0.01);
    }

    #[test]
    fn an_error_shows_the_value_and_the_bounds_in_the_keys_unit() {
        assert_eq!(
            error_of("[motion]\nspeed_deg_s = 100"),
            ["motion.speed_deg_s", "100", "must be in (0, 60]"]
        );
        assert_eq!(
            error_of("[reach]\nlever_mm = -1"),
            ["reach.lever_mm", "-1", "must be in (0, 1000]"]
        );
    }

    #[test]
    fn the_upper_bounds_are_allowed_in_the_keys_unit() {
        // Checked in SI units, the bounds hold as written: 10° and 180°/s are not refused
        // for a last bit of their conversion to radians.
        Config::from_toml(
            "[motion]\nresolution_deg = 10\nmax_step_deg = 10\nmax_speed_deg_s = 180\n\
             speed_deg_s = 180\nhome_deg = [-40, -130, -40, -90, 90, 130]\n\
             [reach]\nlever_mm = 1000\n[camera]\nsearch_radius_mm = 200\n",
        )
        .unwrap();
        assert_eq!(
            key_of("[motion]\nmax_speed_deg_s = 180.000001"),
            "motion.max_speed_deg_s"
        );
    }

    #[test]
    fn a_value_refused_while_parsing_is_shown_as_written_without_its_comment() {
        assert_eq!(
            error_of("[robot]\nmodel = \"ur5\"   # or \"ur3e\"\n"),
            ["robot.model", "ur5", "must be \"ur3\" or \"ur3e\""]
        );
        let [_, value, _] = error_of("[motion]\nhome_deg = [0, 0]  # six");
        assert_eq!(value, "[0, 0]");
        let [_, value, _] = error_of("[ipc]\nbusy_poll = 1e3 # no");
        assert_eq!(value, "1e3");
    }

    #[test]
    fn the_rtde_rate_is_the_models_highest_unless_given() {
        let rate = |text: &str| Config::from_toml(text).unwrap().robot.rtde_frequency_hz;
        assert_eq!(rate(""), 125.0);
        assert_eq!(rate("[robot]\nmodel = \"ur3e\""), 500.0);
        assert_eq!(
            rate("[robot]\nmodel = \"UR3e\"\nrtde_frequency_hz = 125"),
            125.0
        );
    }

    #[test]
    fn a_removed_key_is_refused_by_name() {
        let err = Config::from_toml("[reach]\ncoarse_distance_mm = 150").unwrap_err();
        assert!(
            err.to_string()
                .contains("unknown field `coarse_distance_mm`"),
            "{err}"
        );
    }

    /// Whether two values of the model are equal, numbers compared as numbers.
    fn same(a: &serde_json::Value, b: &serde_json::Value) -> bool {
        use serde_json::Value;
        match (a, b) {
            (Value::Number(x), Value::Number(y)) => x.as_f64() == y.as_f64(),
            (Value::Array(x), Value::Array(y)) => {
                x.len() == y.len() && x.iter().zip(y).all(|(x, y)| same(x, y))
            }
            (Value::Object(x), Value::Object(y)) => {
                x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w)))
            }
            _ => a == b,
        }
    }

    #[test]
    fn the_shipped_file_lists_every_key_of_the_model_with_its_default() {
        let text = include_str!("../../systemd/hpd.toml");
        Config::from_toml(text).unwrap();
        let defaults = serde_json::to_value(Config::default()).unwrap();
        let mut model = std::collections::BTreeMap::new();
        for (section, keys) in defaults.as_object().unwrap() {
            for (key, value) in keys.as_object().unwrap() {
                model.insert(format!("{section}.{key}"), value.clone());
            }
        }
        let mut section = String::new();
        let mut listed = std::collections::BTreeSet::new();
        for line in text.lines() {
            let commented_out = line.starts_with('#');
            let line = line.trim_start_matches('#').trim();
            if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                section = name.to_string();
                continue;
            }
            // A key line, set or commented out, is TOML on its own; prose is not.
            let Ok(entry) = line.parse::<toml::Table>() else {
                continue;
            };
            let Some((key, value)) = entry.into_iter().next() else {
                continue;
            };
            let key = format!("{section}.{key}");
            let Some(default) = model.get(&key) else {
                panic!("hpd.toml lists {key}, which is not a key of the model");
            };
            assert!(listed.insert(key.clone()), "hpd.toml lists {key} twice");
            assert!(line.contains('#'), "{key}: no comment with its unit");
            if commented_out && !default.is_null() {
                let value = serde_json::to_value(value).unwrap();
                assert!(
                    same(&value, default),
                    "{key}: hpd.toml shows {value}, the default is {default}"
                );
            }
        }
        let missing: Vec<_> = model.keys().filter(|k| !listed.contains(*k)).collect();
        assert!(missing.is_empty(), "hpd.toml does not list {missing:?}");
    }
}
