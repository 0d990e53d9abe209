//! The `#[repr(C)]` payloads that cross shared memory. Fixed size, no heap, explicit
//! `#[type_name]` so that hpd and hp-learner agree whatever their crate paths.
//!
//! Enums travel as `u32` codes (a foreign process may send any bit pattern); the accessors
//! decode them and unknown codes decode to `None`, never to a panic.

use iceoryx2::prelude::*;

/// How the learner computes a step (the strategies of SPEC.md and the learning issue).
///
/// On the wire it is a `u32` code ([`Strategy::code`]); in configs, logs, reports and on
/// hp-learner's command line its name ([`Strategy::name`]), which is also how serde writes
/// and reads it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum Strategy {
    /// Iterate relative reaching with the pretrained model, no weight updates (the paper's
    /// Table V baseline), as mental rollouts through the forward model.
    BaselineNoUpdate = 0,
    /// Online iterative learning only (Algorithm 2 at the start state).
    Basic = 1,
    /// Strategy 1: loop (online iterative learning → forward simulation when the threshold
    /// is not met).
    Strategy1 = 2,
    /// Strategy 2: forward simulation first, then Strategy 1's loop.
    Strategy2 = 3,
    /// Strategies 1 and 2 on two threads; the first to meet the threshold cancels the other
    /// and polishes its answer; the better candidate of both is returned.
    Parallel = 4,
    /// Parallel, then the lattice refinement on the joint grid around its solution
    /// (hpreach's default).
    ParallelLattice = 5,
}

impl Strategy {
    /// All strategies, in code order (the order of the benchmark table).
    pub const ALL: [Strategy; 6] = [
        Strategy::BaselineNoUpdate,
        Strategy::Basic,
        Strategy::Strategy1,
        Strategy::Strategy2,
        Strategy::Parallel,
        Strategy::ParallelLattice,
    ];

    /// The wire code.
    pub fn code(self) -> u32 {
        self as u32
    }

    /// The strategy of a wire code, `None` when unknown.
    pub fn from_code(code: u32) -> Option<Self> {
        Strategy::ALL.into_iter().find(|s| s.code() == code)
    }

    /// The name configs, logs, reports and hp-learner use.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::BaselineNoUpdate => "baseline-no-update",
            Strategy::Basic => "basic",
            Strategy::Strategy1 => "strategy1",
            Strategy::Strategy2 => "strategy2",
            Strategy::Parallel => "parallel",
            Strategy::ParallelLattice => "parallel+lattice",
        }
    }

    /// The strategy of a name, `None` when unknown.
    pub fn from_name(name: &str) -> Option<Self> {
        Strategy::ALL.into_iter().find(|s| s.name() == name)
    }
}

impl std::fmt::Display for Strategy {
    /// The name, padded to the formatter's width (for tables).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// A strategy name that is none of [`Strategy::ALL`]'s.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownStrategy(pub String);

impl std::fmt::Display for UnknownStrategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "unknown strategy {:?} (one of", self.0)?;
        for (i, s) in Strategy::ALL.iter().enumerate() {
            write!(f, "{}{s}", if i == 0 { " " } else { ", " })?;
        }
        f.write_str(")")
    }
}

impl std::error::Error for UnknownStrategy {}

impl std::str::FromStr for Strategy {
    type Err = UnknownStrategy;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Strategy::from_name(s).ok_or_else(|| UnknownStrategy(s.to_string()))
    }
}

impl serde::Serialize for Strategy {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for Strategy {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

/// The outcome of one step computation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum StepStatus {
    /// Δq is predicted to bring the residual below the threshold.
    Converged = 0,
    /// The time or iteration budget ran out; Δq is the best found.
    BestEffort = 1,
    /// The request was malformed (reason in the learner's log); Δq is zero.
    Rejected = 2,
    /// The learner failed internally; Δq is zero.
    Failed = 3,
}

impl StepStatus {
    /// The wire code.
    pub fn code(self) -> u32 {
        self as u32
    }

    /// The status of a wire code, `None` when unknown.
    pub fn from_code(code: u32) -> Option<Self> {
        [
            StepStatus::Converged,
            StepStatus::BestEffort,
            StepStatus::Rejected,
            StepStatus::Failed,
        ]
        .into_iter()
        .find(|s| s.code() == code)
    }

