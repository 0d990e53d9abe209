//! The simulated ZED Mini: a renderer of side-by-side stereo frames and the frame server
//! hpd reads them from.
//!
//! # Layout
//! - [`Scene`]: everything one frame shows, in the frames the mock's world knows:
//!   the true left-camera pose in the robot base frame (true flange pose × true hand-eye,
//!   see [`Scene::from_flange`]), the needle in the camera frame, target blocks with their
//!   cross marks or fiducial tags ([`TagMark`]) and the calibration board in the base
//!   frame, and the optics.
//! - [`Renderer`]: pinhole + plumb_bob distortion, defocus blur, pixel-area anti-aliasing
//!   (edges integrated analytically, accurate to ~0.01 px), seeded noise. Only the regions
//!   of interest around visible objects are drawn.
//! - [`Photometry`]: the faults of a real camera in a real cell (light and shadow, a shiny
//!   needle with a rounded point, shot and read noise, gain, saturation, vignetting,
//!   flicker, motion blur, print faults), all off by default; [`Photometry::realistic`]
//!   is a ZED Mini in a lit cell. The world file's `[camera]` section sets them.
//! - [`serve`]: a TCP frame server speaking `hp_stereo::wire`; a frame is rendered only
//!   when a client asks for one, so an idle mock burns no CPU.
//!
//! # Mapping a world onto a scene
//! ```no_run
//! use hp_mock_robot::camera::{default_hand_eye, Scene, TargetBlock};
//! use hp_stereo::StereoRig;
//! # let flange_pose = nalgebra::Isometry3::identity();
//! let rig = StereoRig::zed_mini_hd720();            // true intrinsics
//! let hand_eye = default_hand_eye();                 // true flange → camera
//! let mut scene = Scene::from_flange(rig, &flange_pose, &hand_eye, 0.0848);
//! scene.blocks.push(TargetBlock::at(nalgebra::Vector3::new(0.3, 0.1, 0.02)));
//! ```

mod photometric;
mod render;
mod scene;
mod server;
mod tag;
mod views;

pub use photometric::{
    needle_radius, Illumination, Light, LightFrame, LightKind, MotionBlur, NeedleFinish,
    Photometry, Print, Sensor, REALISTIC_EXPOSURE_S, REALISTIC_FULL_WELL_E, REALISTIC_GAIN,
    REALISTIC_READ_NOISE_E, UR3_FLANGE_RADIUS_M,
};
pub use render::{phi, Renderer};
pub use scene::{
    default_hand_eye, Checkerboard, Needle, Optics, Scene, TargetBlock, DEFAULT_NEEDLE_RADIUS_M,
    DEFAULT_NEEDLE_TIP_LENGTH_M,
};
pub use server::{serve, serve_with, RenderCache};
pub use tag::TagMark;
pub use views::{hand_eye_scenes, look_at, reach_scene, slant_faces, stereo_calibration_scenes};

#[cfg(test)]
mod photometric_tests;
#[cfg(test)]
mod robust_tests;
#[cfg(test)]
mod tag_tests;
#[cfg(test)]
mod tests;
