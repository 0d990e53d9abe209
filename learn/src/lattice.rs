//! Lattice refinement (SPEC.md, "Beyond the paper"): position-only reaching leaves three
//! redundant joints, so the quantized joint grid holds points much closer to a target than one
//! joint's step. Starting from a solution, walk the 3-D self-motion manifold (the Jacobian's
//! null space), snap each walk point to the grid and search its ±1-step neighbourhood with the
//! forward model's kinematics.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use hp_arm::{Arm, DescentSettings, JointLimits, Joints, Resolution, TipTarget, Vector3};
use nalgebra::Vector6;
use rand::Rng;
use rand_distr::StandardNormal;

/// The projection onto the target: full steps, barely damped (λ = 1e-10) and not capped, to
/// 1e-12 m. It starts from points a few grid steps from a solution, where the linearisation
/// holds.
const PROJECTION: DescentSettings = DescentSettings {
    iterations: 6,
    damping: 1e-10,
    max_step_rad: f64::INFINITY,
    tolerance_m: 1e-12,
};

/// Knobs of the lattice search.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LatticeSettings {
    /// Walk points on the self-motion manifold (each followed by a 3⁶-point local search).
    pub seeds: usize,
    /// Largest walk from the solution, in grid steps of the largest joint move. Near a
    /// needle pointing down the grid is sparse, and a longer walk finds closer points: at
    /// 1° on 40 bench targets, 8 steps gave a mean true error of 0.44 mm where 3 gave
    /// 0.68 mm, and the predictions held within 0.2 mm over those moves. With the ±1-step
    /// local search, a move stays within the safety gate's 10° per joint.
    pub radius_steps: f64,
    /// Stop early once the residual is below this fraction of the threshold.
    pub goal_fraction: f64,
    /// What a radian of joint motion (summed over the joints) costs against a millimetre of
    /// predicted residual, in metres per radian, when the search around the arm's own pose
    /// is weighed against the one around the strategies' solution. The model's relative
    /// motion is off by more the farther the arm goes: at 0.1° a 15° null-space move
    /// predicted 0.02 mm and measured 1.07 mm, where a move of a few tenths of a degree
    /// would have done.
    pub move_cost_m_per_rad: f64,
}

