//! The arm model against known poses, finite differences and the grid's contracts.

use hp_arm::*;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn mm(v: Vector3<f64>) -> [f64; 3] {
    [v.x * 1e3, v.y * 1e3, v.z * 1e3]
}

fn assert_close_mm(actual: [f64; 3], expected: [f64; 3], tol_mm: f64) {
    for k in 0..3 {
        assert!(
            (actual[k] - expected[k]).abs() < tol_mm,
            "got {actual:?}, expected {expected:?}"
        );
    }
}

#[test]
fn ur3_zero_pose_flange_and_tip() {
    let arm = Arm::default();
    let q = [0.0; 6];
    assert_close_mm(mm(arm.flange_position(&q)), [-456.90, -194.25, 66.55], 1e-6);
    assert_close_mm(mm(arm.tip_position(&q)), [-456.90, -279.05, 66.55], 1e-6);
}

#[test]
fn ur3_known_pose_needle_points_down() {
    let arm = Arm::default();
    let q = joints_from_deg(&[-45.0, -135.0, -45.0, -90.0, 90.0, 135.0]);
    assert_close_mm(mm(arm.tip_position(&q)), [253.524, -412.411, 157.487], 1e-3);
    let z = arm.flange_pose(&q).rotation * Vector3::z();
    assert!(
        (z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9,
        "needle axis {z:?}"
    );
    // tip_pose agrees with tip_position.
    let pose = arm.tip_pose(&q);
    assert!((pose.translation.vector - arm.tip_position(&q)).norm() < 1e-12);
}

#[test]
fn ur3e_zero_pose_matches_its_table() {
    let arm = Arm::new(DhParams::ur3e(), Tool::flange());
    assert_close_mm(
        mm(arm.flange_position(&[0.0; 6])),
        [-456.75, -223.15, 66.50],
        1e-6,
    );
}

#[test]
fn wrist2_lever_is_166_7_mm_with_the_default_needle() {
    assert!((Arm::default().wrist2_lever_m() - DEFAULT_LEVER_M).abs() < 1e-9);
}

#[test]
fn one_degree_of_wrist_2_moves_the_tip_2_91_mm_anywhere() {
    let arm = Arm::default();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..500 {
        let q = sample_configuration(&mut rng, &JointLimits::hardware());
        let mut q2 = q;
        q2[Joint::Wrist2.index()] += 1f64.to_radians();
        let d_mm = (arm.tip_position(&q2) - arm.tip_position(&q)).norm() * 1e3;
        assert!((d_mm - 2.909).abs() < 0.001, "moved {d_mm} mm at {q:?}");
    }
    let res = Resolution::from_deg(1.0).unwrap();
    assert!((res.min_displacement_m(DEFAULT_LEVER_M) * 1e3 - 2.909).abs() < 0.001);
    let res = Resolution::from_deg(0.01).unwrap();
    assert!((res.min_displacement_m(DEFAULT_LEVER_M) * 1e3 - 0.0291).abs() < 1e-4);
}

#[test]
fn jacobian_agrees_with_finite_differences() {
    let arm = Arm::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let h = 1e-7;
    for _ in 0..200 {
        let q = sample_configuration(&mut rng, &JointLimits::hardware());
        let jac = arm.position_jacobian(&q);
        for i in 0..6 {
            let (mut qp, mut qm) = (q, q);
            qp[i] += h;
            qm[i] -= h;
            let fd = (arm.tip_position(&qp) - arm.tip_position(&qm)) / (2.0 * h);
            assert!(
                (jac.column(i) - fd).norm() < 1e-7,
                "joint {i}: {:?} vs {fd:?}",
                jac.column(i)
            );
        }
    }
}

#[test]
fn kinematics_info_round_trips_and_rejects_garbage() {
    let dh = DhParams::ur3().perturbed(11, 0.001).unwrap();
    let back = DhParams::from_kinematics_info(&dh.to_kinematics_info()).unwrap();
    assert_eq!(dh, back);
    assert!(matches!(
        DhParams::from_kinematics_info(&[0.0; 23]),
        Err(ArmError::WrongCount {
            required: 24,
            actual: 23
        })
    ));
    let mut bad = dh.to_kinematics_info();
    bad[13] = f64::NAN;
    let err = DhParams::from_kinematics_info(&bad).unwrap_err();
    assert!(err.to_string().contains("DHd[1]"), "{err}");
}

#[test]
fn perturbation_has_the_requested_size_and_is_seeded() {
    let nominal = Arm::new(DhParams::ur3(), Tool::flange());
    let dh = DhParams::ur3().perturbed(42, 0.001).unwrap();
    assert_eq!(dh, DhParams::ur3().perturbed(42, 0.001).unwrap());
    assert_ne!(dh, DhParams::ur3().perturbed(43, 0.001).unwrap());
    let truth = Arm::new(dh, Tool::flange());
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let (mut sum, mut max, n) = (0.0f64, 0.0f64, 5000);
    for _ in 0..n {
        let q = sample_configuration(&mut rng, &JointLimits::working_range());
        let e = (truth.flange_position(&q) - nominal.flange_position(&q)).norm();
        sum += e;
        max = max.max(e);
    }
    let mean_mm = sum / n as f64 * 1e3;
    assert!((mean_mm - 1.0).abs() < 0.1, "mean {mean_mm} mm");
    assert!(max * 1e3 > 1.2 && max * 1e3 < 5.0, "max {} mm", max * 1e3);
}

#[test]
fn forward_model_executes_on_the_grid() {
    let res = Resolution::from_deg(1.0).unwrap();
    let fm = KinematicForwardModel::new(Arm::default(), res);
    let q = joints_from_deg(&[-45.0, -135.0, -45.0, -90.0, 90.0, 135.0]);
    // A move smaller than half a step executes as no move at all.
    let tiny = [0.4f64.to_radians(); 6];
    assert!(fm.relative_motion(&q, &tiny).norm() < 1e-12);
    // A full step of wrist 2 moves the tip by the minimum displacement.
    let mut dq = [0.0; 6];
    dq[4] = 1f64.to_radians();
    let d = fm.relative_motion(&q, &dq).norm();
    assert!(
        (d - res.min_displacement_m(DEFAULT_LEVER_M)).abs() < 2e-6,
        "{d}"
    );
    assert!(res.is_on_grid(&fm.executed(&q, &[0.3, -0.2, 0.1, 0.05, 0.0, 0.7]), 1e-12));
}

#[test]
fn table2_sampled_maxima_are_of_the_papers_size() {
    let fm = KinematicForwardModel::new(Arm::default(), Resolution::from_deg(0.01).unwrap());
    let limits = JointLimits::working_range();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut last = 0.0;
    for (k_deg, paper_cm) in [(1.0f64, 2.09), (5.0, 10.45), (10.0, 22.26)] {
        let d = max_relative_distance(&mut rng, &fm, &limits, k_deg.to_radians(), 20_000);
        // Sampled maxima: below the paper's, within 25 %, and growing with the range.
        assert!(
            d * 100.0 < paper_cm * 1.05 && d * 100.0 > paper_cm * 0.75,
            "{k_deg}°: {d}"
        );
        assert!(d > last);
        last = d;
    }
}

#[test]
fn limits_name_the_joint() {
    let limits = JointLimits::working_range();
    let mut q = joints_from_deg(&[-45.0, -135.0, -45.0, -90.0, 90.0, 135.0]);
    assert!(limits.contains(&q));
    q[2] = 0.5;
    let err = limits.check(&q).unwrap_err();
    assert!(err.to_string().contains("elbow (joint 3)"), "{err}");
    q[2] = f64::NAN;
    assert!(matches!(limits.check(&q), Err(ArmError::NotFinite { .. })));
}

#[test]
fn bad_resolutions_are_refused() {
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 10.5, 1e-320, 0.0009] {
        assert!(Resolution::from_deg(bad).is_err(), "{bad}");
    }
    assert!(Resolution::from_deg(0.001).is_ok());
    assert!("ur5".parse::<RobotModel>().is_err());
    assert_eq!("UR3e".parse::<RobotModel>().unwrap(), RobotModel::Ur3e);
}

