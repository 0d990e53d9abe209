//! The control socket's wire format: JSON lines over a Unix stream socket.
//!
//! # Format
//! One request per line, an object with a `"cmd"`:
//! ```text
//! {"cmd":"status"}
//! {"cmd":"stop"}
//! {"cmd":"home"}
//! {"cmd":"move_joints","q_deg":[q1,q2,q3,q4,q5,q6]}
//! {"cmd":"reach","target_mm":[x,y,z],"resolution_deg":1.0,"threshold_mm":2.9,"blind":false}
//! {"cmd":"reach","target_mm":[x,y,z],"dry_run":true,"keep_out":[{"name":"b","center_mm":[x,y,z],"size_mm":[40,40,100],"yaw_deg":0}]}
//! {"cmd":"capture"}
//! {"cmd":"recover","unlock_protective_stop":true,"power_on":false}
//! {"cmd":"recovery_home"}
//! {"cmd":"doctor"}
//! {"cmd":"reach","target":"b1","blind":true}
//! {"cmd":"target_add","name":"b1","target_mm":[x,y,z]}
//! {"cmd":"target_add","name":"b1","here":true,"measured":false}
//! {"cmd":"target_list"}
//! {"cmd":"target_remove","name":"b1"}
//! ```
//! Replies are lines with an `"event"`: `progress` (zero or more, during a reach), then
//! exactly one of `done`, `reach`, `plan` (a dry run: [`PlanReport`]) or `error` (`{"event":"error","code":"busy","message":"…"}`), or
//! `status`. A malformed line gets an `error` with code `bad_request`; the connection stays
//! open. Both sides share these types, so the format exists once.
//!
//! `capture` answers with a `frame` line ([`FrameHeader`]) followed by `payload_bytes` raw
//! bytes: the left eye's 8-bit luma, row-major, then the right eye's. Frames are megabytes;
//! base64 in JSON would cost a third more and a pass over every byte on both sides.

use serde::{Deserialize, Serialize};

use crate::error::Unreachable;
use crate::reach::timing::PhaseTimes;
use crate::robot::{Measurement, Mode};
use crate::DaemonError;

/// The longest request line accepted (bytes); a longer one is answered and the connection
/// closed, so a client never makes hpd hold more than this of its input.
pub const MAX_LINE: usize = 16 * 1024;

/// The stop socket next to the control socket `control`: `hpd.sock` → `hpd.stop.sock`.
///
/// Connecting to it is the request: hpd stops the arm, answers one [`Reply`] line and
/// closes. It reads nothing, so no client can hold it, and it is served apart from the
/// control socket's connection limits: `hpctl stop` works however many connections other
/// clients hold open.
pub fn stop_socket_path(control: &std::path::Path) -> std::path::PathBuf {
    control.with_extension("stop.sock")
}

/// A request as it arrives (not yet validated: see [`Request::validate`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case", deny_unknown_fields)]
pub enum Request {
    /// Robot, learner and daemon state.
    Status,
    /// Cancel any motion or reach at once (stopj).
    Stop,
    /// Move to the configured home position.
    Home,
    /// Move to joint positions (degrees, base first).
    MoveJoints {
        /// Joint targets (°).
        q_deg: Vec<f64>,
    },
    /// Put the needle tip on a target.
    Reach {
        /// Target in the base frame (mm); or give `target`.
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        target_mm: Vec<f64>,
        /// A named target instead of `target_mm`: hpd looks it up (and journals the name).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        target: Option<String>,
        /// Joint resolution (°); default: the configured one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        resolution_deg: Option<f64>,
        /// Success threshold (mm); default: the minimum displacement of the resolution.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        threshold_mm: Option<f64>,
        /// Blind mode: the model kinematics close the loop, not the camera.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        blind: Option<bool>,
        /// Iteration budget; default: the configured one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        max_iterations: Option<u32>,
        /// Where the fine loop's steps come from; default: the learner.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        controller: Option<Controller>,
        /// Plan only: answer with the coarse path and the checks it passes; nothing moves.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        dry_run: Option<bool>,
        /// Keep-out boxes for this reach only, on top of the configured ones (a block just
        /// put on the table): they can only add limits, never lift one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        keep_out: Option<Vec<crate::config::BoxSpec>>,
        /// Record this reach (MCAP, in `record.dir`); every reach is recorded when
        /// `record.enabled` is set.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        record: Option<bool>,
    },
    /// One still frame of the camera with the flange pose it was taken at (calibration).
    Capture,
    /// Read the controller's state, say what is wrong, restore what hpd may (see
    /// [`crate::recovery`]), and report whether hpd is ready.
    Recover {
        /// Unlock a protective stop through the dashboard.
        #[serde(default)]
        unlock_protective_stop: bool,
        /// Power on and release the brakes through the dashboard.
        #[serde(default)]
        power_on: bool,
    },
    /// Home from outside the working ranges: slowly, in small gated steps.
    RecoveryHome,
    /// hpd's own bring-up checks (camera, calibration, learner, journal, limits) for
    /// `hpctl doctor`; nothing moves.
    Doctor,
    /// Teach a named target: at `target_mm`, or `here` (where the tip is now).
    TargetAdd {
        /// Its name ([`crate::targets::check_name`]).
        name: String,
        /// The position in the base frame (mm); or give `here`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        target_mm: Option<Vec<f64>>,
        /// The tip's position now: the camera's measurement of the mark when it sees one,
        /// else hpd's model of the tip.
        #[serde(default)]
        here: bool,
        /// With `here`: the camera's measurement of the mark only, never the model.
        #[serde(default)]
        measured: bool,
    },
    /// The named targets.
    TargetList,
    /// Forget a named target.
    TargetRemove {
        /// Its name.
        name: String,
    },
}

