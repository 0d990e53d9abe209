//! Position inverse kinematics of the reach (to move to hp-arm).

use hp_arm::{joints_add, Arm, JointLimits, Joints, Vector3};
use nalgebra::Matrix3;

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
