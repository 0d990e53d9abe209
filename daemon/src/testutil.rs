//! In-crate doubles for the reach loop's seams: a simulated robot (true kinematics differ
//! from the nominal model), a learner that solves with the nominal Jacobian on the grid, and
//! a perfect camera. Tests only.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use hp_arm::{joints_add, joints_from_deg, Arm, DhParams, Joints, Resolution, Tool, Vector3};
use hp_ipc::{IpcError, StepRequest, StepResponse, StepStatus, Strategy};

use hp_rtde::{RobotMode, RuntimeState, SafetyMode};

use crate::robot::{Arrival, BoxFut, Measure, Measurement, Mode, Robot, StepSource};
use crate::safety::{ApprovedMove, LiveState};
use crate::DaemonError;

pub const START_DEG: Joints = [-30.0, -130.0, -50.0, -90.0, 90.0, 135.0];

/// How far the double's joint readings sit from the commanded grid point (rad): a real arm's
/// read-back is never exactly on the grid.
pub const ENCODER_OFFSET_RAD: f64 = 2e-5;

pub struct SimRobot {
    pub truth: Arm,
    pub q: Mutex<Joints>,
    /// How old the state the double reports is (a stalled RTDE stream keeps its last one).
    pub state_age: Mutex<Duration>,
    pub safety_mode: Mutex<SafetyMode>,
    pub moves: AtomicUsize,
    pub stops: AtomicUsize,
    /// Each move takes this long (to test stop and busy).
    pub move_time: Duration,
}

impl SimRobot {
    pub fn new() -> Self {
        SimRobot {
            truth: Arm::new(
                DhParams::ur3().perturbed(7, 0.001).unwrap(),
                Tool::default(),
            ),
            q: Mutex::new(joints_from_deg(&START_DEG)),
            state_age: Mutex::new(Duration::ZERO),
            safety_mode: Mutex::new(SafetyMode::Normal),
            moves: AtomicUsize::new(0),
            stops: AtomicUsize::new(0),
            move_time: Duration::ZERO,
        }
    }

    pub fn q(&self) -> Joints {
        *self.q.lock().unwrap()
    }
}

impl Robot for SimRobot {
    fn live(&self) -> Option<LiveState> {
        Some(LiveState {
            q: self.q(),
            robot_mode: RobotMode::Running,
            safety_mode: *self.safety_mode.lock().unwrap(),
            runtime_state: RuntimeState::Stopped,
            received: Instant::now() - *self.state_age.lock().unwrap(),
        })
    }

    fn move_joints(
        &self,
        mv: ApprovedMove,
        _timeout: Duration,
    ) -> BoxFut<'_, Result<Arrival, DaemonError>> {
        Box::pin(async move {
            tokio::time::sleep(self.move_time).await;
            // Read back like encoders: within the arrival tolerance of the target, off the
            // grid by a hair.
            let reached = mv.target().map(|v| v + ENCODER_OFFSET_RAD);
            *self.q.lock().unwrap() = reached;
            self.moves.fetch_add(1, Ordering::SeqCst);
            Ok(Arrival {
                q: reached,
                moving_s: self.move_time.as_secs_f64(),
                settling_s: 0.0,
            })
        })
    }

    fn stop(&self) -> BoxFut<'_, Result<(), DaemonError>> {
        self.stops.fetch_add(1, Ordering::SeqCst);
        Box::pin(async { Ok(()) })
    }
}

/// A camera that sees the truth, and says it is good to 10 µm on each axis.
pub struct TrueCamera<'a>(pub &'a SimRobot);

impl Measure for TrueCamera<'_> {
    fn mode(&self) -> Mode {
        Mode::Stereo
    }

    fn relative(
        &self,
        target: &Vector3<f64>,
        q: &Joints,
    ) -> BoxFut<'_, Result<Measurement, DaemonError>> {
        let dp = target - self.0.truth.tip_position(q);
        let cov_m2 = Some(nalgebra::Matrix3::identity() * 1e-10);
        Box::pin(async move { Ok(Measurement { dp, cov_m2 }) })
    }
}

/// A learner that answers with a nominal-Jacobian step searched on the grid.
pub struct JacobianLearner {
    pub alive: AtomicBool,
    pub hang: AtomicBool,
    /// Answers 8° on every joint whatever it is asked.
    pub wild: AtomicBool,
    pub nominal: Arm,
}

impl JacobianLearner {
    pub fn new() -> Self {
        JacobianLearner {
            alive: AtomicBool::new(true),
            hang: AtomicBool::new(false),
            wild: AtomicBool::new(false),
            nominal: Arm::default(),
        }
    }

    fn solve(&self, r: &StepRequest) -> StepResponse {
        let res = Resolution::from_rad(r.resolution_rad).unwrap();
        let dp = Vector3::new(r.dp[0], r.dp[1], r.dp[2]);
        let cont = self
            .nominal
            .position_step(&r.q, &dp, 1e-6)
            .expect("J Jᵀ + λI is invertible");
        let base = res.quantize(&joints_add(&r.q, &cont));
        // Best of the grid neighbours of the rounded solution, joint by joint.
        let predict = |q: &Joints| {
            (dp - (self.nominal.tip_position(q) - self.nominal.tip_position(&r.q))).norm()
        };
        let mut best = base;
        for _ in 0..3 {
            for i in 0..6 {
                for d in [-1.0, 1.0] {
                    let mut c = best;
                    c[i] += d * res.step_rad();
                    if predict(&c) < predict(&best) {
                        best = c;
                    }
                }
            }
        }
        StepResponse {
            dq: std::array::from_fn(|i| best[i] - r.q[i]),
            predicted_residual_m: predict(&best),
            strategy_used: Strategy::ParallelLattice.code(),
            ..StepResponse::no_motion(r, StepStatus::Converged)
        }
    }
}

impl StepSource for JacobianLearner {
    fn alive(&self) -> Result<bool, DaemonError> {
        Ok(self.alive.load(Ordering::SeqCst))
    }

    fn step(
        &self,
        request: StepRequest,
        _timeout: Duration,
    ) -> BoxFut<'_, Result<StepResponse, IpcError>> {
        Box::pin(async move {
            if self.hang.load(Ordering::SeqCst) {
                std::future::pending::<()>().await;
            }
            if !self.alive.load(Ordering::SeqCst) {
                return Err(IpcError::PeerMissing {
                    peer: "hp-learner",
                    node: "test".into(),
                });
            }
            let mut r = self.solve(&request);
            if self.wild.load(Ordering::SeqCst) {
                r.dq = [8f64.to_radians(); 6];
            }
            Ok(r)
        })
    }
}