/// Where a reach's fine-loop steps come from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Controller {
    /// hp-learner's inverse model (the method of the paper, and the lattice search).
    #[default]
    Learned,
    /// Position-based visual servoing with the model Jacobian ([`crate::reach::pbvs`]): the
    /// classical peer, for comparison.
    Pbvs,
}

impl Controller {
    /// The word on the wire and the command line.
    pub fn name(self) -> &'static str {
        match self {
            Controller::Learned => "learned",
            Controller::Pbvs => "pbvs",
        }
    }
}

impl std::str::FromStr for Controller {
    type Err = String;

    /// The word of [`Controller::name`]: what `--controller` takes.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Controller::Learned, Controller::Pbvs]
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| format!("{s:?} is no controller: learned or pbvs"))
    }
}

impl std::fmt::Display for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A validated reach request, SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct ReachRequest {
    /// Target in the base frame (m).
    pub target_m: [f64; 3],
    /// Resolution override.
    pub resolution: Option<hp_arm::Resolution>,
    /// Threshold override (m).
    pub threshold_m: Option<f64>,
    /// Blind-mode override.
    pub blind: Option<bool>,
    /// Iteration-budget override.
    pub max_iterations: Option<u32>,
    /// Where the steps come from.
    pub controller: Controller,
    /// Plan only, move nothing.
    pub dry_run: bool,
    /// Keep-out boxes of this reach only (validated), on top of the configured ones.
    pub keep_out: Vec<crate::config::BoxSpec>,
    /// Record this reach (see [`crate::record`]).
    pub record: bool,
    /// The named target `target_m` was looked up from, if any (journaled with it).
    pub target_name: Option<String>,
}

/// A reach to a named target, its options validated, the name not yet looked up: only hpd
/// knows its targets.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedReach {
    /// The target's name (checked against the naming rule).
    pub name: String,
    /// The request as it came, with no position.
    request: Request,
}

impl NamedReach {
    /// The reach to `target_mm` (the named target's position), validated as any reach.
    pub fn at(&self, target_mm: [f64; 3]) -> Result<ReachRequest, DaemonError> {
        // The request's own options, with the position in place of the name.
        let mut request = self.request.clone();
        let Request::Reach {
            target_mm: position,
            target,
            ..
        } = &mut request
        else {
            return Err(DaemonError::Internal(
                "a named reach without a reach".into(),
            ));
        };
        *position = target_mm.to_vec();
        *target = None;
        match request.validate()? {
            Command::Reach(mut r) => {
                r.target_name = Some(self.name.clone());
                Ok(r)
            }
            other => Err(DaemonError::Internal(format!(
                "a named reach validated to {other:?}"
            ))),
        }
    }

    /// Whether it plans only.
    pub fn dry_run(&self) -> bool {
        matches!(
            self.request,
            Request::Reach {
                dry_run: Some(true),
                ..
            }
        )
    }
}

/// Where a taught target is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TeachAt {
    /// At a position given in the base frame (m).
    Position([f64; 3]),
    /// Where the tip is now; `measured`: only the camera's measurement of the mark counts.
    Here {
        /// No model fallback.
        measured: bool,
    },
}

