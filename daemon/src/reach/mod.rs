//! One reach, as a small state machine: plan → coarse approach → (measure → judge →
//! propose → step)* → finish, the way SPEC.md's data flow describes it.
//!
//! A [`Reach`] owns its state (where the arm is, the best pose measured, the last camera
//! measurement, the polish budget, the clock) and has one method per phase:
//! - [`Reach::plan`]: the refusals (no step source, no configuration, the gate), before
//!   anything moves;
//! - [`Reach::coarse_approach`]: gated segments to the planned goal;
//! - [`Reach::measure`]: Δp = target − tip from the camera (or the model, blind);
//! - [`Reach::recover`]: what to do when the camera loses the mark;
//! - [`Reach::judge`]: the stopping rule (below the threshold with its uncertainty,
//!   polish, back to the best, look again when measurements disagree);
//! - [`Reach::propose`]: the step source's Δq on the grid, and the overshoot check;
//! - [`Reach::step`]: the gated move;
//! - [`Reach::finish`]: the result, the arm stopped on any error, the journal's last line.
//!
//! Every motion goes through [`motion::GatedMotion`]; every journal line is written by
//! [`Reach::record`] or [`Reach::journal`].

#[cfg(test)]
mod journal_tests;
#[cfg(test)]
mod judge_tests;
pub mod motion;
pub mod pbvs;
pub mod timing;

use std::time::{Duration, Instant};

use hp_arm::{joints_add, joints_to_deg, Arm, Joints, Resolution, TipTarget, Vector3};
use hp_ipc::{StepRequest, StepStatus};
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

use crate::config::{MotionConfig, ReachConfig};
use crate::error::{Abort, Stopped, Unreachable};
use crate::journal::{
    record, BackOff, IterationRecord, Journal, ReachEnd, ReachId, ReachStart, Record, Residual,
};
use crate::protocol::{
    BadRequest, Controller, IterationReport, PlanReport, PlanWaypoint, ReachRequest, ReachResult,
    Reply,
};
use crate::robot::{Measure, Measurement, Mode, Robot, StepSource};
use crate::safety::{ApprovedMove, Rule, SafetyError, SafetyGate};
use crate::DaemonError;
use motion::{GatedMotion, Travel};
use timing::{Phase, PhaseClock};

/// How far the needle backs off along its shaft (m) when the camera cannot see the mark.
const LIFT_M: f64 = 0.010;

/// Spacing of the stops of a coarse approach's way over a block (m): short enough that the
/// tip between two stops stays near the straight line at the travel height.
const OVER_STEP_M: f64 = 0.05;

/// Largest last camera residual (m) that may be carried over a move with the model when
/// the camera then loses the mark: the model's relative motion is trusted over millimetres.
const CARRY_MAX_M: f64 = 0.010;

/// 1-σ relative error of the model's tip motion over one move (the nominal kinematics'
/// Jacobian against the arm's own: link lengths and joint offsets off by a few per mille
/// to a degree), applied to a carried measurement in every direction.
const CARRY_RELATIVE_SIGMA: f64 = 0.02;

/// A reach is reached only when the residual's upper bound, the residual plus this many
/// σ of the measurement along it, is below the threshold: one-sided 97.7 % for a
/// Gaussian error along the residual.
pub const CONFIRM_SIGMAS: f64 = 2.0;

/// Two measurements of one pose disagree beyond their σ when the squared Mahalanobis
/// distance of their difference (with the sum of their covariances) passes the 3-σ
/// quantile of a 3-dof chi-square (99.73 %).
pub const DISAGREE_D2: f64 = 14.16;

/// How far wrist 3 turns (°, rounded up to whole grid steps) for the second view that
/// must agree before a stereo reach is declared reached: the needle is axial, so the tip
/// stays where it is while the camera sees the mark and the needle's shadow on its lines
/// from another side, and the detector's bias there is another one.
const CROSS_CHECK_TURN_DEG: f64 = 5.0;

/// How often a reach looks again (a gated move of one grid step away and back, then a new
/// measurement) before it ends "not confirmed".
const LOOK_AGAIN_MAX: u32 = 2;

/// Everything one reach needs, borrowed from the daemon.
pub struct ReachContext<'a> {
    /// The robot.
    pub robot: &'a dyn Robot,
    /// Where the fine loop's steps come from.
    pub learner: &'a dyn StepSource,
    /// The measurement (stereo or blind).
    pub measure: &'a dyn Measure,
    /// The model kinematics (coarse approach, back-off, carry and overshoot checks).
    pub arm: Arm,
    /// The gate.
    pub gate: &'a SafetyGate,
    /// Motion settings.
    pub motion: &'a MotionConfig,
    /// Reach settings.
    pub reach: &'a ReachConfig,
    /// The journal.
    pub journal: &'a tokio::sync::Mutex<Journal>,
    /// Where progress goes (the client's connection).
    pub progress: Option<mpsc::Sender<Reply>>,
    /// Stop, shutdown, or a lost client.
    pub cancel: CancellationToken,
    /// The reach's recording, when it is recorded.
    pub recording: Option<&'a crate::record::Recording>,
}

impl std::fmt::Debug for ReachContext<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReachContext").finish_non_exhaustive()
    }
}

impl ReachContext<'_> {
    /// Gated motion of this context's robot through `gate`; a cancel says `stopped`.
    pub fn motion<'g>(&'g self, gate: &'g SafetyGate, stopped: Stopped) -> GatedMotion<'g> {
        GatedMotion::new(
            self.robot,
            self.arm,
            gate,
            self.motion,
            &self.cancel,
            stopped,
        )
        .recorded(self.recording)
    }
}

/// Runs one reach. Refusals (unreachable target, no learner, gate) come before any motion.
pub async fn reach(
    ctx: &ReachContext<'_>,
    reach_id: impl Into<ReachId>,
    req: &ReachRequest,
) -> Result<ReachResult, DaemonError> {
    let start = Instant::now();
    let mut reach = Reach::plan(ctx, reach_id.into(), req)?;
    if let (Some(r), Some(mv)) = (ctx.recording, &reach.approach) {
        let mut path = vec![*mv.from()];
        path.extend_from_slice(mv.via());
        path.push(*mv.target());
        r.plan(reach.target, path);
    }
    reach.journal_start().await?;
    let outcome = reach.run().await.map_err(DaemonError::after_motion);
    reach.finish(outcome, start).await
}

