//! Joint limits: the working ranges of the paper's Table I and the hardware limits.

use crate::{ArmError, Joint, Joints};

/// Per-joint closed intervals, in radians.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointLimits {
    lower: Joints,
    upper: Joints,
}

/// The narrowest interval allowed: a limit set must hold a point of every resolution grid
/// (steps up to [`crate::Resolution::MAX_STEP_DEG`]).
pub const MIN_INTERVAL_DEG: f64 = 10.0;

impl JointLimits {
    /// Limits from per-joint lower and upper bounds (rad).
    ///
    /// Each interval must be finite and at least [`MIN_INTERVAL_DEG`] wide, so that
    /// quantization inside it always has a grid point to pick.
    pub fn new(lower: Joints, upper: Joints) -> Result<Self, ArmError> {
        for joint in Joint::ALL {
            let (lo, hi) = (lower[joint.index()], upper[joint.index()]);
            if !lo.is_finite() || !hi.is_finite() {
                return Err(ArmError::NotFinite {
                    what: format!("limit of {joint}"),
                    value: if lo.is_finite() { hi } else { lo },
                });
            }
            if hi - lo < MIN_INTERVAL_DEG.to_radians() - 1e-12 {
                return Err(ArmError::EmptyInterval {
                    joint,
                    lower_deg: lo.to_degrees(),
                    upper_deg: hi.to_degrees(),
                });
            }
        }
        Ok(JointLimits { lower, upper })
    }

    /// Limits given in degrees.
    pub fn from_deg(lower: Joints, upper: Joints) -> Result<Self, ArmError> {
        JointLimits::new(lower.map(f64::to_radians), upper.map(f64::to_radians))
    }

    /// The working ranges of the paper's Table I: base [−90, 0]°, shoulder [−180, −90]°,
    /// elbow [−90, 0]°, wrist 1 [−135, −45]°, wrist 2 [45, 135]°, wrist 3 [90, 180]°.
    /// Training data and reach targets live here.
    pub fn working_range() -> Self {
        JointLimits::from_deg(
            [-90.0, -180.0, -90.0, -135.0, 45.0, 90.0],
            [0.0, -90.0, 0.0, -45.0, 135.0, 180.0],
        )
        .expect("Table I is a valid limit set")
    }

    /// The hardware limits of a UR3/UR3e: ±360° on every joint, as the controller enforces.
    pub fn hardware() -> Self {
        JointLimits::from_deg([-360.0; 6], [360.0; 6]).expect("±360° is a valid limit set")
    }

    /// Lower bounds (rad).
    pub fn lower(&self) -> &Joints {
        &self.lower
    }

    /// Upper bounds (rad).
    pub fn upper(&self) -> &Joints {
        &self.upper
    }

    /// Whether every joint of `q` is inside its interval.
    pub fn contains(&self, q: &Joints) -> bool {
        self.check(q).is_ok()
    }

    /// The first joint of `q` outside its interval (or not finite), as an error naming it.
    pub fn check(&self, q: &Joints) -> Result<(), ArmError> {
        for joint in Joint::ALL {
            let i = joint.index();
            let v = q[i];
            if !v.is_finite() {
                return Err(ArmError::NotFinite {
                    what: joint.to_string(),
                    value: v,
                });
            }
            if v < self.lower[i] || v > self.upper[i] {
                return Err(ArmError::OutOfLimits {
                    joint,
                    value_deg: v.to_degrees(),
                    lower_deg: self.lower[i].to_degrees(),
                    upper_deg: self.upper[i].to_degrees(),
                });
            }
        }
        Ok(())
    }

    /// `q` with every joint clamped into its interval.
    pub fn clamp(&self, q: &Joints) -> Joints {
        std::array::from_fn(|i| q[i].clamp(self.lower[i], self.upper[i]))
    }

    /// The part of these limits that one move of at most `max_step_rad` per joint reaches
    /// from `q`: what a safety gate with that step limit lets through. `None` when that part
    /// is narrower than [`MIN_INTERVAL_DEG`] on a joint (a step limit under 5°, or `q` far
    /// outside), where the limits alone have to do.
    pub fn within_step_of(&self, q: &Joints, max_step_rad: f64) -> Option<JointLimits> {
        // Grid points exactly one limit step away must stay inside despite rounding.
        const EDGE_RAD: f64 = 1e-9;
        let lower: Joints =
            std::array::from_fn(|i| self.lower[i].max(q[i] - max_step_rad - EDGE_RAD));
        let upper: Joints =
            std::array::from_fn(|i| self.upper[i].min(q[i] + max_step_rad + EDGE_RAD));
        JointLimits::new(lower, upper).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{joints_from_deg, Resolution};

    #[test]
    fn the_reach_of_one_gated_move_keeps_the_grid_points_a_limit_step_away() {
        let working = JointLimits::working_range();
        let resolution = Resolution::from_deg(1.0).unwrap();
        // Wrist 2 one degree inside its 135° limit.
        let q = resolution.quantize(&joints_from_deg(&[
            -45.0, -135.0, -45.0, -90.0, 134.0, 135.0,
        ]));
        let step = 10f64.to_radians();
        let within = working
            .within_step_of(&q, step)
            .expect("10° steps leave 10° or more");
        let mut far = q;
        far[0] += step;
        assert!(within.contains(&resolution.quantize(&far)));
        far[0] += resolution.step_rad();
        assert!(!within.contains(&resolution.quantize(&far)));
        // Wrist 2 stops at the working range, not at q + 10°.
        let mut up = q;
        up[4] += 1.5f64.to_radians();
        assert!(!within.contains(&up));
        up[4] -= 1f64.to_radians();
        assert!(within.contains(&up));
        // A 2° step limit leaves too narrow a box: the limits alone have to do.
        assert_eq!(working.within_step_of(&q, 2f64.to_radians()), None);
    }
}
