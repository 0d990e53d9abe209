//! Joint names and the joint-vector type.

use std::fmt;

/// Six joint angles in radians, base first (the order of the controller's `actual_q`).
pub type Joints = [f64; 6];

/// Number of joints of a UR arm.
pub const JOINT_COUNT: usize = 6;

/// One joint of a UR arm, named as PolyScope names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Joint {
    /// Joint 1.
    Base,
    /// Joint 2.
    Shoulder,
    /// Joint 3.
    Elbow,
    /// Joint 4.
    Wrist1,
    /// Joint 5.
    Wrist2,
    /// Joint 6.
    Wrist3,
}

impl Joint {
    /// All joints, base first.
    pub const ALL: [Joint; JOINT_COUNT] = [
        Joint::Base,
        Joint::Shoulder,
        Joint::Elbow,
        Joint::Wrist1,
        Joint::Wrist2,
        Joint::Wrist3,
    ];

    /// The joint at `index` (0 = base).
    ///
    /// # Panics
    /// When `index >= 6`; indices come from loops over [`JOINT_COUNT`], never from outside.
    pub fn from_index(index: usize) -> Joint {
        Joint::ALL[index]
    }

    /// Index into a [`Joints`] vector.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Lower-case name as PolyScope shows it.
    pub fn name(self) -> &'static str {
        match self {
            Joint::Base => "base",
            Joint::Shoulder => "shoulder",
            Joint::Elbow => "elbow",
            Joint::Wrist1 => "wrist 1",
            Joint::Wrist2 => "wrist 2",
            Joint::Wrist3 => "wrist 3",
        }
    }
}

impl fmt::Display for Joint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (joint {})", self.name(), self.index() + 1)
    }
}

/// Converts degrees to radians for a whole joint vector.
pub fn joints_from_deg(deg: &Joints) -> Joints {
    deg.map(f64::to_radians)
}

/// Converts radians to degrees for a whole joint vector.
pub fn joints_to_deg(rad: &Joints) -> Joints {
    rad.map(f64::to_degrees)
}

/// Element-wise sum `a + b`.
pub fn joints_add(a: &Joints, b: &Joints) -> Joints {
    std::array::from_fn(|i| a[i] + b[i])
}

/// Element-wise difference `a - b`.
pub fn joints_sub(a: &Joints, b: &Joints) -> Joints {
    std::array::from_fn(|i| a[i] - b[i])
}
