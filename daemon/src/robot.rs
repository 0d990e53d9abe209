//! The seams of the reach loop: the robot, the step source and the measurement, as traits,
//! so the loop is one piece of code for the UR controller, the mock and the unit tests.

use std::future::Future;
use std::pin::Pin;
use std::time::Duration;

use hp_arm::{Arm, Isometry3, Joints, Vector3};
use hp_ipc::{AsyncStepClient, IpcError, PeerState, StepRequest, StepResponse};
use hp_rtde::{RobotMode, SafetyMode};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::safety::{ApprovedMove, LiveState};
use crate::DaemonError;

/// A boxed, sendable future (the traits below are used as `dyn`).
pub type BoxFut<'a, T> = Pin<Box<dyn Future<Output = T> + Send + 'a>>;

/// Where a move ended and how its time went: the reach reports time by phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrival {
    /// The joints read back once the arm is steady (rad).
    pub q: Joints,
    /// From sending the move until the controller says it ended (s).
    pub moving_s: f64,
    /// From then until the joints are read back arrived and steady (s).
    pub settling_s: f64,
}

/// Why the robot did not do what was asked.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum RobotError {
    /// The script or dashboard connection failed.
    #[error("{what}: {source}")]
    Protocol {
        /// What was being done, e.g. "send a script".
        what: &'static str,
        /// The protocol error.
        #[source]
        source: std::sync::Arc<hp_rtde::Error>,
    },
    /// The controller refused a program of hpd's or stopped it with an error (a stop, not
    /// in remote control, a runtime exception).
    #[error("the controller refused or aborted {program}: {source}; `hpctl recover` says what is wrong and brings hpd back")]
    ProgramFailed {
        /// The program's name, e.g. `hp_move_12`.
        program: String,
        /// What the controller said.
        #[source]
        source: std::sync::Arc<hp_rtde::Error>,
    },
    /// No RTDE state is arriving (never connected, or the stream dropped).
    #[error("no robot state: the RTDE stream is not connected")]
    NoState,
    /// The RTDE stream was lost while a motion or capture waited on it.
    #[error("lost the RTDE stream during the {during}")]
    StreamLost {
        /// "motion" or "capture".
        during: &'static str,
    },
    /// The controller left safety mode NORMAL during a motion (protective stop, e-stop …).
    #[error("the controller stopped the arm during the motion, safety mode {mode} ({}); `hpctl recover` says what to do and brings hpd back", .mode.describe())]
    SafetyModeChanged {
        /// The mode it changed to.
        mode: SafetyMode,
    },
    /// The motion did not end within its timeout.
    #[error("the motion did not end within {timeout_s:.1} s")]
    MotionTimeout {
        /// The timeout (s).
        timeout_s: f64,
    },
    /// The controller ended the motion with the arm standing still away from the commanded
    /// point: the controller runs another joint grid than `motion.resolution_deg`, or a
    /// joint is held back.
    #[error("the motion ended off its target: joint {} stands at {:.4}° for the commanded {:.4}° ({:+.4}°); the controller executes another joint grid than motion.resolution_deg, or something holds the joint back: check the robot's resolution and the arm, then `hpctl home`", .joint + 1, .actual_rad.to_degrees(), .commanded_rad.to_degrees(), (.actual_rad - .commanded_rad).to_degrees())]
    EndedOffTarget {
        /// The joint farthest off, from 0 (base).
        joint: usize,
        /// Its commanded position (rad).
        commanded_rad: f64,
        /// Where it stands (rad).
        actual_rad: f64,
    },
    /// The arm moved while a still frame was taken (someone at the pendant).
    #[error("the arm moved {:.3}° during the capture; hold it still", .moved_rad.to_degrees())]
    MovedDuringCapture {
        /// The largest joint's motion (rad).
        moved_rad: f64,
    },
    /// The start-up sequence waited for a robot mode that did not come.
    #[error("the robot is still {mode} after {after_s:.0} s (waiting for {})", wanted.iter().map(|m| m.to_string()).collect::<Vec<_>>().join(" or "))]
    ModeTimeout {
        /// The mode it stayed in.
        mode: RobotMode,
        /// How long the sequence waited (s).
        after_s: f64,
        /// The modes it waited for.
        wanted: Vec<RobotMode>,
    },
    /// The pendant holds local control: the start-up sequence may not start the robot.
    #[error(
        "the robot is in local control: switch the pendant to remote control to let hpd start it"
    )]
    LocalControl,
    /// The start-up sequence does not power on a robot whose safety mode is not NORMAL.
    #[error("safety mode is {mode}: clear it at the pendant; hpd does not power on a robot that is not NORMAL")]
    NotNormal {
        /// The safety mode.
        mode: SafetyMode,
    },
}

impl RobotError {
    /// [`RobotError::EndedOffTarget`] for the joint of `actual` farthest from `commanded`.
    pub fn ended_off_target(commanded: &Joints, actual: &Joints) -> Self {
        let joint = (0..6)
            .max_by(|&a, &b| {
                let off = |i: usize| (actual[i] - commanded[i]).abs();
                off(a).total_cmp(&off(b))
            })
            .unwrap_or(0);
        RobotError::EndedOffTarget {
            joint,
            commanded_rad: commanded[joint],
            actual_rad: actual[joint],
        }
    }

