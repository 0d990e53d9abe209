//! The joint resolution grid: the controller executes joint positions that are multiples of
//! one step (1°, 0.1°, 0.01° or any positive step up to 10°).

use crate::{ArmError, JointLimits, Joints};

/// The default lever of the minimum displacement (m): wrist 2 to the tip of the default
/// 84.8 mm needle on a UR3 (d6 + 84.8 mm), which gives 2.91 / 0.29 / 0.03 mm.
pub const DEFAULT_LEVER_M: f64 = 0.1667;

/// A validated joint resolution step.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, serde::Serialize, serde::Deserialize)]
pub struct Resolution {
    step_rad: f64,
}

impl Resolution {
    /// The coarsest step accepted, in degrees (one model output step is at most 10°).
    pub const MAX_STEP_DEG: f64 = 10.0;
    /// The finest step accepted, in degrees: ten times finer than the paper's finest. A step
    /// of a subnormal number of degrees would make every joint angle an infinite number of
    /// steps.
    pub const MIN_STEP_DEG: f64 = 0.001;

    /// A step given in degrees; it must be finite and within [0.001°, 10°].
    pub fn from_deg(step_deg: f64) -> Result<Self, ArmError> {
        if !step_deg.is_finite() || !(Self::MIN_STEP_DEG..=Self::MAX_STEP_DEG).contains(&step_deg) {
            return Err(ArmError::InvalidResolution { step_deg });
        }
        Ok(Resolution {
            step_rad: step_deg.to_radians(),
        })
    }

    /// A step given in radians; the same rules as [`Resolution::from_deg`].
    pub fn from_rad(step_rad: f64) -> Result<Self, ArmError> {
        Resolution::from_deg(step_rad.to_degrees())
    }

    /// The step (rad).
    pub fn step_rad(&self) -> f64 {
        self.step_rad
    }

    /// The step (degrees).
    pub fn step_deg(&self) -> f64 {
        self.step_rad.to_degrees()
    }

    /// The nearest grid value to one angle.
    #[inline]
    pub fn quantize_angle(&self, angle: f64) -> f64 {
        (angle / self.step_rad).round() * self.step_rad
    }

    /// The nearest grid point to `q`, joint by joint. Idempotent: a grid point maps to itself.
    #[inline]
    pub fn quantize(&self, q: &Joints) -> Joints {
        q.map(|v| self.quantize_angle(v))
    }

    /// The nearest grid point to `q` that lies inside `limits`.
    ///
    /// A joint beyond a limit goes to the grid point nearest the limit on its inner side;
    /// limits always hold a grid point (they are at least 10° wide).
    pub fn quantize_within(&self, q: &Joints, limits: &JointLimits) -> Joints {
        std::array::from_fn(|i| {
            let (lo, hi) = (limits.lower()[i], limits.upper()[i]);
            let mut k = (q[i].clamp(lo, hi) / self.step_rad).round();
            if k * self.step_rad > hi {
                k -= 1.0;
            }
            if k * self.step_rad < lo {
                k += 1.0;
            }
            k * self.step_rad
        })
    }

    /// Whether every joint of `q` lies on the grid, within `tolerance_rad`.
    pub fn is_on_grid(&self, q: &Joints, tolerance_rad: f64) -> bool {
        q.iter()
            .all(|v| (v - self.quantize_angle(*v)).abs() <= tolerance_rad)
    }

    /// The end effector's smallest configuration-independent step: step × lever (m).
    pub fn min_displacement_m(&self, lever_m: f64) -> f64 {
        self.step_rad * lever_m
    }
}

impl std::fmt::Display for Resolution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}°", self.step_deg())
    }
}
