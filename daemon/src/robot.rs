//! The seams of the reach loop: the robot, the learner and the measurement, as traits, so
//! the loop is one piece of code for the UR controller, the mock and the unit tests.

use std::future::Future;
use std::pin::Pin;
use std::time::Duration;

use hp_arm::{Arm, Isometry3, Joints, Vector3};
use hp_ipc::{AsyncStepClient, IpcError, PeerState, StepRequest, StepResponse};

use crate::safety::{ApprovedMove, LiveState};
use crate::DaemonError;

/// A boxed, sendable future (the traits below are used as `dyn`).
pub type BoxFut<'a, T> = Pin<Box<dyn Future<Output = T> + Send + 'a>>;

/// The robot: latest state, gated joint moves, stop.
pub trait Robot: Send + Sync {
    /// The newest state of the RTDE stream, `None` before the first sample or when the stream
    /// is down.
    fn live(&self) -> Option<LiveState>;

    /// Executes one gated move and waits until the arm is steady; returns the final joint
    /// positions. Must stop the arm when the future is dropped or the timeout passes.
    fn move_joints(
        &self,
        mv: ApprovedMove,
        timeout: Duration,
    ) -> BoxFut<'_, Result<Joints, DaemonError>>;

    /// Stops any motion at once (stopj).
    fn stop(&self) -> BoxFut<'_, Result<(), DaemonError>>;

    /// The flange pose as the controller computes it (its own calibrated kinematics), when
    /// the robot reports one: hand-eye calibration wants it rather than the nominal model.
    fn controller_flange_pose(&self) -> Option<Isometry3<f64>> {
        None
    }
}

/// The learner: one step per call.
pub trait StepSource: Send + Sync {
    /// Whether the learner is alive right now.
    fn alive(&self) -> Result<bool, DaemonError>;

    /// The learner's answer to `request`.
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

/// Measures the relative position target − tip in the base frame.
pub trait Measure: Send + Sync {
    /// `"stereo"` or `"blind"`.
    fn mode(&self) -> &'static str;

    /// Δp = target − tip (m), base frame, with the arm at `q`. `target_estimate` is the
    /// requested target; a camera measures the real one near it.
    fn relative(
        &self,
        target_estimate: &Vector3<f64>,
        q: &Joints,
    ) -> BoxFut<'_, Result<Vector3<f64>, DaemonError>>;

    /// 1-σ uncertainty (m, √trace of the covariance) of the last successful
    /// [`Self::relative`], when the measurement has one: a camera does, the model does not.
    fn last_sigma_m(&self) -> Option<f64> {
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
    fn mode(&self) -> &'static str {
        "blind"
    }

    fn relative(
        &self,
        target_estimate: &Vector3<f64>,
        q: &Joints,
    ) -> BoxFut<'_, Result<Vector3<f64>, DaemonError>> {
        let dp = target_estimate - self.arm.tip_position(q);
        Box::pin(async move { Ok(dp) })
    }
}
