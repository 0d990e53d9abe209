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
}
