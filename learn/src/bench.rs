//! The strategy benchmark of the paper's Tables V–VII: random working-range configurations
//! with targets one ±10° step away, each reached by one solver call per strategy.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use hp_arm::{
    sample_configuration, sample_delta, ForwardModel, JointLimits, Joints, KinematicForwardModel,
    Resolution, Vector3,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::encoding::DQ_MAX_RAD;
use crate::pretrain::stats_mm;
use crate::solver::{StepSolver, Strategy};
use crate::LearnError;

/// One benchmark target: a grid configuration and a relative target one step away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Start configuration, on the grid (rad).
    pub q: Joints,
    /// Target − tip (m).
    pub dp: Vector3<f64>,
}

/// `count` targets from `seed`: q uniform in the working range snapped to the grid, the
/// target where a uniform ±10° move would put the tip.
pub fn targets(fm: &KinematicForwardModel, count: usize, seed: u64) -> Vec<Target> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let limits = JointLimits::working_range();
    let res = fm.resolution();
    (0..count)
        .map(|_| {
            let q = res.quantize_within(&sample_configuration(&mut rng, &limits), &limits);
            let dq = sample_delta(&mut rng, DQ_MAX_RAD);
            Target {
                q,
                dp: fm.relative_motion(&q, &dq),
            }
        })
        .collect()
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StrategyRow {
    /// The strategy (written by its name).
    pub strategy: Strategy,
    /// Mean final error (mm).
    pub mean_mm: f64,
    /// Median final error (mm).
    pub median_mm: f64,
    /// Worst final error (mm).
    pub worst_mm: f64,
    /// Fraction of targets whose final error is below the threshold.
    pub success_rate: f64,
    /// Median compute time per target (s).
    pub median_compute_s: f64,
    /// 99th-percentile compute time per target (s).
    pub p99_compute_s: f64,
    /// Mean iterations per target (Algorithm 2 iterations and simulation steps).
    pub mean_iterations: f64,
}

/// Runs `strategy` on every target with `threshold_m` and `time_budget` per target.
/// `progress` is called after each target.
pub fn run(
    solver: &StepSolver,
    resolution: Resolution,
    targets: &[Target],
    threshold_m: f64,
    strategy: Strategy,
    time_budget: Duration,
    mut progress: impl FnMut(),
) -> Result<StrategyRow, LearnError> {
    let cancel = AtomicBool::new(false);
    let mut errors = Vec::with_capacity(targets.len());
    let mut times = Vec::with_capacity(targets.len());
    let mut hits = 0usize;
    let mut iterations = 0usize;
    for t in targets {
        let out = solver.solve(
            &t.q,
            &t.dp,
            resolution,
            threshold_m,
            strategy,
            time_budget,
            &cancel,
        )?;
        if out.predicted_residual_m < threshold_m {
            hits += 1;
        }
        iterations += out.iterations;
        errors.push(out.predicted_residual_m * 1000.0);
        times.push(out.compute_time.as_secs_f64());
        progress();
    }
    let e = stats_mm(&mut errors);
    times.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        if times.is_empty() {
            f64::NAN
        } else {
            times[((times.len() - 1) as f64 * p).round() as usize]
        }
    };
    Ok(StrategyRow {
        strategy,
        mean_mm: e.mean_mm,
        median_mm: e.median_mm,
        worst_mm: e.worst_mm,
        success_rate: hits as f64 / targets.len().max(1) as f64,
        median_compute_s: pct(0.5),
        p99_compute_s: pct(0.99),
        mean_iterations: iterations as f64 / targets.len().max(1) as f64,
    })
}
