//! The shipped model and the step solver, tried as the daemon uses them.

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use hp_arm::{Arm, ForwardModel, KinematicForwardModel, Resolution, Vector3, DEFAULT_LEVER_M};
use hp_learn::bench;
use hp_learn::encoding::ARCHITECTURE;
use hp_learn::model::InverseModel;
use hp_learn::solver::{OnlineSettings, StepSolver, Strategy};

fn shipped() -> InverseModel {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/ur3_needle.safetensors");
    InverseModel::load(&path).expect("the shipped model loads")
}

fn solver() -> StepSolver {
    StepSolver::new(
        Arc::new(shipped()),
        Arm::default(),
        OnlineSettings::default(),
    )
    .unwrap()
}

#[test]
fn shipped_model_matches_the_code() {
    let m = shipped();
    assert_eq!(m.mlp().sizes(), ARCHITECTURE);
    assert_eq!(m.info().method, "EMSSL");
    m.check_kinematics(&Arm::default()).unwrap();
    let p = m
        .info()
        .heldout_mean_mm
        .expect("precision recorded at training");
    assert!(p < 1.97, "shipped model's held-out mean {p} mm");
}

#[test]
fn strategies_reach_the_threshold_on_seeded_targets() {
    let solver = solver();
    let res = Resolution::from_deg(0.1).unwrap();
    let fm = KinematicForwardModel::new(Arm::default(), res);
    let threshold = res.min_displacement_m(DEFAULT_LEVER_M);
    let targets = bench::targets(&fm, 4, 11);
    let cancel = AtomicBool::new(false);
    for strategy in [Strategy::Parallel, Strategy::ParallelLattice] {
        for t in &targets {
            let out = solver
                .solve(
                    &t.q,
                    &t.dp,
                    res,
                    threshold,
                    strategy,
                    Duration::from_secs(5),
                    &cancel,
                )
                .unwrap();
            assert!(out.met_threshold, "{strategy}: {out:?}");
            // The move lands on the grid and its residual is what the FM says.
            let landed = hp_arm::joints_add(&t.q, &out.dq);
            assert!(res.is_on_grid(&landed, 1e-9));
            let r = (t.dp - fm.relative_motion(&t.q, &out.dq)).norm();
            assert!((r - out.predicted_residual_m).abs() < 1e-9);
        }
    }
}

#[test]
fn zero_and_tiny_targets_and_off_grid_states_are_handled() {
    let solver = solver();
    let res = Resolution::from_deg(1.0).unwrap();
    let cancel = AtomicBool::new(false);
    let q = [-0.7, -2.1, -0.9, -1.6, 1.55, 2.3];
    for dp in [Vector3::zeros(), Vector3::new(1e-5, 0.0, -1e-5)] {
        let out = solver
            .solve(
                &q,
                &dp,
                res,
                0.0029,
                Strategy::Parallel,
                Duration::from_secs(2),
                &cancel,
            )
            .unwrap();
        assert!(out.predicted_residual_m.is_finite());
        assert!(out.dq.iter().all(|d| d.abs() < 0.2), "{out:?}");
    }
    let bad = solver.solve(
        &[f64::NAN; 6],
        &Vector3::zeros(),
        res,
        0.001,
        Strategy::Basic,
        Duration::from_secs(1),
        &cancel,
    );
    assert!(bad.is_err());
}

#[test]
fn a_set_cancel_flag_returns_at_once_with_a_valid_move() {
    let solver = solver();
    let res = Resolution::from_deg(0.01).unwrap();
    let fm = KinematicForwardModel::new(Arm::default(), res);
    let t = bench::targets(&fm, 1, 5)[0];
    let cancel = AtomicBool::new(true);
    // Threshold 0 is never met: only the cancel flag can end the search early.
    let out = solver
        .solve(
            &t.q,
            &t.dp,
            res,
            0.0,
            Strategy::Parallel,
            Duration::from_secs(30),
            &cancel,
        )
        .unwrap();
    assert!(out.iterations <= 2, "{out:?}");
    assert!(out.compute_time < Duration::from_secs(5));
    assert!(!out.met_threshold);
}

/// Seeded 1° targets, their threshold and a cancel flag that stays clear.
fn one_degree_targets(count: usize) -> (Resolution, f64, Vec<bench::Target>) {
    let res = Resolution::from_deg(1.0).unwrap();
    let fm = KinematicForwardModel::new(Arm::default(), res);
    (
        res,
        res.min_displacement_m(DEFAULT_LEVER_M),
        bench::targets(&fm, count, 21),
    )
}