/// A validated request.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// See [`Request::Status`].
    Status,
    /// See [`Request::Stop`].
    Stop,
    /// See [`Request::Home`].
    Home,
    /// Joint targets (rad).
    MoveJoints([f64; 6]),
    /// See [`ReachRequest`].
    Reach(ReachRequest),
    /// See [`Request::Capture`].
    Capture,
    /// See [`Request::Recover`].
    Recover(crate::recovery::RecoverOptions),
    /// See [`Request::RecoveryHome`].
    RecoveryHome,
    /// See [`Request::Doctor`].
    Doctor,
    /// A reach to a named target.
    ReachNamed(NamedReach),
    /// Teach a target (name checked).
    TargetAdd {
        /// Its name.
        name: String,
        /// Where.
        at: TeachAt,
    },
    /// See [`Request::TargetList`].
    TargetList,
    /// Forget the target of that name.
    TargetRemove(String),
}

/// Why a request line is refused before anything sees its numbers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BadRequest {
    /// Not JSON, or not a request (serde's words: the line and column, the field).
    #[error("{0}")]
    Malformed(String),
    /// A list has the wrong number of values.
    #[error("{field} needs {expected} {what}, got {got}")]
    WrongCount {
        /// The field, e.g. `target_mm`.
        field: &'static str,
        /// How many it needs.
        expected: usize,
        /// What they are, e.g. "coordinates".
        what: &'static str,
        /// How many came.
        got: usize,
    },
    /// A number is NaN or infinite.
    #[error("{field} must be finite numbers, got {value}")]
    NotFinite {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// A number is outside what is allowed.
    #[error("{field} must be in {allowed}, got {value}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
        /// The allowed range, in words, e.g. "(0, 100]".
        allowed: &'static str,
    },
    /// The joint resolution is not one the grid supports.
    #[error("resolution_deg: {0}")]
    Resolution(hp_arm::ArmError),
    /// A line longer than the limit.
    #[error("request line longer than {limit} bytes; hpd closes the connection")]
    TooLong {
        /// The limit (bytes).
        limit: usize,
    },
    /// The requested resolution is not one the cell runs: the controller executes the
    /// configured grid, and a step that is not a whole multiple of it aims between the
    /// controller's grid points, where no motion ends.
    #[error("resolution_deg {requested_deg} is not a whole multiple of the cell's motion.resolution_deg {cell_deg}: ask for {cell_deg}° or a multiple of it, or reconfigure hpd for the controller's grid")]
    ResolutionOffCellGrid {
        /// The requested step (°).
        requested_deg: f64,
        /// The configured step (°).
        cell_deg: f64,
    },
}

/// The farthest a reach target may be from the base origin (m): beyond the sum of a UR3's
/// link lengths and the needle nothing is reachable (the IK check decides below this).
pub const MAX_TARGET_DISTANCE_M: f64 = 0.9;

/// A `target_mm` field: three finite coordinates within the arm's reach, in m.
fn target_m(target_mm: &[f64]) -> Result<[f64; 3], DaemonError> {
    let t: [f64; 3] = target_mm.try_into().map_err(|_| BadRequest::WrongCount {
        field: "target_mm",
        expected: 3,
        what: "coordinates",
        got: target_mm.len(),
    })?;
    finite("target_mm", &t)?;
    let target_m = t.map(|v| v / 1e3);
    let dist = target_m.iter().map(|v| v * v).sum::<f64>().sqrt();
    if dist > MAX_TARGET_DISTANCE_M {
        return Err(Unreachable::TooFar {
            target_m,
            distance_m: dist,
            limit_m: MAX_TARGET_DISTANCE_M,
        }
        .into());
    }
    Ok(target_m)
}

fn finite(field: &'static str, values: &[f64]) -> Result<(), BadRequest> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(BadRequest::NotFinite { field, value }),
        None => Ok(()),
    }
}

impl Request {
    /// Parses one line (bad JSON is a [`DaemonError::BadRequest`] with serde's words).
    pub fn parse(line: &str) -> Result<Request, DaemonError> {
        serde_json::from_str(line.trim())
            .map_err(|e| DaemonError::BadRequest(BadRequest::Malformed(e.to_string())))
    }

