//! The true scene the simulated camera renders: the world's blocks and board, seen from the
//! true flange pose through the camera's true hand-eye transform, with the needle.

use hp_arm::{Arm, Isometry3, Joints};

use crate::camera::{default_hand_eye, Checkerboard, MotionBlur, Scene, TargetBlock};
use crate::world::World;

/// The scene of one frame: `flange` is the true flange pose (base frame), `seed` varies the
/// sensor noise from frame to frame.
pub fn scene(world: &World, flange: &Isometry3<f64>, seed: u64) -> Scene {
    let rig = hp_stereo::StereoRig::zed_mini_hd720();
    let mut scene = Scene::from_flange(
        rig,
        flange,
        &default_hand_eye(),
        world.tool.needle_length_mm * 1e-3,
    );
    for block in &world.blocks {
        for mark in &block.targets {
            let centre = block.target_position(mark);
            let mut face = TargetBlock::at(centre);
            face.base_from_face = Isometry3::from_parts(
                nalgebra::Translation3::from(centre),
                block.top_pose().rotation,
            );
            face.size_m = block.size_mm[0].min(block.size_mm[1]) * 1e-3;
            face.cross_half_length_m = mark.cross_arm_mm * 1e-3;
            face.line_width_m = mark.line_width_mm * 1e-3;
            // Validated when the world was read; a world built in code that is wrong
            // shows its cross.
            face.tag = mark.tag().ok().flatten();
            scene.blocks.push(face);
        }
    }
    if let Some(b) = &world.board {
        // The camera's board frame starts at the pattern's outer corner, one square before
        // the world's first inner corner.
        let s = b.square_mm * 1e-3;
        let mut board = Checkerboard::new(b.pose() * Isometry3::translation(-s, -s, 0.0));
        board.squares_x = b.inner_corners[0] + 1;
        board.squares_y = b.inner_corners[1] + 1;
        board.square_m = s;
        scene.board = Some(board);
    }
    scene.noise_seed = seed;
    // Validated when the world was read; a world built in code that is wrong draws plain.
    scene.photometry = world
        .camera
        .as_ref()
        .and_then(|c| c.photometry().ok())
        .unwrap_or_default();
    scene
}

/// The true left-camera poses (base frame) over an exposure that ends now, while the joints
/// move at `qd` (rad/s) from the true `q` (rad): the true kinematics at `q − qd·τ` for the
/// sub-frames' centres τ, oldest first. Empty when the arm is still.
pub fn exposure_path(arm: &Arm, q: &Joints, qd: &Joints, blur: &MotionBlur) -> Vec<Isometry3<f64>> {
    if qd.iter().all(|v| *v == 0.0) || blur.exposure_s <= 0.0 || blur.subframes == 0 {
        return Vec::new();
    }
    let hand_eye = default_hand_eye();
    let n = blur.subframes;
    (0..n)
        .map(|k| {
            let tau =
                blur.exposure_s * (n - k) as f64 / n as f64 - blur.exposure_s / (2 * n) as f64;
            let qk: Joints = std::array::from_fn(|i| q[i] - qd[i] * tau);
            arm.flange_pose(&qk) * hand_eye
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scene_carries_every_target_and_the_board_corners() {
        let world = World::default_world();
        let s = scene(&world, &Isometry3::identity(), 3);
        let targets = world.targets();
        assert_eq!(s.blocks.len(), targets.len());
        for (face, t) in s.blocks.iter().zip(&targets) {
            assert!((face.centre_base_m() - t.position).norm() < 1e-12);
        }
        let board = s.board.unwrap();
        let corners_cam: Vec<_> = board
            .corner_points()
            .iter()
            .map(|p| board.base_from_board * nalgebra::Point3::from(*p))
            .collect();
        let corners_world = world.board.as_ref().unwrap().corners();
        assert_eq!(corners_cam.len(), corners_world.len());
        for (a, b) in corners_cam.iter().zip(&corners_world) {
            assert!((a.coords - b).norm() < 1e-12);
        }
        assert_eq!(s.noise_seed, 3);
        assert!(s.photometry.is_off(), "no [camera] section, no effects");
    }

    #[test]
    fn the_camera_section_reaches_the_scene() {
        let text = format!(
            "{}\n[camera]\npreset = \"realistic\"\nseed = 4\n",
            crate::world::DEFAULT_WORLD_TOML
        );
        let world = World::from_toml(&text, "t").unwrap();
        let s = scene(&world, &Isometry3::identity(), 3);
        assert_eq!(s.photometry, crate::camera::Photometry::realistic(4));
        let e = World::from_toml(&format!("{text}gain = 0\n"), "t").unwrap_err();
        assert!(e.to_string().contains("camera.gain"), "{e}");
    }

    #[test]
    fn the_exposure_path_follows_the_joint_velocities_back_over_the_exposure() {
        let arm = Arm::new(hp_arm::DhParams::ur3(), hp_arm::Tool::needle(0.0848));
        let q = hp_arm::joints_from_deg(&[-20.0, -120.0, -60.0, -90.0, 90.0, 135.0]);
        let blur = MotionBlur {
            exposure_s: 0.01,
            subframes: 4,
        };
        assert!(exposure_path(&arm, &q, &[0.0; 6], &blur).is_empty());
        let qd = [0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
        let path = exposure_path(&arm, &q, &qd, &blur);
        assert_eq!(path.len(), 4);
        let now = arm.flange_pose(&q) * default_hand_eye();
        // The newest sub-frame is half a sub-frame before now, the oldest 3.5 earlier; the
        // camera moved between them at the speed the joints give it.
        let step = 0.01 / 4.0;
        let expected_newest = arm.flange_pose(&std::array::from_fn(|i| q[i] - qd[i] * step / 2.0))
            * default_hand_eye();
        assert!((path[3].translation.vector - expected_newest.translation.vector).norm() < 1e-12);
        let travelled = (path[3].translation.vector - path[0].translation.vector).norm();
        let speed = {
            let later =
                arm.flange_pose(&std::array::from_fn(|i| q[i] + qd[i] * 1e-6)) * default_hand_eye();
            (later.translation.vector - now.translation.vector).norm() / 1e-6
        };
        assert!(
            (travelled / (speed * 3.0 * step) - 1.0).abs() < 0.01,
            "{travelled} m"
        );
    }
}
