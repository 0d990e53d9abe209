//! Inverse kinematics of the tool tip's position, and optionally of the needle's axis.
//!
//! Reaching asks only where the tip is: three equations for six joints. A damped
//! least-squares descent from a seed ([`Arm::descend_tip`]) stays on the seed's branch and
//! leaves three joints free, the self-motion manifold; a search from several seeds
//! ([`Arm::inverse_tip`]) says whether the working ranges hold the target at all. The free
//! joints serve twice: [`Arm::centre_tip`] draws them toward the middle of the working
//! ranges, and the lattice search walks them ([`Arm::position_null_space`]). A target may
//! also fix the needle's axis ([`TipTarget::pointing`], e.g. straight down): two more
//! equations, one joint left free.
//!
//! The Jacobian is analytic ([`Arm::position_jacobian`]); the damping λ is added to the
//! diagonal of J Jᵀ, so a step stays finite near a singularity.
//!
//! # Example
//! ```
//! use hp_arm::{Arm, JointLimits, TipTarget, Unit, Vector3};
//!
//! let arm = Arm::default();
//! let limits = JointLimits::working_range();
//! let seed = [-0.3, -1.8, -0.6, -2.0, 1.1, 2.1]; // the needle tilted 30° off vertical
//! let down = TipTarget::at(Vector3::new(0.25, -0.3, 0.15)).pointing(-Vector3::z_axis());
//! let found = arm.inverse_tip(&down, &[seed], &limits)?;
//! assert!(found.residual_m < 1e-6 && limits.contains(&found.q));
//! assert!(arm.tip_axis(&found.q).z < -0.999_999);
//! # Ok::<(), hp_arm::ArmError>(())
//! ```

use nalgebra::{Matrix6, SMatrix, SVector, Unit, UnitQuaternion, Vector3, Vector6};

use crate::inverse::ROTATION_WEIGHT_M;
use crate::{joints_add, Arm, ArmError, JointLimits, Joints};

/// The largest tip residual a target may have to count as reachable (m): far below a
/// joint step's 2.91 mm at 1°, far above what the descent leaves on a reachable target.
pub const REACHABLE_TOLERANCE_M: f64 = 0.5e-3;

/// Where the tip should be, and optionally which way the needle should point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipTarget {
    /// Tip position in the base frame (m).
    pub position: Vector3<f64>,
    /// The direction of [`Arm::tip_axis`] asked for, base frame; `None` leaves it free.
    pub axis: Option<Unit<Vector3<f64>>>,
}

impl TipTarget {
    /// The tip at `position` (m), the needle free.
    pub fn at(position: Vector3<f64>) -> Self {
        TipTarget {
            position,
            axis: None,
        }
    }

    /// The same target with the needle pointing along `axis`. Its error weighs like the
    /// position's at 0.3 m per radian (the scale of a UR3's reach), as in
    /// [`Arm::inverse_flange_pose`].
    pub fn pointing(self, axis: Unit<Vector3<f64>>) -> Self {
        TipTarget {
            axis: Some(axis),
            ..self
        }
    }
}

impl From<Vector3<f64>> for TipTarget {
    fn from(position: Vector3<f64>) -> Self {
        TipTarget::at(position)
    }
}

/// The knobs of one damped least-squares descent ([`Arm::descend_tip`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DescentSettings {
    /// Most steps taken.
    pub iterations: usize,
    /// λ added to the diagonal of J Jᵀ (m²).
    pub damping: f64,
    /// Largest move of any joint in one step (rad, ≥ 0; `f64::INFINITY` for no cap). A cap
    /// keeps a far seed from jumping branches on a linearisation that no longer holds.
    pub max_step_rad: f64,
    /// The descent stops once the task error is below this (m).
    pub tolerance_m: f64,
}

impl DescentSettings {
    /// The reach's descent: 200 steps of at most 0.2 rad, λ = 1e-4, down to 0.1 µm.
    pub const REACH: DescentSettings = DescentSettings {
        iterations: 200,
        damping: 1e-4,
        max_step_rad: 0.2,
        tolerance_m: 1e-7,
    };
}

impl Default for DescentSettings {
    /// [`DescentSettings::REACH`].
    fn default() -> Self {
        DescentSettings::REACH
    }
}

/// The best configuration a search found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipSolution {
    /// The joints (rad), inside the search's limits.
    pub q: Joints,
    /// Its task residual ([`Arm::tip_residual`], m).
    pub residual_m: f64,
}