    /// Checks every number before anything else sees it.
    pub fn validate(self) -> Result<Command, DaemonError> {
        match self {
            Request::Status => Ok(Command::Status),
            Request::Stop => Ok(Command::Stop),
            Request::Home => Ok(Command::Home),
            Request::Capture => Ok(Command::Capture),
            Request::Recover {
                unlock_protective_stop,
                power_on,
            } => Ok(Command::Recover(crate::recovery::RecoverOptions {
                unlock_protective_stop,
                power_on,
            })),
            Request::RecoveryHome => Ok(Command::RecoveryHome),
            Request::Doctor => Ok(Command::Doctor),
            Request::TargetList => Ok(Command::TargetList),
            Request::TargetRemove { name } => {
                crate::targets::check_name(&name)?;
                Ok(Command::TargetRemove(name))
            }
            Request::TargetAdd {
                name,
                target_mm,
                here,
                measured,
            } => {
                crate::targets::check_name(&name)?;
                let at = match (target_mm, here) {
                    (Some(_), true) | (None, false) => {
                        return Err(BadRequest::Malformed(
                            "target_add needs target_mm or here, not both".into(),
                        )
                        .into())
                    }
                    (Some(_), false) if measured => {
                        return Err(BadRequest::Malformed(
                            "measured goes with here, not with target_mm".into(),
                        )
                        .into())
                    }
                    (Some(mm), false) => TeachAt::Position(target_m(&mm)?),
                    (None, true) => TeachAt::Here { measured },
                };
                Ok(Command::TargetAdd { name, at })
            }
            Request::Reach {
                ref target_mm,
                target: Some(ref name),
                ..
            } => {
                if !target_mm.is_empty() {
                    return Err(BadRequest::Malformed(
                        "reach needs target_mm or target, not both".into(),
                    )
                    .into());
                }
                crate::targets::check_name(name)?;
                let named = NamedReach {
                    name: name.clone(),
                    request: self.clone(),
                };
                // The options are checked now, before the name is looked up.
                named.at([0.0, 0.0, 0.0])?;
                Ok(Command::ReachNamed(named))
            }
            Request::MoveJoints { q_deg } => {
                let q: [f64; 6] =
                    q_deg
                        .as_slice()
                        .try_into()
                        .map_err(|_| BadRequest::WrongCount {
                            field: "q_deg",
                            expected: 6,
                            what: "joint angles",
                            got: q_deg.len(),
                        })?;
                finite("q_deg", &q)?;
                Ok(Command::MoveJoints(hp_arm::joints_from_deg(&q)))
            }
            Request::Reach {
                target_mm,
                target: None,
                resolution_deg,
                threshold_mm,
                blind,
                max_iterations,
                controller,
                dry_run,
                keep_out,
                record,
            } => {
                let target_m = target_m(&target_mm)?;
                let resolution = resolution_deg
                    .map(|d| hp_arm::Resolution::from_deg(d).map_err(BadRequest::Resolution))
                    .transpose()?;
                let threshold_m = threshold_mm
                    .map(|t| {
                        if t.is_finite() && t > 0.0 && t <= 100.0 {
                            Ok(t / 1e3)
                        } else {
                            Err(BadRequest::OutOfRange {
                                field: "threshold_mm",
                                value: t,
                                allowed: "(0, 100]",
                            })
                        }
                    })
                    .transpose()?;
                if let Some(n) = max_iterations {
                    if n == 0 || n > 1000 {
                        return Err(BadRequest::OutOfRange {
                            field: "max_iterations",
                            value: f64::from(n),
                            allowed: "1..=1000",
                        }
                        .into());
                    }
                }
                let keep_out = keep_out.unwrap_or_default();
                for b in &keep_out {
                    finite("keep_out", &b.center_m)?;
                    finite("keep_out", &[b.yaw_rad])?;
                    if let Some(&value) = b.size_m.iter().find(|v| !(**v > 0.0 && **v <= 10.0)) {
                        return Err(BadRequest::OutOfRange {
                            field: "keep_out size_mm",
                            value: value * 1e3,
                            allowed: "(0, 10000]",
                        }
                        .into());
                    }
                }
                Ok(Command::Reach(ReachRequest {
                    target_m,
                    resolution,
                    threshold_m,
                    blind,
                    max_iterations,
                    controller: controller.unwrap_or_default(),
                    dry_run: dry_run.unwrap_or(false),
                    keep_out,
                    record: record.unwrap_or(false),
                    target_name: None,
                }))
            }
        }
    }
}