/// The joints on the grid of `resolution` that put the tip on `target` inside the gate's
/// working ranges: the coarse approach's goal.
fn goal_of(
    ctx: &ReachContext<'_>,
    gate: &SafetyGate,
    resolution: Resolution,
    target: &Vector3<f64>,
) -> Result<Joints, DaemonError> {
    let live = ctx.robot.live().map(|l| l.q);
    let seeds: Vec<Joints> = live.into_iter().chain([ctx.motion.home_rad]).collect();
    // The joints drawn toward the middle of their working ranges: the damped descent can
    // stop with one at its limit, where the fine loop's moves are cut and the camera sees
    // the target's face at a grazing angle.
    let limits = &gate.working;
    let tip = TipTarget::at(*target);
    let goal = ctx
        .arm
        .inverse_tip(&tip, &seeds, limits)
        .map_err(|_| Unreachable::NoConfiguration {
            target_m: [target.x, target.y, target.z],
        })?
        .q;
    let goal = ctx.arm.centre_tip(&tip, &goal, limits).unwrap_or(goal);
    Ok(resolution.quantize_within(&goal, limits))
}

/// Checks a target as a reach checks it before it plans a way there: a configuration on
/// the cell's grid inside the working ranges puts the tip on it, and the tool there
/// crosses no Cartesian limit (the refusal names the rule). Nothing moves; what a named
/// target must pass when it is taught.
pub fn check_target(ctx: &ReachContext<'_>, target_m: [f64; 3]) -> Result<(), DaemonError> {
    let target = Vector3::from(target_m);
    let mut gate = ctx.gate.with_resolution(ctx.motion.resolution);
    if let Some(c) = &gate.cartesian {
        gate = gate.with_limits(c.with_target(target));
    }
    let goal = goal_of(ctx, &gate, ctx.motion.resolution, &target)?;
    if let Some(c) = &gate.cartesian {
        let from = ctx.robot.live().map_or(goal, |l| l.q);
        c.check_target(&from, &goal)?;
    }
    Ok(())
}

/// Plans a reach as [`reach`] would and answers with its coarse path and the checks it
/// passed; nothing moves and nothing is journaled.
pub fn dry_run(ctx: &ReachContext<'_>, req: &ReachRequest) -> Result<PlanReport, DaemonError> {
    // An id of its own, never journaled: a dry run is no reach.
    let id = crate::journal::ReachIds::after(None).next();
    Ok(Reach::plan(ctx, id, req)?.report())
}

/// How a reach's fine loop ended: the last residual, its upper bound when the measurement
/// had a covariance, and why a residual below the threshold was not believed.
#[derive(Debug, Clone, PartialEq)]
pub struct Ending {
    /// The last residual (m).
    pub residual_m: f64,
    /// The residual plus [`CONFIRM_SIGMAS`] σ along it (m); `None` without a covariance
    /// (blind: the model's own prediction, judged as it is).
    pub bound_m: Option<f64>,
    /// Why the reach is not confirmed although its residual is below the threshold (two
    /// measurements disagreed, the uncertainty too large); `None` otherwise.
    pub not_confirmed: Option<String>,
}

impl Ending {
    /// The end of a measurement `m` judged against `threshold_m`.
    pub fn of(m: &Measurement, threshold_m: f64) -> Self {
        let residual_m = m.dp.norm();
        let bound_m = upper_bound_m(m);
        let not_confirmed = match bound_m {
            Some(b) if residual_m < threshold_m && b >= threshold_m => Some(format!(
                "the residual {:.4} mm is below the threshold {:.4} mm but its upper bound \
                 {:.4} mm (+{CONFIRM_SIGMAS} σ along it) is not",
                residual_m * 1e3,
                threshold_m * 1e3,
                b * 1e3
            )),
            _ => None,
        };
        Ending {
            residual_m,
            bound_m,
            not_confirmed,
        }
    }

    /// Whether this end is a reach: below the threshold with its uncertainty, and no
    /// disagreement left standing.
    pub fn reached(&self, threshold_m: f64) -> bool {
        self.not_confirmed.is_none() && self.bound_m.unwrap_or(self.residual_m) < threshold_m
    }
}

/// The residual plus [`CONFIRM_SIGMAS`] σ of the measurement along it (m); `None` without
/// a covariance.
pub fn upper_bound_m(m: &Measurement) -> Option<f64> {
    let cov = m.cov_m2?;
    Some(m.dp.norm() + CONFIRM_SIGMAS * hp_stereo::coverage::sigma_along(&cov, &m.dp))
}

/// The squared Mahalanobis distance between two measurements of one Δp (their covariances
/// added); `None` when either has none.
pub fn disagreement_d2(a: &Measurement, b: &Measurement) -> Option<f64> {
    let cov = a.cov_m2? + b.cov_m2?;
    hp_stereo::coverage::mahalanobis_sq(&(a.dp - b.dp), &cov)
}

/// What the judge decided after a measurement.
pub enum Verdict {
    /// The reach ends here.
    End(Ending),
    /// A polish step measured worse: the reach ends back on the best pose, as measured
    /// there.
    BackToBest(Ending),
    /// The measurement is not to be believed alone (below the threshold but not
    /// confirmed, or in disagreement with the one before it at this pose): a gated move
    /// one grid step away and back, and a new measurement.
    LookAgain,
    /// Ask for a step.
    Step {
        /// The residual is below the threshold with its uncertainty: the step is a polish.
        below: bool,
    },
}

/// What a lost measurement leads to.
pub enum Recovery {
    /// The reach ends.
    End(Ending),
    /// Look again from where the arm is now.
    LookAgain,
}

/// Whether the grid of `requested` lies on the cell's grid `cell`: a whole multiple of it
/// (to the last digits of a step written in decimal degrees). Every point of a coarser
/// multiple is a point the controller executes; any other step aims between them.
pub fn on_cell_grid(requested: Resolution, cell: Resolution) -> bool {
    let k = requested.step_rad() / cell.step_rad();
    k.round() >= 1.0 && (k - k.round()).abs() <= 1e-6 * k.round()
}