/// The task error at one configuration.
struct TaskError {
    /// target − tip (m).
    position: Vector3<f64>,
    /// With an axis: the rotation vector from the needle's axis to the asked one, times
    /// [`ROTATION_WEIGHT_M`] (m), and the needle's axis.
    axis: Option<(Vector3<f64>, Vector3<f64>)>,
}

impl TaskError {
    fn norm(&self) -> f64 {
        match &self.axis {
            None => self.position.norm(),
            Some((r, _)) => (self.position.norm_squared() + r.norm_squared()).sqrt(),
        }
    }

    fn stacked(&self, r: &Vector3<f64>) -> Vector6<f64> {
        let p = &self.position;
        Vector6::new(p.x, p.y, p.z, r.x, r.y, r.z)
    }
}

/// The rotation vector that turns `from` onto `to` (rad).
fn rotation_between(from: &Vector3<f64>, to: &Vector3<f64>) -> Vector3<f64> {
    match UnitQuaternion::rotation_between(from, to) {
        Some(r) => r.scaled_axis(),
        // Opposite: half a turn about any axis across `from`.
        None => {
            let across = if from.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            from.cross(&across).normalize() * std::f64::consts::PI
        }
    }
}

/// Jᵀ (J Jᵀ + λI)⁻¹ e: the damped least-squares joint step for the task error `e`.
fn damped_step<const R: usize>(
    j: &SMatrix<f64, R, 6>,
    e: &SVector<f64, R>,
    damping: f64,
) -> Option<Vector6<f64>> {
    let jjt = j * j.transpose() + SMatrix::<f64, R, R>::identity() * damping;
    let inv = jjt.try_inverse()?;
    Some(j.transpose() * (inv * e))
}

/// J⁺e and the null-space projector I − J⁺J, with J⁺ = Jᵀ (J Jᵀ + λI)⁻¹.
fn damped_pinv<const R: usize>(
    j: &SMatrix<f64, R, 6>,
    e: &SVector<f64, R>,
    damping: f64,
) -> Option<(Vector6<f64>, Matrix6<f64>)> {
    let jjt = j * j.transpose() + SMatrix::<f64, R, R>::identity() * damping;
    let inv = jjt.try_inverse()?;
    let pinv = j.transpose() * inv;
    Some((pinv * e, Matrix6::identity() - pinv * j))
}

/// The middle of every interval of `limits`.
fn middle(limits: &JointLimits) -> Joints {
    std::array::from_fn(|i| 0.5 * (limits.lower()[i] + limits.upper()[i]))
}

/// Centring: most steps, λ, largest null-space step (rad), and the end condition (the
/// null-space step below this, rad, with the tip within 1e-7 m).
const CENTRE_ITERATIONS: usize = 300;
const CENTRE_DAMPING: f64 = 1e-6;
const CENTRE_MAX_STEP_RAD: f64 = 0.01;
const CENTRE_SETTLED_RAD: f64 = 1e-5;

impl Arm {
    fn task_error(&self, target: &TipTarget, q: &Joints) -> TaskError {
        TaskError {
            position: target.position - self.tip_position(q),
            axis: target.axis.map(|want| {
                let at = self.tip_axis(q);
                (rotation_between(&at, &want) * ROTATION_WEIGHT_M, at)
            }),
        }
    }

    /// The task Jacobian with an axis: position rows, then the weighted rotation rates
    /// across the needle's axis `at` (a turn about the needle itself does not count).
    fn jacobian_with_axis(&self, q: &Joints, at: &Vector3<f64>) -> Matrix6<f64> {
        let across = nalgebra::Matrix3::identity() - at * at.transpose();
        let turn = across * self.joint_axes(q) * ROTATION_WEIGHT_M;
        let mut j = Matrix6::zeros();
        j.fixed_rows_mut::<3>(0)
            .copy_from(&self.position_jacobian(q));
        j.fixed_rows_mut::<3>(3).copy_from(&turn);
        j
    }

    fn task_step(&self, q: &Joints, e: &TaskError, damping: f64) -> Option<Vector6<f64>> {
        match &e.axis {
            None => damped_step(&self.position_jacobian(q), &e.position, damping),
            Some((r, at)) => damped_step(&self.jacobian_with_axis(q, at), &e.stacked(r), damping),
        }
    }

    fn task_pinv(
        &self,
        q: &Joints,
        e: &TaskError,
        damping: f64,
    ) -> Option<(Vector6<f64>, Matrix6<f64>)> {
        match &e.axis {
            None => damped_pinv(&self.position_jacobian(q), &e.position, damping),
            Some((r, at)) => damped_pinv(&self.jacobian_with_axis(q, at), &e.stacked(r), damping),
        }
    }