/// One iteration of a reach, as reported and journaled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationReport {
    /// Iteration number, from 1 (0 = the measurement after the coarse approach).
    pub iteration: u32,
    /// Measured residual before this iteration's move (mm).
    pub measured_residual_mm: f64,
    /// 1-σ uncertainty of the measured Δp (mm, √trace of its covariance in the base frame,
    /// hand-eye rotation included); none in blind mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured_sigma_mm: Option<f64>,
    /// The learner's predicted residual after the move (mm), if a move was made.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predicted_residual_mm: Option<f64>,
    /// The learner's strategy that produced the move (none for another step source, or a
    /// code this hpd does not know).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strategy: Option<hp_ipc::Strategy>,
    /// Joint move (°).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dq_deg: Option<[f64; 6]>,
    /// Learner compute time (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compute_s: Option<f64>,
    /// Where the residual came from when not from a camera measurement: `"model"` in blind
    /// mode (the model kinematics' prediction), `"camera+model"` when the camera lost the
    /// mark and the last camera measurement was carried over the move with the model,
    /// `"second-view"` for the cross-check before a success (the tip seen with wrist 3
    /// turned, carried back with the model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// The time spent since the iteration before: the move that brought the arm here, the
    /// measurement here, the step computed from here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub times: Option<PhaseTimes>,
}

impl IterationReport {
    /// The report of a measurement, before any step is asked for.
    pub fn measured(iteration: u32, m: &Measurement) -> Self {
        IterationReport {
            iteration,
            measured_residual_mm: m.dp.norm() * 1e3,
            measured_sigma_mm: m.sigma_m().map(|s| s * 1e3),
            predicted_residual_mm: None,
            strategy: None,
            dq_deg: None,
            compute_s: None,
            source: None,
            times: None,
        }
    }

    /// The report of a last camera measurement carried over a move with the model.
    pub fn carried(iteration: u32, dp: hp_arm::Vector3<f64>) -> Self {
        IterationReport {
            source: Some("camera+model".into()),
            ..Self::measured(iteration, &Measurement::model(dp))
        }
    }
}

/// The result of a reach: what `hpctl reach --json` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReachResult {
    /// Whether the reach is reached: the measured residual below the threshold with its
    /// uncertainty (see `bound_mm`), or blind the model's residual below it.
    pub ok: bool,
    /// Reach id (unique in the journal: `hpctl journal --reach ID` shows its lines).
    pub reach_id: crate::journal::ReachId,
    /// Fine-loop iterations with a move.
    pub iterations: u32,
    /// The last measured residual (mm).
    pub measured_residual_mm: f64,
    /// The residual plus 2 σ of its measurement along it (mm), when the measurement has a
    /// covariance: `ok` needs it below the threshold.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound_mm: Option<f64>,
    /// Why a residual below the threshold was not believed: the reach is "not confirmed".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub not_confirmed: Option<String>,
    /// The threshold (mm).
    pub threshold_mm: f64,
    /// Wall-clock time of the reach (s).
    pub elapsed_s: f64,
    /// Blind or stereo.
    pub mode: Mode,
    /// Where the steps came from.
    #[serde(default)]
    pub controller: Controller,
    /// Where the time went, by phase (s), over the whole reach.
    #[serde(default)]
    pub times: PhaseTimes,
    /// The time-optimal duration of the reach's moves at the configured speed and
    /// acceleration (s): the floor of [`PhaseTimes::moving_s`].
    #[serde(default)]
    pub optimal_motion_s: f64,
    /// Every iteration.
    pub per_iteration: Vec<IterationReport>,
    /// The reach's recording (an MCAP file), when it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<String>,
}

/// One waypoint of a planned coarse path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanWaypoint {
    /// Joint positions (°).
    pub q_deg: [f64; 6],
    /// The needle tip there, by the model (mm).
    pub tip_mm: [f64; 3],
    /// Blend radius through it (mm); 0: the arm stops there.
    pub blend_mm: f64,
}

/// The answer to a dry-run reach: what the coarse approach would do, and why it may.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanReport {
    /// The target (mm).
    pub target_mm: [f64; 3],
    /// `direct`, or `above-then-down` (it stops above the target, then comes down along
    /// the needle).
    pub approach: String,
    /// The keep-out box whose face the target lies on, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub face_of: Option<String>,
    /// The path: the arm's joints now, then every waypoint to the goal.
    pub waypoints: Vec<PlanWaypoint>,
    /// The gate's rules the path passed, by name, in order.
    pub checks: Vec<String>,
    /// How close the path came to each Cartesian limit.
    pub clearance: Vec<crate::limits::LimitClearance>,
    /// Configurations the Cartesian check evaluated along the path.
    pub samples: usize,
    /// The most a point may cross a limit between samples (mm).
    pub margin_mm: f64,
}

