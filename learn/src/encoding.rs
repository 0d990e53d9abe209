//! The model's input and output spaces (SPEC.md, "Resolving the paper's open points"):
//! input = [q normalised to the working ranges to [−1, 1], Δp / 0.1 m], output
//! Δq = u · 10° with u = 2σ(z) − 1.

use hp_arm::{JointLimits, Joints, Vector3};

/// Width of the input vector: six joints and three position components.
pub const INPUT_WIDTH: usize = 9;
/// Width of the output vector: one move per joint.
pub const OUTPUT_WIDTH: usize = 6;
/// The network of the paper's Table III: 9 → 1024 → 512 → 256 → 128 → 6.
pub const ARCHITECTURE: [usize; 6] = [INPUT_WIDTH, 1024, 512, 256, 128, OUTPUT_WIDTH];
/// The largest move per joint one output can ask for: 10° (Table II's range).
pub const DQ_MAX_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;
/// Scale of the relative-position input: about the largest one 10° step produces.
pub const DP_SCALE_M: f64 = 0.1;

/// How states, relative positions and moves map to the network's numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalisation {
    /// Joint value mapped to −1 (rad).
    pub q_lower: Joints,
    /// Joint value mapped to +1 (rad).
    pub q_upper: Joints,
    /// Δp is divided by this (m).
    pub dp_scale_m: f64,
    /// u = ±1 means ± this move (rad).
    pub dq_max_rad: f64,
}

impl Default for Normalisation {
    /// The working ranges of Table I, 0.1 m and 10°.
    fn default() -> Self {
        let wr = JointLimits::working_range();
        Normalisation {
            q_lower: *wr.lower(),
            q_upper: *wr.upper(),
            dp_scale_m: DP_SCALE_M,
            dq_max_rad: DQ_MAX_RAD,
        }
    }
}

impl Normalisation {
    /// Writes the 9 network inputs for state `q` and relative position `dp` into `out`.
    #[inline]
    pub fn encode_input(&self, q: &Joints, dp: &Vector3<f64>, out: &mut [f32]) {
        for i in 0..6 {
            let (lo, hi) = (self.q_lower[i], self.q_upper[i]);
            out[i] = (2.0 * (q[i] - lo) / (hi - lo) - 1.0) as f32;
        }
        for k in 0..3 {
            out[6 + k] = (dp[k] / self.dp_scale_m) as f32;
        }
    }

    /// The move (rad) that network outputs `u` stand for.
    #[inline]
    pub fn decode_output(&self, u: &[f32]) -> Joints {
        std::array::from_fn(|i| f64::from(u[i]) * self.dq_max_rad)
    }

    /// The network target for move `dq` (rad), clamped into the representable range.
    #[inline]
    pub fn encode_target(&self, dq: &Joints, out: &mut [f32]) {
        for i in 0..6 {
            out[i] = (dq[i] / self.dq_max_rad).clamp(-1.0, 1.0) as f32;
        }
    }
}