    /// How far `q` is from `target` (m): ‖target − tip‖, and with an axis the angle between
    /// the needle and the asked direction at 0.3 m per radian, in quadrature.
    pub fn tip_residual(&self, target: &TipTarget, q: &Joints) -> f64 {
        self.task_error(target, q).norm()
    }

    /// The damped least-squares joint move that carries the tip by `dp` (m, base frame) to
    /// first order: Jᵀ (J Jᵀ + λI)⁻¹ dp. `None` when J Jᵀ + λI cannot be inverted.
    pub fn position_step(&self, q: &Joints, dp: &Vector3<f64>, damping: f64) -> Option<Joints> {
        let dq = damped_step(&self.position_jacobian(q), dp, damping)?;
        Some(std::array::from_fn(|i| dq[i]))
    }

    /// The projector onto the joint motions that leave the tip where it is (to first order):
    /// I − J⁺J with the damped pseudo-inverse J⁺ = Jᵀ (J Jᵀ + λI)⁻¹. Its range is the
    /// self-motion manifold's tangent, three-dimensional away from singularities.
    pub fn position_null_space(&self, q: &Joints, damping: f64) -> Option<Matrix6<f64>> {
        damped_pinv(&self.position_jacobian(q), &Vector3::zeros(), damping).map(|(_, null)| null)
    }

    /// Damped least-squares steps from `seed` (clamped into `limits`) toward `target`,
    /// every step clamped into `limits`: the branch of the seed, wherever the descent stops
    /// (see [`Arm::tip_residual`] for how far that is).
    pub fn descend_tip(
        &self,
        target: &TipTarget,
        seed: &Joints,
        limits: &JointLimits,
        settings: &DescentSettings,
    ) -> Joints {
        // A negative or NaN cap would panic in `clamp`: it stops every joint instead.
        let cap = if settings.max_step_rad >= 0.0 {
            settings.max_step_rad
        } else {
            0.0
        };
        let mut q = limits.clamp(seed);
        for _ in 0..settings.iterations {
            let e = self.task_error(target, &q);
            if e.norm() < settings.tolerance_m {
                break;
            }
            let Some(dq) = self.task_step(&q, &e, settings.damping) else {
                break;
            };
            let step: Joints = std::array::from_fn(|i| dq[i].clamp(-cap, cap));
            q = limits.clamp(&joints_add(&q, &step));
        }
        q
    }

    /// The configuration inside `limits` nearest `target`, descending
    /// ([`DescentSettings::REACH`]) from every seed and from the middle of the limits.
    ///
    /// Fails with [`ArmError::TipUnreachable`] (the best residual) when even the best is
    /// farther than [`REACHABLE_TOLERANCE_M`]: out of reach, or only outside the limits.
    pub fn inverse_tip(
        &self,
        target: &TipTarget,
        seeds: &[Joints],
        limits: &JointLimits,
    ) -> Result<TipSolution, ArmError> {
        let mid = middle(limits);
        let mut best: Option<TipSolution> = None;
        for seed in seeds.iter().chain(std::iter::once(&mid)) {
            let q = self.descend_tip(target, seed, limits, &DescentSettings::REACH);
            let residual_m = self.tip_residual(target, &q);
            if best.is_none_or(|b| residual_m < b.residual_m) {
                best = Some(TipSolution { q, residual_m });
            }
        }
        match best {
            Some(b) if b.residual_m <= REACHABLE_TOLERANCE_M => Ok(b),
            b => Err(ArmError::TipUnreachable {
                residual_m: b.map_or(f64::INFINITY, |b| b.residual_m),
                tolerance_m: REACHABLE_TOLERANCE_M,
            }),
        }
    }

