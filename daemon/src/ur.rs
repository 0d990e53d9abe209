//! The UR controller as a [`Robot`]: the RTDE stream for state, URScript programs on the
//! primary interface for motion (`movej`, waited for by the controller's program-ended
//! message and the RTDE state), `stopj` on a connection of its own so that a stop never
//! waits behind a motion.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use hp_arm::{Isometry3, Joints, UnitQuaternion, Vector3};
use hp_rtde::client::{LinkState, PrimaryClient, RtdeClient, RtdeConfig, Sample, WaitFor};
use hp_rtde::rtde::{Recipe, Value};
use hp_rtde::script::{MoveJ, Program, ScriptText};
use hp_rtde::{RobotMode, RuntimeState, SafetyMode};
use nalgebra::Translation3;
use tokio::sync::{watch, Mutex};

use crate::config::RobotConfig;
use crate::robot::{Arrival, BoxFut, Robot, RobotError};
use crate::safety::{ApprovedMove, LiveState, ARRIVED_TOLERANCE_RAD};
use crate::DaemonError;

/// The RTDE outputs hpd subscribes to, in this order.
pub const OUTPUTS: [&str; 9] = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "target_q",
    "actual_TCP_pose",
    "robot_mode",
    "safety_mode",
    "runtime_state",
    "tcp_offset",
];

/// A decoded RTDE sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrState {
    /// The live state the gate checks.
    pub live: LiveState,
    /// Controller time (s).
    pub timestamp_s: f64,
    /// Joint velocities (rad/s).
    pub qd: Joints,
    /// Target joint positions (rad).
    pub target_q: Joints,
    /// TCP pose (m, axis-angle), from the controller's own calibrated kinematics.
    pub tcp_pose: [f64; 6],
    /// The TCP offset the pendant or a script set, in the flange frame (m, axis-angle).
    pub tcp_offset: [f64; 6],
    /// Sample counter.
    pub seq: u64,
}

/// Where each output hpd reads sits in a sample: looked up by name in the recipe the
/// controller accepted, so the order of [`OUTPUTS`] is nobody's business.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Fields {
    timestamp: usize,
    actual_q: usize,
    actual_qd: usize,
    target_q: usize,
    actual_tcp_pose: usize,
    robot_mode: usize,
    safety_mode: usize,
    runtime_state: usize,
    tcp_offset: usize,
}

impl Fields {
    fn of(recipe: &Recipe) -> Option<Fields> {
        let at = |name: &str| recipe.index_of(name);
        Some(Fields {
            timestamp: at("timestamp")?,
            actual_q: at("actual_q")?,
            actual_qd: at("actual_qd")?,
            target_q: at("target_q")?,
            actual_tcp_pose: at("actual_TCP_pose")?,
            robot_mode: at("robot_mode")?,
            safety_mode: at("safety_mode")?,
            runtime_state: at("runtime_state")?,
            tcp_offset: at("tcp_offset")?,
        })
    }

    fn decode(&self, s: &Sample) -> Option<UrState> {
        if s.seq == 0 {
            return None;
        }
        let v6 = |i: usize| match s.values.get(i)? {
            Value::Vector6d(a) => Some(*a),
            _ => None,
        };
        let int = |i: usize| match s.values.get(i)? {
            Value::Int32(v) => Some(*v),
            Value::Uint32(u) => i32::try_from(*u).ok(),
            _ => None,
        };
        let Some(Value::Double(t)) = s.values.get(self.timestamp) else {
            return None;
        };
        Some(UrState {
            live: LiveState {
                q: v6(self.actual_q)?,
                robot_mode: RobotMode::from_value(int(self.robot_mode)?),
                safety_mode: SafetyMode::from_value(int(self.safety_mode)?),
                runtime_state: RuntimeState::from_value(int(self.runtime_state)?),
                received: s.received_at,
            },
            timestamp_s: *t,
            qd: v6(self.actual_qd)?,
            target_q: v6(self.target_q)?,
            tcp_pose: v6(self.actual_tcp_pose)?,
            tcp_offset: v6(self.tcp_offset)?,
            seq: s.seq,
        })
    }
}

/// A UR controller reached over TCP.
pub struct UrRobot {
    config: RobotConfig,
    samples: RwLock<Option<watch::Receiver<Sample>>>,
    fields: RwLock<Option<Fields>>,
    link: RwLock<Option<watch::Receiver<LinkState>>>,
    motion: Mutex<Option<PrimaryClient>>,
    stopper: Mutex<Option<PrimaryClient>>,
    client: Mutex<Option<RtdeClient>>,
    /// Numbers hpd's programs (`hp_move_17`), so that an answer names the run it answers.
    programs: AtomicU64,
}

