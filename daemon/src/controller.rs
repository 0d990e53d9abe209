//! The reach controller: coarse approach, then the fine loop of SPEC.md.
//!
//! Fine loop: measure Δp = target − tip → ask the learner for Δq → quantize q + Δq → safety
//! gate → move → measure again, until the measured residual is below the threshold or the
//! iteration budget is spent. Every iteration is journaled and reported as it happens.

use std::time::{Duration, Instant};

use hp_arm::{joints_add, joints_to_deg, Arm, JointLimits, Joints, Resolution, Vector3};
use hp_ipc::{StepRequest, StepStatus, Strategy};
use nalgebra::Matrix3;
use serde_json::json;
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

use crate::config::{MotionConfig, ReachConfig};
use crate::journal::Journal;
use crate::protocol::{IterationReport, ReachRequest, ReachResult, Reply};
use crate::robot::{Measure, Robot, StepSource};
use crate::safety::SafetyGate;
use crate::DaemonError;

/// The largest continuous-IK residual a target may have to count as reachable (m).
pub const REACHABLE_TOLERANCE_M: f64 = 0.5e-3;

/// Damped least-squares steps from `q` toward a tip at `target`, inside `limits`: the
/// branch of `q`, wherever the descent stops.
fn descend(arm: &Arm, target: &Vector3<f64>, q: &Joints, limits: &JointLimits) -> Joints {
    let mut q = *q;
    for _ in 0..200 {
        let e = target - arm.tip_position(&q);
        if e.norm() < 1e-7 {
            break;
        }
        let j = arm.position_jacobian(&q);
        let jjt: Matrix3<f64> = j * j.transpose() + Matrix3::identity() * 1e-4;
        let Some(inv) = jjt.try_inverse() else { break };
        let dq = j.transpose() * (inv * e);
        let step: Joints = std::array::from_fn(|i| dq[i].clamp(-0.2, 0.2));
        q = limits.clamp(&joints_add(&q, &step));
    }
    q
}

/// A joint configuration in the working ranges whose model tip is nearest `target`
/// (damped least squares from several seeds). `None` when the best is farther than
/// [`REACHABLE_TOLERANCE_M`].
pub fn inverse_kinematics(
    arm: &Arm,
    target: &Vector3<f64>,
    seeds: &[Joints],
) -> Option<(Joints, f64)> {
    let limits = JointLimits::working_range();
    let mid: Joints = std::array::from_fn(|i| 0.5 * (limits.lower()[i] + limits.upper()[i]));
    let mut best: Option<(Joints, f64)> = None;
    for seed in seeds.iter().chain(std::iter::once(&mid)) {
        let q = descend(arm, target, &limits.clamp(seed), &limits);
        let r = (target - arm.tip_position(&q)).norm();
        if best.is_none_or(|(_, b)| r < b) {
            best = Some((q, r));
        }
    }
    best.filter(|(_, r)| *r <= REACHABLE_TOLERANCE_M)
}

/// The same tip position with the joints drawn toward the middle of their working ranges,
/// through the null space of the position Jacobian. Position-only IK leaves three joints
/// free, and the damped descent can stop with one at its range limit (wrist 2 at 135°):
/// there the fine loop's moves are cut by the limit, and the camera on the flange sees the
/// target's face at a grazing angle. `None` when the position cannot be held.
pub fn centre_in_working_range(arm: &Arm, target: &Vector3<f64>, q: &Joints) -> Option<Joints> {
    let limits = JointLimits::working_range();
    let mid: Joints = std::array::from_fn(|i| 0.5 * (limits.lower()[i] + limits.upper()[i]));
    let half: Joints = std::array::from_fn(|i| 0.5 * (limits.upper()[i] - limits.lower()[i]));
    let mut q = *q;
    for _ in 0..300 {
        let e = target - arm.tip_position(&q);
        let j = arm.position_jacobian(&q);
        let jjt: Matrix3<f64> = j * j.transpose() + Matrix3::identity() * 1e-6;
        let inv = jjt.try_inverse()?;
        let pinv = j.transpose() * inv;
        let null = nalgebra::Matrix6::identity() - pinv * j;
        // Down the gradient of Σ ((q − mid) / half)², at most 0.01 rad a step.
        let pull = nalgebra::Vector6::from_fn(|i, _| -(q[i] - mid[i]) / (half[i] * half[i]));
        let mut step = null * pull;
        let largest = step.amax();
        if largest > 0.01 {
            step *= 0.01 / largest;
        }
        if largest < 1e-5 && e.norm() < 1e-7 {
            break;
        }
        let dq = pinv * e + step;
        q = limits.clamp(&joints_add(&q, &std::array::from_fn(|i| dq[i])));
    }
    // Settle the position on this branch (no other seeds).
    let q = descend(arm, target, &q, &limits);
    ((target - arm.tip_position(&q)).norm() <= REACHABLE_TOLERANCE_M).then_some(q)
}