    /// Whether Δq may be executed (after the safety gate).
    pub fn has_motion(self) -> bool {
        matches!(self, StepStatus::Converged | StepStatus::BestEffort)
    }
}

/// `robot/state`: one RTDE sample as hpd saw it. Latest-wins; `seq` exposes gaps.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("hpreach::RobotState")]
#[repr(C)]
pub struct RobotState {
    /// Sample counter of hpd's RTDE stream, from 1.
    pub seq: u64,
    /// When hpd received the sample (ns since the Unix epoch).
    pub stamp_ns: u64,
    /// The controller's own timestamp (s since its start).
    pub controller_time_s: f64,
    /// Actual joint positions (rad).
    pub q: [f64; 6],
    /// Actual joint velocities (rad/s).
    pub qd: [f64; 6],
    /// Target joint positions (rad).
    pub target_q: [f64; 6],
    /// Actual TCP pose [x, y, z, rx, ry, rz] (m, axis-angle rad).
    pub tcp_pose: [f64; 6],
    /// RTDE robot_mode (7 = RUNNING).
    pub robot_mode: i32,
    /// RTDE safety_mode (1 = NORMAL).
    pub safety_mode: i32,
    /// RTDE runtime_state (1 = stopped, 2 = playing …).
    pub runtime_state: i32,
    /// Bit 0: the RTDE stream is connected; bit 1: a motion is in progress.
    pub flags: u32,
}

impl RobotState {
    /// Bit of [`RobotState::flags`]: the RTDE stream is connected.
    pub const FLAG_CONNECTED: u32 = 1;
    /// Bit of [`RobotState::flags`]: hpd is executing a motion.
    pub const FLAG_MOVING: u32 = 2;
}

/// `reach/step` request: hpd asks for the next joint move of a reach.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("hpreach::StepRequest")]
#[repr(C)]
pub struct StepRequest {
    /// Which reach (unique per hpd run; 0 is never used).
    pub reach_id: u64,
    /// Iteration within the reach, from 1.
    pub iteration: u32,
    /// [`Strategy`] code.
    pub strategy: u32,
    /// Current joint positions (rad), on the grid.
    pub q: [f64; 6],
    /// Relative position target − tip, base frame (m).
    pub dp: [f64; 3],
    /// Joint resolution step (rad).
    pub resolution_rad: f64,
    /// Success threshold on the predicted residual (m).
    pub threshold_m: f64,
    /// Wall-clock budget of the computation (s).
    pub time_budget_s: f64,
    /// Largest move of any one joint hpd's safety gate lets through (rad): a longer one
    /// would be cut, and would not go where the learner predicted.
    pub max_step_rad: f64,
}

/// Why a [`StepRequest`] is malformed.
#[derive(Debug, Clone, PartialEq)]
pub enum RequestFault {
    /// A field that must be finite is not.
    NotFinite(&'static str),
    /// A field outside its range.
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// An unknown strategy code.
    UnknownStrategy(u32),
}

impl std::fmt::Display for RequestFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RequestFault::NotFinite(field) => write!(f, "{field} is not finite"),
            RequestFault::OutOfRange { field, value } => {
                write!(f, "{field} = {value} is out of range")
            }
            RequestFault::UnknownStrategy(code) => write!(f, "unknown strategy code {code}"),
        }
    }
}

impl StepRequest {
    /// The longest time budget a request may ask for (s).
    pub const MAX_TIME_BUDGET_S: f64 = 60.0;

    /// Checks every field a foreign process could have garbled.
    pub fn validate(&self) -> Result<Strategy, RequestFault> {
        if self.q.iter().any(|v| !v.is_finite()) {
            return Err(RequestFault::NotFinite("q"));
        }
        if self.dp.iter().any(|v| !v.is_finite()) {
            return Err(RequestFault::NotFinite("dp"));
        }
        let ranges = [
            ("resolution_rad", self.resolution_rad, 10f64.to_radians()),
            ("threshold_m", self.threshold_m, 1.0),
            ("time_budget_s", self.time_budget_s, Self::MAX_TIME_BUDGET_S),
            ("max_step_rad", self.max_step_rad, std::f64::consts::PI),
        ];
        for (field, value, max) in ranges {
            if !value.is_finite() {
                return Err(RequestFault::NotFinite(field));
            }
            if value <= 0.0 || value > max {
                return Err(RequestFault::OutOfRange { field, value });
            }
        }
        Strategy::from_code(self.strategy).ok_or(RequestFault::UnknownStrategy(self.strategy))
    }
}

/// `reach/step` response: the learner's joint move for one request.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("hpreach::StepResponse")]
#[repr(C)]
pub struct StepResponse {
    /// The request's reach id.
    pub reach_id: u64,
    /// The request's iteration.
    pub iteration: u32,
    /// [`StepStatus`] code.
    pub status: u32,
    /// Joint move (rad); q + dq lies on the request's grid.
    pub dq: [f64; 6],
    /// ‖Δp − FM(q, Δq)‖ under the learner's model (m).
    pub predicted_residual_m: f64,
    /// [`Strategy`] code of the strategy that produced Δq.
    pub strategy_used: u32,
    /// Inner iterations (online-learning updates or simulations) spent.
    pub solver_iterations: u32,
    /// Time spent computing (s), excluding transport.
    pub compute_s: f64,
}

impl StepResponse {
    /// A response with no motion and the given status, for `request`.
    pub fn no_motion(request: &StepRequest, status: StepStatus) -> Self {
        StepResponse {
            reach_id: request.reach_id,
            iteration: request.iteration,
            status: status.code(),
            ..Default::default()
        }
    }

