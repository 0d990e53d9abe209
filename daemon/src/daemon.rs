//! The daemon's core: one reach or motion at a time, stop at any time, status always.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use hp_arm::{joints_to_deg, Arm};
use tokio::sync::{mpsc, Mutex};
use tokio_util::sync::CancellationToken;

use crate::camera::Camera;
use crate::config::Config;
use crate::controller::{self, ReachContext};
use crate::journal::Journal;
use crate::protocol::{Command, FrameHeader, Reply, StatusReport};
use crate::robot::{Measure, Robot, StepSource};
use crate::safety::SafetyGate;
use crate::DaemonError;

/// What is running.
#[derive(Debug, Clone, PartialEq)]
enum Activity {
    Reach(u64),
    Motion(&'static str),
    Capture,
}

struct Running {
    activity: Activity,
    cancel: CancellationToken,
}

/// The daemon's state, shared by every control connection.
pub struct Daemon {
    config: Config,
    gate: SafetyGate,
    arm: Arm,
    robot: Arc<dyn Robot>,
    learner: Arc<dyn StepSource>,
    stereo: Option<Arc<dyn Measure>>,
    camera: Option<Arc<Camera>>,
    blind: crate::robot::BlindMeasure,
    journal: Mutex<Journal>,
    running: std::sync::Mutex<Option<Running>>,
    next_reach: AtomicU64,
    shutdown: CancellationToken,
}

impl std::fmt::Debug for Daemon {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Daemon").finish_non_exhaustive()
    }
}

/// Releases the "one at a time" slot when a command ends, however it ends.
struct Slot<'a>(&'a Daemon);

impl Drop for Slot<'_> {
    fn drop(&mut self) {
        if let Ok(mut r) = self.0.running.lock() {
            *r = None;
        }
    }
}

impl Daemon {
    /// A daemon over its parts. `stereo` = `None` means every reach runs blind.
    pub fn new(
        config: Config,
        robot: Arc<dyn Robot>,
        learner: Arc<dyn StepSource>,
        stereo: Option<Arc<dyn Measure>>,
        journal: Journal,
        shutdown: CancellationToken,
    ) -> Self {
        let gate = SafetyGate::from_config(&config.motion);
        let arm = Arm::new(config.robot.model.nominal_dh(), hp_arm::Tool::default());
        Daemon {
            config,
            gate,
            arm,
            robot,
            learner,
            stereo,
            camera: None,
            blind: crate::robot::BlindMeasure { arm },
            journal: Mutex::new(journal),
            running: std::sync::Mutex::new(None),
            next_reach: AtomicU64::new(1),
            shutdown,
        }
    }

    /// The same daemon serving `capture` from `camera` (calibration frames need no
    /// calibration, so this is independent of stereo mode).
    pub fn with_camera(mut self, camera: Arc<Camera>) -> Self {
        self.camera = Some(camera);
        self
    }