/// Everything one reach needs, borrowed from the daemon.
pub struct ReachContext<'a> {
    /// The robot.
    pub robot: &'a dyn Robot,
    /// The learner.
    pub learner: &'a dyn StepSource,
    /// The measurement (stereo or blind).
    pub measure: &'a dyn Measure,
    /// The nominal model (coarse approach).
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
}

impl std::fmt::Debug for ReachContext<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReachContext").finish_non_exhaustive()
    }
}

/// Moves through gated grid segments to `target`; refused before any motion if the first
/// segment is refused.
pub async fn move_to(
    ctx: &ReachContext<'_>,
    gate: &SafetyGate,
    target: &Joints,
) -> Result<Joints, DaemonError> {
    let live = ctx.robot.live().ok_or_else(|| {
        DaemonError::Safety(crate::safety::SafetyError {
            rule: crate::safety::Rule::FreshState,
            detail: "no robot state received yet".into(),
        })
    })?;
    let mut at = live.q;
    for waypoint in gate.segments(&live.q, target) {
        if ctx.cancel.is_cancelled() {
            return Err(DaemonError::Stopped("the motion was stopped".into()));
        }
        let live = ctx.robot.live();
        let mv = gate.check(
            live.as_ref(),
            &waypoint,
            ctx.motion.speed_rad_s,
            ctx.motion.acceleration_rad_s2,
            Instant::now(),
        )?;
        let timeout = Duration::from_secs_f64(ctx.motion.motion_timeout_s);
        at = tokio::select! {
            r = ctx.robot.move_joints(mv, timeout) => r?,
            _ = ctx.cancel.cancelled() => {
                ctx.robot.stop().await?;
                return Err(DaemonError::Stopped("the motion was stopped".into()));
            }
        };
    }
    Ok(at)
}

async fn journal(ctx: &ReachContext<'_>, record: serde_json::Value) -> Result<(), DaemonError> {
    ctx.journal.lock().await.append(&record)
}

