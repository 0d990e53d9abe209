//! The UR controller as a [`Robot`]: the RTDE stream for state, URScript programs on the
//! primary interface for motion (`movej`, waited for by the controller's program-ended
//! message and the RTDE state), `stopj` on a connection of its own so that a stop never
//! waits behind a motion.

use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use hp_arm::{Isometry3, Joints, UnitQuaternion, Vector3};
use hp_rtde::client::{LinkState, PrimaryClient, RtdeClient, RtdeConfig, Sample, WaitFor};
use hp_rtde::rtde::Value;
use hp_rtde::script::{MoveJ, Program, ScriptText};
use nalgebra::Translation3;
use tokio::sync::{watch, Mutex};

use crate::config::RobotConfig;
use crate::robot::{BoxFut, Robot};
use crate::safety::{ApprovedMove, LiveState};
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

fn decode(s: &Sample) -> Option<UrState> {
    if s.seq == 0 || s.values.len() != OUTPUTS.len() {
        return None;
    }
    let v6 = |v: &Value| match v {
        Value::Vector6d(a) => Some(*a),
        _ => None,
    };
    let int = |v: &Value| match v {
        Value::Int32(i) => Some(*i),
        Value::Uint32(u) => i32::try_from(*u).ok(),
        _ => None,
    };
    let Value::Double(t) = s.values[0] else {
        return None;
    };
    Some(UrState {
        live: LiveState {
            q: v6(&s.values[1])?,
            robot_mode: int(&s.values[5])?,
            safety_mode: int(&s.values[6])?,
            runtime_state: int(&s.values[7])?,
            received: s.received_at,
        },
        timestamp_s: t,
        qd: v6(&s.values[2])?,
        target_q: v6(&s.values[3])?,
        tcp_pose: v6(&s.values[4])?,
        tcp_offset: v6(&s.values[8])?,
        seq: s.seq,
    })
}

/// A UR controller reached over TCP.
pub struct UrRobot {
    config: RobotConfig,
    samples: RwLock<Option<watch::Receiver<Sample>>>,
    link: RwLock<Option<watch::Receiver<LinkState>>>,
    motion: Mutex<Option<PrimaryClient>>,
    stopper: Mutex<Option<PrimaryClient>>,
    client: Mutex<Option<RtdeClient>>,
}

impl std::fmt::Debug for UrRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UrRobot")
            .field("host", &self.config.host)
            .finish_non_exhaustive()
    }
}

/// Joint positions count as arrived within this (rad): far below the finest grid step.
pub const ARRIVED_TOLERANCE_RAD: f64 = 1e-4;
/// Joint speeds count as steady below this (rad/s).
pub const STEADY_SPEED_RAD_S: f64 = 1e-3;

impl UrRobot {
    /// A robot that is not connected yet; [`UrRobot::connect_rtde`] starts the stream.
    pub fn new(config: RobotConfig) -> Arc<Self> {
        Arc::new(UrRobot {
            config,
            samples: RwLock::new(None),
            link: RwLock::new(None),
            motion: Mutex::new(None),
            stopper: Mutex::new(None),
            client: Mutex::new(None),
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
        let s = rx.borrow();
        decode(&s)
    }

    async fn send_program(
        &self,
        slot: &Mutex<Option<PrimaryClient>>,
        program: &Program,
        until: Option<WaitFor>,
        timeout: Duration,
    ) -> Result<(), DaemonError> {
        let text = ScriptText::parse(&program.to_script())
            .map_err(|e| DaemonError::Robot(e.to_string()))?;
        let mut guard = slot.lock().await;
        for attempt in 0..2 {
            if guard.is_none() {
                let c = PrimaryClient::connect(
                    &self.config.host,
                    self.config.script_port,
                    Duration::from_secs(3),
                )
                .await
                .map_err(|e| DaemonError::Robot(e.to_string()))?;
                *guard = Some(c);
            }
            let Some(client) = guard.as_mut() else {
                continue;
            };
            let r = match until {
                Some(w) => client.run_program(&text, w, timeout).await.map(|_| ()),
                None => client.send_script(&text.text).await,
            };
            match r {
                Ok(()) => return Ok(()),
                Err(e) if attempt == 0 && e.to_string().contains("connection") => {
                    // A stale connection: reconnect once.
                    *guard = None;
                }
                Err(e) => {
                    *guard = None;
                    return Err(DaemonError::Robot(e.to_string()));
                }
            }
        }
        Err(DaemonError::Robot(
            "the script connection failed twice".into(),
        ))
    }

    async fn stop_now(&self) -> Result<(), DaemonError> {
        let mut p = Program::def("hp_stop").map_err(|e| DaemonError::Robot(e.to_string()))?;
        p.stopj(3.0)
            .map_err(|e| DaemonError::Robot(e.to_string()))?;
        self.send_program(&self.stopper, &p, None, Duration::from_secs(2))
            .await
    }

    async fn wait_steady(&self, target: &Joints, deadline: Instant) -> Result<Joints, DaemonError> {
        let mut rx = self
            .subscribe()
            .ok_or_else(|| DaemonError::Robot("the RTDE stream is not connected".into()))?;
        loop {
            if let Some(s) = self.state() {
                let arrived =
                    (0..6).all(|i| (s.live.q[i] - target[i]).abs() < ARRIVED_TOLERANCE_RAD);
                let steady = s.qd.iter().all(|v| v.abs() < STEADY_SPEED_RAD_S);
                if arrived && steady {
                    return Ok(s.live.q);
                }
                if s.live.safety_mode != crate::safety::SAFETY_MODE_NORMAL {
                    return Err(DaemonError::Robot(format!(
                        "safety mode changed to {} during the motion",
                        s.live.safety_mode
                    )));
                }
            } else {
                return Err(DaemonError::Robot(
                    "lost the RTDE stream during the motion".into(),
                ));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(DaemonError::Robot("the motion did not end in time".into()));
            }
            match tokio::time::timeout(left.min(Duration::from_millis(500)), rx.changed()).await {
                Ok(Ok(())) => {}
                Ok(Err(_)) => return Err(DaemonError::Robot("the RTDE stream ended".into())),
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

    fn move_joints(
        &self,
        mv: ApprovedMove,
        timeout: Duration,
    ) -> BoxFut<'_, Result<Joints, DaemonError>> {
        Box::pin(async move {
            let robot = &self.0;
            let deadline = Instant::now() + timeout;
            let movej = MoveJ::new(*mv.target())
                .and_then(|m| m.a(mv.acceleration_rad_s2()))
                .and_then(|m| m.v(mv.speed_rad_s()))
                .map_err(|e| DaemonError::Robot(e.to_string()))?;
            let mut p = Program::def("hp_move").map_err(|e| DaemonError::Robot(e.to_string()))?;
            p.movej(movej);
            let mut guard = StopOnDrop {
                robot: Some(Arc::clone(robot)),
            };
            let sent = robot
                .send_program(&robot.motion, &p, Some(WaitFor::Ended), timeout)
                .await;
            let result = match sent {
                Ok(()) => robot.wait_steady(mv.target(), deadline).await,
                Err(e) => Err(e),
            };
            if result.is_ok() {
                guard.robot = None;
            }
            result
        })
    }

    fn stop(&self) -> BoxFut<'_, Result<(), DaemonError>> {
        Box::pin(self.0.stop_now())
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
                robot_mode: 7,
                safety_mode: 1,
                runtime_state: 1,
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
}
