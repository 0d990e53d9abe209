//! Ready-made scenes for calibration and benchmarks: the poses a calibration routine
//! would drive the arm through, and reach scenes with a target at a given range.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hp_stereo::StereoRig;

use super::scene::{default_hand_eye, Checkerboard, Scene, TargetBlock};

/// A camera pose at `eye` looking at `target`, turned by `spin` about its optical axis.
pub fn look_at(eye: &Vector3<f64>, target: &Vector3<f64>, spin: f64) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let up = if z.y.abs() < 0.9 {
        Vector3::y()
    } else {
        Vector3::x()
    };
    let x = up.cross(&z).normalize();
    let y = z.cross(&x);
    let r = Matrix3::from_columns(&[x, y, z]);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), spin);
    Isometry3::from_parts(Translation3::from(*eye), q)
}

/// `n` stereo-calibration scenes: the default board held in front of the rig at 15–22 cm,
/// tilted up to ±25° and spread over the common field (the base frame is the camera).
pub fn stereo_calibration_scenes(rig: &StereoRig, n: usize, seed: u64) -> Vec<Scene> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let board = Checkerboard::new(Isometry3::identity());
    let mid = -rig.translation_m[0] / 2.0;
    (0..n)
        .map(|k| {
            let z = rng.gen_range(0.15..0.22);
            let centre = Vector3::new(
                mid + rng.gen_range(-0.35..0.35) * z * 0.5,
                rng.gen_range(-0.25..0.25) * z * 0.5,
                z,
            );
            let tilt = UnitQuaternion::from_euler_angles(
                rng.gen_range(-0.45..0.45),
                rng.gen_range(-0.45..0.45),
                rng.gen_range(-0.6..0.6),
            );
            // Board normal toward the camera: flip about x, then tilt.
            let q =
                tilt * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
            let mut b = board;
            b.base_from_board =
                Isometry3::from_parts(Translation3::from(centre - q * b.centre_board_m()), q);
            let mut scene =
                Scene::from_flange(*rig, &Isometry3::identity(), &Isometry3::identity(), 0.0);
            scene.board = Some(b);
            scene.noise_seed = seed.wrapping_mul(1000) + k as u64 + 1;
            scene
        })
        .collect()
}

/// `n` hand-eye scenes: the board fixed on the table (base frame), the camera 20 cm from
/// it in `n` directions up to ~25° off the normal with varied spins; each with the flange
/// pose that puts the camera there through `hand_eye` (no needle drawn).
pub fn hand_eye_scenes(
    rig: &StereoRig,
    hand_eye: &Isometry3<f64>,
    n: usize,
    seed: u64,
) -> Vec<(Isometry3<f64>, Scene)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut board = Checkerboard::new(Isometry3::translation(0.25, -0.05, 0.0));
    board.base_from_board = Isometry3::translation(0.25, -0.05, 0.0);
    let centre = (board.base_from_board * Point3::from(board.centre_board_m())).coords;
    (0..n)
        .map(|k| {
            let dir = Vector3::new(rng.gen_range(-0.45..0.45), rng.gen_range(-0.45..0.45), 1.0)
                .normalize();
            let spin = rng.gen_range(-1.2..1.2);
            let cam = look_at(&(centre + dir * 0.2), &centre, spin);
            let flange = cam * hand_eye.inverse();
            let mut scene = Scene::from_flange(*rig, &flange, hand_eye, 0.0);
            scene.board = Some(board);
            scene.noise_seed = seed.wrapping_mul(1000) + k as u64 + 1;
            (flange, scene)
        })
        .collect()
}

/// A reach scene of the default cell (default hand-eye and needle, the camera at the base
/// origin): one target block `range_m` from the needle tip in a random direction that
/// keeps it in both views, its face turned toward the camera. Returns the scene and the
/// true target − tip vector in the camera frame.
pub fn reach_scene(rig: &StereoRig, range_m: f64, rng: &mut impl Rng) -> (Scene, Vector3<f64>) {
    let he = default_hand_eye();
    let mut scene = Scene::from_flange(*rig, &he.inverse(), &he, 0.0848);
    let Some(needle) = scene.needle else {
        return (scene, Vector3::zeros());
    };
    let tip = needle.tip_camera_m;
    let mut target = tip - needle.axis_camera * range_m;
    for _ in 0..1000 {
        // A direction within 35° of "along the needle, away from the camera".
        let d = -needle.axis_camera
            + Vector3::new(
                rng.gen_range(-0.7..0.7),
                rng.gen_range(-0.7..0.7),
                rng.gen_range(-0.7..0.7),
            );
        let cand = tip + d.normalize() * range_m;
        // Keep the whole face (±15 mm) in both images, away from the needle.
        let corners = [
            Vector3::new(0.015, 0.015, 0.0),
            Vector3::new(-0.015, 0.015, 0.0),
            Vector3::new(0.015, -0.015, 0.0),
            Vector3::new(-0.015, -0.015, 0.0),
        ];
        let inside = corners.iter().all(|c| {
            rig.project_both(&(cand + c))
                .map(|(l, r)| rig.inside(&l, 20.0) && rig.inside(&r, 20.0))
                .unwrap_or(false)
        });
        let (tl, _) = rig.project_both(&tip).unwrap_or_default();
        let (cl, _) = rig.project_both(&cand).unwrap_or_default();
        let clear = (cl - tl).norm() > 120.0 && cl.y < tl.y - 40.0;
        if inside && clear {
            target = cand;
            break;
        }
    }
    let cam_base = scene.base_from_camera.translation.vector;
    let block = TargetBlock::at(scene.to_base(&target)).facing(&cam_base, rng.gen_range(0.0..1.5));
    scene.blocks.push(block);
    (scene, target - tip)
}

/// Turns every face of `scene` by `slant_rad` from where it faces, about a random axis in
/// its plane through the cross centre (the target point stays): a mark seen at a slant.
pub fn slant_faces(scene: &mut Scene, slant_rad: f64, rng: &mut impl Rng) {
    for block in &mut scene.blocks {
        let phi = rng.gen_range(0.0..std::f64::consts::TAU);
        let axis = nalgebra::Unit::new_normalize(
            block.base_from_face.rotation * Vector3::new(phi.cos(), phi.sin(), 0.0),
        );
        let turn = UnitQuaternion::from_axis_angle(&axis, slant_rad);
        block.base_from_face.rotation = turn * block.base_from_face.rotation;
    }
}
