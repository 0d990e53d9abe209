//! What the simulated camera sees, in the frames the mock world uses.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use hp_stereo::StereoRig;

use super::photometric::Photometry;
use super::tag::TagMark;

/// Radius of the default needle's shaft (m): a 0.8 mm needle.
pub const DEFAULT_NEEDLE_RADIUS_M: f64 = 0.0004;
/// Length of the default needle's conical point (m).
pub const DEFAULT_NEEDLE_TIP_LENGTH_M: f64 = 0.004;

/// The true hand-eye transform of the default cell: the nominal ZED Mini mount, which the
/// simulated camera has exactly.
pub use hp_stereo::default_hand_eye;

/// The needle as the camera sees it. It is rigid on the flange, so in the camera frame it
/// does not move when the arm does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Needle {
    /// The apex in the left camera frame (m).
    pub tip_camera_m: Vector3<f64>,
    /// Unit vector from the tip back along the shaft toward the flange (camera frame).
    pub axis_camera: Vector3<f64>,
    /// Visible length from the tip back to the flange (m).
    pub length_m: f64,
    /// Shaft radius (m).
    pub radius_m: f64,
    /// Length of the conical point (m): the radius falls linearly to 0 at the apex.
    pub tip_length_m: f64,
    /// Grey level (a dark, matt needle).
    pub gray: f64,
}

impl Needle {
    /// An axial needle of `length_m` on the flange z axis, seen through `flange_from_camera`.
    pub fn axial(flange_from_camera: &Isometry3<f64>, length_m: f64) -> Needle {
        let camera_from_flange = flange_from_camera.inverse();
        Needle {
            tip_camera_m: camera_from_flange
                .transform_point(&[0.0, 0.0, length_m].into())
                .coords,
            axis_camera: camera_from_flange.rotation * Vector3::new(0.0, 0.0, -1.0),
            length_m,
            radius_m: DEFAULT_NEEDLE_RADIUS_M,
            tip_length_m: DEFAULT_NEEDLE_TIP_LENGTH_M,
            gray: 35.0,
        }
    }
}

/// A target block: a light square face with a dark cross (two lines crossing at its
/// centre), as in the paper's real experiment, or a fiducial tag. Only the face is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetBlock {
    /// Pose of the face in the base frame: origin at the cross centre (the target point),
    /// x and y along the two lines, z the face normal (toward the camera).
    pub base_from_face: Isometry3<f64>,
    /// Side of the square face (m).
    pub size_m: f64,
    /// Half length of each line of the cross (m).
    pub cross_half_length_m: f64,
    /// Width of the lines (m).
    pub line_width_m: f64,
    /// Grey level of the face.
    pub face_gray: f64,
    /// Grey level of the lines (and of a tag's black cells).
    pub line_gray: f64,
    /// A tag printed instead of the cross, centred at the face's origin, its x and y
    /// along the face's (see [`TagMark`]).
    pub tag: Option<TagMark>,
}

impl TargetBlock {
    /// A 20 mm face with a 14 mm × 0.6 mm cross, centred at `centre_base_m`, facing +z of
    /// the base frame.
    pub fn at(centre_base_m: Vector3<f64>) -> TargetBlock {
        TargetBlock {
            base_from_face: Isometry3::translation(
                centre_base_m.x,
                centre_base_m.y,
                centre_base_m.z,
            ),
            size_m: 0.020,
            cross_half_length_m: 0.007,
            line_width_m: 0.0006,
            face_gray: 215.0,
            line_gray: 40.0,
            tag: None,
        }
    }

    /// The same block with its face turned toward a camera at `camera_base_m` (rotated
    /// about the cross centre by `spin_rad` about the normal).
    pub fn facing(mut self, camera_base_m: &Vector3<f64>, spin_rad: f64) -> TargetBlock {
        let c = self.base_from_face.translation.vector;
        let normal = (camera_base_m - c).normalize();
        let look = UnitQuaternion::rotation_between(&Vector3::z(), &normal).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        });
        let spin = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), spin_rad);
        self.base_from_face = Isometry3::from_parts(Translation3::from(c), look * spin);
        self
    }

    /// The target point (cross centre) in the base frame (m).
    pub fn centre_base_m(&self) -> Vector3<f64> {
        self.base_from_face.translation.vector
    }
}

/// A planar checkerboard for calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checkerboard {
    /// Pose in the base frame: origin at the pattern's outer corner, x along the
    /// `squares_x` direction, y along `squares_y`, z the normal (toward the camera).
    pub base_from_board: Isometry3<f64>,
    /// Squares along x.
    pub squares_x: u32,
    /// Squares along y.
    pub squares_y: u32,
    /// Side of a square (m).
    pub square_m: f64,
    /// White margin around the pattern (m).
    pub margin_m: f64,
    /// Grey of the dark squares.
    pub dark: f64,
    /// Grey of the light squares and margin.
    pub light: f64,
}

impl Checkerboard {
    /// 10 × 7 squares of 8 mm (9 × 6 inner corners, no 180° symmetry) at `pose`.
    pub fn new(base_from_board: Isometry3<f64>) -> Checkerboard {
        Checkerboard {
            base_from_board,
            squares_x: 10,
            squares_y: 7,
            square_m: 0.008,
            margin_m: 0.008,
            dark: 30.0,
            light: 220.0,
        }
    }

    /// Inner corners (columns, rows), as OpenCV's pattern size.
    pub fn inner_corners(&self) -> (u32, u32) {
        (self.squares_x - 1, self.squares_y - 1)
    }