/// One reach in progress.
pub struct Reach<'a> {
    ctx: &'a ReachContext<'a>,
    id: ReachId,
    target: Vector3<f64>,
    /// The named target it was looked up from, for the journal.
    target_name: Option<String>,
    resolution: Resolution,
    threshold_m: f64,
    max_iterations: u32,
    controller: Controller,
    gate: SafetyGate,
    /// The coarse approach's goal, on the grid.
    goal: Joints,
    /// Where the coarse approach stops: the goal, or above it and then the goal.
    stops: Vec<Joints>,
    /// The coarse approach as the gate approved it when planned.
    approach: Option<ApprovedMove>,
    /// The keep-out box whose face the target lies on.
    face_of: Option<String>,
    /// Where the arm is (read back after the last move).
    q: Joints,
    /// Where the last move was commanded to (on the grid); `None` before the first.
    q_commanded: Option<Joints>,
    /// Where the last residual recorded comes from.
    residual: Residual,
    /// The best pose measured below the threshold with its uncertainty (on the grid) and
    /// how it ended there.
    best: Option<(Joints, Ending)>,
    /// The last camera measurement: where it was taken (read back) and what it measured.
    last: Option<(Joints, Measurement)>,
    /// The measurement before the last look again, on the grid pose it was taken at: the
    /// next one there must agree with it.
    looked: Option<(Joints, Measurement)>,
    /// Looks again left (a move away and back, a new measurement).
    look_again_left: u32,
    /// The measurement at the best pose, for the cross-check after a return to it.
    best_measurement: Option<Measurement>,
    /// Polish steps left below the threshold (camera only: blind residuals are the model's
    /// own guess).
    polish_left: u32,
    /// Whether the arm backed off once already because the camera lost the mark.
    backed_off: bool,
    reports: Vec<IterationReport>,
    clock: PhaseClock,
}

impl std::fmt::Debug for Reach<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reach")
            .field("id", &self.id)
            .field("q", &self.q)
            .finish_non_exhaustive()
    }
}

impl<'a> Reach<'a> {
    /// Checks everything that can refuse the reach before the arm moves: a live step
    /// source, a configuration that puts the tip on the target, and every leg of the
    /// coarse approach through the gate, the Cartesian limits along the whole path
    /// included ([`Reach::plan_approach`]).
    pub fn plan(
        ctx: &'a ReachContext<'a>,
        id: ReachId,
        req: &ReachRequest,
    ) -> Result<Self, DaemonError> {
        let planning = Instant::now();
        let resolution = req.resolution.unwrap_or(ctx.motion.resolution);
        if !on_cell_grid(resolution, ctx.motion.resolution) {
            return Err(BadRequest::ResolutionOffCellGrid {
                requested_deg: crate::config::significant(resolution.step_deg()),
                cell_deg: crate::config::significant(ctx.motion.resolution.step_deg()),
            }
            .into());
        }
        let threshold_m = req
            .threshold_m
            .unwrap_or_else(|| resolution.min_displacement_m(ctx.reach.lever_m));
        let target = Vector3::from(req.target_m);
        let mut gate = ctx.gate.with_resolution(resolution);
        if let Some(c) = &gate.cartesian {
            // The request's own boxes add limits; the target's face may be touched.
            gate = gate.with_limits(c.with_keep_out(&req.keep_out).with_target(target));
        }
        let face_of = gate
            .cartesian
            .as_ref()
            .and_then(|c| c.target_on_a_face(&target))
            .map(str::to_string);
        if !ctx.learner.alive()? {
            return Err(DaemonError::NoLearner);
        }
        let live = ctx.robot.live().map(|l| l.q);
        let goal = goal_of(ctx, &gate, resolution, &target)?;
        let mut clock = PhaseClock::default();
        clock.charge(Phase::Computing, planning);
        let mut reach = Reach {
            ctx,
            id,
            target,
            target_name: req.target_name.clone(),
            resolution,
            threshold_m,
            max_iterations: req.max_iterations.unwrap_or(ctx.reach.max_iterations),
            controller: req.controller,
            gate,
            goal,
            stops: vec![goal],
            approach: None,
            face_of,
            q: live.unwrap_or(goal),
            q_commanded: None,
            residual: Residual::of_mode(ctx.measure.mode()),
            best: None,
            last: None,
            looked: None,
            look_again_left: LOOK_AGAIN_MAX,
            best_measurement: None,
            polish_left: match ctx.measure.mode() {
                Mode::Stereo => ctx.reach.polish_steps,
                Mode::Blind => 0,
            },
            backed_off: false,
            reports: Vec::new(),
            clock,
        };
        let checking = Instant::now();
        let (stops, approach) = reach.plan_approach()?;
        reach.stops = stops;
        reach.approach = Some(approach);
        reach.clock.charge(Phase::Waiting, checking);
        Ok(reach)
    }

    /// The coarse approach's stops and its approved path. On a keep-out box's face, or when
    /// the direct path would cross a Cartesian limit, it stops above the target (back
    /// along the goal's needle by `limits.approach_mm`) and comes down along the needle; a
    /// path that passes neither way is refused with the rule, the point and the limit.
    fn plan_approach(&self) -> Result<(Vec<Joints>, ApprovedMove), SafetyError> {
        let motion = self.motion();
        if let (Some(c), Some(live)) = (&self.gate.cartesian, self.ctx.robot.live()) {
            // No way to a goal that is itself beyond a limit: say so, not what the way meets.
            c.check_target(&live.q, &self.goal)?;
        }
        let cartesian =
            |e: &SafetyError| matches!(e.rule, Rule::SafetyPlane | Rule::KeepIn | Rule::KeepOut);
        // The ways to try, in order: direct (unless onto a face); stop above the target and
        // come down along the needle; first lift the tip straight up above both, across at
        // that height, then down onto the target; direct, last, onto a face (proven clear
        // all the same).
        let goal = self.goal;
        let mut ways: Vec<Vec<Joints>> = Vec::new();
        if self.face_of.is_none() {
            ways.push(vec![goal]);
        }
        if let Some(above) = self.above_goal() {
            ways.push(vec![above, goal]);
            if let Some(mut over) = self.over_to(&above) {
                over.extend([above, goal]);
                ways.push(over);
            }
        }
        if self.face_of.is_some() {
            ways.push(vec![goal]);
        }
        let mut refused: Vec<SafetyError> = Vec::new();
        for stops in ways {
            match motion.plan_through(&stops) {
                Ok(mv) => return Ok((stops, mv)),
                Err(e) if !cartesian(&e) => return Err(e),
                Err(e) => refused.push(e),
            }
        }
        let Some(first) = refused.first() else {
            return Err(SafetyError {
                rule: Rule::KeepOut,
                detail: "no way to the target".into(),
            });
        };
        let others: String = refused[1..]
            .iter()
            .map(|e| format!("; {}", e.detail))
            .collect();
        Err(SafetyError {
            rule: first.rule,
            detail: format!(
                "{}{others} (every way tried: direct, from above the target, lifted over the \
                 limits); move the arm clear of the limits first (`hpctl move-joints`)",
                first.detail
            ),
        })
    }

