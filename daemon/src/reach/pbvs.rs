//! The classical peer of the learned step: eye-in-hand position-based visual servoing on a
//! quantized arm, as ViSP's UR examples do it. Each step is Δq = J⁺ Δp with J the model
//! kinematics' position Jacobian (damped least squares, gain 1), scaled into the step limit
//! and rounded to the grid. The same camera, gate and stopping rule close the loop; only
//! the step differs, so a reach bench of both says what the learned step is worth.

use std::time::{Duration, Instant};

use hp_arm::{joints_add, Arm, JointLimits, Joints, Resolution, Vector3};
use hp_ipc::{IpcError, StepRequest, StepResponse, StepStatus};

use crate::robot::{BoxFut, StepSource};
use crate::DaemonError;

/// Damping of the pseudo-inverse (m²): keeps the step bounded near a singularity and is
/// negligible elsewhere (a UR3's JJᵀ has eigenvalues of order 0.01–0.1 m²).
const DAMPING_M2: f64 = 1e-6;

/// Position-based visual servoing steps from the model kinematics.
#[derive(Debug, Clone, Copy)]
pub struct PbvsSteps {
    arm: Arm,
}

impl PbvsSteps {
    /// Steps computed with `arm` (hpd's model: the calibrated needle when there is one).
    pub fn new(arm: Arm) -> Self {
        PbvsSteps { arm }
    }

    /// The step for `request`: Δq with q + Δq on the request's grid, inside the working
    /// ranges and within its step limit of q.
    pub fn solve(&self, request: &StepRequest) -> StepResponse {
        let started = Instant::now();
        let Ok(resolution) = Resolution::from_rad(request.resolution_rad) else {
            return StepResponse::no_motion(request, StepStatus::Rejected);
        };
        let q = request.q;
        let dp = Vector3::from(request.dp);
        let Some(dq) = self.arm.position_step(&q, &dp, DAMPING_M2) else {
            return StepResponse::no_motion(request, StepStatus::Failed);
        };
        // Scaled, not clipped joint by joint: the step keeps its direction.
        let largest = dq.iter().fold(0.0f64, |m, d| m.max(d.abs()));
        let scale = if largest > request.max_step_rad {
            request.max_step_rad / largest
        } else {
            1.0
        };
        let continuous: Joints = std::array::from_fn(|i| dq[i] * scale);
        let limits = JointLimits::working_range();
        let mut target = resolution.quantize_within(&joints_add(&q, &continuous), &limits);
        // Rounding can carry a joint one grid step past the limit: take it back toward q.
        for i in 0..6 {
            let over = (target[i] - q[i]).abs() - request.max_step_rad;
            if over > 0.0 {
                target[i] -= (target[i] - q[i]).signum() * resolution.step_rad();
            }
        }
        let moved = self.arm.tip_position(&target) - self.arm.tip_position(&q);
        let predicted_residual_m = (dp - moved).norm();
        let status = if predicted_residual_m < request.threshold_m {
            StepStatus::Converged
        } else {
            StepStatus::BestEffort
        };
        StepResponse {
            dq: std::array::from_fn(|i| target[i] - q[i]),
            predicted_residual_m,
            solver_iterations: 1,
            compute_s: started.elapsed().as_secs_f64(),
            ..StepResponse::no_motion(request, status)
        }
    }
}

impl StepSource for PbvsSteps {
    fn alive(&self) -> Result<bool, DaemonError> {
        Ok(true)
    }

    fn step(
        &self,
        request: StepRequest,
        _timeout: Duration,
    ) -> BoxFut<'_, Result<StepResponse, IpcError>> {
        let response = self.solve(&request);
        Box::pin(async move { Ok(response) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hp_arm::joints_from_deg;

    fn request(q: Joints, dp: Vector3<f64>, resolution_deg: f64) -> StepRequest {
        StepRequest {
            reach_id: 1,
            iteration: 1,
            strategy: 0,
            q,
            dp: dp.into(),
            resolution_rad: resolution_deg.to_radians(),
            threshold_m: 1e-4,
            time_budget_s: 1.0,
            max_step_rad: 10f64.to_radians() - 1e-4,
        }
    }

    #[test]
    fn a_step_moves_the_tip_toward_the_target_on_the_grid() {
        let arm = Arm::default();
        let pbvs = PbvsSteps::new(arm);
        let q = joints_from_deg(&[-45.0, -120.0, -60.0, -90.0, 90.0, 135.0]);
        let dp = Vector3::new(0.004, -0.003, 0.002);
        let r = pbvs.solve(&request(q, dp, 0.01));
        let converged = r.predicted_residual_m < 1e-4;
        let status = if converged {
            StepStatus::Converged
        } else {
            StepStatus::BestEffort
        };
        assert_eq!(r.status(), Some(status));
        let target = joints_add(&q, &r.dq);
        let res = Resolution::from_deg(0.01).unwrap();
        assert_eq!(res.quantize(&target), target, "on the grid");
        let moved = arm.tip_position(&target) - arm.tip_position(&q);
        // A linear step from a 5.4 mm error leaves only the second-order and grid error.
        assert!((dp - moved).norm() < 0.2e-3, "{:?}", (dp - moved) * 1e3);
        assert!(((dp - moved).norm() - r.predicted_residual_m).abs() < 1e-12);
    }

    #[test]
    fn a_far_target_is_a_step_within_the_limit_in_the_same_direction() {
        let arm = Arm::default();
        let q = joints_from_deg(&[-45.0, -120.0, -60.0, -90.0, 90.0, 135.0]);
        let req = request(q, Vector3::new(0.3, 0.0, 0.0), 1.0);
        let r = PbvsSteps::new(arm).solve(&req);
        assert!(
            r.dq.iter().all(|d| d.abs() <= req.max_step_rad + 1e-12),
            "{:?}",
            r.dq
        );
        let moved = arm.tip_position(&joints_add(&q, &r.dq)) - arm.tip_position(&q);
        assert!(
            moved.x > 0.0 && moved.x.abs() > 3.0 * moved.y.abs(),
            "{moved:?}"
        );
    }

    #[test]
    fn a_grid_too_coarse_for_the_error_is_no_motion() {
        // 0.3 mm at 1°: every joint's rounding lands back on q.
        let arm = Arm::default();
        let q = joints_from_deg(&[-45.0, -120.0, -60.0, -90.0, 90.0, 135.0]);
        let r = PbvsSteps::new(arm).solve(&request(q, Vector3::new(0.0003, 0.0, 0.0), 1.0));
        assert!(r.dq.iter().all(|d| d.abs() < 1e-12), "{:?}", r.dq);
    }
}
