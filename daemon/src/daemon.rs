//! The daemon's core: one reach or motion at a time, stop at any time, status always.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use hp_arm::{joints_to_deg, Arm};
use tokio::sync::{mpsc, Mutex};
use tokio_util::sync::CancellationToken;

use crate::camera::{Camera, CameraError};
use crate::config::Config;
use crate::error::{Activity, Busy, Stopped, Unreachable};
use crate::journal::{Journal, ReachIds};
use crate::limits::CartesianLimits;
use crate::protocol::{Command, Controller, FrameHeader, Reply, StatusReport, TeachAt};
use crate::reach::{self, ReachContext};
use crate::robot::{Measure, Robot, RobotError, StepSource};
use crate::safety::SafetyGate;
use crate::targets::{Target, TargetError, TargetSource, TargetStore};
use crate::DaemonError;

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
    pbvs: crate::reach::pbvs::PbvsSteps,
    journal: Mutex<Journal>,
    recorder: crate::record::Recorder,
    targets: TargetStore,
    running: std::sync::Mutex<Option<Running>>,
    reach_ids: ReachIds,
    /// Reaches asked for since start.
    reaches: AtomicU64,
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
        let arm = Arm::new(config.robot.model.nominal_dh(), hp_arm::Tool::default());
        let gate = SafetyGate::from_config(&config.motion)
            .with_limits(CartesianLimits::new(&config.limits, arm));
        let reach_ids = ReachIds::after(journal.newest_id());
        let recorder = crate::record::Recorder::new(config.record.clone(), arm);
        Daemon {
            config,
            gate,
            arm,
            robot,
            learner,
            stereo,
            camera: None,
            blind: crate::robot::BlindMeasure { arm },
            pbvs: crate::reach::pbvs::PbvsSteps::new(arm),
            journal: Mutex::new(journal),
            recorder,
            targets: TargetStore::none(),
            running: std::sync::Mutex::new(None),
            reach_ids,
            reaches: AtomicU64::new(0),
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
    /// nominal one): the coarse approach, blind mode, the carry checks and the gate's
    /// Cartesian limits use it.
    pub fn with_arm(mut self, arm: Arm) -> Self {
        self.arm = arm;
        if let Some(c) = &self.gate.cartesian {
            self.gate = self.gate.with_limits(c.with_arm(arm));
        }
        self.blind = crate::robot::BlindMeasure { arm };
        self.pbvs = crate::reach::pbvs::PbvsSteps::new(arm);
        self.recorder = self.recorder.with_arm(arm);
        self
    }

    /// The same daemon with the camera's hand-eye transform, so that recordings place the
    /// camera frame on the flange.
    pub fn with_recorded_camera(mut self, flange_from_camera: hp_arm::Isometry3<f64>) -> Self {
        self.recorder = self.recorder.with_camera(flange_from_camera);
        self
    }

    /// One RTDE sample as read back: the recording of the reach running (if any) takes it
    /// through its bounded queue, never waiting.
    pub fn record_state(&self, state: &hp_ipc::RobotState) {
        self.recorder.joint_state(state);
    }

    /// The recorder (recordings and the live view).
    pub fn recorder(&self) -> &crate::record::Recorder {
        &self.recorder
    }

    /// The same daemon keeping its named targets in `targets` (without, every target
    /// command is refused).
    pub fn with_targets(mut self, targets: TargetStore) -> Self {
        self.targets = targets;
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
            .map_err(|_| DaemonError::Internal("the activity lock is poisoned".into()))?;
        if let Some(run) = r.as_ref() {
            return Err(Busy::Running(run.activity.clone()).into());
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
        // A named target is looked up first: then it is a reach like any other.
        let command = match command {
            Command::ReachNamed(named) => {
                let target = self.targets.get(&named.name)?;
                Command::Reach(named.at(target.position_mm)?)
            }
            other => other,
        };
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
                let ctx = self.context(progress, cancel);
                let at = ctx
                    .motion(&self.gate, Stopped::Motion)
                    .travel(&self.config.motion.home_rad)
                    .await
                    .map_err(|e| self.outside_hint(e))?;
                Ok(Reply::Done {
                    what: "home".into(),
                    q_deg: Some(joints_to_deg(&at.q)),
                })
            }
            Command::MoveJoints(q) => {
                let (_slot, cancel) = self.claim(Activity::Motion("move-joints"))?;
                let ctx = self.context(progress, cancel);
                let motion = ctx.motion(&self.gate, Stopped::Motion);
                // The target itself must pass the gate (grid, ranges) before any segment moves.
                motion
                    .check_from(Some(q), &q)
                    .map_err(|e| self.outside_hint(e.into()))?;
                let at = motion.travel(&q).await.map_err(|e| self.outside_hint(e))?;
                Ok(Reply::Done {
                    what: "move-joints".into(),
                    q_deg: Some(joints_to_deg(&at.q)),
                })
            }
            Command::Capture => self.capture().await.map(Reply::Frame),
            Command::Doctor => Ok(Reply::Doctor(
                crate::doctor::hpd_report(crate::doctor::HpdParts {
                    config: &self.config,
                    camera: self.camera.clone(),
                    learner: self.learner.as_ref(),
                    journal: &self.journal,
                    status: self.status(),
                })
                .await,
            )),
            Command::ReachNamed(named) => Err(DaemonError::Internal(format!(
                "the named reach to {:?} was not looked up",
                named.name
            ))),
            Command::TargetList => Ok(Reply::Targets {
                targets: self.targets.list()?,
                file: self.targets_file(),
            }),
            Command::TargetRemove(name) => Ok(Reply::Target {
                action: "removed".into(),
                target: self.targets.remove(&name)?,
                file: self.targets_file(),
            }),
            Command::TargetAdd { name, at } => {
                // A file that cannot be read is named before anything else is looked at,
                // then a name that is taken.
                if let Some(t) = self.targets.list()?.into_iter().find(|t| t.name == name) {
                    return Err(TargetError::Exists {
                        name: t.name,
                        position_mm: t.position_mm,
                    }
                    .into());
                }
                let (position_m, source) = match at {
                    TeachAt::Position(p) => (p, TargetSource::Typed),
                    TeachAt::Here { measured } => self.here(measured).await?,
                };
                let ctx = self.context(None, self.shutdown.child_token());
                reach::check_target(&ctx, position_m)?;
                let target = Target {
                    name,
                    position_mm: position_m.map(|v| v * 1e3),
                    source,
                };
                self.targets.add(target.clone())?;
                tracing::info!(target = %target.name, position_mm = ?target.position_mm, source = target.source.name(), "target taught");
                Ok(Reply::Target {
                    action: "added".into(),
                    target,
                    file: self.targets_file(),
                })
            }
            Command::Reach(req) if req.dry_run => {
                // Nothing moves: no slot, no reach number, no journal.
                let ctx = self.context(progress, self.shutdown.child_token());
                Ok(Reply::Plan(reach::dry_run(&ctx, &req)?))
            }
            Command::Recover(options) => {
                let (_slot, _cancel) = self.claim(Activity::Recovery)?;
                let report = crate::recovery::recover(
                    &self.config.robot,
                    self.robot.as_ref(),
                    &self.gate,
                    options,
                )
                .await?;
                Ok(Reply::Recovery(report))
            }
            Command::RecoveryHome => {
                let (_slot, cancel) = self.claim(Activity::Motion("recovery home"))?;
                let steps = crate::recovery::home_from_outside(
                    self.robot.as_ref(),
                    self.arm,
                    &self.gate,
                    &self.config.motion,
                    &cancel,
                    &self.config.motion.home_rad,
                )
                .await?;
                let q = self.robot.live().ok_or(RobotError::NoState)?.q;
                Ok(Reply::RecoveryHome {
                    steps,
                    q_deg: joints_to_deg(&q),
                })
            }
            Command::Reach(req) => {
                let id = self.reach_ids.next();
                self.reaches.fetch_add(1, Ordering::Relaxed);
                let (_slot, cancel) = self.claim(Activity::Reach(id))?;
                let blind = req.blind.unwrap_or(self.config.reach.blind);
                let measure: &dyn Measure = match (&self.stereo, blind) {
                    (Some(s), false) => s.as_ref(),
                    (None, false) if self.camera.is_some() => {
                        return Err(Unreachable::NotCalibrated.into())
                    }
                    (None, false) => return Err(Unreachable::NoCamera.into()),
                    (_, true) => &self.blind,
                };
                let recording = self
                    .recorder
                    .start(id, hp_arm::Vector3::from(req.target_m), req.record)
                    .await?;
                let mut ctx = self.context(progress, cancel);
                ctx.measure = measure;
                ctx.recording = recording.as_ref();
                if req.controller == Controller::Pbvs {
                    ctx.learner = &self.pbvs;
                }
                tracing::info!(reach = %id, target_m = ?req.target_m, blind, "reach started");
                let outcome = reach::reach(&ctx, id, &req)
                    .await
                    .map_err(|e| self.outside_hint(e));
                drop(ctx);
                let recorded = match recording {
                    // A refusal is no reach: nothing moved and nothing was journaled.
                    Some(r) if outcome.as_ref().is_err_and(DaemonError::is_refusal) => {
                        self.recorder.discard(r).await;
                        None
                    }
                    Some(r) => match self.recorder.finish(r).await {
                        Ok(Some(summary)) => {
                            tracing::info!(
                                reach = %id,
                                recording = %summary.path.display(),
                                messages = summary.messages,
                                joint_states = summary.joint_states,
                                dropped = summary.dropped,
                                rtde_dropped = summary.rtde_dropped,
                                missed = summary.missed,
                                "reach recorded"
                            );
                            Some(summary.path.display().to_string())
                        }
                        // Watched live only: no file.
                        Ok(None) => None,
                        Err(e) => {
                            // The reach's own outcome stands; the recording is what failed.
                            tracing::error!(reach = %id, "the reach's recording failed: {e}");
                            None
                        }
                    },
                    None => None,
                };
                let mut result = match outcome {
                    Ok(result) => result,
                    Err(e) => {
                        tracing::warn!("request failed: {e}");
                        let mut reply = Reply::error(&e);
                        if let Reply::Error { recording, .. } = &mut reply {
                            *recording = recorded;
                        }
                        return Ok(reply);
                    }
                };
                result.recording = recorded;
                tracing::info!(
                    reach = %id,
                    ok = result.ok,
                    residual_mm = result.measured_residual_mm,
                    "reach ended"
                );
                Ok(Reply::Reach(result))
            }
        }
    }

    fn targets_file(&self) -> String {
        self.targets
            .path()
            .map(|p| p.display().to_string())
            .unwrap_or_default()
    }

    /// Where the tip is now (m) and how that is known: the camera's measurement of the
    /// mark when it sees one near the tip (only that, when `measured`), else hpd's model of
    /// the tip. Holds the one-at-a-time slot, so the arm stands still meanwhile.
    async fn here(&self, measured: bool) -> Result<([f64; 3], TargetSource), DaemonError> {
        let (_slot, _cancel) = self.claim(Activity::Teaching)?;
        let live = self.robot.live().ok_or(RobotError::NoState)?;
        let tip = self.arm.tip_position(&live.q);
        let seen = match &self.stereo {
            Some(stereo) => stereo
                .relative(&tip, &live.q)
                .await
                .map_err(|e| e.to_string()),
            None if self.camera.is_some() => {
                Err("the camera has no calibration yet (camera.calibration)".to_string())
            }
            None => Err("no camera is configured".to_string()),
        };
        match seen {
            Ok(m) => {
                let p = tip + m.dp;
                Ok(([p.x, p.y, p.z], TargetSource::Camera))
            }
            Err(reason) if measured => Err(TargetError::NotMeasured { reason }.into()),
            Err(reason) => {
                tracing::info!(
                    "teaching the tip by the model: the camera did not measure the mark ({reason})"
                );
                Ok(([tip.x, tip.y, tip.z], TargetSource::Model))
            }
        }
    }

    /// A refusal by the working ranges with the arm already outside them names the way
    /// back: no move of the plain gate starts out there.
    fn outside_hint(&self, e: DaemonError) -> DaemonError {
        let outside = self
            .robot
            .live()
            .is_some_and(|l| !self.gate.working.contains(&l.q));
        let hint = |s: crate::safety::SafetyError| crate::safety::SafetyError {
            detail: format!(
                "{}; the arm is outside the working ranges: `hpctl home --from-outside` \
                 brings it back, slowly and in gated steps",
                s.detail
            ),
            ..s
        };
        match e {
            DaemonError::Safety(s) if outside && s.rule == crate::safety::Rule::WorkingRange => {
                DaemonError::Safety(hint(s))
            }
            DaemonError::Aborted(crate::error::Abort::Refused(s))
                if outside && s.rule == crate::safety::Rule::WorkingRange =>
            {
                DaemonError::Aborted(crate::error::Abort::Refused(hint(s)))
            }
            other => other,
        }
    }

    /// One frame with the pose it was taken at. It holds the one-at-a-time slot, so no
    /// motion of hpd's runs while the frame is grabbed.
    async fn capture(&self) -> Result<FrameHeader, DaemonError> {
        let camera = self.camera.clone().ok_or(CameraError::NotConfigured)?;
        let (_slot, _cancel) = self.claim(Activity::Capture)?;
        let live = self.robot.live().ok_or(RobotError::NoState)?;
        let discard = camera.config().discard;
        let mut frames = tokio::task::spawn_blocking(move || camera.grab(discard, 1))
            .await
            .map_err(|e| DaemonError::Internal(format!("camera task: {e}")))??;
        let frame = frames.pop().ok_or(CameraError::NoFrame)?;
        // The arm must not have moved while the frame was taken (someone at the pendant).
        let after = self
            .robot
            .live()
            .ok_or(RobotError::StreamLost { during: "capture" })?;
        let moved_rad = (0..6)
            .map(|i| (after.q[i] - live.q[i]).abs())
            .fold(0.0, f64::max);
        if moved_rad > 1e-4 {
            return Err(RobotError::MovedDuringCapture { moved_rad }.into());
        }
        let (pose, source) = match self.robot.controller_flange_pose() {
            Some(p) => (p, "controller"),
            None => (self.arm.flange_pose(&live.q), "model"),
        };
        let expected = 2 * frame.width as usize * frame.height as usize;
        if frame.left.len() + frame.right.len() != expected {
            return Err(CameraError::BadFrame {
                sequence: frame.sequence,
                left: frame.left.len(),
                right: frame.right.len(),
                width: frame.width,
                height: frame.height,
            }
            .into());
        }
        let kinematics_checksum = self.robot.kinematics_checksum().await;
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
            kinematics_checksum,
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
            recording: None,
        }
    }

    /// The status report.
    pub fn status(&self) -> StatusReport {
        let live = self.robot.live();
        let state_age = live.map(|l| l.received.elapsed());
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
            Some(Activity::Recovery) => "recovering".to_string(),
            Some(Activity::Teaching) => "teaching a target".to_string(),
        };
        StatusReport {
            robot_connected: state_age.is_some_and(|a| a <= self.gate.max_state_age),
            state_age_s: state_age.map(|a| a.as_secs_f64()),
            q_deg: live.map(|l| joints_to_deg(&l.q)),
            tip_mm: live.map(|l| mm3(&self.arm.tip_position(&l.q))),
            flange_mm: live.map(|l| mm3(&self.arm.flange_pose(&l.q).translation.vector)),
            flange_rotvec_deg: live.map(|l| {
                let v = self.arm.flange_pose(&l.q).rotation.scaled_axis();
                [v.x.to_degrees(), v.y.to_degrees(), v.z.to_degrees()]
            }),
            tip_in_flange_mm: Some(mm3(&self.arm.tool().tip_offset())),
            robot_mode: live.map(|l| l.robot_mode.value()),
            safety_mode: live.map(|l| l.safety_mode.value()),
            learner: learner.to_string(),
            activity,
            reaches: self.reaches.load(Ordering::Relaxed),
            resolution_deg: self.config.motion.resolution.step_deg(),
            threshold_mm: self
                .config
                .motion
                .resolution
                .min_displacement_m(self.config.reach.lever_m)
                * 1e3,
            blind_default: self.config.reach.blind,
            record: {
                let c = self.recorder.counters();
                crate::protocol::RecordStatus {
                    dropped: c.dropped,
                    rtde_dropped: c.rtde_dropped,
                    live_addr: c.live_addr,
                    live_clients: c.live_clients,
                }
            },
            version: env!("CARGO_PKG_VERSION").to_string(),
        }
    }
}

/// A position in mm, for the reports (m inside).
fn mm3(v: &hp_arm::Vector3<f64>) -> [f64; 3] {
    [v.x * 1e3, v.y * 1e3, v.z * 1e3]
}