    /// The way over a block: the tip straight up from where it is to the height of `above`
    /// (if that is higher), then along a straight line at that height to `above` (stops at
    /// most [`OVER_STEP_M`] apart, the needle as it is now where it can be), on the grid.
    /// `None` when no configuration holds one of them.
    fn over_to(&self, above: &Joints) -> Option<Vec<Joints>> {
        let arm = &self.ctx.arm;
        let now = self.ctx.robot.live()?.q;
        let tip = arm.tip_position(&now);
        let end = arm.tip_position(above);
        let height = tip.z.max(end.z);
        let axis = hp_arm::Unit::new_normalize(arm.tip_axis(&now));
        let from = Vector3::new(tip.x, tip.y, height);
        let to = Vector3::new(end.x, end.y, height);
        let n = ((to - from).norm() / OVER_STEP_M).ceil().max(1.0) as usize;
        let mut seed = now;
        let mut stops = Vec::with_capacity(n + 1);
        for k in 0..=n {
            let p = from + (to - from) * (k as f64 / n as f64);
            // The needle as it is where that holds, else wherever it may point.
            let pointing = TipTarget::at(p).pointing(axis);
            seed = arm
                .inverse_tip(&pointing, &[seed], &self.gate.working)
                .or_else(|_| arm.inverse_tip(&TipTarget::at(p), &[seed], &self.gate.working))
                .ok()?
                .q;
            stops.push(self.resolution.quantize_within(&seed, &self.gate.working));
        }
        Some(stops)
    }

    /// The configuration with the tip `limits.approach_mm` back along the goal's needle and
    /// the needle pointing the same way, on the grid.
    fn above_goal(&self) -> Option<Joints> {
        let c = self.gate.cartesian.as_ref()?;
        let arm = &self.ctx.arm;
        let axis = arm.tip_axis(&self.goal);
        let above = arm.tip_position(&self.goal) - axis * c.approach_m();
        let tip = TipTarget::at(above).pointing(hp_arm::Unit::new_normalize(axis));
        let q = arm
            .inverse_tip(&tip, &[self.goal], &self.gate.working)
            .ok()?
            .q;
        Some(self.resolution.quantize_within(&q, &self.gate.working))
    }

    /// The plan as a dry run reports it.
    pub fn report(&self) -> PlanReport {
        let arm = &self.ctx.arm;
        let from = self.q;
        let mut waypoints = Vec::new();
        let mut clearance = Default::default();
        if let Some(mv) = &self.approach {
            (waypoints, clearance) = Self::path_of(arm, mv);
        } else {
            let p = arm.tip_position(&from) * 1e3;
            waypoints.push(PlanWaypoint {
                q_deg: joints_to_deg(&from),
                tip_mm: [p.x, p.y, p.z],
                blend_mm: 0.0,
            });
        }
        let clearance: crate::limits::PathClearance = clearance;
        let checks = Rule::ALL
            .iter()
            .filter(|r| match r {
                Rule::SafetyPlane | Rule::KeepIn | Rule::KeepOut => {
                    clearance.limits.iter().any(|l| l.rule == r.name())
                }
                _ => true,
            })
            .map(|r| r.name().to_string())
            .collect();
        PlanReport {
            target_mm: [self.target.x, self.target.y, self.target.z].map(|v| v * 1e3),
            approach: if self.stops.len() > 1 {
                "above-then-down".into()
            } else {
                "direct".into()
            },
            face_of: self.face_of.clone(),
            waypoints,
            checks,
            samples: clearance.samples,
            clearance: clearance.limits,
            margin_mm: self
                .gate
                .cartesian
                .as_ref()
                .map_or(0.0, |c| c.margin_m() * 1e3),
        }
    }

    /// The waypoints of an approved path (from where it starts) and its clearances.
    fn path_of(arm: &Arm, mv: &ApprovedMove) -> (Vec<PlanWaypoint>, crate::limits::PathClearance) {
        let tip_mm = |q: &Joints| {
            let p = arm.tip_position(q) * 1e3;
            [p.x, p.y, p.z]
        };
        let mut waypoints = vec![PlanWaypoint {
            q_deg: joints_to_deg(mv.from()),
            tip_mm: tip_mm(mv.from()),
            blend_mm: 0.0,
        }];
        for (q, r) in mv.via().iter().zip(mv.blend_radii_m()) {
            waypoints.push(PlanWaypoint {
                q_deg: joints_to_deg(q),
                tip_mm: tip_mm(q),
                blend_mm: r * 1e3,
            });
        }
        waypoints.push(PlanWaypoint {
            q_deg: joints_to_deg(mv.target()),
            tip_mm: tip_mm(mv.target()),
            blend_mm: 0.0,
        });
        (waypoints, mv.clearance().cloned().unwrap_or_default())
    }