/// A reply line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Reply {
    /// A reach's progress.
    Progress(IterationReport),
    /// A reach ended (met the threshold or not).
    Reach(ReachResult),
    /// A dry-run reach: the planned coarse path and the checks it passed; nothing moved.
    Plan(PlanReport),
    /// A motion command ended.
    Done {
        /// What was done.
        what: String,
        /// Final joint positions (°), if known.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        q_deg: Option<[f64; 6]>,
    },
    /// The request failed or was refused.
    Error {
        /// Machine-readable kind (`refused`, `busy`, `bad_request`, `learner`, …).
        code: String,
        /// One line for people.
        message: String,
        /// Whether nothing moved because of it (hpctl exit code 2).
        refused: bool,
        /// The recording of a reach that failed (an MCAP file), when it was recorded.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        recording: Option<String>,
    },
    /// Daemon state.
    Status(StatusReport),
    /// A captured frame; its pixels follow the line.
    Frame(FrameHeader),
    /// What `recover` found, did and left.
    Recovery(crate::recovery::RecoveryReport),
    /// hpd's answer to `doctor`: its own checks.
    Doctor(crate::doctor::HpdReport),
    /// A target was taught or removed.
    Target {
        /// `added` or `removed`.
        action: String,
        /// The target.
        target: crate::targets::Target,
        /// The targets file.
        file: String,
    },
    /// The named targets, in the file's order.
    Targets {
        /// Every target.
        targets: Vec<crate::targets::Target>,
        /// The targets file.
        file: String,
    },
    /// A home from outside the working ranges ended at home.
    RecoveryHome {
        /// Every gated step, in order.
        steps: Vec<crate::recovery::RecoveryStep>,
        /// Final joint positions (°).
        q_deg: [f64; 6],
    },
}

/// What a `capture` sends before the pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameHeader {
    /// Width of one eye (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// The source's frame counter.
    pub sequence: u64,
    /// Capture time (ns, the source's clock).
    pub timestamp_ns: u64,
    /// Joint positions when the frame was taken (°).
    pub q_deg: [f64; 6],
    /// The flange pose when the frame was taken.
    pub base_from_flange: hp_stereo::RigidTransform,
    /// `"controller"` (the robot's own kinematics, TCP offset removed) or `"model"` (the
    /// nominal kinematics, when the robot reports no pose).
    pub pose_source: String,
    /// The controller's KINEMATICS_INFO checksums when the frame was taken (none when the
    /// robot did not send them): a calibration from these poses holds for them only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kinematics_checksum: Option<[u32; 6]>,
    /// Bytes that follow the line: 2 × width × height.
    pub payload_bytes: u64,
    /// The pixels (not in the JSON line: written after it).
    #[serde(skip)]
    pub payload: Vec<u8>,
}

impl Reply {
    /// Bytes to write after the reply's line (a frame's pixels), if any.
    pub fn payload(&self) -> Option<&[u8]> {
        match self {
            Reply::Frame(h) => Some(&h.payload),
            _ => None,
        }
    }
}

/// The largest frame payload a client accepts (bytes): two eyes of the ZED's 2.2K mode
/// with room to spare.
pub const MAX_FRAME_PAYLOAD: u64 = 2 * 4416 * 1242 + 1024;

impl Reply {
    /// The error reply of `err`.
    pub fn error(err: &DaemonError) -> Reply {
        Reply::Error {
            code: err.code().to_string(),
            message: err.to_string(),
            refused: err.is_refusal(),
            recording: None,
        }
    }

    /// One line, newline included.
    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self).unwrap_or_else(|e| {
            format!("{{\"event\":\"error\",\"code\":\"internal\",\"message\":\"encode: {e}\",\"refused\":false}}")
        });
        s.push('\n');
        s
    }
}