/// Runs one reach. Refusals (unreachable target, no learner, gate) come before any motion.
pub async fn reach(
    ctx: &ReachContext<'_>,
    reach_id: u64,
    req: &ReachRequest,
) -> Result<ReachResult, DaemonError> {
    let start = Instant::now();
    let resolution: Resolution = req.resolution.unwrap_or(ctx.motion.resolution);
    let threshold_m = req
        .threshold_m
        .unwrap_or_else(|| resolution.min_displacement_m(ctx.reach.lever_m));
    let max_iterations = req.max_iterations.unwrap_or(ctx.reach.max_iterations);
    let gate = ctx.gate.with_resolution(resolution);
    let target = Vector3::new(req.target_m[0], req.target_m[1], req.target_m[2]);

    // Refusals first: nothing has moved yet.
    if !ctx.learner.alive()? {
        return Err(DaemonError::NoLearner(
            "its iceoryx2 node is not alive in hpd's domain".into(),
        ));
    }
    let live = ctx.robot.live();
    let seeds: Vec<Joints> = live
        .iter()
        .map(|l| l.q)
        .chain(std::iter::once(ctx.motion.home_rad))
        .collect();
    let (q_goal, _) = inverse_kinematics(&ctx.arm, &target, &seeds).ok_or_else(|| {
        DaemonError::Unreachable(format!(
            "no configuration inside the working ranges puts the tip at ({:.1}, {:.1}, {:.1}) mm",
            target.x * 1e3,
            target.y * 1e3,
            target.z * 1e3
        ))
    })?;
    let q_goal = centre_in_working_range(&ctx.arm, &target, &q_goal).unwrap_or(q_goal);
    let q_goal = resolution.quantize_within(&q_goal, &gate.working);
    // The first segment passes the gate or nothing moves.
    let first = gate.segments(&live.map(|l| l.q).unwrap_or(q_goal), &q_goal)[0];
    gate.check(
        live.as_ref(),
        &first,
        ctx.motion.speed_rad_s,
        ctx.motion.acceleration_rad_s2,
        Instant::now(),
    )?;

    journal(
        ctx,
        json!({"type": "reach", "reach_id": reach_id, "target_mm": req.target_m.map(|v| v * 1e3),
               "resolution_deg": resolution.step_deg(), "threshold_mm": threshold_m * 1e3,
               "mode": ctx.measure.mode(), "max_iterations": max_iterations, "stamp_ns": hp_ipc::now_ns()}),
    )
    .await?;

    let outcome = fine_loop(
        ctx,
        reach_id,
        &gate,
        &target,
        &q_goal,
        resolution,
        threshold_m,
        max_iterations,
    )
    .await;
    // After the first motion, a refusal no longer means "nothing moved".
    let outcome = outcome.map_err(|e| match e {
        DaemonError::Safety(s) => DaemonError::Aborted(s.to_string()),
        other => other,
    });
    let elapsed_s = start.elapsed().as_secs_f64();
    match outcome {
        Ok((per_iteration, residual)) => {
            let iterations = per_iteration.iter().filter(|r| r.dq_deg.is_some()).count() as u32;
            let result = ReachResult {
                ok: residual < threshold_m,
                reach_id,
                iterations,
                measured_residual_mm: residual * 1e3,
                threshold_mm: threshold_m * 1e3,
                elapsed_s,
                mode: ctx.measure.mode().to_string(),
                per_iteration,
            };
            journal(
                ctx,
                json!({"type": "reach_end", "reach_id": reach_id, "ok": result.ok, "iterations": iterations,
                       "measured_residual_mm": result.measured_residual_mm, "elapsed_s": elapsed_s}),
            )
            .await?;
            Ok(result)
        }
        Err(e) => {
            // Whatever happened, the arm is stopped before the journal line is written.
            let stop = ctx.robot.stop().await;
            journal(
                ctx,
                json!({"type": "reach_end", "reach_id": reach_id, "ok": false, "error": e.to_string(),
                       "code": e.code(), "arm_stopped": stop.is_ok(), "elapsed_s": elapsed_s}),
            )
            .await?;
            Err(e)
        }
    }
}

/// How far the needle backs off along its shaft (m) when the camera cannot see the mark.
const LIFT_M: f64 = 0.010;

/// Largest last camera residual (m) that may be carried over a move with the model when
/// the camera then loses the mark: the model's relative motion is trusted over millimetres.
const CARRY_MAX_M: f64 = 0.010;