    /// The coarse approach, then the fine loop: how it ended.
    async fn run(&mut self) -> Result<Ending, DaemonError> {
        self.coarse_approach().await?;
        for iteration in 0..=self.max_iterations {
            if self.ctx.cancel.is_cancelled() {
                return Err(DaemonError::Stopped(Stopped::Reach(self.id)));
            }
            let m = match self.measure().await {
                Ok(m) => m,
                Err(e) => match self.recover(iteration, e).await? {
                    Recovery::End(residual) => return Ok(residual),
                    Recovery::LookAgain => continue,
                },
            };
            let mut report = IterationReport::measured(iteration, &m);
            if self.ctx.measure.mode() == Mode::Blind {
                // The model's own residual: a prediction, not a measurement.
                report.source = Some("model".into());
            }
            if let Some(tx) = &self.ctx.progress {
                let _ = tx.try_send(Reply::Progress(report.clone()));
            }
            let below = match self.judge(iteration, &m) {
                Verdict::Step { below } => below,
                Verdict::End(ending) => {
                    self.record(report, &m, None).await?;
                    match self.cross_check(iteration, ending, &m).await? {
                        Some(ending) => return Ok(ending),
                        None => continue,
                    }
                }
                Verdict::BackToBest(ending) => {
                    self.record(report, &m, None).await?;
                    self.return_to_best().await?;
                    let best = self.best_measurement.unwrap_or(m);
                    match self.cross_check(iteration, ending, &best).await? {
                        Some(ending) => return Ok(ending),
                        None => continue,
                    }
                }
                Verdict::LookAgain => {
                    self.record(report, &m, None).await?;
                    self.look_again(&m).await?;
                    continue;
                }
            };
            let proposal = self.propose(iteration, &m, &mut report).await;
            let next = proposal.as_ref().ok().copied().flatten();
            self.record(report, &m, next).await?;
            let Some(target_q) = proposal? else {
                // Nothing worth a move: a residual below the threshold that its uncertainty
                // does not confirm is looked at again, from one grid step away and back.
                let ending = Ending::of(&m, self.threshold_m);
                if ending.not_confirmed.is_some() && self.look_again_left > 0 {
                    self.look_again(&m).await?;
                    continue;
                }
                let back = self.best.is_some() && !ending.reached(self.threshold_m);
                let ending = self.no_better(ending).await?;
                let seen = if back {
                    self.best_measurement.unwrap_or(m)
                } else {
                    m
                };
                match self.cross_check(iteration, ending, &seen).await? {
                    Some(ending) => return Ok(ending),
                    None => continue,
                }
            };
            if below {
                self.polish_left -= 1;
            }
            self.step(&target_q).await?;
        }
        // `judge` ends the reach at the last iteration; only looks again run past it.
        match self.last {
            Some((_, m)) => self.no_better(Ending::of(&m, self.threshold_m)).await,
            None => Err(DaemonError::Stopped(Stopped::Reach(self.id))),
        }
    }

    /// The end where the step source offers nothing better than `ending` measured here:
    /// back on the best pose when one was confirmed and this one is not.
    async fn no_better(&mut self, ending: Ending) -> Result<Ending, DaemonError> {
        match self.best.clone() {
            Some((_, best)) if !ending.reached(self.threshold_m) => {
                self.return_to_best().await?;
                Ok(best)
            }
            _ => Ok(ending),
        }
    }

    /// Before a stereo reach is declared reached with `m` measured here: the same tip seen
    /// from wrist 3 turned by [`CROSS_CHECK_TURN_DEG`] (a gated move there and back),
    /// carried back with the model, must agree with `m` beyond neither's σ
    /// ([`DISAGREE_D2`]). `Some` ends the reach (with `not_confirmed` when they disagreed
    /// and no look is left); `None` asks the loop for a new measurement here (a look
    /// again). Blind, an end that is no success, or no turn the gate passes: `ending` as
    /// it is.
    pub async fn cross_check(
        &mut self,
        iteration: u32,
        mut ending: Ending,
        m: &Measurement,
    ) -> Result<Option<Ending>, DaemonError> {
        if self.ctx.measure.mode() != Mode::Stereo || !ending.reached(self.threshold_m) {
            return Ok(Some(ending));
        }
        let here = self.resolution.quantize_within(&self.q, &self.gate.working);
        let step = self.resolution.step_rad();
        let k = (CROSS_CHECK_TURN_DEG.to_radians() / step).ceil().max(1.0);
        let turned = [1.0, -1.0].into_iter().find_map(|sign| {
            let mut q = here;
            q[5] += sign * k * step;
            (self.gate.working.contains(&q) && self.motion().plan_through(&[q]).is_ok())
                .then_some(q)
        });
        let Some(turned) = turned else {
            tracing::warn!(reach_id = %self.id, "no second view for the cross-check (wrist 3 at its limits); the measurement stands alone");
            return Ok(Some(ending));
        };
        let travel = self.motion().step(&turned).await?;
        self.arrived(turned, travel);
        let measuring = Instant::now();
        let seen = self.ctx.measure.relative(&self.target, &self.q).await;
        self.clock.charge(Phase::Measuring, measuring);
        let arm = &self.ctx.arm;
        let moved = arm.tip_position(&here) - arm.tip_position(&self.q);
        let travel = self.motion().step(&here).await?;
        self.arrived(here, travel);
        let seen = match seen {
            Ok(seen) => seen,
            Err(e) => {
                tracing::warn!(reach_id = %self.id, error = %e, "the cross-check's second view did not measure; the measurement stands alone");
                return Ok(Some(ending));
            }
        };
        let carried = Measurement {
            dp: seen.dp - moved,
            cov_m2: seen.cov_m2.map(|c| {
                c + nalgebra::Matrix3::identity() * (CARRY_RELATIVE_SIGMA * moved.norm()).powi(2)
            }),
        };
        let mut report = IterationReport::measured(iteration, &carried);
        report.source = Some("second-view".into());
        self.record(report, &carried, None).await?;
        let Some(d2) = disagreement_d2(m, &carried).filter(|&d2| d2 >= DISAGREE_D2) else {
            return Ok(Some(ending));
        };
        tracing::warn!(reach_id = %self.id, d2, "the second view disagrees with the first beyond their σ");
        if self.look_again_left > 0 && iteration < self.max_iterations {
            self.look_again_left -= 1;
            // Neither view is the best pose's any more.
            self.best = None;
            self.best_measurement = None;
            return Ok(None);
        }
        ending.not_confirmed = Some(format!(
            "a second view (wrist 3 turned {:.1}°) disagrees with the first beyond their σ: \
             {:.4} mm apart (d² {d2:.1} ≥ {DISAGREE_D2})",
            (k * step).to_degrees(),
            (m.dp - carried.dp).norm() * 1e3
        ));
        Ok(Some(ending))
    }

