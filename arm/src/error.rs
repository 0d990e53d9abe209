//! The one error type of the arm crate.

use crate::Joint;

/// What can go wrong when building kinematic models or checking joint values.
///
/// Variants carry the numbers, so a caller can say which joint and by how much.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ArmError {
    /// A value that must be a finite number was NaN or infinite.
    #[error("{what} is not a finite number ({value})")]
    NotFinite {
        /// What the value is (e.g. "joint 3", "resolution").
        what: String,
        /// The offending value.
        value: f64,
    },
    /// A joint value outside its limits.
    #[error("{joint} at {value_deg:.4}° is outside its limits [{lower_deg:.4}°, {upper_deg:.4}°]")]
    OutOfLimits {
        /// The joint.
        joint: Joint,
        /// The value, in degrees.
        value_deg: f64,
        /// Lower limit, in degrees.
        lower_deg: f64,
        /// Upper limit, in degrees.
        upper_deg: f64,
    },
    /// A joint resolution outside [0.001°, 10°].
    #[error("resolution {step_deg}° is invalid: it must be a step from 0.001° to 10°")]
    InvalidResolution {
        /// The rejected step, in degrees.
        step_deg: f64,
    },
    /// A list of joint values of the wrong length.
    #[error("expected {required} joint values, got {actual}")]
    WrongCount {
        /// The count needed.
        required: usize,
        /// The count given.
        actual: usize,
    },
    /// An unknown robot model name.
    #[error("unknown robot model {0:?} (known: ur3, ur3e)")]
    UnknownModel(String),
    /// A pose the inverse kinematics could not reach from its seed.
    #[error("pose not reached: {:.3} mm and {:.4}° off", position_error_m * 1e3, rotation_error_rad.to_degrees())]
    Unreachable {
        /// Position residual (m).
        position_error_m: f64,
        /// Rotation residual (rad).
        rotation_error_rad: f64,
    },
    /// A tip target no configuration inside the joint limits reaches within the tolerance.
    #[error("tip target not reached: the best configuration is {:.3} mm off (tolerance {:.3} mm)", residual_m * 1e3, tolerance_m * 1e3)]
    TipUnreachable {
        /// The best task residual found (m).
        residual_m: f64,
        /// The largest residual that counts as reached (m).
        tolerance_m: f64,
    },
    /// A limit interval whose lower bound exceeds the upper one, or holds no grid point.
    #[error("{joint}: empty interval [{lower_deg}°, {upper_deg}°]")]
    EmptyInterval {
        /// The joint.
        joint: Joint,
        /// Lower limit, in degrees.
        lower_deg: f64,
        /// Upper limit, in degrees.
        upper_deg: f64,
    },
}
