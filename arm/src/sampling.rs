//! Sampling for the paper's data: configurations in the working ranges, joint moves in
//! [−k°, k°], and the relative positions they produce.

use nalgebra::Vector3;
use rand::Rng;

use crate::{ForwardModel, JointLimits, Joints};

/// One embodied sample: from q, the move Δq gave the tip motion Δp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelativeSample {
    /// Start configuration (rad).
    pub q: Joints,
    /// Commanded joint move (rad).
    pub dq: Joints,
    /// Tip motion in the base frame (m).
    pub dp: Vector3<f64>,
}

/// A configuration drawn uniformly inside `limits`.
pub fn sample_configuration<R: Rng + ?Sized>(rng: &mut R, limits: &JointLimits) -> Joints {
    std::array::from_fn(|i| rng.gen_range(limits.lower()[i]..=limits.upper()[i]))
}

/// A joint move drawn uniformly in [−max, max] on every joint (rad).
pub fn sample_delta<R: Rng + ?Sized>(rng: &mut R, max_rad: f64) -> Joints {
    std::array::from_fn(|_| rng.gen_range(-max_rad..=max_rad))
}

/// A full sample: q in `limits`, Δq in ±`max_delta_rad`, Δp from the forward model.
pub fn sample_relative<R: Rng + ?Sized, F: ForwardModel + ?Sized>(
    rng: &mut R,
    fm: &F,
    limits: &JointLimits,
    max_delta_rad: f64,
) -> RelativeSample {
    let q = sample_configuration(rng, limits);
    let dq = sample_delta(rng, max_delta_rad);
    RelativeSample {
        q,
        dq,
        dp: fm.relative_motion(&q, &dq),
    }
}

/// The largest ‖Δp‖ over `samples` draws: the paper's Table II, the farthest a target can be
/// for one step of at most `max_delta_rad` per joint.
pub fn max_relative_distance<R: Rng + ?Sized, F: ForwardModel + ?Sized>(
    rng: &mut R,
    fm: &F,
    limits: &JointLimits,
    max_delta_rad: f64,
    samples: usize,
) -> f64 {
    (0..samples)
        .map(|_| sample_relative(rng, fm, limits, max_delta_rad).dp.norm())
        .fold(0.0, f64::max)
}