    /// A second look at the pose of `m`: a gated move of one grid step away (on the first
    /// joint whose step the gate passes, a wrist first: it moves the tip least) and back
    /// to the pose on the grid; the next measurement there must agree with `m`.
    pub async fn look_again(&mut self, m: &Measurement) -> Result<(), DaemonError> {
        self.look_again_left = self.look_again_left.saturating_sub(1);
        let here = self.resolution.quantize_within(&self.q, &self.gate.working);
        self.looked = Some((here, *m));
        let step = self.resolution.step_rad();
        let mut away = None;
        for joint in [5usize, 4, 3, 2, 1, 0] {
            for sign in [1.0, -1.0] {
                let mut q = here;
                q[joint] += sign * step;
                if self.gate.working.contains(&q) && self.motion().plan_through(&[q]).is_ok() {
                    away = Some(q);
                    break;
                }
            }
            if away.is_some() {
                break;
            }
        }
        tracing::info!(reach_id = %self.id, "the measurement is not confirmed alone; looking again from one grid step away and back");
        if let Some(q) = away {
            let travel = self.motion().step(&q).await?;
            self.arrived(q, travel);
        }
        let travel = self.motion().step(&here).await?;
        self.arrived(here, travel);
        Ok(())
    }

    /// Gated segments to the planned goal, through the planned stops.
    pub async fn coarse_approach(&mut self) -> Result<(), DaemonError> {
        let (goal, stops) = (self.goal, self.stops.clone());
        let travel = self.motion().travel_through(&stops).await?;
        self.arrived(goal, travel);
        Ok(())
    }

    /// Δp from the camera (or the model) with the arm where it is.
    pub async fn measure(&mut self) -> Result<Measurement, DaemonError> {
        let measuring = Instant::now();
        let m = self.ctx.measure.relative(&self.target, &self.q).await;
        self.clock.charge(Phase::Measuring, measuring);
        if let Some(r) = self.ctx.recording {
            r.measured(self.q, m.as_ref(), self.ctx.measure.take_evidence());
        }
        let m = m?;
        self.last = Some((self.q, m));
        Ok(m)
    }

    /// The camera lost the mark (`error`). Near contact the needle may hide it:
    /// 1. the last camera measurement, carried over the one move since with the model
    ///    kinematics, may end the reach below the threshold (never start another move);
    /// 2. after a polish step, the arm goes back to the best pose measured;
    /// 3. once per reach, the needle backs off along its shaft and looks again;
    /// 4. otherwise the reach ends with the error.
    pub async fn recover(
        &mut self,
        iteration: u32,
        error: DaemonError,
    ) -> Result<Recovery, DaemonError> {
        let camera_lost =
            matches!(error, DaemonError::Camera(_)) && self.ctx.measure.mode() == Mode::Stereo;
        if let Some(carried) = self.carried().filter(|_| camera_lost) {
            tracing::warn!(reach_id = %self.id, %error, "the camera lost the mark; the last measurement carried over the move ends the reach");
            let mut report = IterationReport::carried(iteration, carried.dp);
            report.measured_sigma_mm = carried.sigma_m().map(|s| s * 1e3);
            self.record(report, &carried, None).await?;
            return Ok(Recovery::End(Ending::of(&carried, self.threshold_m)));
        }
        if let Some((_, best)) = self.best.clone() {
            tracing::warn!(reach_id = %self.id, %error, "no measurement after a polish step; back to the best pose");
            self.return_to_best().await?;
            return Ok(Recovery::End(best));
        }
        if !camera_lost || self.backed_off {
            return Err(error);
        }
        self.backed_off = true;
        let arm = &self.ctx.arm;
        let away = arm.tip_position(&self.q) - arm.tip_axis(&self.q) * LIFT_M;
        let Ok(q_away) = arm.inverse_tip(&TipTarget::at(away), &[self.q], &self.gate.working)
        else {
            return Err(error);
        };
        let q_away = self
            .resolution
            .quantize_within(&q_away.q, &self.gate.working);
        tracing::warn!(reach_id = %self.id, %error, "the camera does not see the mark; backing off along the needle");
        self.journal(Record::BackOff(BackOff {
            reach_id: self.id,
            iteration,
            distance_mm: LIFT_M * 1e3,
            reason: error.to_string(),
        }))
        .await?;
        let travel = self.motion().travel(&q_away).await?;
        self.arrived(q_away, travel);
        Ok(Recovery::LookAgain)
    }

    /// The last camera measurement carried to where the arm is now, when it may end the
    /// reach: small enough to trust the model over the move, below the threshold with its
    /// uncertainty (the measurement's and the model's over the move), and better than the
    /// best pose measured.
    fn carried(&self) -> Option<Measurement> {
        let (q_m, m) = self.last?;
        if m.dp.norm() > CARRY_MAX_M {
            return None;
        }
        let arm = &self.ctx.arm;
        let moved = arm.tip_position(&self.q) - arm.tip_position(&q_m);
        let carried = Measurement {
            dp: m.dp - moved,
            cov_m2: m.cov_m2.map(|c| {
                c + nalgebra::Matrix3::identity() * (CARRY_RELATIVE_SIGMA * moved.norm()).powi(2)
            }),
        };
        let ending = Ending::of(&carried, self.threshold_m);
        let better = self.best.as_ref().is_none_or(|(_, b)| {
            ending.bound_m.unwrap_or(ending.residual_m) < b.bound_m.unwrap_or(b.residual_m)
        });
        (ending.reached(self.threshold_m) && better).then_some(carried)
    }