/// What `hpctl status` shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReport {
    /// Whether the RTDE stream delivers state: a state no older than the gate accepts
    /// (a stalled stream keeps its last joints, which are then stale, not connected).
    pub robot_connected: bool,
    /// Age of the newest robot state (s), when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_age_s: Option<f64>,
    /// Joint positions (°).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_deg: Option<[f64; 6]>,
    /// Where the needle tip is (mm, base frame), by hpd's model: the nominal kinematics
    /// with the needle of the calibration (or the nominal needle without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_mm: Option<[f64; 3]>,
    /// The flange's position (mm, base frame), by the same model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flange_mm: Option<[f64; 3]>,
    /// The flange's orientation as a rotation vector (°, base frame; the pendant shows the
    /// same vector in rad as RX, RY, RZ).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flange_rotvec_deg: Option<[f64; 3]>,
    /// The needle tip in the flange frame that model uses (mm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_in_flange_mm: Option<[f64; 3]>,
    /// RTDE robot_mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot_mode: Option<i32>,
    /// RTDE safety_mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety_mode: Option<i32>,
    /// `alive`, `dead` or `missing`.
    pub learner: String,
    /// What hpd is doing: `idle`, `reach <id>`, `moving`.
    pub activity: String,
    /// Reaches since start.
    pub reaches: u64,
    /// Configured resolution (°).
    pub resolution_deg: f64,
    /// Default threshold (mm).
    pub threshold_mm: f64,
    /// Whether reaches default to blind mode.
    pub blind_default: bool,
    /// The recorder's counters and the live view.
    #[serde(default)]
    pub record: RecordStatus,
    /// hpd's version.
    pub version: String,
}