    /// The same daemon with another model of the arm (the calibrated needle instead of the
    /// nominal one): the coarse approach, blind mode and the carry checks use it.
    pub fn with_arm(mut self, arm: Arm) -> Self {
        self.arm = arm;
        self.blind = crate::robot::BlindMeasure { arm };
        self
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The robot.
    pub fn robot(&self) -> &Arc<dyn Robot> {
        &self.robot
    }

    fn claim(&self, activity: Activity) -> Result<(Slot<'_>, CancellationToken), DaemonError> {
        let mut r = self
            .running
            .lock()
            .map_err(|_| DaemonError::Busy("internal lock poisoned".into()))?;
        if let Some(run) = r.as_ref() {
            let what = match &run.activity {
                Activity::Reach(id) => format!("reach {id} is running"),
                Activity::Motion(m) => format!("a {m} motion is running"),
                Activity::Capture => "a capture is running".to_string(),
            };
            return Err(DaemonError::Busy(format!(
                "{what}; one motion at a time (hpctl stop cancels it)"
            )));
        }
        let cancel = self.shutdown.child_token();
        *r = Some(Running {
            activity,
            cancel: cancel.clone(),
        });
        Ok((Slot(self), cancel))
    }

    /// Cancels whatever runs and stops the arm.
    pub async fn stop(&self) -> Result<(), DaemonError> {
        if let Ok(r) = self.running.lock() {
            if let Some(run) = r.as_ref() {
                run.cancel.cancel();
            }
        }
        self.robot.stop().await
    }

    /// Runs one command; `progress` receives progress lines of a reach.
    pub async fn execute(&self, command: Command, progress: Option<mpsc::Sender<Reply>>) -> Reply {
        match self.run(command, progress).await {
            Ok(reply) => reply,
            Err(e) => {
                tracing::warn!("request failed: {e}");
                Reply::error(&e)
            }
        }
    }

    async fn run(
        &self,
        command: Command,
        progress: Option<mpsc::Sender<Reply>>,
    ) -> Result<Reply, DaemonError> {
        match command {
            Command::Status => Ok(Reply::Status(self.status())),
            Command::Stop => {
                self.stop().await?;
                Ok(Reply::Done {
                    what: "stop".into(),
                    q_deg: self.robot.live().map(|l| joints_to_deg(&l.q)),
                })
            }
            Command::Home => {
                let (_slot, cancel) = self.claim(Activity::Motion("home"))?;
                let q = self.config.motion.home_rad;
                let at =
                    controller::move_to(&self.context(progress, cancel), &self.gate, &q).await?;
                Ok(Reply::Done {
                    what: "home".into(),
                    q_deg: Some(joints_to_deg(&at)),
                })
            }
            Command::MoveJoints(q) => {
                let (_slot, cancel) = self.claim(Activity::Motion("move-joints"))?;
                // The target itself must pass the gate (grid, ranges) before any segment moves.
                let live = self.robot.live();
                let mut probe = live;
                if let Some(p) = probe.as_mut() {
                    p.q = q;
                }
                self.gate.check(
                    probe.as_ref(),
                    &q,
                    self.config.motion.speed_rad_s,
                    self.config.motion.acceleration_rad_s2,
                    std::time::Instant::now(),
                )?;
                let at =
                    controller::move_to(&self.context(progress, cancel), &self.gate, &q).await?;
                Ok(Reply::Done {
                    what: "move-joints".into(),
                    q_deg: Some(joints_to_deg(&at)),
                })
            }
            Command::Capture => self.capture().await.map(Reply::Frame),
            Command::Reach(req) => {
                let id = self.next_reach.fetch_add(1, Ordering::Relaxed);
                let (_slot, cancel) = self.claim(Activity::Reach(id))?;
                let blind = req.blind.unwrap_or(self.config.reach.blind);
                let measure: &dyn Measure = match (&self.stereo, blind) {
                    (Some(s), false) => s.as_ref(),
                    (None, false) if self.camera.is_some() => {
                        return Err(DaemonError::Unreachable(
                            "stereo mode needs a calibrated camera and this one has no \
                             calibration yet: run `hpctl calib stereo|handeye|tip --live`, set \
                             camera.calibration and restart hpd, or use --blind"
                                .into(),
                        ))
                    }
                    (None, false) => {
                        return Err(DaemonError::Unreachable(
                            "stereo mode needs a camera and none is configured; use --blind".into(),
                        ))
                    }
                    (_, true) => &self.blind,
                };
                let mut ctx = self.context(progress, cancel);
                ctx.measure = measure;
                tracing::info!(reach = id, target_m = ?req.target_m, blind, "reach started");
                let result = controller::reach(&ctx, id, &req).await?;
                tracing::info!(
                    reach = id,
                    ok = result.ok,
                    residual_mm = result.measured_residual_mm,
                    "reach ended"
                );
                Ok(Reply::Reach(result))
            }
        }
    }

    /// One frame with the pose it was taken at. It holds the one-at-a-time slot, so no
    /// motion of hpd's runs while the frame is grabbed.
    async fn capture(&self) -> Result<FrameHeader, DaemonError> {
        let camera = self.camera.clone().ok_or_else(|| {
            DaemonError::Camera("no camera is configured (camera.address or camera.device)".into())
        })?;
        let (_slot, _cancel) = self.claim(Activity::Capture)?;
        let live = self.robot.live().ok_or_else(|| {
            DaemonError::Robot("no robot state: the pose of a frame is unknown".into())
        })?;
        let discard = camera.config().discard;
        let mut frames = tokio::task::spawn_blocking(move || camera.grab(discard, 1))
            .await
            .map_err(|e| DaemonError::Camera(format!("camera task: {e}")))??;
        let frame = frames
            .pop()
            .ok_or_else(|| DaemonError::Camera("the camera returned no frame".into()))?;
        // The arm must not have moved while the frame was taken (someone at the pendant).
        let after = self
            .robot
            .live()
            .ok_or_else(|| DaemonError::Robot("lost the robot state during the capture".into()))?;
        let moved = (0..6)
            .map(|i| (after.q[i] - live.q[i]).abs())
            .fold(0.0, f64::max);
        if moved > 1e-4 {
            return Err(DaemonError::Robot(format!(
                "the arm moved {:.3}° during the capture; hold it still",
                moved.to_degrees()
            )));
        }
        let (pose, source) = match self.robot.controller_flange_pose() {
            Some(p) => (p, "controller"),
            None => (self.arm.flange_pose(&live.q), "model"),
        };
        let expected = 2 * frame.width as usize * frame.height as usize;
        if frame.left.len() + frame.right.len() != expected {
            return Err(DaemonError::Camera(format!(
                "frame {} has {} + {} bytes for two {}x{} eyes",
                frame.sequence,
                frame.left.len(),
                frame.right.len(),
                frame.width,
                frame.height
            )));
        }
        let mut payload = frame.left;
        payload.extend_from_slice(&frame.right);
        Ok(FrameHeader {
            width: frame.width,
            height: frame.height,
            sequence: frame.sequence,
            timestamp_ns: frame.timestamp_ns,
            q_deg: joints_to_deg(&live.q),
            base_from_flange: hp_stereo::RigidTransform::from_isometry(&pose),
            pose_source: source.into(),
            payload_bytes: payload.len() as u64,
            payload,
        })
    }

    fn context(
        &self,
        progress: Option<mpsc::Sender<Reply>>,
        cancel: CancellationToken,
    ) -> ReachContext<'_> {
        ReachContext {
            robot: self.robot.as_ref(),
            learner: self.learner.as_ref(),
            measure: &self.blind,
            arm: self.arm,
            gate: &self.gate,
            motion: &self.config.motion,
            reach: &self.config.reach,
            journal: &self.journal,
            progress,
            cancel,
        }
    }

