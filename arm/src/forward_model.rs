//! The forward model FM(q, Δq) → Δp of SPEC.md: where the tip goes when the controller
//! executes q + Δq on its resolution grid. Not differentiable, and need not be: quantization
//! is inside it, as it is inside the real arm.

use nalgebra::Vector3;

use crate::{joints_add, Arm, Joints, Resolution};

/// Predicts the tip motion of a joint move. The learner's training data, its mental rollouts,
/// the daemon's blind mode and the mock's world all go through this one interface.
pub trait ForwardModel: Send + Sync {
    /// Tip motion Δp = tip(quantize(q + Δq)) − tip(q), base frame, metres.
    fn relative_motion(&self, q: &Joints, dq: &Joints) -> Vector3<f64>;

    /// The joint positions the controller would execute for the command q + Δq.
    fn executed(&self, q: &Joints, dq: &Joints) -> Joints;

    /// The resolution grid the model executes on.
    fn resolution(&self) -> Resolution;
}

/// The forward model built from a kinematic model and a resolution grid.
#[derive(Debug, Clone, Copy)]
pub struct KinematicForwardModel {
    arm: Arm,
    resolution: Resolution,
}

impl KinematicForwardModel {
    /// FM of `arm` executing on `resolution`.
    pub fn new(arm: Arm, resolution: Resolution) -> Self {
        KinematicForwardModel { arm, resolution }
    }

    /// The kinematic model.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }
}

impl ForwardModel for KinematicForwardModel {
    #[inline]
    fn relative_motion(&self, q: &Joints, dq: &Joints) -> Vector3<f64> {
        let executed = self.executed(q, dq);
        self.arm.tip_position(&executed) - self.arm.tip_position(q)
    }

    #[inline]
    fn executed(&self, q: &Joints, dq: &Joints) -> Joints {
        self.resolution.quantize(&joints_add(q, dq))
    }

    fn resolution(&self) -> Resolution {
        self.resolution
    }
}
