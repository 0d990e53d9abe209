//! UR3 / UR3e kinematics for hpreach: everything that knows the arm's geometry.
//!
//! # Layout
//! - [`DhParams`], [`RobotModel`]: nominal DH tables, a controller's calibration
//!   (KINEMATICS_INFO) and seeded calibration errors (the mock's "true" arm).
//! - [`Arm`], [`Tool`]: forward kinematics of flange and tip, the position Jacobian, and
//!   the inverse kinematics of a flange pose near a seed.
//! - [`TipTarget`], [`Arm::inverse_tip`], [`Arm::descend_tip`], [`Arm::centre_tip`]: the
//!   inverse kinematics of the tip's position (and optionally the needle's axis), the one
//!   the reach, the lattice search and the test doubles share.
//! - [`JointLimits`]: the working ranges of the paper's Table I and the hardware limits.
//! - [`Resolution`]: the joint grid the controller executes on, and the minimum displacement.
//! - [`ForwardModel`], [`KinematicForwardModel`]: FM(q, Δq) → Δp with quantization inside.
//! - [`sample_relative`] and friends: the paper's training and test data.
//!
//! Units are SI: radians and metres. Everything here is a pure function of its inputs.
//!
//! # Example
//! ```
//! use hp_arm::{Arm, Resolution, DEFAULT_LEVER_M};
//!
//! let arm = Arm::default(); // nominal UR3, 84.8 mm needle
//! let tip = arm.tip_position(&[0.0; 6]);
//! assert!((tip.x + 0.45690).abs() < 1e-9);
//! let one_degree = Resolution::from_deg(1.0).unwrap();
//! assert!((one_degree.min_displacement_m(DEFAULT_LEVER_M) - 0.00291).abs() < 1e-5);
//! ```
#![deny(missing_docs)]

mod dh;
mod error;
mod forward_model;
mod inverse;
mod joint;
mod kinematics;
mod limits;
mod position_ik;
mod profile;
mod resolution;
mod sampling;
mod tool;

pub use dh::{DhParams, RobotModel};
pub use error::ArmError;
pub use forward_model::{ForwardModel, KinematicForwardModel};
pub use inverse::POSE_TOLERANCE;
pub use joint::{
    joints_add, joints_from_deg, joints_sub, joints_to_deg, Joint, Joints, JOINT_COUNT,
};
pub use kinematics::Arm;
pub use limits::{JointLimits, MIN_INTERVAL_DEG};
pub use position_ik::{DescentSettings, TipSolution, TipTarget, REACHABLE_TOLERANCE_M};
pub use profile::{movej_min_s, rest_to_rest_s};
pub use resolution::{Resolution, DEFAULT_LEVER_M};
pub use sampling::{
    max_relative_distance, sample_configuration, sample_delta, sample_relative, RelativeSample,
};
pub use tool::{Tool, DEFAULT_NEEDLE_LENGTH_M};

/// The nalgebra types of the public API, so callers never mix nalgebra versions.
pub use nalgebra::{Isometry3, Matrix3x6, Matrix6, Unit, UnitQuaternion, Vector3};