impl std::fmt::Debug for UrRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UrRobot")
            .field("host", &self.config.host)
            .finish_non_exhaustive()
    }
}

/// Joint speeds count as steady below this (rad/s).
pub const STEADY_SPEED_RAD_S: f64 = 1e-3;

/// How long the arm may stand steady off its target after the program ended before the
/// motion counts as ended there (s): at [`STEADY_SPEED_RAD_S`] it creeps at most 1 mrad in
/// that time, ten times the arrival tolerance, so a joint still settling is not cut short.
pub const ENDED_OFF_TARGET_AFTER_S: f64 = 1.0;

impl UrRobot {
    /// A robot that is not connected yet; [`UrRobot::connect_rtde`] starts the stream.
    pub fn new(config: RobotConfig) -> Arc<Self> {
        Arc::new(UrRobot {
            config,
            samples: RwLock::new(None),
            fields: RwLock::new(None),
            link: RwLock::new(None),
            motion: Mutex::new(None),
            stopper: Mutex::new(None),
            client: Mutex::new(None),
            programs: AtomicU64::new(1),
        })
    }

    /// Connects the RTDE stream, retrying with backoff until it succeeds or `cancel` fires.
    /// The client reconnects by itself after that.
    pub async fn connect_rtde(self: &Arc<Self>, cancel: tokio_util::sync::CancellationToken) {
        let mut backoff = Duration::from_millis(100);
        loop {
            let mut cfg = RtdeConfig::new(&self.config.host, &OUTPUTS);
            cfg.port = self.config.rtde_port;
            cfg.frequency = Some(self.config.rtde_frequency_hz);
            let attempt = tokio::select! {
                r = RtdeClient::connect(cfg) => r,
                _ = cancel.cancelled() => return,
            };
            match attempt {
                Ok(client) => {
                    tracing::info!(host = %self.config.host, port = self.config.rtde_port, "RTDE stream connected");
                    let fields = Fields::of(&client.info().outputs.recipe);
                    if fields.is_none() {
                        tracing::error!("the controller's output recipe lacks a field hpd reads; no state will be decoded");
                    }
                    if let Ok(mut f) = self.fields.write() {
                        *f = fields;
                    }
                    if let Ok(mut s) = self.samples.write() {
                        *s = Some(client.subscribe());
                    }
                    if let Ok(mut l) = self.link.write() {
                        *l = Some(client.link_state());
                    }
                    *self.client.lock().await = Some(client);
                    return;
                }
                Err(e) => {
                    tracing::warn!("RTDE connect failed (retrying in {backoff:?}): {e}");
                    tokio::select! {
                        _ = tokio::time::sleep(backoff) => {}
                        _ = cancel.cancelled() => return,
                    }
                    backoff = (backoff * 2).min(Duration::from_secs(5));
                }
            }
        }
    }

    /// A tap of every RTDE sample from now on, once connected (see
    /// [`hp_rtde::client::RtdeClient::tap`]): for the recorder, which wants them all where
    /// the control path wants the newest.
    pub async fn tap(&self, capacity: usize) -> Option<hp_rtde::client::SampleTap> {
        self.client.lock().await.as_ref().map(|c| c.tap(capacity))
    }

    /// Decodes a sample of this connection's recipe (a tapped one).
    pub fn decode(&self, sample: &Sample) -> Option<UrState> {
        let fields = self.fields.read().ok().and_then(|f| *f)?;
        fields.decode(sample)
    }

    /// A receiver of raw samples, once connected.
    pub fn subscribe(&self) -> Option<watch::Receiver<Sample>> {
        self.samples.read().ok().and_then(|s| s.clone())
    }

    /// The newest decoded state.
    pub fn state(&self) -> Option<UrState> {
        let rx = self.subscribe()?;
        let streaming = self
            .link
            .read()
            .ok()
            .and_then(|l| {
                l.as_ref()
                    .map(|l| matches!(*l.borrow(), LinkState::Streaming { .. }))
            })
            .unwrap_or(false);
        if !streaming {
            return None;
        }
        let fields = self.fields.read().ok().and_then(|f| *f)?;
        let s = rx.borrow();
        fields.decode(&s)
    }

    /// A program named `hp_<what>_<n>`, `n` new for every program sent.
    fn program(&self, what: &str) -> Result<Program, RobotError> {
        let n = self.programs.fetch_add(1, Ordering::Relaxed);
        Program::def(&format!("hp_{what}_{n}"))
            .map_err(|e| RobotError::protocol("name a program", e))
    }