    /// Inner corners in the board frame (m), row by row, the order of OpenCV's detectors
    /// for an unrotated view.
    pub fn corner_points(&self) -> Vec<Vector3<f64>> {
        let (cx, cy) = self.inner_corners();
        (1..=cy)
            .flat_map(|j| (1..=cx).map(move |i| Vector3::new(i as f64, j as f64, 0.0)))
            .map(|p| p * self.square_m)
            .collect()
    }

    /// Centre of the pattern in the board frame (m).
    pub fn centre_board_m(&self) -> Vector3<f64> {
        Vector3::new(
            self.squares_x as f64 * self.square_m / 2.0,
            self.squares_y as f64 * self.square_m / 2.0,
            0.0,
        )
    }
}

/// Lens and sensor effects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Optics {
    /// Grey level of the background (the table).
    pub background_gray: f64,
    /// Standard deviation of the additive sensor noise (DN); the photometric sensor model
    /// ([`Photometry::sensor`]) replaces it when on.
    pub noise_dn: f64,
    /// Distance in best focus (m).
    pub focus_m: f64,
    /// Defocus blur σ per dioptre of defocus, |1/z − 1/focus| (px·m).
    pub blur_px_per_diopter: f64,
    /// Blur σ in focus: lens and demosaicking (px).
    pub min_blur_px: f64,
}

impl Default for Optics {
    fn default() -> Self {
        Optics {
            background_gray: 120.0,
            noise_dn: 2.0,
            focus_m: 0.15,
            blur_px_per_diopter: 0.25,
            min_blur_px: 0.5,
        }
    }
}

impl Optics {
    /// Gaussian blur σ (px) of an object at depth `z_m`, pixel area included.
    pub fn sigma_px(&self, z_m: f64) -> f64 {
        let defocus = self.blur_px_per_diopter * (1.0 / z_m.max(1e-3) - 1.0 / self.focus_m).abs();
        (self.min_blur_px.powi(2) + defocus.powi(2) + 1.0 / 12.0).sqrt()
    }
}

/// Everything one frame shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The true camera: intrinsics, distortion, and the right eye relative to the left.
    pub rig: StereoRig,
    /// True pose of the left camera in the base frame: true flange pose × true hand-eye.
    pub base_from_camera: Isometry3<f64>,
    /// The needle, if mounted (camera frame).
    pub needle: Option<Needle>,
    /// Target blocks (base frame).
    pub blocks: Vec<TargetBlock>,
    /// The calibration board, if placed (base frame).
    pub board: Option<Checkerboard>,
    /// Blur, noise, background.
    pub optics: Optics,
    /// Seed of this frame's noise; the server mixes in a frame counter.
    pub noise_seed: u64,
    /// Light, sensor, motion and print effects (all off by default).
    pub photometry: Photometry,
    /// True left-camera poses in the base frame over the exposure, oldest first, when the
    /// arm moves during it; empty for a still frame. Used when motion blur is on.
    pub exposure_path: Vec<Isometry3<f64>>,
}

impl Scene {
    /// A scene seen from a flange pose through a hand-eye transform, with an axial needle
    /// of `needle_m` (0 for none). No blocks and no board yet.
    pub fn from_flange(
        rig: StereoRig,
        base_from_flange: &Isometry3<f64>,
        flange_from_camera: &Isometry3<f64>,
        needle_m: f64,
    ) -> Scene {
        Scene {
            rig,
            base_from_camera: base_from_flange * flange_from_camera,
            needle: (needle_m > 0.0).then(|| Needle::axial(flange_from_camera, needle_m)),
            blocks: Vec::new(),
            board: None,
            optics: Optics::default(),
            noise_seed: 1,
            photometry: Photometry::default(),
            exposure_path: Vec::new(),
        }
    }

    /// The default cell seen from the camera itself: default rig, hand-eye and needle,
    /// the camera at the base origin (handy for tests that think in the camera frame).
    pub fn camera_only() -> Scene {
        let he = default_hand_eye();
        Scene::from_flange(StereoRig::zed_mini_hd720(), &he.inverse(), &he, 0.0848)
    }

    /// The true needle tip in the base frame (m).
    pub fn tip_base_m(&self) -> Option<Vector3<f64>> {
        self.needle.map(|n| {
            self.base_from_camera
                .transform_point(&n.tip_camera_m.into())
                .coords
        })
    }

    /// A base-frame point in the left camera frame (m).
    pub fn to_camera(&self, p_base: &Vector3<f64>) -> Vector3<f64> {
        self.base_from_camera
            .inverse_transform_point(&(*p_base).into())
            .coords
    }

    /// A left-camera-frame point in the base frame (m).
    pub fn to_base(&self, p_cam: &Vector3<f64>) -> Vector3<f64> {
        self.base_from_camera
            .transform_point(&(*p_cam).into())
            .coords
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_needle_tip_is_where_documented() {
        let he = default_hand_eye();
        let n = Needle::axial(&he, 0.0848);
        assert!((n.tip_camera_m - Vector3::new(0.0315, 0.025, 0.090)).norm() < 1e-12);
        let scene = Scene::camera_only();
        let tip = scene.tip_base_m().unwrap();
        assert!((scene.to_camera(&tip) - n.tip_camera_m).norm() < 1e-12);
        // The tip is inside both images with margin.
        let (l, r) = scene.rig.project_both(&n.tip_camera_m).unwrap();
        assert!(
            scene.rig.inside(&l, 100.0) && scene.rig.inside(&r, 100.0),
            "{l} {r}"
        );
    }
}