#[allow(clippy::too_many_arguments)]
async fn fine_loop(
    ctx: &ReachContext<'_>,
    reach_id: u64,
    gate: &SafetyGate,
    target: &Vector3<f64>,
    q_goal: &Joints,
    resolution: Resolution,
    threshold_m: f64,
    max_iterations: u32,
) -> Result<(Vec<IterationReport>, f64), DaemonError> {
    // Coarse approach.
    let mut q = move_to(ctx, gate, q_goal).await?;
    let mut reports = Vec::new();
    // Below the threshold a camera-measured reach may still come closer: a few polish
    // steps, keeping the best pose measured. Blind residuals are the model's own guess.
    let mut polish_left = if ctx.measure.mode() == "stereo" {
        ctx.reach.polish_steps
    } else {
        0
    };
    // The best pose measured below the threshold (on the grid) and its residual.
    let mut best: Option<(Joints, f64)> = None;
    // The last camera measurement: (q, Δp).
    let mut last: Option<(Joints, Vector3<f64>)> = None;
    // Whether the arm backed off once already because the camera lost the mark.
    let mut lifted = false;
    for iteration in 0..=max_iterations {
        if ctx.cancel.is_cancelled() {
            return Err(DaemonError::Stopped(format!(
                "reach {reach_id} was stopped"
            )));
        }
        let dp = match ctx.measure.relative(target, &q).await {
            Ok(dp) => dp,
            Err(e) => {
                // Near contact the needle may hide the mark. The last camera measurement,
                // carried over the one move since with the model kinematics, is as good
                // as the model's relative motion (a few µm over millimetres): it may end
                // a reach below the threshold, never start another move.
                let carried = match (&e, last) {
                    (DaemonError::Camera(_), Some((q_m, dp_m)))
                        if ctx.measure.mode() == "stereo" && dp_m.norm() <= CARRY_MAX_M =>
                    {
                        Some(dp_m - (ctx.arm.tip_position(&q) - ctx.arm.tip_position(&q_m)))
                    }
                    _ => None,
                };
                if let Some(dp) = carried
                    .filter(|dp| dp.norm() < threshold_m && best.is_none_or(|(_, b)| dp.norm() < b))
                {
                    tracing::warn!(reach_id, error = %e, "the camera lost the mark; the last measurement carried over the move ends the reach");
                    let report = IterationReport {
                        iteration,
                        measured_residual_mm: dp.norm() * 1e3,
                        measured_sigma_mm: None,
                        predicted_residual_mm: None,
                        strategy: None,
                        dq_deg: None,
                        compute_s: None,
                        source: Some("camera+model".into()),
                    };
                    record(ctx, reach_id, &report).await?;
                    reports.push(report);
                    return Ok((reports, dp.norm()));
                }
                // A polish step that cannot be measured: back to the best pose measured.
                match best {
                    Some((best_q, best_residual)) => {
                        tracing::warn!(reach_id, error = %e, "no measurement after a polish step; back to the best pose");
                        move_to(ctx, gate, &best_q).await?;
                        return Ok((reports, best_residual));
                    }
                    None if matches!(e, DaemonError::Camera(_))
                        && ctx.measure.mode() == "stereo"
                        && !lifted =>
                    {
                        // Near contact the needle's shaft may hide the mark from one eye:
                        // back off along the shaft once and look again from there.
                        lifted = true;
                        let axis = ctx.arm.tip_pose(&q).rotation * Vector3::z();
                        let away = ctx.arm.tip_position(&q) - axis * LIFT_M;
                        let Some((q_away, _)) = inverse_kinematics(&ctx.arm, &away, &[q]) else {
                            return Err(e);
                        };
                        let q_away = resolution.quantize_within(&q_away, &gate.working);
                        tracing::warn!(reach_id, error = %e, "the camera does not see the mark; backing off along the needle");
                        journal(
                            ctx,
                            json!({"type": "back_off", "reach_id": reach_id, "iteration": iteration,
                                   "distance_mm": LIFT_M * 1e3, "reason": e.to_string()}),
                        )
                        .await?;
                        q = move_to(ctx, gate, &q_away).await?;
                        continue;
                    }
                    None => return Err(e),
                }
            }
        };
        last = Some((q, dp));
        let residual = dp.norm();
        let mut report = IterationReport {
            iteration,
            measured_residual_mm: residual * 1e3,
            measured_sigma_mm: ctx.measure.last_sigma_m().map(|s| s * 1e3),
            predicted_residual_mm: None,
            strategy: None,
            dq_deg: None,
            compute_s: None,
            source: None,
        };
        if let Some(tx) = &ctx.progress {
            let _ = tx.try_send(Reply::Progress(report.clone()));
        }
        if let Some((best_q, best_residual)) = best {
            if residual >= best_residual {
                // The polish measured worse: back to the best pose measured.
                record(ctx, reach_id, &report).await?;
                reports.push(report);
                move_to(ctx, gate, &best_q).await?;
                return Ok((reports, best_residual));
            }
        }
        let below = residual < threshold_m;
        if below {
            // The joints read back after a move sit within the arrival tolerance of the grid,
            // not on it: the best pose is kept on the grid, where a return to it is
            // commanded (the two `move_to` calls above).
            best = Some((resolution.quantize_within(&q, &gate.working), residual));
        }
        if (below && polish_left == 0) || iteration == max_iterations {
            record(ctx, reach_id, &report).await?;
            reports.push(report);
            return Ok((reports, residual));
        }
        let request = StepRequest {
            reach_id,
            iteration: iteration + 1,
            strategy: ctx.reach.strategy.code(),
            q,
            dp: [dp.x, dp.y, dp.z],
            resolution_rad: resolution.step_rad(),
            threshold_m,
            time_budget_s: ctx.reach.step_time_budget_s,
            // The gate measures a move from wherever the arm reads back when it is checked:
            // keep the learner's box inside the limit by the arrival tolerance.
            max_step_rad: gate.max_step_rad - crate::ur::ARRIVED_TOLERANCE_RAD,
        };
        let timeout = Duration::from_secs_f64(ctx.reach.step_time_budget_s * 2.0 + 1.0);
        let response = tokio::select! {
            r = ctx.learner.step(request, timeout) => r?,
            _ = ctx.cancel.cancelled() => return Err(DaemonError::Stopped(format!("reach {reach_id} was stopped"))),
        };
        let status = response.status();
        if !status.is_some_and(StepStatus::has_motion) {
            return Err(DaemonError::Learner(hp_ipc::IpcError::Iceoryx {
                what: format!("step {} of reach {reach_id}", iteration + 1),
                detail: format!("the learner answered status {:?}", status),
            }));
        }
        // A proposal beyond the step limit is cut to it, joint by joint (the limit is a
        // grid multiple): a smaller move the same way, which the next iteration corrects.
        let limit = gate.max_step_rad;
        let dq: Joints = std::array::from_fn(|i| response.dq[i].clamp(-limit, limit));
        // ... and projected into the working ranges, on the grid.
        let target_q = resolution.quantize_within(&joints_add(&q, &dq), &gate.working);
        let no_motion = target_q
            .iter()
            .zip(resolution.quantize(&q).iter())
            .all(|(a, b)| (a - b).abs() < SafetyGate::GRID_TOLERANCE_RAD);
        report.predicted_residual_mm = Some(response.predicted_residual_m * 1e3);
        report.strategy = Some(
            response
                .strategy_used()
                .map(Strategy::name)
                .unwrap_or("unknown")
                .to_string(),
        );
        report.dq_deg = Some(joints_to_deg(&response.dq));
        report.compute_s = Some(response.compute_s);
        record(ctx, reach_id, &report).await?;
        reports.push(report);
        // A move that would carry the tip (by the model) far past the measured target is no
        // correction of it: a wrong measurement or a confused learner. Stop there.
        let carry_m = (ctx.arm.tip_position(&target_q) - ctx.arm.tip_position(&q)).norm();
        let carry_limit_m = 2.0 * residual + 2.0 * resolution.min_displacement_m(ctx.reach.lever_m);
        if carry_m > carry_limit_m {
            return Err(DaemonError::Aborted(format!(
                "the learner's move would carry the tip {:.2} mm for a measured residual of {:.2} mm (limit {:.2} mm)",
                carry_m * 1e3,
                residual * 1e3,
                carry_limit_m * 1e3
            )));
        }
        let min_gain_m =
            ctx.reach.polish_min_gain * resolution.min_displacement_m(ctx.reach.lever_m);
        if no_motion || (below && response.predicted_residual_m > residual - min_gain_m) {
            // The learner sees no better grid point (or, below the threshold, none better
            // by more than its own prediction error): more iterations would repeat this one.
            return Ok((reports, residual));
        }
        if below {
            polish_left -= 1;
        }
        let live = ctx.robot.live();
        let mv = gate.check(
            live.as_ref(),
            &target_q,
            ctx.motion.speed_rad_s,
            ctx.motion.acceleration_rad_s2,
            Instant::now(),
        )?;
        let timeout = Duration::from_secs_f64(ctx.motion.motion_timeout_s);
        q = tokio::select! {
            r = ctx.robot.move_joints(mv, timeout) => r?,
            _ = ctx.cancel.cancelled() => return Err(DaemonError::Stopped(format!("reach {reach_id} was stopped"))),
        };
    }
    // The loop returns at iteration == max_iterations; this is never reached.
    Err(DaemonError::Stopped(format!(
        "reach {reach_id} ran out of iterations"
    )))
}

async fn record(
    ctx: &ReachContext<'_>,
    reach_id: u64,
    report: &IterationReport,
) -> Result<(), DaemonError> {
    let mut rec = serde_json::to_value(report).unwrap_or_default();
    if let Some(obj) = rec.as_object_mut() {
        obj.insert("type".into(), json!("iteration"));
        obj.insert("reach_id".into(), json!(reach_id));
    }
    journal(ctx, rec).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centring_keeps_the_tip_and_moves_a_joint_off_its_limit() {
        let arm = Arm::default();
        // Wrist 2 at its 135° limit.
        let q = hp_arm::joints_from_deg(&[-61.0, -113.0, -45.0, -89.0, 135.0, 135.0]);
        let target = arm.tip_position(&q);
        let c = centre_in_working_range(&arm, &target, &q).expect("centred");
        assert!((arm.tip_position(&c) - target).norm() < 1e-6);
        assert!(JointLimits::working_range().contains(&c));
        let w2 = c[4].to_degrees();
        assert!(w2 < 130.0, "wrist 2 still at {w2}°");
        // No flip to another branch: every joint stays within 45° of where it was.
        for i in 0..6 {
            assert!((c[i] - q[i]).abs() < 45f64.to_radians(), "joint {i}");
        }
    }
}