fn resolution_strategy() -> impl Strategy<Value = Resolution> {
    prop_oneof![
        Just(Resolution::from_deg(1.0).unwrap()),
        Just(Resolution::from_deg(0.1).unwrap()),
        Just(Resolution::from_deg(0.01).unwrap()),
        (0.001f64..10.0).prop_map(|d| Resolution::from_deg(d).unwrap()),
    ]
}

proptest! {
    #[test]
    fn quantization_is_idempotent_and_nearest(
        res in resolution_strategy(),
        q in proptest::array::uniform6(-7.0f64..7.0),
    ) {
        let once = res.quantize(&q);
        prop_assert_eq!(once, res.quantize(&once));
        for i in 0..6 {
            // Nearest: within half a step, and no neighbour is closer.
            let step = res.step_rad();
            prop_assert!((once[i] - q[i]).abs() <= step / 2.0 + 1e-12);
            prop_assert!((once[i] + step - q[i]).abs() >= (once[i] - q[i]).abs() - 1e-12);
            prop_assert!((once[i] - step - q[i]).abs() >= (once[i] - q[i]).abs() - 1e-12);
        }
    }

    #[test]
    fn quantization_within_limits_never_leaves_them(
        res in resolution_strategy(),
        q in proptest::array::uniform6(-9.0f64..9.0),
    ) {
        for limits in [JointLimits::working_range(), JointLimits::hardware()] {
            let inside = res.quantize_within(&q, &limits);
            prop_assert!(limits.contains(&inside), "{:?} -> {:?}", q, inside);
            prop_assert!(res.is_on_grid(&inside, 1e-12));
            prop_assert_eq!(inside, res.quantize_within(&inside, &limits));
            // Inside the limits it is plain nearest rounding.
            let plain = res.quantize(&q);
            if limits.contains(&q) && limits.contains(&plain) {
                prop_assert_eq!(inside, plain);
            }
        }
    }
}