    /// The decoded status, `None` for an unknown code.
    pub fn status(&self) -> Option<StepStatus> {
        StepStatus::from_code(self.status)
    }

    /// The decoded strategy, `None` for an unknown code.
    pub fn strategy_used(&self) -> Option<Strategy> {
        Strategy::from_code(self.strategy_used)
    }
}

/// `learner/telemetry`: one record per answered or dropped step, for status displays.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("hpreach::Telemetry")]
#[repr(C)]
pub struct Telemetry {
    /// When the record was made (ns since the Unix epoch).
    pub stamp_ns: u64,
    /// Reach id of the step.
    pub reach_id: u64,
    /// Iteration of the step.
    pub iteration: u32,
    /// [`StepStatus`] code, or [`Telemetry::DROPPED`] for a dropped stale request.
    pub status: u32,
    /// [`Strategy`] code used.
    pub strategy_used: u32,
    /// Inner iterations spent.
    pub solver_iterations: u32,
    /// Predicted residual (m).
    pub predicted_residual_m: f64,
    /// Compute time (s).
    pub compute_s: f64,
    /// Requests answered since the learner started.
    pub served: u64,
    /// Requests dropped as stale since the learner started.
    pub dropped: u64,
}

impl Telemetry {
    /// [`Telemetry::status`] of a request dropped because hpd abandoned it.
    pub const DROPPED: u32 = u32::MAX;
}

/// Nanoseconds since the Unix epoch, for stamps (0 if the clock is before 1970).
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> StepRequest {
        StepRequest {
            reach_id: 1,
            iteration: 1,
            strategy: Strategy::Parallel.code(),
            q: [0.1; 6],
            dp: [0.01, 0.0, 0.0],
            resolution_rad: 1f64.to_radians(),
            threshold_m: 0.00291,
            time_budget_s: 1.0,
            max_step_rad: 10f64.to_radians(),
        }
    }

    #[test]
    fn a_good_request_validates() {
        assert_eq!(good().validate(), Ok(Strategy::Parallel));
    }

    #[test]
    fn garbled_requests_name_the_field() {
        let mut r = good();
        r.dp[1] = f64::NAN;
        assert_eq!(r.validate(), Err(RequestFault::NotFinite("dp")));
        let mut r = good();
        r.q[5] = f64::INFINITY;
        assert_eq!(r.validate(), Err(RequestFault::NotFinite("q")));
        let mut r = good();
        r.resolution_rad = 0.0;
        assert!(matches!(
            r.validate(),
            Err(RequestFault::OutOfRange {
                field: "resolution_rad",
                ..
            })
        ));
        let mut r = good();
        r.time_budget_s = 1e308;
        assert!(matches!(
            r.validate(),
            Err(RequestFault::OutOfRange {
                field: "time_budget_s",
                ..
            })
        ));
        let mut r = good();
        r.max_step_rad = -0.1;
        assert!(matches!(
            r.validate(),
            Err(RequestFault::OutOfRange {
                field: "max_step_rad",
                ..
            })
        ));
        let mut r = good();
        r.strategy = 99;
        assert_eq!(r.validate(), Err(RequestFault::UnknownStrategy(99)));
    }

    #[test]
    fn codes_round_trip_and_unknown_codes_decode_to_none() {
        for s in Strategy::ALL {
            assert_eq!(Strategy::from_code(s.code()), Some(s));
            assert_eq!(Strategy::from_name(s.name()), Some(s));
        }
        assert_eq!(Strategy::from_code(7), None);
        // The wire codes are the protocol: they never change.
        let codes: Vec<u32> = Strategy::ALL.iter().map(|s| s.code()).collect();
        assert_eq!(codes, [0, 1, 2, 3, 4, 5]);
        assert_eq!(StepStatus::from_code(3), Some(StepStatus::Failed));
        assert_eq!(StepStatus::from_code(4), None);
        assert!(!StepStatus::Rejected.has_motion());
    }

    #[test]
    fn a_strategy_is_written_and_read_by_its_name() {
        for s in Strategy::ALL {
            let json = serde_json::to_string(&s).unwrap();
            assert_eq!(json, format!("\"{}\"", s.name()));
            assert_eq!(serde_json::from_str::<Strategy>(&json).unwrap(), s);
            assert_eq!(s.to_string(), s.name());
            assert_eq!(s.name().parse::<Strategy>(), Ok(s));
        }
        assert_eq!(
            serde_json::to_string(&Strategy::ParallelLattice).unwrap(),
            "\"parallel+lattice\""
        );
        // The variant name is not the name.
        let e = serde_json::from_str::<Strategy>("\"ParallelLattice\"").unwrap_err();
        assert!(e.to_string().contains("parallel+lattice"), "{e}");
        assert_eq!(format!("[{:<7}]", Strategy::Basic), "[basic  ]");
        let e = "fast".parse::<Strategy>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown strategy \"fast\" (one of baseline-no-update, basic, strategy1, strategy2, parallel, parallel+lattice)"
        );
    }
}
