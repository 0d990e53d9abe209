//! Lattice refinement (SPEC.md, "Beyond the paper"): position-only reaching leaves three
//! redundant joints, so the quantized joint grid holds points much closer to a target than one
//! joint's step. Starting from a solution, walk the 3-D self-motion manifold (the Jacobian's
//! null space), snap each walk point to the grid and search its ±1-step neighbourhood with the
//! forward model's kinematics.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use hp_arm::{Arm, JointLimits, Joints, Matrix3x6, Resolution, Vector3};
use nalgebra::{Matrix3, Matrix6, Vector6};
use rand::Rng;
use rand_distr::StandardNormal;

/// Knobs of the lattice search.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LatticeSettings {
    /// Walk points on the self-motion manifold (each followed by a 3⁶-point local search).
    pub seeds: usize,
    /// Largest walk from the solution, in grid steps of the largest joint move.
    pub radius_steps: f64,
    /// Stop early once the residual is below this fraction of the threshold.
    pub goal_fraction: f64,
}

impl Default for LatticeSettings {
    fn default() -> Self {
        LatticeSettings {
            seeds: 48,
            radius_steps: 3.0,
            goal_fraction: 0.05,
        }
    }
}

/// The best grid point found and its residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatticeResult {
    /// Grid configuration.
    pub q: Joints,
    /// ‖p_target − tip(q)‖ (m).
    pub residual_m: f64,
    /// Forward-model evaluations spent.
    pub evaluations: usize,
}

/// Context of one search.
pub struct Lattice<'a> {
    /// Kinematic model (the forward model's).
    pub arm: &'a Arm,
    /// The grid.
    pub resolution: Resolution,
    /// Joint limits every candidate must respect.
    pub limits: &'a JointLimits,
    /// The tip target in the base frame (m).
    pub target: Vector3<f64>,
}

impl Lattice<'_> {
    fn residual(&self, q: &Joints) -> f64 {
        (self.target - self.arm.tip_position(q)).norm()
    }

    /// Damped least-squares steps towards the target (continuous joints).
    fn project(&self, q: &mut Joints, steps: usize) {
        for _ in 0..steps {
            let e = self.target - self.arm.tip_position(q);
            if e.norm() < 1e-12 {
                break;
            }
            let j = self.arm.position_jacobian(q);
            let jjt: Matrix3<f64> = j * j.transpose() + Matrix3::identity() * 1e-10;
            let Some(inv) = jjt.try_inverse() else { break };
            let dq: Vector6<f64> = j.transpose() * (inv * e);
            for i in 0..6 {
                q[i] += dq[i];
            }
        }
    }

    /// Best point of the ±1-step neighbourhood of grid point `g` (3⁶ points).
    fn local(&self, g: &Joints, best: &mut LatticeResult) {
        let step = self.resolution.step_rad();
        for code in 0..729usize {
            let mut c = code;
            let mut q = *g;
            for v in q.iter_mut() {
                *v += (c % 3) as f64 * step - step;
                c /= 3;
            }
            best.evaluations += 1;
            if !self.limits.contains(&q) {
                continue;
            }
            let r = self.residual(&q);
            if r < best.residual_m {
                best.residual_m = r;
                best.q = q;
            }
        }
    }

    /// Searches the grid around `start` (a grid point) until the residual is at most
    /// `goal_m`, the settings' seeds are spent, `deadline` passes or `cancel` is set.
    pub fn refine<R: Rng + ?Sized>(
        &self,
        start: &Joints,
        settings: &LatticeSettings,
        goal_m: f64,
        deadline: Instant,
        cancel: &AtomicBool,
        rng: &mut R,
    ) -> LatticeResult {
        let mut best = LatticeResult {
            q: *start,
            residual_m: self.residual(start),
            evaluations: 1,
        };
        let mut centre = *start;
        self.project(&mut centre, 6);
        let step = self.resolution.step_rad();
        for seed in 0..settings.seeds.max(1) {
            if best.residual_m <= goal_m
                || cancel.load(Ordering::Relaxed)
                || (seed > 0 && Instant::now() >= deadline)
            {
                break;
            }
            let mut q = centre;
            if seed > 0 {
                let j: Matrix3x6<f64> = self.arm.position_jacobian(&centre);
                let jjt: Matrix3<f64> = j * j.transpose() + Matrix3::identity() * 1e-10;
                let Some(inv) = jjt.try_inverse() else { break };
                let null: Matrix6<f64> = Matrix6::identity() - j.transpose() * inv * j;
                let z = Vector6::from_fn(|_, _| rng.sample::<f64, _>(StandardNormal));
                let d = null * z;
                let largest = d.amax();
                if largest <= 0.0 {
                    continue;
                }
                let length = rng.gen_range(0.5..=settings.radius_steps.max(0.5)) * step / largest;
                for i in 0..6 {
                    q[i] += d[i] * length;
                }
                self.project(&mut q, 2);
            }
            let g = self.resolution.quantize(&q);
            self.local(&g, &mut best);
        }
        best
    }
}