/// The recorder in `hpctl status`: what its queues dropped since hpd started (values
/// never waited for: a slow disk or viewer costs the recording values, never the control
/// path time) and where the live view is.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RecordStatus {
    /// Values the recorder's queue dropped because its writer was behind.
    pub dropped: u64,
    /// RTDE samples the RTDE client's tap dropped because the recorder was behind.
    pub rtde_dropped: u64,
    /// The live view's address (`ip:port`), when it is served.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub live_addr: Option<String>,
    /// Viewers connected to it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub live_clients: Option<usize>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(line: &str) -> DaemonError {
        Request::parse(line)
            .and_then(Request::validate)
            .unwrap_err()
    }

    #[test]
    fn good_requests_parse_and_validate() {
        let c =
            Request::parse(r#"{"cmd":"reach","target_mm":[-300,-100,150],"resolution_deg":0.1}"#)
                .unwrap()
                .validate()
                .unwrap();
        let Command::Reach(r) = c else {
            panic!("{c:?}")
        };
        assert_eq!(r.target_m, [-0.3, -0.1, 0.15]);
        assert!((r.resolution.unwrap().step_deg() - 0.1).abs() < 1e-12);
        assert_eq!(
            Request::parse(r#"{"cmd":"status"}"#).unwrap(),
            Request::Status
        );
        let c = Request::parse(r#"{"cmd":"move_joints","q_deg":[0,-90,0,-90,90,90]}"#)
            .unwrap()
            .validate()
            .unwrap();
        assert!(matches!(c, Command::MoveJoints(_)));
    }

    #[test]
    fn recover_and_the_recovery_home_parse_with_what_the_operator_allowed() {
        let c = |line: &str| Request::parse(line).unwrap().validate().unwrap();
        assert_eq!(
            c(r#"{"cmd":"recover"}"#),
            Command::Recover(crate::recovery::RecoverOptions::default())
        );
        assert_eq!(
            c(r#"{"cmd":"recover","unlock_protective_stop":true}"#),
            Command::Recover(crate::recovery::RecoverOptions {
                unlock_protective_stop: true,
                power_on: false,
            })
        );
        assert_eq!(c(r#"{"cmd":"recovery_home"}"#), Command::RecoveryHome);
        assert_eq!(
            err(r#"{"cmd":"recover","unlock":true}"#).code(),
            "bad_request"
        );
    }

    #[test]
    fn garbage_is_a_bad_request() {
        for line in [
            "",
            "garbage",
            "{",
            "[]",
            r#"{"cmd":"dance"}"#,
            r#"{"cmd":"reach"}"#,
            r#"{"cmd":"reach","target_mm":[1,2,3],"extra":1}"#,
            r#"{"cmd":"reach","target_mm":"x"}"#,
        ] {
            assert_eq!(err(line).code(), "bad_request", "{line:?}");
        }
    }

    #[test]
    fn non_finite_and_huge_numbers_are_refused() {
        // JSON has no NaN; a NaN or 1e999 arrives as garbage or as infinity.
        assert_eq!(
            err(r#"{"cmd":"reach","target_mm":[NaN,0,0]}"#).code(),
            "bad_request"
        );
        assert_eq!(
            err(r#"{"cmd":"reach","target_mm":[1e999,0,0]}"#).code(),
            "bad_request"
        );
        assert_eq!(
            err(r#"{"cmd":"reach","target_mm":[1e308,0,0]}"#).code(),
            "unreachable"
        );
        assert_eq!(
            err(r#"{"cmd":"reach","target_mm":[1,2]}"#).code(),
            "bad_request"
        );
        assert_eq!(
            err(r#"{"cmd":"reach","target_mm":[100,0,0],"resolution_deg":0}"#).code(),
            "bad_request"
        );
        // A subnormal step would make every angle an infinite number of steps.
        assert_eq!(
            err(r#"{"cmd":"reach","target_mm":[100,0,0],"resolution_deg":1e-320}"#).code(),
            "bad_request"
        );
        assert_eq!(
            err(r#"{"cmd":"reach","target_mm":[100,0,0],"threshold_mm":-1}"#).code(),
            "bad_request"
        );
        assert_eq!(
            err(r#"{"cmd":"reach","target_mm":[100,0,0],"max_iterations":0}"#).code(),
            "bad_request"
        );
        assert_eq!(
            err(r#"{"cmd":"move_joints","q_deg":[0,0,0,0,0]}"#).code(),
            "bad_request"
        );
        assert_eq!(
            err(r#"{"cmd":"move_joints","q_deg":[0,0,0,0,0,1e999]}"#).code(),
            "bad_request"
        );
        assert!(err(r#"{"cmd":"reach","target_mm":[1000,0,0]}"#).is_refusal());
    }

    #[test]
    fn replies_round_trip() {
        let r = Reply::Progress(IterationReport {
            iteration: 2,
            measured_residual_mm: 1.5,
            measured_sigma_mm: Some(0.02),
            predicted_residual_mm: Some(0.2),
            strategy: Some(hp_ipc::Strategy::ParallelLattice),
            dq_deg: None,
            compute_s: Some(0.1),
            source: Some("camera+model".into()),
            times: Some(PhaseTimes {
                moving_s: 0.5,
                ..PhaseTimes::default()
            }),
        });
        let line = r.to_line();
        assert!(
            line.ends_with('\n') && line.contains("\"event\":\"progress\""),
            "{line}"
        );
        assert_eq!(serde_json::from_str::<Reply>(&line).unwrap(), r);
        let e = Reply::error(&DaemonError::Busy(crate::error::Busy::Running(
            crate::error::Activity::Reach(3.into()),
        )));
        assert!(e.to_line().contains("\"code\":\"busy\""));
    }
}

/// Whatever numbers a client sends, validation answers without a panic, and what it lets
/// through is finite and in range.
#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;

    fn any_number() -> impl Strategy<Value = f64> {
        prop_oneof![
            -1000.0f64..1000.0,
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(1e-320),
            Just(-0.0),
            any::<f64>(),
        ]
    }

    proptest! {
        #[test]
        fn a_reach_request_is_validated_without_a_panic(
            target_mm in proptest::collection::vec(any_number(), 0..5),
            resolution_deg in proptest::option::of(any_number()),
            threshold_mm in proptest::option::of(any_number()),
            max_iterations in proptest::option::of(any::<u32>()),
        ) {
            let request = Request::Reach {
                target_mm,
                target: None,
                resolution_deg,
                threshold_mm,
                blind: None,
                max_iterations,
                controller: None,
                dry_run: None,
                keep_out: None,
                record: None,
            };
            // Through the wire too: JSON has no NaN, so serde writes null and the parse refuses.
            let line = serde_json::to_string(&request).unwrap_or_default();
            let _ = Request::parse(&line).and_then(Request::validate);
            if let Ok(Command::Reach(r)) = request.validate() {
                prop_assert!(r.target_m.iter().all(|v| v.is_finite()));
                prop_assert!(r.threshold_m.is_none_or(|t| t > 0.0 && t <= 0.1));
                prop_assert!(r.resolution.is_none_or(|s| s.step_rad() > 0.0 && s.step_rad().is_finite()));
                prop_assert!(r.max_iterations.is_none_or(|n| (1..=1000).contains(&n)));
            }
        }
    }
}
