//! The tool on the flange: a rigid transform from the flange frame to the tool tip.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Length of hpreach's default axial needle (m). With it, wrist 2 has a constant lever of
/// d6 + 84.8 mm = 166.7 mm on a UR3, which gives the paper's 2.91 mm per degree.
pub const DEFAULT_NEEDLE_LENGTH_M: f64 = 0.0848;

/// A rigid tool: the tip pose in the flange frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tool {
    /// Flange → tip transform.
    pub flange_to_tip: Isometry3<f64>,
}

impl Tool {
    /// No tool: the tip is the flange centre.
    pub fn flange() -> Self {
        Tool {
            flange_to_tip: Isometry3::identity(),
        }
    }

    /// An axial needle of `length_m` along the flange z axis.
    pub fn needle(length_m: f64) -> Self {
        Tool {
            flange_to_tip: Isometry3::from_parts(
                Translation3::new(0.0, 0.0, length_m),
                UnitQuaternion::identity(),
            ),
        }
    }

    /// The tip offset in the flange frame (m).
    pub fn tip_offset(&self) -> Vector3<f64> {
        self.flange_to_tip.translation.vector
    }
}

impl Default for Tool {
    /// The default 84.8 mm axial needle.
    fn default() -> Self {
        Tool::needle(DEFAULT_NEEDLE_LENGTH_M)
    }
}
