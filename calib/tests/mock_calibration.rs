//! Calibrations on frames rendered by the mock ZED Mini, where the truth is known: the
//! calibration must recover the true intrinsics, baseline, hand-eye and tip.

use hp_calib::{
    board_pose, calibrate_hand_eye, calibrate_stereo, pivot_calibration, tip_in_camera, BoardSpec,
    Capture, HandEyeConfig, PoseObservation,
};
use hp_mock_robot::camera::{
    default_hand_eye, hand_eye_scenes, stereo_calibration_scenes, Renderer, Scene,
};
use hp_stereo::camera::{matrix_to_rows, rotation_from_rotvec};
use hp_stereo::{MeasureConfig, StereoMeasurer, StereoRig};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// A rig like a real ZED Mini's factory file: unequal eyes, a small rotation, TY/TZ.
fn true_rig() -> StereoRig {
    let mut rig = StereoRig::zed_mini_hd720();
    (rig.left.fx, rig.left.fy, rig.left.cx, rig.left.cy) = (699.0, 699.4, 641.2, 356.3);
    (rig.right.fx, rig.right.fy, rig.right.cx, rig.right.cy) = (701.2, 701.0, 648.9, 362.1);
    rig.left.dist = [-0.05, 0.012, 0.0003, -0.0002, 0.0];
    rig.right.dist = [-0.048, 0.011, -0.0001, 0.0002, 0.0];
    rig.rotation = matrix_to_rows(&rotation_from_rotvec(&Vector3::new(
        -0.0021, 0.0061, 0.0013,
    )));
    rig.translation_m = [-0.0628212, -0.0000812, -0.0000304];
    rig
}

#[test]
fn stereo_calibration_from_a_recorded_folder_recovers_the_rig() {
    let rig = true_rig();
    let renderer = Renderer::new(&rig);
    let dir = tempfile::tempdir().unwrap();
    let mut capture = Capture::new(dir.path(), Some(BoardSpec::default()));
    for scene in stereo_calibration_scenes(&rig, 8, 11) {
        capture
            .push_frame(Some(&renderer.render(&scene)), None)
            .unwrap();
    }
    capture.save().unwrap();
    // Offline: everything from the folder.
    let loaded = Capture::load(dir.path()).unwrap();
    let frames: Vec<_> = loaded
        .entries()
        .unwrap()
        .into_iter()
        .filter_map(|e| e.0)
        .collect();
    let cal = calibrate_stereo(&frames, &loaded.board.unwrap()).unwrap();
    eprintln!(
        "rms {:.4} px, fx {:.3}/{:.3} (true 699.0/701.2), baseline {:.4} mm (true {:.4})",
        cal.rms_px,
        cal.rig.left.fx,
        cal.rig.right.fx,
        cal.rig.baseline_m() * 1e3,
        rig.baseline_m() * 1e3
    );
    assert!(cal.views_used >= 6, "{} views", cal.views_used);
    assert!(cal.rms_px < 0.1, "rms {}", cal.rms_px);
    for (got, want) in [(cal.rig.left, rig.left), (cal.rig.right, rig.right)] {
        assert!(
            (got.fx - want.fx).abs() < 1.5,
            "fx {} vs {}",
            got.fx,
            want.fx
        );
        assert!(
            (got.fy - want.fy).abs() < 1.5,
            "fy {} vs {}",
            got.fy,
            want.fy
        );
        assert!(
            (got.cx - want.cx).abs() < 1.5,
            "cx {} vs {}",
            got.cx,
            want.cx
        );
        assert!(
            (got.cy - want.cy).abs() < 1.5,
            "cy {} vs {}",
            got.cy,
            want.cy
        );
    }
    assert!((cal.rig.baseline_m() - rig.baseline_m()).abs() < 0.05e-3);
    let dr = (cal.rig.rotation_matrix().transpose() * rig.rotation_matrix()).trace();
    let angle = ((dr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    assert!(angle < 0.05, "rotation off by {angle} deg");
}

#[test]
fn hand_eye_recovers_the_mounting_within_half_a_millimetre_and_a_tenth_of_a_degree() {
    let rig = true_rig();
    let renderer = Renderer::new(&rig);
    let he = default_hand_eye();
    let board = BoardSpec::default();
    let mut obs = Vec::new();
    let scenes = hand_eye_scenes(&rig, &he, 10, 5);
    for (flange, scene) in &scenes {
        let frame = renderer.render(scene);
        if let Some(pose) = board_pose(&frame, &rig, &board).unwrap() {
            obs.push(PoseObservation {
                base_from_flange: *flange,
                camera_from_board: pose,
            });
        }
    }
    // A near-duplicate pose (1° away) must be dropped.
    let mut dup = obs[0];
    dup.base_from_flange.rotation *= UnitQuaternion::from_euler_angles(0.0, 0.0, 1f64.to_radians());
    obs.push(dup);
    let res = calibrate_hand_eye(&obs, &HandEyeConfig::default()).unwrap();
    assert_eq!(res.poses_used, obs.len() - 1);
    assert_eq!(res.method, "park");
    assert_eq!(res.methods.len(), 5);
    let x = res.flange_from_camera.to_isometry();
    let dt = (x.translation.vector - he.translation.vector).norm() * 1e3;
    let dr = x.rotation.angle_to(&he.rotation).to_degrees();
    eprintln!(
        "hand-eye error {dt:.4} mm {dr:.4} deg; residual {:.4} mm {:.4} deg; {:?}",
        res.residual_translation_mm,
        res.residual_rotation_deg,
        res.methods
            .iter()
            .map(|m| (m.method.as_str(), m.translation_diff_mm, m.error.is_some()))
            .collect::<Vec<_>>()
    );
    assert!(dt < 0.5, "translation off by {dt} mm");
    assert!(dr < 0.1, "rotation off by {dr} deg");
    assert!(res.residual_translation_mm < 0.5);
}

#[test]
fn tip_in_camera_and_pivot_agree_with_the_true_needle() {
    let rig = true_rig();
    let renderer = Renderer::new(&rig);
    let he = default_hand_eye();
    let mut scene = Scene::from_flange(rig, &he.inverse(), &he, 0.0848);
    let truth = scene.needle.unwrap().tip_camera_m;
    let measurer = StereoMeasurer::new(&rig, MeasureConfig::default()).unwrap();
    let frames: Vec<_> = (0..6)
        .map(|k| {
            scene.noise_seed = 50 + k;
            renderer.render(&scene)
        })
        .collect();
    let tip = tip_in_camera(&measurer, &frames).unwrap();
    let err = (tip.position_m - truth).norm();
    eprintln!(
        "tip in camera error {:.4} mm, residual {:.4} mm",
        err * 1e3,
        tip.residual_m * 1e3
    );
    assert!(err < 0.05e-3, "tip off by {err} m");
    assert!(tip.residual_m < 0.1e-3);
    // Camera-based tip in the flange frame vs pivot calibration of the same needle.
    let tip_flange = he.transform_point(&tip.position_m.into()).coords;
    let poses: Vec<Isometry3<f64>> = (0..10)
        .map(|k| {
            let a = k as f64 * 0.63;
            let rot = UnitQuaternion::from_euler_angles(0.5 * a.sin(), 0.4 * a.cos(), a)
                * UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
            let pivot = Vector3::new(0.3, 0.1, 0.02);
            Isometry3::from_parts(
                Translation3::from(pivot - rot * Vector3::new(0.0, 0.0, 0.0848)),
                rot,
            )
        })
        .collect();
    let p = pivot_calibration(&poses).unwrap();
    assert!((p.tip_in_flange_m - tip_flange).norm() < 0.1e-3);
}
