//! Hand-eye calibration (eye in hand): the camera's pose in the flange frame from flange
//! poses and board poses, with OpenCV's `calibrateHandEye`.
//!
//! Park–Martin is the default: on OpenCV 4.6 Tsai breaks on pose pairs with little
//! rotation and Horaud/Daniilidis on quaternion sign flips (fixed only in 4.10). All five
//! methods run and are compared with the chosen one; poses whose rotation is within
//! `min_rotation_deg` of an already kept pose are dropped first, so no motion pair is
//! nearly a pure translation.

use hp_stereo::cv::{dist_mat, mat31, mat33, matrix3, vector3};
use hp_stereo::{
    HandEyeMethodResult, HandEyeSection, Intrinsics, RigidTransform, StereoFrame, StereoRig,
};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use opencv::calib3d::{self, HandEyeCalibrationMethod as M};
use opencv::core::{Mat, Point2f, Vector};

use crate::board::{find_corners, BoardSpec};
use crate::{CalibError, Result};

/// The five methods, by name.
pub const METHODS: [(&str, M); 5] = [
    ("park", M::CALIB_HAND_EYE_PARK),
    ("tsai", M::CALIB_HAND_EYE_TSAI),
    ("horaud", M::CALIB_HAND_EYE_HORAUD),
    ("andreff", M::CALIB_HAND_EYE_ANDREFF),
    ("daniilidis", M::CALIB_HAND_EYE_DANIILIDIS),
];

/// Settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandEyeConfig {
    /// Poses closer than this in rotation to a kept pose are dropped (deg).
    pub min_rotation_deg: f64,
    /// A method farther than this from the chosen one is a disagreement (mm).
    pub max_disagreement_mm: f64,
    /// A method farther than this from the chosen one is a disagreement (deg).
    pub max_disagreement_deg: f64,
    /// The chosen method (index into [`METHODS`]); 0 = Park.
    pub method: usize,
}

impl Default for HandEyeConfig {
    fn default() -> Self {
        HandEyeConfig {
            min_rotation_deg: 5.0,
            max_disagreement_mm: 1.0,
            max_disagreement_deg: 0.1,
            method: 0,
        }
    }
}

/// One robot pose and what the camera saw there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseObservation {
    /// Flange pose in the base frame (from the controller).
    pub base_from_flange: Isometry3<f64>,
    /// Board pose in the left camera frame (from the image).
    pub camera_from_board: Isometry3<f64>,
}

/// The board's pose in the left camera from one frame (`solvePnP`, iterative, on the left
/// eye's corners); `None` when the board is not found.
pub fn board_pose(
    frame: &StereoFrame,
    rig: &StereoRig,
    board: &BoardSpec,
) -> Result<Option<Isometry3<f64>>> {
    Ok(board_view(frame, rig, board)?.map(|(pose, _)| pose))
}

/// [`board_pose`] with the left eye's corners it was solved from (px).
pub fn board_view(
    frame: &StereoFrame,
    rig: &StereoRig,
    board: &BoardSpec,
) -> Result<Option<(Isometry3<f64>, Vector<Point2f>)>> {
    let Some(corners) = find_corners(frame.width, frame.height, &frame.left, board)? else {
        return Ok(None);
    };
    Ok(pose_from_corners(&corners, &rig.left, board)?.map(|pose| (pose, corners)))
}

/// The board's pose in a camera from its corners in that camera's image (`solvePnP`,
/// iterative).
pub(crate) fn pose_from_corners(
    corners: &Vector<Point2f>,
    camera: &Intrinsics,
    board: &BoardSpec,
) -> Result<Option<Isometry3<f64>>> {
    let (mut rvec, mut tvec) = (Mat::default(), Mat::default());
    let ok = calib3d::solve_pnp(
        &board.object_points(),
        corners,
        &mat33(&camera.matrix())?,
        &dist_mat(camera)?,
        &mut rvec,
        &mut tvec,
        false,
        calib3d::SOLVEPNP_ITERATIVE,
    )?;
    if !ok {
        return Ok(None);
    }
    let rv = vector3(&rvec)?;
    let t = vector3(&tvec)?;
    Ok(Some(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_scaled_axis(rv),
    )))
}

fn rot_deg(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b).to_degrees()
}

fn run(obs: &[PoseObservation], method: M) -> Result<Isometry3<f64>> {
    let (mut rg, mut tg, mut rc, mut tc) = (
        Vector::<Mat>::new(),
        Vector::<Mat>::new(),
        Vector::<Mat>::new(),
        Vector::<Mat>::new(),
    );
    for o in obs {
        rg.push(mat33(
            o.base_from_flange.rotation.to_rotation_matrix().matrix(),
        )?);
        tg.push(mat31(&o.base_from_flange.translation.vector)?);
        rc.push(mat33(
            o.camera_from_board.rotation.to_rotation_matrix().matrix(),
        )?);
        tc.push(mat31(&o.camera_from_board.translation.vector)?);
    }
    let (mut r, mut t) = (Mat::default(), Mat::default());
    calib3d::calibrate_hand_eye(&rg, &tg, &rc, &tc, &mut r, &mut t, method)?;
    let r: Matrix3<f64> = matrix3(&r)?;
    let t: Vector3<f64> = vector3(&t)?;
    if !r.iter().chain(t.iter()).all(|v| v.is_finite()) {
        return Err(CalibError::Degenerate {
            what: "hand-eye",
            reason: "the solver returned non-finite numbers".into(),
        });
    }
    Ok(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r)),
    ))
}