    async fn send_program(
        &self,
        slot: &Mutex<Option<PrimaryClient>>,
        program: &Program,
        until: Option<WaitFor>,
        timeout: Duration,
    ) -> Result<(), RobotError> {
        let text = ScriptText::from(program);
        let mut guard = slot.lock().await;
        // A connection that went stale since the last program is reconnected once.
        let mut retried = false;
        loop {
            let client = match guard.as_mut() {
                Some(c) => c,
                None => guard.insert(
                    PrimaryClient::connect(
                        &self.config.host,
                        self.config.script_port,
                        Duration::from_secs(3),
                    )
                    .await
                    .map_err(|e| RobotError::protocol("connect the script interface", e))?,
                ),
            };
            let r = match until {
                Some(w) => client.run_program(&text, w, timeout).await.map(|_| ()),
                // Nothing waits for the answer: drop what came meanwhile, so that the
                // connection's buffer never fills (and a dead one shows before the send).
                None => match client.drain_received().await {
                    Ok(_) => client.send_script(&text.text).await,
                    Err(e) => Err(e),
                },
            };
            match r {
                Ok(()) => return Ok(()),
                Err(e) => {
                    *guard = None;
                    if !retried && e.is_connection_lost() {
                        retried = true;
                        continue;
                    }
                    if matches!(
                        e.kind(),
                        hp_rtde::Error::ControllerError { .. }
                            | hp_rtde::Error::RuntimeException { .. }
                    ) {
                        return Err(RobotError::ProgramFailed {
                            program: text.name.clone(),
                            source: Arc::new(e),
                        });
                    }
                    return Err(RobotError::protocol("send a script", e));
                }
            }
        }
    }

    async fn stop_now(&self) -> Result<(), DaemonError> {
        let mut p = self.program("stop")?;
        p.stopj(3.0)
            .map_err(|e| RobotError::protocol("write stopj", e))?;
        Ok(self
            .send_program(&self.stopper, &p, None, Duration::from_secs(2))
            .await?)
    }

    async fn wait_steady(
        &self,
        target: &Joints,
        deadline: Instant,
        timeout: Duration,
    ) -> Result<Joints, RobotError> {
        let mut rx = self.subscribe().ok_or(RobotError::NoState)?;
        let mut steady_off_since: Option<Instant> = None;
        loop {
            let s = self
                .state()
                .ok_or(RobotError::StreamLost { during: "motion" })?;
            let arrived = (0..6).all(|i| (s.live.q[i] - target[i]).abs() < ARRIVED_TOLERANCE_RAD);
            let steady = s.qd.iter().all(|v| v.abs() < STEADY_SPEED_RAD_S);
            if arrived && steady {
                return Ok(s.live.q);
            }
            // The program has ended: an arm that stands still elsewhere will not arrive.
            if steady {
                let since = *steady_off_since.get_or_insert_with(Instant::now);
                if since.elapsed().as_secs_f64() >= ENDED_OFF_TARGET_AFTER_S {
                    return Err(RobotError::ended_off_target(target, &s.live.q));
                }
            } else {
                steady_off_since = None;
            }
            if s.live.safety_mode != SafetyMode::Normal {
                return Err(RobotError::SafetyModeChanged {
                    mode: s.live.safety_mode,
                });
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(RobotError::MotionTimeout {
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            match tokio::time::timeout(left.min(Duration::from_millis(500)), rx.changed()).await {
                Ok(Ok(())) => {}
                Ok(Err(_)) => return Err(RobotError::StreamLost { during: "motion" }),
                Err(_) => {} // re-check freshness above
            }
        }
    }
}

/// Stops the arm if a motion future is dropped before it finished.
struct StopOnDrop {
    robot: Option<Arc<UrRobot>>,
}

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        if let Some(robot) = self.robot.take() {
            if let Ok(handle) = tokio::runtime::Handle::try_current() {
                handle.spawn(async move {
                    if let Err(e) = robot.stop_now().await {
                        tracing::error!("stopping after an abandoned motion failed: {e}");
                    }
                });
            }
        }
    }
}

/// How long reading the controller's KINEMATICS_INFO may take (it comes in every robot
/// state on the primary interface, at 10 Hz).
const KINEMATICS_TIMEOUT: Duration = Duration::from_secs(1);

/// The robot behind an `Arc`, so that an abandoned motion can still stop it.
#[derive(Debug, Clone)]
pub struct SharedUr(pub Arc<UrRobot>);

/// A UR pose vector [x, y, z, rx, ry, rz] (m, axis-angle) as an isometry.
fn pose_isometry(p: &[f64; 6]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(p[3], p[4], p[5])),
    )
}