    /// The stopping rule after a measurement. Below the threshold means the residual's
    /// upper bound ([`upper_bound_m`]: the residual plus [`CONFIRM_SIGMAS`] σ along it) is
    /// below it; a residual below the threshold whose bound is not is no success.
    /// - a measurement that disagrees beyond its σ ([`DISAGREE_D2`]) with the one before
    ///   it at the same pose is believed neither: look again while looks are left, else
    ///   the reach ends not confirmed;
    /// - a polish that measured worse (by the bound) ends on the best pose;
    /// - below with no polish left, or at the last iteration, the reach ends here;
    /// - otherwise a step is asked for (a residual below the threshold but not confirmed
    ///   asks for one as if above it: closer is what confirms it).
    pub fn judge(&mut self, iteration: u32, m: &Measurement) -> Verdict {
        let mut ending = Ending::of(m, self.threshold_m);
        let on_grid = self.resolution.quantize_within(&self.q, &self.gate.working);
        if let Some((q, before)) = self.looked.take() {
            let same = (0..6).all(|i| (q[i] - on_grid[i]).abs() < SafetyGate::GRID_TOLERANCE_RAD);
            if let Some(d2) = disagreement_d2(m, &before).filter(|&d2| same && d2 >= DISAGREE_D2) {
                tracing::warn!(reach_id = %self.id, d2, "two measurements of one pose disagree beyond their σ");
                let why = format!(
                    "two measurements of the same pose disagree beyond their σ: {:.4} mm apart \
                     (d² {d2:.1} ≥ {DISAGREE_D2})",
                    (m.dp - before.dp).norm() * 1e3
                );
                if self.look_again_left > 0 && iteration < self.max_iterations {
                    return Verdict::LookAgain;
                }
                ending.not_confirmed = Some(why);
                return Verdict::End(ending);
            }
        }
        let score = |e: &Ending| e.bound_m.unwrap_or(e.residual_m);
        if let Some((_, best)) = &self.best {
            if score(&ending) >= score(best) {
                return Verdict::BackToBest(best.clone());
            }
        }
        let below = ending.reached(self.threshold_m);
        if below {
            // The joints read back after a move sit within the arrival tolerance of the grid,
            // not on it: the best pose is kept on the grid, where a return to it is commanded.
            self.best = Some((on_grid, ending.clone()));
            self.best_measurement = Some(*m);
        }
        if (below && self.polish_left == 0) || iteration >= self.max_iterations {
            if !below
                && ending.not_confirmed.is_some()
                && self.look_again_left > 0
                && iteration < self.max_iterations
            {
                return Verdict::LookAgain;
            }
            return Verdict::End(ending);
        }
        Verdict::Step { below }
    }

    /// Asks the step source for Δq from here, fills the report with its answer, and returns
    /// the grid target to move to; `None` when there is nothing worth moving for (no grid
    /// point better, or below the threshold none better by more than the step source's own
    /// prediction error).
    pub async fn propose(
        &mut self,
        iteration: u32,
        m: &Measurement,
        report: &mut IterationReport,
    ) -> Result<Option<Joints>, DaemonError> {
        let residual = m.dp.norm();
        let request = StepRequest {
            reach_id: self.id.as_u64(),
            iteration: iteration + 1,
            strategy: self.ctx.reach.strategy.code(),
            q: self.q,
            dp: m.dp.into(),
            resolution_rad: self.resolution.step_rad(),
            threshold_m: self.threshold_m,
            time_budget_s: self.ctx.reach.step_time_budget_s,
            max_step_rad: self.gate.step_room_rad(),
        };
        let timeout = Duration::from_secs_f64(self.ctx.reach.step_time_budget_s * 2.0 + 1.0);
        let computing = Instant::now();
        let response = tokio::select! {
            r = self.ctx.learner.step(request, timeout) => r,
            _ = self.ctx.cancel.cancelled() => return Err(DaemonError::Stopped(Stopped::Reach(self.id))),
        };
        self.clock.charge(Phase::Computing, computing);
        if let Some(r) = self.ctx.recording {
            r.learner(&request, response.as_ref().map_err(|e| e.to_string()));
        }
        let response = response?;
        let status = response.status();
        if !status.is_some_and(StepStatus::has_motion) {
            return Err(Abort::NoStep {
                reach_id: self.id,
                iteration: iteration + 1,
                status: format!("{status:?}"),
            }
            .into());
        }
        report.predicted_residual_mm = Some(response.predicted_residual_m * 1e3);
        report.strategy = response.strategy_used();
        report.dq_deg = Some(joints_to_deg(&response.dq));
        report.compute_s = Some(response.compute_s);
        // A proposal beyond the step limit is cut to it, joint by joint (the limit is a
        // grid multiple): a smaller move the same way, which the next iteration corrects;
        // and projected into the working ranges, on the grid.
        let limit = self.gate.max_step_rad;
        let dq: Joints = std::array::from_fn(|i| response.dq[i].clamp(-limit, limit));
        let target_q = self
            .resolution
            .quantize_within(&joints_add(&self.q, &dq), &self.gate.working);
        let here = self.resolution.quantize(&self.q);
        let no_motion =
            (0..6).all(|i| (target_q[i] - here[i]).abs() < SafetyGate::GRID_TOLERANCE_RAD);
        // A move that would carry the tip (by the model) far past the measured target is no
        // correction of it: a wrong measurement or a confused learner. Stop there.
        let arm = &self.ctx.arm;
        let carry_m = (arm.tip_position(&target_q) - arm.tip_position(&self.q)).norm();
        let min_displacement_m = self.resolution.min_displacement_m(self.ctx.reach.lever_m);
        let limit_m = 2.0 * residual + 2.0 * min_displacement_m;
        if carry_m > limit_m {
            return Err(Abort::WouldOvershoot {
                carry_m,
                residual_m: residual,
                limit_m,
            }
            .into());
        }
        let below = Ending::of(m, self.threshold_m).reached(self.threshold_m);
        let min_gain_m = self.ctx.reach.polish_min_gain * min_displacement_m;
        if no_motion || (below && response.predicted_residual_m > residual - min_gain_m) {
            return Ok(None);
        }
        Ok(Some(target_q))
    }

    /// One gated move to `target_q`.
    pub async fn step(&mut self, target_q: &Joints) -> Result<(), DaemonError> {
        let travel = self.motion().step(target_q).await?;
        self.arrived(*target_q, travel);
        Ok(())
    }

    /// Back to the best pose measured.
    async fn return_to_best(&mut self) -> Result<(), DaemonError> {
        if let Some(best_q) = self.best.as_ref().map(|b| b.0) {
            let travel = self.motion().travel(&best_q).await?;
            self.arrived(best_q, travel);
            self.residual = Residual::of_mode(self.ctx.measure.mode());
        }
        Ok(())
    }

