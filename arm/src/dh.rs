//! Denavit–Hartenberg parameter sets: the nominal UR3 and UR3e tables, a controller's
//! calibration (KINEMATICS_INFO), and seeded perturbations that stand in for a real arm's
//! factory calibration.

use std::str::FromStr;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::{ArmError, Joints};

/// A UR robot model whose nominal kinematics hpreach knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RobotModel {
    /// UR3 (CB3 series).
    Ur3,
    /// UR3e (e-Series).
    Ur3e,
}

impl RobotModel {
    /// Lower-case name, as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            RobotModel::Ur3 => "ur3",
            RobotModel::Ur3e => "ur3e",
        }
    }

    /// The nominal DH table of this model.
    pub fn nominal_dh(self) -> DhParams {
        match self {
            RobotModel::Ur3 => DhParams::ur3(),
            RobotModel::Ur3e => DhParams::ur3e(),
        }
    }
}

impl FromStr for RobotModel {
    type Err = ArmError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "ur3" => Ok(RobotModel::Ur3),
            "ur3e" => Ok(RobotModel::Ur3e),
            _ => Err(ArmError::UnknownModel(s.to_string())),
        }
    }
}

impl std::fmt::Display for RobotModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Standard DH parameters in UR's convention: `A_i = Rz(q_i + θ_i)·Tz(d_i)·Tx(a_i)·Rx(α_i)`.
///
/// `theta` holds the joint offsets (zero on the nominal tables); lengths in metres, angles in
/// radians. The base frame is the controller's "base" (DH frame 0).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DhParams {
    /// Joint angle offsets θ_i (rad).
    pub theta: Joints,
    /// Link lengths a_i along x_i (m).
    pub a: Joints,
    /// Link offsets d_i along z_{i-1} (m).
    pub d: Joints,
    /// Link twists α_i (rad).
    pub alpha: Joints,
}

const HALF_PI: f64 = std::f64::consts::FRAC_PI_2;

impl DhParams {
    /// The nominal UR3 (CB3) table.
    pub fn ur3() -> Self {
        DhParams {
            theta: [0.0; 6],
            a: [0.0, -0.24365, -0.21325, 0.0, 0.0, 0.0],
            d: [0.1519, 0.0, 0.0, 0.11235, 0.08535, 0.0819],
            alpha: [HALF_PI, 0.0, 0.0, HALF_PI, -HALF_PI, 0.0],
        }
    }

    /// The nominal UR3e table.
    pub fn ur3e() -> Self {
        DhParams {
            theta: [0.0; 6],
            a: [0.0, -0.24355, -0.2132, 0.0, 0.0, 0.0],
            d: [0.15185, 0.0, 0.0, 0.13105, 0.08535, 0.0921],
            alpha: [HALF_PI, 0.0, 0.0, HALF_PI, -HALF_PI, 0.0],
        }
    }

    /// Builds a table from a controller's calibration as the primary interface's
    /// KINEMATICS_INFO sub-package carries it: θ[6], a[6], d[6], α[6] in that order.
    ///
    /// Rejects non-finite values, so a corrupt package cannot poison the model.
    pub fn from_kinematics_info(values: &[f64]) -> Result<Self, ArmError> {
        if values.len() != 24 {
            return Err(ArmError::WrongCount {
                required: 24,
                actual: values.len(),
            });
        }
        for (i, v) in values.iter().enumerate() {
            if !v.is_finite() {
                let group = ["DHtheta", "DHa", "DHd", "DHalpha"][i / 6];
                return Err(ArmError::NotFinite {
                    what: format!("KINEMATICS_INFO {group}[{}]", i % 6),
                    value: *v,
                });
            }
        }
        let take = |k: usize| -> Joints { std::array::from_fn(|i| values[k * 6 + i]) };
        Ok(DhParams {
            theta: take(0),
            a: take(1),
            d: take(2),
            alpha: take(3),
        })
    }

    /// The 24 values in KINEMATICS_INFO order (θ, a, d, α).
    pub fn to_kinematics_info(&self) -> [f64; 24] {
        let mut out = [0.0; 24];
        for (chunk, values) in
            out.chunks_exact_mut(6)
                .zip([&self.theta, &self.a, &self.d, &self.alpha])
        {
            chunk.copy_from_slice(values);
        }
        out
    }

    /// A copy with a seeded random calibration error, scaled so that the mean flange position
    /// error over the working ranges of Table I is `mean_flange_error_m`.
    ///
    /// Lengths get errors of the scale of the requested error, offsets and twists the angular
    /// equivalent over a 0.3 m lever, as a factory calibration of a real UR3 shows
    /// (about 1 mm mean, 2–3 mm max with the default). The same seed gives the same arm.
    pub fn perturbed(&self, seed: u64, mean_flange_error_m: f64) -> Result<Self, ArmError> {
        if !mean_flange_error_m.is_finite() || mean_flange_error_m < 0.0 {
            return Err(ArmError::NotFinite {
                what: "calibration error".into(),
                value: mean_flange_error_m,
            });
        }
        if mean_flange_error_m == 0.0 {
            return Ok(*self);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let unit = Normal::new(0.0, 1.0).expect("unit normal is valid");
        let mut delta = DhParams {
            theta: [0.0; 6],
            a: [0.0; 6],
            d: [0.0; 6],
            alpha: [0.0; 6],
        };
        for i in 0..6 {
            delta.a[i] = unit.sample(&mut rng);
            delta.d[i] = unit.sample(&mut rng);
            delta.theta[i] = unit.sample(&mut rng) / 0.3;
            delta.alpha[i] = unit.sample(&mut rng) / 0.3;
        }
        // Measure the mean flange error of a unit-sized perturbation over the working ranges,
        // then scale linearly (the error is linear in small parameter changes).
        let probe = 1e-4;
        let measure = |scale: f64| -> f64 {
            let model = crate::Arm::new(self.add_scaled(&delta, scale), crate::Tool::flange());
            let nominal = crate::Arm::new(*self, crate::Tool::flange());
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
            let limits = crate::JointLimits::working_range();
            let n = 2000;
            let mut sum = 0.0;
            for _ in 0..n {
                let q = crate::sample_configuration(&mut rng, &limits);
                sum += (model.flange_position(&q) - nominal.flange_position(&q)).norm();
            }
            sum / n as f64
        };
        let per_unit = measure(probe) / probe;
        let scale = mean_flange_error_m / per_unit;
        Ok(self.add_scaled(&delta, scale))
    }

    fn add_scaled(&self, delta: &DhParams, scale: f64) -> DhParams {
        let f = |a: &Joints, b: &Joints| -> Joints { std::array::from_fn(|i| a[i] + scale * b[i]) };
        DhParams {
            theta: f(&self.theta, &delta.theta),
            a: f(&self.a, &delta.a),
            d: f(&self.d, &delta.d),
            alpha: f(&self.alpha, &delta.alpha),
        }
    }
}