    /// The status report.
    pub fn status(&self) -> StatusReport {
        let live = self.robot.live();
        let learner = match self.learner.alive() {
            Ok(true) => "alive",
            Ok(false) => "missing",
            Err(_) => "unknown",
        };
        let activity = match self
            .running
            .lock()
            .ok()
            .and_then(|r| r.as_ref().map(|r| r.activity.clone()))
        {
            None => "idle".to_string(),
            Some(Activity::Reach(id)) => format!("reach {id}"),
            Some(Activity::Motion(m)) => format!("moving ({m})"),
            Some(Activity::Capture) => "capturing".to_string(),
        };
        StatusReport {
            robot_connected: live.is_some(),
            q_deg: live.map(|l| joints_to_deg(&l.q)),
            robot_mode: live.map(|l| l.robot_mode),
            safety_mode: live.map(|l| l.safety_mode),
            learner: learner.to_string(),
            activity,
            reaches: self.next_reach.load(Ordering::Relaxed) - 1,
            resolution_deg: self.config.motion.resolution.step_deg(),
            threshold_mm: self
                .config
                .motion
                .resolution
                .min_displacement_m(self.config.reach.lever_m)
                * 1e3,
            blind_default: self.config.reach.blind,
            version: env!("CARGO_PKG_VERSION").to_string(),
        }
    }
}