#[test]
fn the_polish_keeps_a_candidate_no_worse_than_the_first_under_the_threshold() {
    let solver = solver();
    let (res, threshold, targets) = one_degree_targets(6);
    let cancel = AtomicBool::new(false);
    let (mut first_sum, mut final_sum) = (0.0, 0.0);
    for t in &targets {
        let out = solver
            .solve(
                &t.q,
                &t.dp,
                res,
                threshold,
                Strategy::Parallel,
                Duration::from_secs(10),
                &cancel,
            )
            .unwrap();
        let first = out.first_met_residual_m.expect("threshold met");
        assert!(first < threshold, "{out:?}");
        assert!(out.predicted_residual_m <= first, "{out:?}");
        first_sum += first;
        final_sum += out.predicted_residual_m;
    }
    // The first candidate under the threshold is any point under it; the polish must find
    // better ones on average.
    assert!(
        final_sum < 0.9 * first_sum,
        "polished {final_sum} m against first {first_sum} m"
    );
}

#[test]
fn without_polish_a_strategy_returns_its_first_candidate_under_the_threshold() {
    let settings = OnlineSettings {
        polish_iterations: 0,
        ..OnlineSettings::default()
    };
    let solver = StepSolver::new(Arc::new(shipped()), Arm::default(), settings).unwrap();
    let (res, threshold, targets) = one_degree_targets(3);
    let cancel = AtomicBool::new(false);
    for t in &targets {
        let out = solver
            .solve(
                &t.q,
                &t.dp,
                res,
                threshold,
                Strategy::Strategy1,
                Duration::from_secs(10),
                &cancel,
            )
            .unwrap();
        assert!(out.met_threshold, "{out:?}");
        assert_eq!(out.first_met_residual_m, Some(out.predicted_residual_m));
    }
}

#[test]
fn bounded_forward_simulation_reaches_a_target_where_the_mental_state_ran_away() {
    // Target 170 of seed 1 at 0.01°: with unbounded forward simulation Strategy 1's mental
    // state drifts hundreds of mm away and ends at 0.044 mm, above the 0.029 mm threshold.
    let res = Resolution::from_deg(0.01).unwrap();
    let fm = KinematicForwardModel::new(Arm::default(), res);
    let t = bench::targets(&fm, 171, 1)[170];
    let threshold = res.min_displacement_m(DEFAULT_LEVER_M);
    let cancel = AtomicBool::new(false);
    let reach = |growth: f64| {
        let settings = OnlineSettings {
            simulation_max_growth: growth,
            polish_iterations: 0,
            ..OnlineSettings::default()
        };
        let solver = StepSolver::new(Arc::new(shipped()), Arm::default(), settings).unwrap();
        solver
            .solve(
                &t.q,
                &t.dp,
                res,
                threshold,
                Strategy::Strategy1,
                Duration::from_secs(20),
                &cancel,
            )
            .unwrap()
    };
    let bounded = reach(OnlineSettings::default().simulation_max_growth);
    assert!(bounded.met_threshold, "{bounded:?}");
    let free = reach(f64::INFINITY);
    assert!(
        free.predicted_residual_m > bounded.predicted_residual_m,
        "unbounded {free:?}"
    );
}

/// A target a long way off needs joint moves over 10°: within a 10° box the solver keeps
/// every joint inside it, so that hpd's gate does not cut the move it predicted.
#[test]
fn a_bounded_step_keeps_every_joint_within_its_box() {
    let solver = solver();
    let res = Resolution::from_deg(1.0).unwrap();
    let arm = Arm::default();
    let cancel = AtomicBool::new(false);
    let q = res.quantize(&hp_arm::joints_from_deg(&[
        -45.0, -135.0, -45.0, -90.0, 90.0, 135.0,
    ]));
    let dp = Vector3::new(0.06, -0.05, 0.04);
    let step = 10f64.to_radians();
    let solve = |limits: &hp_arm::JointLimits| {
        solver
            .solve_within(
                &q,
                &dp,
                res,
                0.0029,
                Strategy::ParallelLattice,
                Duration::from_secs(5),
                limits,
                &cancel,
            )
            .unwrap()
    };
    let largest = |dq: &hp_arm::Joints| dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    // The settings' limits (the hardware's), as `solve` uses them.
    let free = solve(&OnlineSettings::default().limits);
    assert!(largest(&free.dq) > step, "{:?}", free.dq);
    let bounds = hp_arm::JointLimits::working_range()
        .within_step_of(&q, step)
        .unwrap();
    let bounded = solve(&bounds);
    assert!(largest(&bounded.dq) <= step + 1e-9, "{:?}", bounded.dq);
    // Still the best it can do from here: closer than where it started, and predicted
    // the way the forward model sees it.
    let fm = KinematicForwardModel::new(arm, res);
    let r = (dp - fm.relative_motion(&q, &bounded.dq)).norm();
    assert!((r - bounded.predicted_residual_m).abs() < 1e-9);
    assert!(r < 0.5 * dp.norm(), "{r}");
}