    /// The result of the reach, and its last journal line. On any error the arm is stopped
    /// before the line is written.
    pub async fn finish(
        mut self,
        outcome: Result<Ending, DaemonError>,
        start: Instant,
    ) -> Result<ReachResult, DaemonError> {
        let elapsed_s = start.elapsed().as_secs_f64();
        let times = self.clock.total();
        let optimal_motion_s = self.clock.optimal_motion_s();
        match outcome {
            Ok(ending) => {
                let end = self.end_record(elapsed_s);
                let iterations = self.reports.iter().filter(|r| r.dq_deg.is_some()).count() as u32;
                let residual = ending.residual_m;
                if let Some(why) = &ending.not_confirmed {
                    tracing::warn!(reach_id = %self.id, "not confirmed: {why}");
                }
                let result = ReachResult {
                    ok: ending.reached(self.threshold_m),
                    bound_mm: ending.bound_m.map(|b| b * 1e3),
                    not_confirmed: ending.not_confirmed.clone(),
                    reach_id: self.id,
                    iterations,
                    measured_residual_mm: residual * 1e3,
                    threshold_mm: self.threshold_m * 1e3,
                    elapsed_s,
                    mode: self.ctx.measure.mode(),
                    controller: self.controller,
                    times,
                    optimal_motion_s,
                    per_iteration: std::mem::take(&mut self.reports),
                    // The daemon names the file once the writer has finished it.
                    recording: None,
                };
                self.journal(Record::ReachEnd(ReachEnd {
                    ok: result.ok,
                    iterations: Some(iterations),
                    residual: Some(self.residual),
                    residual_mm: Some(result.measured_residual_mm),
                    bound_mm: result.bound_mm,
                    not_confirmed: result.not_confirmed.clone(),
                    ..end
                }))
                .await?;
                Ok(result)
            }
            Err(e) => {
                let stop = self.ctx.robot.stop().await;
                self.journal(Record::ReachEnd(ReachEnd {
                    code: Some(e.code().into()),
                    error: Some(e.to_string()),
                    arm_stopped: Some(stop.is_ok()),
                    ..self.end_record(elapsed_s)
                }))
                .await?;
                Err(e)
            }
        }
    }

    fn motion(&self) -> GatedMotion<'_> {
        self.ctx.motion(&self.gate, Stopped::Reach(self.id))
    }

    /// The arm arrived from a move commanded to `commanded`.
    fn arrived(&mut self, commanded: Joints, travel: Travel) {
        self.q_commanded = Some(commanded);
        self.q = travel.q;
        self.clock.add_motion(travel.times, travel.optimal_s);
    }

    /// The `reach_end` line's common part: where the arm ended (read back, after the stop
    /// on an error) and the time.
    fn end_record(&self, elapsed_s: f64) -> ReachEnd {
        let q = self.ctx.robot.live().map_or(self.q, |l| l.q);
        ReachEnd {
            reach_id: self.id,
            q_end_deg: Some(joints_to_deg(&q)),
            tip_model_mm: Some(record::mm(&self.ctx.arm.tip_position(&q))),
            elapsed_s: Some(elapsed_s),
            recording: self
                .ctx
                .recording
                .and_then(|r| r.path())
                .map(|p| p.display().to_string()),
            times: Some(self.clock.total()),
            optimal_motion_s: Some(self.clock.optimal_motion_s()),
            ..ReachEnd::default()
        }
    }

    async fn journal_start(&mut self) -> Result<(), DaemonError> {
        let q_start = self.ctx.robot.live().map(|l| l.q);
        self.journal(Record::Reach(ReachStart {
            reach_id: self.id,
            target_mm: record::mm(&self.target),
            target: self.target_name.clone(),
            resolution_deg: self.resolution.step_deg(),
            threshold_mm: self.threshold_m * 1e3,
            mode: self.ctx.measure.mode(),
            controller: self.controller,
            max_iterations: self.max_iterations,
            q_start_deg: q_start.map(|q| joints_to_deg(&q)),
            tip_model_mm: q_start.map(|q| record::mm(&self.ctx.arm.tip_position(&q))),
        }))
        .await
    }

    /// One iteration's line: the arm here (commanded and read back), Δp measured (or
    /// predicted, blind) with its covariance, the step asked for, `next` the joints it
    /// commands and Δp after it as the model predicts; and the time spent since the line
    /// before it.
    async fn record(
        &mut self,
        mut report: IterationReport,
        m: &Measurement,
        next: Option<Joints>,
    ) -> Result<(), DaemonError> {
        report.times = Some(self.clock.take());
        self.residual = match report.source.as_deref() {
            Some("camera+model") => Residual::Carried,
            _ => Residual::of_mode(self.ctx.measure.mode()),
        };
        let arm = &self.ctx.arm;
        let predicted_dp = next.map(|q| m.dp - (arm.tip_position(&q) - arm.tip_position(&self.q)));
        let line = IterationRecord {
            reach_id: self.id,
            iteration: report.iteration,
            residual: Some(self.residual),
            residual_mm: report.measured_residual_mm,
            dp_mm: Some(record::mm(&m.dp)),
            dp_cov_mm2: m.cov_m2.as_ref().map(record::cov_mm2),
            sigma_mm: report.measured_sigma_mm,
            q_commanded_deg: self.q_commanded.map(|q| joints_to_deg(&q)),
            q_read_deg: Some(joints_to_deg(&self.q)),
            dq_deg: report.dq_deg,
            q_next_deg: next.map(|q| joints_to_deg(&q)),
            predicted_dp_mm: predicted_dp.as_ref().map(record::mm),
            predicted_residual_mm: report.predicted_residual_mm,
            strategy: report.strategy,
            compute_s: report.compute_s,
            times: report.times,
        };
        self.journal(Record::Iteration(line)).await?;
        self.reports.push(report);
        Ok(())
    }

    async fn journal(&self, record: Record) -> Result<(), DaemonError> {
        if let Some(r) = self.ctx.recording {
            r.journal(&record);
        }
        self.ctx.journal.lock().await.append(record)
    }
}