impl UrState {
    /// The flange pose by the controller: the TCP pose with the TCP offset taken off.
    pub fn flange_pose(&self) -> Isometry3<f64> {
        pose_isometry(&self.tcp_pose) * pose_isometry(&self.tcp_offset).inverse()
    }
}

impl Robot for SharedUr {
    fn live(&self) -> Option<LiveState> {
        self.0.state().map(|s| s.live)
    }

    fn controller_flange_pose(&self) -> Option<Isometry3<f64>> {
        self.0.state().map(|s| s.flange_pose())
    }

    fn kinematics_checksum(&self) -> BoxFut<'_, Option<[u32; 6]>> {
        Box::pin(async move {
            let c = &self.0.config;
            // A connection of its own: the motion one drops the state it receives.
            let read = async {
                let mut p =
                    PrimaryClient::connect(&c.host, c.script_port, KINEMATICS_TIMEOUT).await?;
                p.kinematics_info(KINEMATICS_TIMEOUT).await
            };
            match read.await {
                Ok(k) => Some(k.checksum),
                Err(e) => {
                    tracing::warn!(
                        "the controller's KINEMATICS_INFO could not be read ({e}): the frame \
                         is recorded without its checksums"
                    );
                    None
                }
            }
        })
    }

    fn move_joints(
        &self,
        mv: ApprovedMove,
        timeout: Duration,
    ) -> BoxFut<'_, Result<Arrival, DaemonError>> {
        Box::pin(async move {
            let robot = &self.0;
            let start = Instant::now();
            let deadline = start + timeout;
            let movej = |q: &Joints, r: f64| {
                MoveJ::new(*q)
                    .and_then(|m| m.a(mv.acceleration_rad_s2()))
                    .and_then(|m| m.v(mv.speed_rad_s()))
                    .and_then(|m| if r > 0.0 { m.r(r) } else { Ok(m) })
                    .map_err(|e| RobotError::protocol("write movej", e))
            };
            let mut p = robot.program("move")?;
            for (q, r) in mv.via().iter().zip(mv.blend_radii_m()) {
                p.movej(movej(q, *r)?);
            }
            p.movej(movej(mv.target(), 0.0)?);
            let mut guard = StopOnDrop {
                robot: Some(Arc::clone(robot)),
            };
            robot
                .send_program(&robot.motion, &p, Some(WaitFor::Ended), timeout)
                .await?;
            let ended = Instant::now();
            let q = robot.wait_steady(mv.target(), deadline, timeout).await?;
            guard.robot = None;
            Ok(Arrival {
                q,
                moving_s: (ended - start).as_secs_f64(),
                settling_s: ended.elapsed().as_secs_f64(),
            })
        })
    }

    fn stop(&self) -> BoxFut<'_, Result<(), DaemonError>> {
        Box::pin(self.0.stop_now())
    }

    fn check_programs(&self) -> BoxFut<'_, Result<(), DaemonError>> {
        Box::pin(async move {
            let robot = &self.0;
            let mut p = robot.program("check")?;
            p.sync();
            robot
                .send_program(
                    &robot.motion,
                    &p,
                    Some(WaitFor::Ended),
                    Duration::from_secs(5),
                )
                .await?;
            Ok(())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose_vector(p: &Isometry3<f64>) -> [f64; 6] {
        let r = p.rotation.scaled_axis();
        let t = p.translation.vector;
        [t.x, t.y, t.z, r.x, r.y, r.z]
    }

    /// A sample in the recipe's order, whatever that order is.
    fn sample(names: &[&str]) -> (Recipe, Sample) {
        let recipe = Recipe::from_names(names).unwrap();
        let values = names
            .iter()
            .map(|n| match *n {
                "timestamp" => Value::Double(12.5),
                "actual_q" => Value::Vector6d([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]),
                "actual_qd" => Value::Vector6d([0.0; 6]),
                "target_q" => Value::Vector6d([1.0; 6]),
                "actual_TCP_pose" => Value::Vector6d([0.3, 0.0, 0.2, 0.0, 3.0, 0.0]),
                "robot_mode" => Value::Int32(7),
                "safety_mode" => Value::Int32(3),
                "runtime_state" => Value::Uint32(2),
                "tcp_offset" => Value::Vector6d([0.0, 0.0, 0.0848, 0.0, 0.0, 0.0]),
                other => panic!("{other}"),
            })
            .collect();
        let s = Sample {
            seq: 4,
            generation: 1,
            received_at: Instant::now(),
            values,
        };
        (recipe, s)
    }

    #[test]
    fn samples_are_read_by_field_name_in_any_recipe_order() {
        let (recipe, s) = sample(&OUTPUTS);
        let a = Fields::of(&recipe).unwrap().decode(&s).unwrap();
        let mut reversed = OUTPUTS;
        reversed.reverse();
        let (recipe, s) = sample(&reversed);
        let b = Fields::of(&recipe).unwrap().decode(&s).unwrap();
        assert_eq!(a.live.q, b.live.q);
        assert_eq!(b.live.q, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
        assert_eq!(b.live.safety_mode, SafetyMode::ProtectiveStop);
        assert_eq!(b.live.runtime_state, RuntimeState::Playing);
        assert_eq!((a.timestamp_s, b.tcp_offset[2]), (12.5, 0.0848));
        // A recipe without a field hpd reads decodes nothing.
        let (recipe, _) = sample(&OUTPUTS[..8]);
        assert_eq!(Fields::of(&recipe), None);
    }

    #[test]
    fn the_flange_pose_is_the_tcp_pose_without_the_tcp_offset() {
        let flange = hp_arm::Arm::default().flange_pose(&hp_arm::joints_from_deg(&[
            -45.0, -135.0, -45.0, -90.0, 90.0, 135.0,
        ]));
        // A needle TCP, tilted and offset, as a pendant might set it.
        let offset = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 0.0848),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.0, -0.3)),
        );
        let state = UrState {
            live: LiveState {
                q: [0.0; 6],
                robot_mode: RobotMode::Running,
                safety_mode: SafetyMode::Normal,
                runtime_state: RuntimeState::Stopped,
                received: Instant::now(),
            },
            timestamp_s: 0.0,
            qd: [0.0; 6],
            target_q: [0.0; 6],
            tcp_pose: pose_vector(&(flange * offset)),
            tcp_offset: pose_vector(&offset),
            seq: 1,
        };
        let got = state.flange_pose();
        assert!((got.translation.vector - flange.translation.vector).norm() < 1e-12);
        assert!(got.rotation.angle_to(&flange.rotation) < 1e-12);
    }

    /// A controller that runs a coarser grid than hpd is told: the motion ends on the
    /// controller's grid point, and the error says which joint, commanded and actual, at
    /// once rather than after the motion timeout.
    #[tokio::test]
    async fn a_motion_that_ends_off_its_target_names_the_joint_commanded_and_actual() {
        let mut mock = hp_mock_robot::MockConfig::for_tests(hp_arm::RobotModel::Ur3);
        mock.sim.resolution = hp_arm::Resolution::from_deg(1.0).unwrap();
        let mock = hp_mock_robot::MockUr3::start(mock).await.unwrap();
        let ports = mock.ports();
        let ur = UrRobot::new(RobotConfig {
            rtde_port: ports.rtde,
            script_port: ports.primary,
            dashboard_port: ports.dashboard,
            ..RobotConfig::default()
        });
        let cancel = tokio_util::sync::CancellationToken::new();
        tokio::spawn({
            let (ur, cancel) = (Arc::clone(&ur), cancel.clone());
            async move { ur.connect_rtde(cancel).await }
        });
        let robot = SharedUr(Arc::clone(&ur));
        let live = tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                if let Some(l) = robot.live() {
                    break l;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
        .await
        .expect("RTDE state from the mock");
        let motion = crate::config::MotionConfig {
            resolution: hp_arm::Resolution::from_deg(0.5).unwrap(),
            ..Default::default()
        };
        let gate = crate::safety::SafetyGate::from_config(&motion);
        // Half a degree off the controller's 1° grid on the last joint.
        let mut target = hp_arm::Resolution::from_deg(1.0).unwrap().quantize(&live.q);
        target[5] += 0.5f64.to_radians();
        let mv = gate
            .check(
                Some(&live),
                &target,
                motion.speed_rad_s,
                motion.acceleration_rad_s2,
                Instant::now(),
            )
            .unwrap();
        let err = robot
            .move_joints(mv, Duration::from_secs(30))
            .await
            .unwrap_err();
        let DaemonError::Robot(RobotError::EndedOffTarget {
            joint,
            commanded_rad,
            actual_rad,
        }) = &err
        else {
            panic!("{err}")
        };
        assert_eq!(*joint, 5, "{err}");
        assert_eq!(*commanded_rad, target[5]);
        let off_deg = (actual_rad - commanded_rad).to_degrees().abs();
        assert!((off_deg - 0.5).abs() < 0.01, "{err}");
        let message = err.to_string();
        assert!(
            message.contains("joint 6 stands at") && message.contains("motion.resolution_deg"),
            "{message}"
        );
        cancel.cancel();
        mock.shutdown().await;
    }
}