impl Default for LatticeSettings {
    fn default() -> Self {
        LatticeSettings {
            seeds: 400,
            radius_steps: 8.0,
            goal_fraction: 0.05,
            move_cost_m_per_rad: 0.5e-3,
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

    /// Damped least-squares steps towards the target, on continuous joints bounded only by the
    /// hardware: between grid snaps a walk point may leave the working ranges, and the local
    /// search checks the limits.
    fn project(&self, q: &mut Joints, steps: usize) {
        let settings = DescentSettings {
            iterations: steps,
            ..PROJECTION
        };
        *q = self.arm.descend_tip(
            &TipTarget::at(self.target),
            q,
            &JointLimits::hardware(),
            &settings,
        );
    }

    /// The joints that move the tip at `q`. A joint on the tool's own axis (wrist 3 under an
    /// axial needle) does not: searching it would triple the local search for nothing, and a
    /// walk along it would use up the walk length.
    fn moving_joints(&self, q: &Joints) -> [bool; 6] {
        let j = self.arm.position_jacobian(q);
        let norms: [f64; 6] = std::array::from_fn(|i| j.column(i).norm());
        let largest = norms.iter().cloned().fold(0.0, f64::max);
        norms.map(|n| n > 1e-9 * largest.max(1e-12))
    }

    /// Best point of the ±1-step neighbourhood of grid point `g` over the `moving` joints
    /// (3ᵏ points for k moving joints; the others keep their grid value).
    fn local(&self, g: &Joints, moving: &[bool; 6], best: &mut LatticeResult) {
        let step = self.resolution.step_rad();
        let axes: Vec<usize> = (0..6).filter(|&i| moving[i]).collect();
        let count = 3usize.pow(axes.len() as u32);
        for code in 0..count {
            let mut c = code;
            let mut q = *g;
            for &i in &axes {
                q[i] += (c % 3) as f64 * step - step;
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
        let moving = self.moving_joints(&centre);
        let step = self.resolution.step_rad();
        // The self-motion directions at the solution, where every walk starts.
        let null = self.arm.position_null_space(&centre, PROJECTION.damping);
        for seed in 0..settings.seeds.max(1) {
            if best.residual_m <= goal_m
                || cancel.load(Ordering::Relaxed)
                || (seed > 0 && Instant::now() >= deadline)
            {
                break;
            }
            let mut q = centre;
            if seed > 0 {
                let Some(null) = null else { break };
                let z = Vector6::from_fn(|_, _| rng.sample::<f64, _>(StandardNormal));
                let mut d = null * z;
                for i in 0..6 {
                    if !moving[i] {
                        d[i] = 0.0;
                    }
                }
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
            self.local(&g, &moving, &mut best);
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hp_arm::{joints_from_deg, Tool};
    use rand::SeedableRng;

    #[test]
    fn wrist_3_does_not_move_an_axial_needle_and_an_offset_tool_uses_every_joint() {
        let limits = JointLimits::working_range();
        let q = joints_from_deg(&[-40.0, -120.0, -60.0, -90.0, 90.0, 135.0]);
        let axial = Arm::default();
        fn moving(arm: &Arm, limits: &JointLimits, q: &Joints) -> [bool; 6] {
            Lattice {
                arm,
                resolution: Resolution::from_deg(1.0).unwrap(),
                limits,
                target: arm.tip_position(q),
            }
            .moving_joints(q)
        }
        assert_eq!(
            moving(&axial, &limits, &q),
            [true, true, true, true, true, false]
        );
        let mut tool = Tool::needle(0.0848);
        tool.flange_to_tip.translation.vector.x = 0.02;
        let offset = axial.with_tool(tool);
        assert_eq!(moving(&offset, &limits, &q), [true; 6]);
    }

    /// A grid pose with the needle pointing down (base at `base_deg`, elbow at `elbow_deg`)
    /// and a target between grid points, 2 mm from its tip.
    fn needle_down_case(
        arm: &Arm,
        resolution: Resolution,
        base_deg: f64,
        elbow_deg: f64,
    ) -> (Joints, Vector3<f64>) {
        let q0 = resolution.quantize(&joints_from_deg(&[
            base_deg, -120.0, elbow_deg, -90.0, 90.0, 135.0,
        ]));
        let target = arm.tip_position(&q0) + Vector3::new(0.0012, -0.0011, 0.0012);
        (q0, target)
    }

    /// The lattice search with `settings`, no goal and time to spare.
    fn refine_with<R: Rng + ?Sized>(
        lattice: &Lattice<'_>,
        q0: &Joints,
        settings: &LatticeSettings,
        rng: &mut R,
    ) -> LatticeResult {
        lattice.refine(
            q0,
            settings,
            0.0,
            Instant::now() + std::time::Duration::from_secs(5),
            &AtomicBool::new(false),
            rng,
        )
    }

    /// The best grid point of every combination of ±`r` steps of the first five joints.
    fn brute_force(arm: &Arm, q0: &Joints, target: &Vector3<f64>, step: f64, r: i32) -> f64 {
        let n = (2 * r + 1) as usize;
        let mut best = f64::INFINITY;
        for code in 0..n.pow(5) {
            let mut c = code;
            let mut q = *q0;
            for v in q.iter_mut().take(5) {
                *v += ((c % n) as i32 - r) as f64 * step;
                c /= n;
            }
            best = best.min((target - arm.tip_position(&q)).norm());
        }
        best
    }

    /// Needle straight down: the lattice search finds what an exhaustive search of the
    /// ±3-step box finds. (On ten such targets an exhaustive ±6-step search found the 1°
    /// grid's nearest point 0.48–0.82 mm away, mean 0.66 mm: the grid is that sparse there,
    /// with wrist 3 turning an axial needle about itself.)
    #[test]
    fn refinement_finds_the_best_grid_point_of_an_exhaustive_search() {
        let limits = JointLimits::working_range();
        let arm = Arm::default();
        let resolution = Resolution::from_deg(1.0).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for k in 0..6 {
            let (q0, target) =
                needle_down_case(&arm, resolution, -40.0 + 2.0 * k as f64, -60.0 + k as f64);
            let lattice = Lattice {
                arm: &arm,
                resolution,
                limits: &limits,
                target,
            };
            let start = lattice.residual(&q0);
            let r = refine_with(&lattice, &q0, &LatticeSettings::default(), &mut rng);
            assert!(resolution.is_on_grid(&r.q, 1e-9) && limits.contains(&r.q));
            assert!((r.residual_m - lattice.residual(&r.q)).abs() < 1e-12);
            assert!(r.residual_m <= start);
            let exhaustive = brute_force(&arm, &q0, &target, resolution.step_rad(), 3);
            assert!(
                r.residual_m <= exhaustive + 0.02e-3,
                "target {k}: lattice {:.3} mm, exhaustive {:.3} mm",
                r.residual_m * 1e3,
                exhaustive * 1e3
            );
        }
    }

    /// The walk length: a needle tilted up to 20° from straight down, as at the bench's
    /// targets. A walk of 8 steps finds closer 1° grid points than one of 3, and none of its
    /// moves leaves the safety gate's 10° per joint (`cargo test -p hp-learn --lib
    /// longer_walk -- --nocapture` prints the means).
    #[test]
    fn a_longer_walk_finds_closer_grid_points_within_one_gated_move() {
        let limits = JointLimits::working_range();
        let arm = Arm::default();
        let resolution = Resolution::from_deg(1.0).unwrap();
        let mean_for = |radius_steps: f64| {
            let settings = LatticeSettings {
                radius_steps,
                ..LatticeSettings::default()
            };
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            let (mut sum, mut largest_move) = (0.0, 0.0f64);
            let n = 12;
            for k in 0..n {
                let wrist_2 = 70.0 + (k % 5) as f64 * 10.0;
                let q0 = resolution.quantize(&joints_from_deg(&[
                    -50.0 + 3.0 * k as f64,
                    -125.0 + k as f64,
                    -50.0 - 1.5 * k as f64,
                    -95.0,
                    wrist_2,
                    135.0,
                ]));
                let target = arm.tip_position(&q0) + Vector3::new(0.0012, -0.0011, 0.0012);
                let lattice = Lattice {
                    arm: &arm,
                    resolution,
                    limits: &limits,
                    target,
                };
                let r = refine_with(&lattice, &q0, &settings, &mut rng);
                sum += r.residual_m;
                for (a, b) in r.q.iter().zip(q0.iter()) {
                    largest_move = largest_move.max((a - b).abs());
                }
            }
            (sum / n as f64, largest_move.to_degrees())
        };
        let (short, short_move) = mean_for(3.0);
        let (default, default_move) = mean_for(LatticeSettings::default().radius_steps);
        eprintln!(
            "nearest 1° grid point found, mean of 12 targets: 3-step walk {:.3} mm (largest move {short_move:.1}°), default walk {:.3} mm (largest move {default_move:.1}°)",
            short * 1e3,
            default * 1e3
        );
        assert!(default < 0.8 * short, "{default} vs {short}");
        assert!(default_move < 10.0 - 1e-6, "{default_move}°");
    }

    /// Why the 1° grid is sparse under a needle pointing down: wrist 3 turns an axial needle
    /// about itself. A tip off the flange axis puts wrist 3 to work and the nearest grid
    /// point comes much closer (`cargo test -p hp-learn --lib off_axis -- --nocapture`
    /// prints the means).
    #[test]
    fn an_off_axis_tip_makes_the_grid_denser_under_a_needle_pointing_down() {
        let limits = JointLimits::working_range();
        let resolution = Resolution::from_deg(1.0).unwrap();
        let mean_for = |offset_m: f64| {
            let mut tool = Tool::needle(0.0848);
            tool.flange_to_tip.translation.vector.x = offset_m;
            let arm = Arm::default().with_tool(tool);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let mut sum = 0.0;
            for k in 0..10 {
                let (q0, target) =
                    needle_down_case(&arm, resolution, -40.0 + k as f64, -60.0 + 0.5 * k as f64);
                let lattice = Lattice {
                    arm: &arm,
                    resolution,
                    limits: &limits,
                    target,
                };
                let r = refine_with(&lattice, &q0, &LatticeSettings::default(), &mut rng);
                sum += r.residual_m;
            }
            sum / 10.0
        };
        let (axial, off5, off10) = (mean_for(0.0), mean_for(0.005), mean_for(0.010));
        eprintln!(
            "nearest 1° grid point found, mean of 10 targets: axial {:.3} mm, 5 mm off axis {:.3} mm, 10 mm off axis {:.3} mm",
            axial * 1e3,
            off5 * 1e3,
            off10 * 1e3
        );
        assert!(axial > 0.55e-3, "axial {axial}");
        assert!(
            off5 < 0.8 * axial && off10 < 0.6 * axial,
            "{off5} {off10} vs {axial}"
        );
    }
}
