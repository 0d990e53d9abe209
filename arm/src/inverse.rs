//! Inverse kinematics of a whole flange pose, near a seed configuration.
//!
//! Calibration moves the camera through views around a board; each view is a flange pose
//! a few tens of degrees from where the arm stands, so a damped least-squares descent from
//! the current joints finds the branch the arm is on (no elbow or wrist flips) and needs no
//! closed form. The Jacobian is taken by central differences of [`Arm::flange_pose`].

use nalgebra::{Isometry3, Matrix6, Vector6};

use crate::{joints_add, Arm, ArmError, JointLimits, Joints};

/// Position and rotation error below which a pose counts as reached (m, rad).
pub const POSE_TOLERANCE: (f64, f64) = (1e-6, 1e-6);

/// The error twist from `at` to `target`: translation (m) then rotation vector (rad, times
/// [`ROTATION_WEIGHT_M`]), base frame.
fn pose_error(at: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - at.translation.vector;
    let dr = (target.rotation * at.rotation.inverse()).scaled_axis() * ROTATION_WEIGHT_M;
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// A radian of rotation error weighs like this many metres (the scale of a UR3's reach).
pub(crate) const ROTATION_WEIGHT_M: f64 = 0.3;

fn weighted(e: &Vector6<f64>) -> f64 {
    e.norm_squared()
}

impl Arm {
    /// Joints inside `limits` that put the flange at `target`, found from `seed`.
    ///
    /// Fails with [`ArmError::Unreachable`] (its residuals) when the descent does not reach
    /// the pose within [`POSE_TOLERANCE`]: out of reach, or only on another branch.
    pub fn inverse_flange_pose(
        &self,
        target: &Isometry3<f64>,
        seed: &Joints,
        limits: &JointLimits,
    ) -> Result<Joints, ArmError> {
        let mut q = limits.clamp(seed);
        let h = 1e-6;
        let mut e = pose_error(&self.flange_pose(&q), target);
        for _ in 0..100 {
            if e.fixed_rows::<3>(0).norm() < POSE_TOLERANCE.0
                && e.fixed_rows::<3>(3).norm() < POSE_TOLERANCE.1 * ROTATION_WEIGHT_M
            {
                return Ok(q);
            }
            let mut j = Matrix6::zeros();
            for k in 0..6 {
                let (mut plus, mut minus) = (q, q);
                plus[k] += h;
                minus[k] -= h;
                let col = (pose_error(&self.flange_pose(&minus), target)
                    - pose_error(&self.flange_pose(&plus), target))
                    / (2.0 * h);
                j.set_column(k, &col);
            }
            let damped = j.transpose() * j + Matrix6::identity() * 1e-8;
            let Some(inv) = damped.try_inverse() else {
                break;
            };
            let dq = inv * (j.transpose() * e);
            // Halve the step until the error shrinks (a clamp at a limit can make the full
            // step worse).
            let mut scale = 1.0;
            let mut improved = false;
            while scale > 1e-3 {
                let step: Joints = std::array::from_fn(|i| (scale * dq[i]).clamp(-0.2, 0.2));
                let trial = limits.clamp(&joints_add(&q, &step));
                let te = pose_error(&self.flange_pose(&trial), target);
                if weighted(&te) < weighted(&e) {
                    (q, e, improved) = (trial, te, true);
                    break;
                }
                scale *= 0.5;
            }
            if !improved {
                break;
            }
        }
        Err(ArmError::Unreachable {
            position_error_m: e.fixed_rows::<3>(0).norm(),
            rotation_error_rad: e.fixed_rows::<3>(3).norm() / ROTATION_WEIGHT_M,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::joints_from_deg;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn a_pose_near_the_seed_is_reached_on_the_same_branch() {
        let arm = Arm::default();
        let limits = JointLimits::working_range();
        let q0 = joints_from_deg(&[-45.0, -135.0, -45.0, -90.0, 90.0, 135.0]);
        let start = arm.flange_pose(&q0);
        // 15° about a tilted axis and 30 mm closer to the base (the start pose is near the edge
        // of the UR3's reach).
        let turn = UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(Vector3::new(1.0, 0.5, 0.2)),
            15f64.to_radians(),
        );
        let target = Isometry3::from_parts(
            Translation3::from(start.translation.vector + Vector3::new(-0.02, 0.02, 0.01)),
            turn * start.rotation,
        );
        let q = arm.inverse_flange_pose(&target, &q0, &limits).unwrap();
        let at = arm.flange_pose(&q);
        assert!((at.translation.vector - target.translation.vector).norm() < 1e-6);
        assert!(at.rotation.angle_to(&target.rotation) < 1e-6);
        // Same branch: no joint swings far from where it started.
        for i in 0..6 {
            assert!(
                (q[i] - q0[i]).abs() < 0.6,
                "joint {i}: {} rad",
                q[i] - q0[i]
            );
        }
    }

    #[test]
    fn a_pose_out_of_reach_is_an_error_with_its_residual() {
        let arm = Arm::default();
        let q0 = joints_from_deg(&[-45.0, -135.0, -45.0, -90.0, 90.0, 135.0]);
        let target = Isometry3::translation(2.0, 0.0, 0.0);
        match arm.inverse_flange_pose(&target, &q0, &JointLimits::working_range()) {
            Err(ArmError::Unreachable {
                position_error_m, ..
            }) => assert!(position_error_m > 1.0, "{position_error_m}"),
            other => panic!("expected Unreachable, got {other:?}"),
        }
    }
}