/// The board's pose in the base frame by each observation through `x`.
fn boards_in_base(obs: &[PoseObservation], x: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
    obs.iter()
        .map(|o| o.base_from_flange * x * o.camera_from_board)
        .collect()
}

/// The mean of poses near one another (rotations averaged about the first).
fn mean_pose(poses: &[Isometry3<f64>]) -> Isometry3<f64> {
    let n = poses.len().max(1) as f64;
    let mean_t = poses
        .iter()
        .fold(Vector3::zeros(), |a, b| a + b.translation.vector / n);
    let r0 = poses
        .first()
        .map_or(UnitQuaternion::identity(), |p| p.rotation);
    let mean_rv = poses.iter().fold(Vector3::zeros(), |a, b| {
        a + (r0.inverse() * b.rotation).scaled_axis() / n
    });
    Isometry3::from_parts(
        Translation3::from(mean_t),
        r0 * UnitQuaternion::from_scaled_axis(mean_rv),
    )
}

/// The board's pose in the left camera that the hand-eye result `x` predicts at each
/// observation's flange pose: the board held where all of them put it on average. Its
/// reprojection beside the corners found is the hand-eye's error in pixels.
pub fn predicted_board_poses(obs: &[PoseObservation], x: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
    let base_from_board = mean_pose(&boards_in_base(obs, x));
    obs.iter()
        .map(|o| (o.base_from_flange * x).inverse() * base_from_board)
        .collect()
}

/// Spread of the board's pose in the base frame, which a right X keeps fixed:
/// (RMS rotation about the mean, deg; RMS position about the mean, mm).
pub fn consistency(obs: &[PoseObservation], x: &Isometry3<f64>) -> (f64, f64) {
    let boards = boards_in_base(obs, x);
    let n = boards.len() as f64;
    let mean = mean_pose(&boards);
    let (mean_t, mean_r) = (mean.translation.vector, mean.rotation);
    let rot = (boards
        .iter()
        .map(|b| rot_deg(&b.rotation, &mean_r).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let pos = (boards
        .iter()
        .map(|b| (b.translation.vector - mean_t).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    (rot, pos * 1e3)
}

/// Runs the calibration: drop near-duplicate rotations, solve with every method, keep
/// the configured one, flag disagreement.
pub fn calibrate_hand_eye(obs: &[PoseObservation], cfg: &HandEyeConfig) -> Result<HandEyeSection> {
    let mut kept: Vec<PoseObservation> = Vec::new();
    for o in obs {
        let far = kept.iter().all(|k| {
            rot_deg(&k.base_from_flange.rotation, &o.base_from_flange.rotation)
                >= cfg.min_rotation_deg
        });
        if far {
            kept.push(*o);
        } else {
            tracing::info!(
                "hand-eye: pose dropped, rotation within {} deg of a kept pose",
                cfg.min_rotation_deg
            );
        }
    }
    if kept.len() < 3 {
        return Err(CalibError::TooFew {
            what: "poses with distinct rotations",
            got: kept.len(),
            need: 3,
        });
    }
    let chosen_idx = cfg.method.min(METHODS.len() - 1);
    let chosen = run(&kept, METHODS[chosen_idx].1)?;
    let mut methods = Vec::new();
    let mut disagreement = false;
    for (name, m) in METHODS {
        match run(&kept, m) {
            Ok(x) => {
                let dr = rot_deg(&x.rotation, &chosen.rotation);
                let dt = (x.translation.vector - chosen.translation.vector).norm() * 1e3;
                if dr > cfg.max_disagreement_deg || dt > cfg.max_disagreement_mm {
                    disagreement = true;
                    tracing::warn!(
                        method = name,
                        rotation_deg = dr,
                        translation_mm = dt,
                        "hand-eye methods disagree"
                    );
                }
                methods.push(HandEyeMethodResult {
                    method: name.into(),
                    flange_from_camera: Some(RigidTransform::from_isometry(&x)),
                    rotation_diff_deg: Some(dr),
                    translation_diff_mm: Some(dt),
                    error: None,
                });
            }
            Err(e) => {
                tracing::warn!(method = name, error = %e, "hand-eye method failed");
                methods.push(HandEyeMethodResult {
                    method: name.into(),
                    flange_from_camera: None,
                    rotation_diff_deg: None,
                    translation_diff_mm: None,
                    error: Some(e.to_string()),
                });
            }
        }
    }
    let (res_rot, res_mm) = consistency(&kept, &chosen);
    Ok(HandEyeSection {
        flange_from_camera: RigidTransform::from_isometry(&chosen),
        method: METHODS[chosen_idx].0.into(),
        poses_used: kept.len(),
        poses_offered: obs.len(),
        residual_rotation_deg: res_rot,
        residual_translation_mm: res_mm,
        disagreement,
        methods,
        // The capture knows it, not the observations: the caller sets it.
        kinematics_checksum: None,
    })
}