    /// A protocol error while doing `what`.
    pub fn protocol(what: &'static str, source: hp_rtde::Error) -> Self {
        RobotError::Protocol {
            what,
            source: std::sync::Arc::new(source),
        }
    }
}

/// The robot: latest state, gated joint moves, stop.
pub trait Robot: Send + Sync {
    /// The newest state of the RTDE stream, `None` before the first sample or when the stream
    /// is down.
    fn live(&self) -> Option<LiveState>;

    /// Executes one gated move and waits until the arm is steady. Must stop the arm when the
    /// future is dropped or the timeout passes.
    fn move_joints(
        &self,
        mv: ApprovedMove,
        timeout: Duration,
    ) -> BoxFut<'_, Result<Arrival, DaemonError>>;

    /// Stops any motion at once (stopj).
    fn stop(&self) -> BoxFut<'_, Result<(), DaemonError>>;

    /// Runs a program that does not move the arm and waits for its end: proof that the
    /// controller accepts hpd's programs again (after a stop, an unlock, a power-on).
    fn check_programs(&self) -> BoxFut<'_, Result<(), DaemonError>> {
        Box::pin(async { Ok(()) })
    }

    /// The flange pose as the controller computes it (its own calibrated kinematics), when
    /// the robot reports one: hand-eye calibration wants it rather than the nominal model.
    fn controller_flange_pose(&self) -> Option<Isometry3<f64>> {
        None
    }

    /// The controller's KINEMATICS_INFO checksums, which change when the arm is
    /// recalibrated: a calibration made from flange poses records them. `None` when the
    /// robot does not say.
    fn kinematics_checksum(&self) -> BoxFut<'_, Option<[u32; 6]>> {
        Box::pin(async { None })
    }
}

/// Where the fine loop's joint steps come from: hp-learner, or a classical controller.
pub trait StepSource: Send + Sync {
    /// Whether the source can answer right now (a learner: its node is alive).
    fn alive(&self) -> Result<bool, DaemonError>;

    /// The answer to `request`.
    fn step(
        &self,
        request: StepRequest,
        timeout: Duration,
    ) -> BoxFut<'_, Result<StepResponse, IpcError>>;
}

impl StepSource for AsyncStepClient {
    fn alive(&self) -> Result<bool, DaemonError> {
        Ok(self.learner().state()? == PeerState::Alive)
    }

    fn step(
        &self,
        request: StepRequest,
        timeout: Duration,
    ) -> BoxFut<'_, Result<StepResponse, IpcError>> {
        Box::pin(AsyncStepClient::step(self, request, timeout))
    }
}

/// What closes the loop: the camera, or the model kinematics alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The stereo camera measures target − tip.
    Stereo,
    /// The model kinematics compute target − tip (no camera).
    Blind,
}

impl Mode {
    /// The word on the wire and in the journal.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Stereo => "stereo",
            Mode::Blind => "blind",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One measurement of the relative position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Δp = target − tip (m), base frame.
    pub dp: Vector3<f64>,
    /// The covariance of Δp (m², base frame), when the measurement has one: a camera does
    /// (hand-eye rotation included), the model does not.
    pub cov_m2: Option<Matrix3<f64>>,
}

impl Measurement {
    /// Δp from the model kinematics: no covariance, the model's error is not known.
    pub fn model(dp: Vector3<f64>) -> Self {
        Measurement { dp, cov_m2: None }
    }

    /// 1-σ uncertainty (m, √trace of the covariance), when there is a covariance.
    pub fn sigma_m(&self) -> Option<f64> {
        self.cov_m2.map(|c| c.trace().max(0.0).sqrt())
    }
}

/// Measures the relative position target − tip in the base frame.
pub trait Measure: Send + Sync {
    /// Camera or model.
    fn mode(&self) -> Mode;

    /// Δp = target − tip with the arm at `q`. `target_estimate` is the requested target; a
    /// camera measures the real one near it.
    fn relative(
        &self,
        target_estimate: &Vector3<f64>,
        q: &Joints,
    ) -> BoxFut<'_, Result<Measurement, DaemonError>>;

    /// What the camera saw in the last measurement (a frame pair and the detections), for a
    /// recording; taken once. The model sees nothing.
    fn take_evidence(&self) -> Option<crate::record::CameraEvidence> {
        None
    }
}

/// Blind mode: Δp from the model kinematics alone (no camera). What the arm does is only as
/// good as the model: the calibration error stays in the result.
#[derive(Debug, Clone, Copy)]
pub struct BlindMeasure {
    /// The model the relative position is computed with.
    pub arm: Arm,
}

impl Measure for BlindMeasure {
    fn mode(&self) -> Mode {
        Mode::Blind
    }

    fn relative(
        &self,
        target_estimate: &Vector3<f64>,
        q: &Joints,
    ) -> BoxFut<'_, Result<Measurement, DaemonError>> {
        let dp = target_estimate - self.arm.tip_position(q);
        Box::pin(async move { Ok(Measurement::model(dp)) })
    }
}