    /// The same target with the free joints drawn toward the middle of `limits`, through the
    /// null space of the task Jacobian, from `q` (on its branch). Position-only IK leaves
    /// three joints free, and a descent can stop with one at its range limit (wrist 2 at
    /// 135°): there the fine loop's moves are cut by the limit, and the camera on the flange
    /// sees the target's face at a grazing angle.
    ///
    /// Fails with [`ArmError::TipUnreachable`] when the target cannot be held within
    /// [`REACHABLE_TOLERANCE_M`] on the way.
    pub fn centre_tip(
        &self,
        target: &TipTarget,
        q: &Joints,
        limits: &JointLimits,
    ) -> Result<Joints, ArmError> {
        let unreachable = |residual_m| ArmError::TipUnreachable {
            residual_m,
            tolerance_m: REACHABLE_TOLERANCE_M,
        };
        let mid = middle(limits);
        let half: Joints = std::array::from_fn(|i| 0.5 * (limits.upper()[i] - limits.lower()[i]));
        let mut q = *q;
        for _ in 0..CENTRE_ITERATIONS {
            let e = self.task_error(target, &q);
            let Some((toward, null)) = self.task_pinv(&q, &e, CENTRE_DAMPING) else {
                return Err(unreachable(e.norm()));
            };
            // Down the gradient of Σ ((q − mid) / half)², at most CENTRE_MAX_STEP_RAD a step.
            let pull = Vector6::from_fn(|i, _| -(q[i] - mid[i]) / (half[i] * half[i]));
            let mut step = null * pull;
            let largest = step.amax();
            if largest > CENTRE_MAX_STEP_RAD {
                step *= CENTRE_MAX_STEP_RAD / largest;
            }
            if largest < CENTRE_SETTLED_RAD && e.norm() < DescentSettings::REACH.tolerance_m {
                break;
            }
            let dq = toward + step;
            q = limits.clamp(&joints_add(&q, &std::array::from_fn(|i| dq[i])));
        }
        // Settle on this branch (no other seeds).
        let q = self.descend_tip(target, &q, limits, &DescentSettings::REACH);
        let residual_m = self.tip_residual(target, &q);
        if residual_m <= REACHABLE_TOLERANCE_M {
            Ok(q)
        } else {
            Err(unreachable(residual_m))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{joints_from_deg, sample_configuration};
    use rand::SeedableRng;

    fn working() -> JointLimits {
        JointLimits::working_range()
    }

    /// A home pose inside the working ranges, as the daemon's default.
    fn home() -> Joints {
        joints_from_deg(&[-45.0, -120.0, -60.0, -90.0, 90.0, 135.0])
    }

    #[test]
    fn targets_inside_the_working_ranges_are_reached_from_a_far_seed() {
        let arm = Arm::default();
        let limits = working();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for k in 0..40 {
            let q_true = sample_configuration(&mut rng, &limits);
            let target = TipTarget::at(arm.tip_position(&q_true));
            let found = arm
                .inverse_tip(&target, &[home()], &limits)
                .unwrap_or_else(|e| panic!("target {k}: {e}"));
            assert!(limits.contains(&found.q), "target {k}");
            assert!(found.residual_m < 1e-6, "target {k}: {}", found.residual_m);
            assert!(
                (arm.tip_position(&found.q) - target.position).norm() - found.residual_m < 1e-15
            );
        }
    }

    #[test]
    fn a_descent_stays_inside_its_limits_and_steps_at_most_its_cap() {
        let arm = Arm::default();
        let limits = working();
        // Base at +30°, outside its [−90°, 0°] working range: the descent stops at the limit.
        let outside = joints_from_deg(&[30.0, -120.0, -60.0, -90.0, 90.0, 135.0]);
        let target = TipTarget::at(arm.tip_position(&outside));
        let q = arm.descend_tip(&target, &home(), &limits, &DescentSettings::REACH);
        assert!(limits.contains(&q));
        assert!(arm.tip_residual(&target, &q) > 0.05);
        // One step of a 0.01 rad cap moves no joint farther.
        let one = DescentSettings {
            iterations: 1,
            max_step_rad: 0.01,
            ..DescentSettings::REACH
        };
        let q1 = arm.descend_tip(&target, &home(), &limits, &one);
        let largest = (0..6)
            .map(|i| (q1[i] - home()[i]).abs())
            .fold(0.0, f64::max);
        assert!(largest > 0.0099 && largest <= 0.01 + 1e-15, "{largest}");
    }

    #[test]
    fn an_unreachable_target_is_an_error_with_the_best_residual_and_the_tolerance() {
        let arm = Arm::default();
        let far = TipTarget::at(Vector3::new(2.0, 0.0, 0.0));
        match arm.inverse_tip(&far, &[home()], &working()) {
            Err(ArmError::TipUnreachable {
                residual_m,
                tolerance_m,
            }) => {
                assert!(residual_m > 1.0, "{residual_m}");
                assert_eq!(tolerance_m, REACHABLE_TOLERANCE_M);
            }
            other => panic!("expected TipUnreachable, got {other:?}"),
        }
        // Reachable by the arm, but only with the base outside its working range.
        let outside = joints_from_deg(&[60.0, -120.0, -60.0, -90.0, 90.0, 135.0]);
        let behind = TipTarget::at(arm.tip_position(&outside));
        assert!(matches!(
            arm.inverse_tip(&behind, &[home()], &working()),
            Err(ArmError::TipUnreachable { residual_m, .. }) if residual_m > REACHABLE_TOLERANCE_M
        ));
        assert!(arm
            .inverse_tip(&behind, &[home()], &JointLimits::hardware())
            .is_ok());
    }

    #[test]
    fn the_needle_can_be_held_pointing_down() {
        let arm = Arm::default();
        let limits = working();
        let down = -Vector3::z_axis();
        // A seed with the needle tilted 30° off vertical.
        let tilted = joints_from_deg(&[-20.0, -100.0, -30.0, -120.0, 60.0, 120.0]);
        assert!(arm.tip_axis(&tilted).angle(&down) > 0.4);
        // Tips of configurations with the needle down (shoulder + elbow + wrist 1 = −270°,
        // wrist 2 at 90°).
        for (k, q_down) in [
            [-30.0, -110.0, -70.0, -90.0, 90.0, 150.0],
            [-60.0, -140.0, -40.0, -90.0, 90.0, 100.0],
            [-10.0, -100.0, -50.0, -120.0, 90.0, 170.0],
        ]
        .into_iter()
        .enumerate()
        {
            let p = arm.tip_position(&joints_from_deg(&q_down));
            let target = TipTarget::at(p).pointing(down);
            let found = arm
                .inverse_tip(&target, &[tilted], &limits)
                .unwrap_or_else(|e| panic!("target {k}: {e}"));
            assert!(limits.contains(&found.q));
            assert!((arm.tip_position(&found.q) - p).norm() < 1e-6, "target {k}");
            let angle = arm.tip_axis(&found.q).angle(&down);
            assert!(angle < 1e-6, "target {k}: {angle} rad off");
        }
    }

    #[test]
    fn centring_keeps_the_tip_and_moves_a_joint_off_its_limit() {
        let arm = Arm::default();
        // Wrist 2 at its 135° limit.
        let q = joints_from_deg(&[-61.0, -113.0, -45.0, -89.0, 135.0, 135.0]);
        let target = TipTarget::at(arm.tip_position(&q));
        let c = arm.centre_tip(&target, &q, &working()).expect("centred");
        assert!((arm.tip_position(&c) - target.position).norm() < 1e-6);
        assert!(working().contains(&c));
        let w2 = c[4].to_degrees();
        assert!(w2 < 130.0, "wrist 2 still at {w2}°");
        // No flip to another branch: every joint stays within 45° of where it was.
        for i in 0..6 {
            assert!((c[i] - q[i]).abs() < 45f64.to_radians(), "joint {i}");
        }
    }

    #[test]
    fn centring_with_the_needle_down_keeps_the_axis() {
        let arm = Arm::default();
        let limits = working();
        let down = -Vector3::z_axis();
        let target = TipTarget::at(Vector3::new(0.25, -0.36, 0.20)).pointing(down);
        let q = arm.inverse_tip(&target, &[home()], &limits).unwrap().q;
        let c = arm.centre_tip(&target, &q, &limits).expect("centred");
        assert!(limits.contains(&c));
        assert!((arm.tip_position(&c) - target.position).norm() < 1e-6);
        assert!(arm.tip_axis(&c).angle(&down) < 1e-6);
        // Nearer the middle of the ranges than before, by the same measure it descends.
        let mid = middle(&limits);
        let spread = |q: &Joints| -> f64 {
            (0..6)
                .map(|i| ((q[i] - mid[i]) / (limits.upper()[i] - limits.lower()[i])).powi(2))
                .sum()
        };
        assert!(
            spread(&c) <= spread(&q) + 1e-12,
            "{} vs {}",
            spread(&c),
            spread(&q)
        );
    }

    #[test]
    fn a_step_carries_the_tip_by_dp_and_the_null_space_keeps_it() {
        let arm = Arm::default();
        let q = home();
        let dp = Vector3::new(1e-4, -2e-4, 0.5e-4);
        let dq = arm.position_step(&q, &dp, 1e-10).unwrap();
        let moved = arm.tip_position(&joints_add(&q, &dq)) - arm.tip_position(&q);
        assert!((moved - dp).norm() < 1e-7, "{}", (moved - dp).norm());
        let null = arm.position_null_space(&q, 1e-10).unwrap();
        let j = arm.position_jacobian(&q);
        assert!((j * null).amax() < 1e-8);
        // Three directions of self-motion, not fewer.
        let rank = null
            .svd(false, false)
            .singular_values
            .iter()
            .filter(|s| **s > 0.5)
            .count();
        assert_eq!(rank, 3);
    }
}
