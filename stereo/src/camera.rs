//! The stereo rig model: pinhole intrinsics with OpenCV's plumb_bob distortion, and the
//! right camera's pose relative to the left one.
//!
//! The same equations as OpenCV's `projectPoints`, in plain Rust, so the mock camera can
//! render with them and tests can check OpenCV against them.

use nalgebra::{Isometry3, Matrix3, Point2, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::{Result, StereoError};

/// Pinhole intrinsics (px) and plumb_bob distortion `[k1, k2, p1, p2, k3]` of one eye.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x (px).
    pub fx: f64,
    /// Focal length along y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Distortion `[k1, k2, p1, p2, k3]` (OpenCV order).
    pub dist: [f64; 5],
}

impl Intrinsics {
    /// The 3×3 camera matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Applies the distortion to normalised coordinates (x/z, y/z).
    pub fn distort_normalized(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (xd, yd)
    }

    /// Projects a point in this camera's frame (m) to raw (distorted) pixel coordinates.
    /// `None` when the point is not in front of the camera.
    pub fn project(&self, p: &Vector3<f64>) -> Option<Point2<f64>> {
        if p.z <= 1e-9 {
            return None;
        }
        let (xd, yd) = self.distort_normalized(p.x / p.z, p.y / p.z);
        Some(Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// Inverse of the distortion: raw pixel → undistorted normalised coordinates, by the same
    /// fixed-point iteration OpenCV uses (more iterations, for the renderer's sake).
    pub fn undistort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        let [k1, k2, p1, p2, k3] = self.dist;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            let nx = (xd - dx) / radial;
            let ny = (yd - dy) / radial;
            let done = (nx - x).abs() < 1e-13 && (ny - y).abs() < 1e-13;
            x = nx;
            y = ny;
            if done {
                break;
            }
        }
        (x, y)
    }

    /// Checks that every number is finite and the focal lengths are positive.
    pub fn validate(&self, what: &str) -> Result<()> {
        let all = [self.fx, self.fy, self.cx, self.cy];
        if all.iter().chain(self.dist.iter()).any(|v| !v.is_finite())
            || self.fx <= 0.0
            || self.fy <= 0.0
        {
            return Err(StereoError::BadFile {
                path: what.to_string(),
                reason: format!("intrinsics not finite or focal length not positive: {self:?}"),
            });
        }
        Ok(())
    }
}

/// Per-eye image size (px).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageSize {
    /// Width of one eye (px): half the side-by-side frame.
    pub width: u32,
    /// Height (px).
    pub height: u32,
}

/// A calibrated stereo rig. Convention of OpenCV's `stereoCalibrate`:
/// `X_right = rotation · X_left + translation_m`, so a right camera at +x gives a
/// translation of about `(−baseline, 0, 0)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StereoRig {
    /// Size of each eye's image.
    pub size: ImageSize,
    /// Left eye.
    pub left: Intrinsics,
    /// Right eye.
    pub right: Intrinsics,
    /// Rotation right ← left (row-major 3×3).
    pub rotation: [[f64; 3]; 3],
    /// Translation right ← left (m).
    pub translation_m: [f64; 3],
}

impl StereoRig {
    /// A ZED Mini at HD720 with textbook numbers: fx = fy = 700 px, principal point at the
    /// centre, 63 mm baseline, no rotation, mild barrel distortion.
    pub fn zed_mini_hd720() -> Self {
        let eye = |cx: f64| Intrinsics {
            fx: 700.0,
            fy: 700.0,
            cx,
            cy: 360.0,
            dist: [-0.04, 0.01, 0.0, 0.0, 0.0],
        };
        StereoRig {
            size: ImageSize {
                width: 1280,
                height: 720,
            },
            left: eye(640.0),
            right: eye(640.0),
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation_m: [-0.063, 0.0, 0.0],
        }
    }

    /// Rotation right ← left as a matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        let r = &self.rotation;
        Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        )
    }

    /// Translation right ← left (m).
    pub fn translation(&self) -> Vector3<f64> {
        Vector3::from(self.translation_m)
    }

    /// Distance between the optical centres (m).
    pub fn baseline_m(&self) -> f64 {
        self.translation().norm()
    }

    /// A point in the left camera frame expressed in the right camera frame.
    pub fn to_right(&self, p_left: &Vector3<f64>) -> Vector3<f64> {
        self.rotation_matrix() * p_left + self.translation()
    }

    /// Projects a point of the left camera frame (m) into both raw images.
    pub fn project_both(&self, p_left: &Vector3<f64>) -> Option<(Point2<f64>, Point2<f64>)> {
        Some((
            self.left.project(p_left)?,
            self.right.project(&self.to_right(p_left))?,
        ))
    }

    /// True when a raw pixel lies inside the image with `margin_px` to spare.
    pub fn inside(&self, p: &Point2<f64>, margin_px: f64) -> bool {
        p.x >= margin_px
            && p.y >= margin_px
            && p.x <= self.size.width as f64 - 1.0 - margin_px
            && p.y <= self.size.height as f64 - 1.0 - margin_px
    }

    /// Checks numbers and the rotation's orthonormality.
    pub fn validate(&self, what: &str) -> Result<()> {
        self.left.validate(what)?;
        self.right.validate(what)?;
        let r = self.rotation_matrix();
        let t = self.translation();
        let ortho = (r.transpose() * r - Matrix3::identity()).abs().max();
        if !r.iter().chain(t.iter()).all(|v| v.is_finite())
            || ortho > 1e-6
            || (r.determinant() - 1.0).abs() > 1e-6
        {
            return Err(StereoError::BadFile {
                path: what.to_string(),
                reason: format!("rotation is not a rotation (|RᵀR − I| = {ortho:e})"),
            });
        }
        if self.baseline_m() < 1e-3 || self.size.width == 0 || self.size.height == 0 {
            return Err(StereoError::BadFile {
                path: what.to_string(),
                reason: format!(
                    "baseline {:.6} m or image size {}x{} is degenerate",
                    self.baseline_m(),
                    self.size.width,
                    self.size.height
                ),
            });
        }
        Ok(())
    }
}

/// The nominal ZED Mini mount of the cell: the left camera's pose in the flange frame
/// (OpenCV's cam2gripper), as the bracket holds it. The ZED Mini sits beside the flange,
/// diagonally above the needle, looking along it at 20°: with the default 84.8 mm needle
/// the tip is at (31.5, 25, 90) mm in the left camera frame — on the mid-plane between the
/// lenses, 90 mm deep, in the lower half of both images — and a target 100 mm beyond the
/// tip is near the image centres. Good enough to plan calibration views before the
/// hand-eye calibration measures the true mount; the mock renders through it as its truth.
pub fn default_hand_eye() -> Isometry3<f64> {
    hand_eye_for_needle(0.0848)
}

fn hand_eye_for_needle(needle_m: f64) -> Isometry3<f64> {
    let tilt = 20f64.to_radians();
    let (s, c) = tilt.sin_cos();
    // Flange axes expressed in the camera frame (columns).
    let r_cam_flange = Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c);
    let tip_cam = Vector3::new(0.0315, 0.025, 0.090);
    let flange_origin_cam = tip_cam - r_cam_flange * Vector3::new(0.0, 0.0, needle_m);
    let camera_from_flange = Isometry3::from_parts(
        Translation3::from(flange_origin_cam),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r_cam_flange)),
    );
    camera_from_flange.inverse()
}

/// Rotation matrix from a Rodrigues vector (rad).
pub fn rotation_from_rotvec(v: &Vector3<f64>) -> Matrix3<f64> {
    *Rotation3::new(*v).matrix()
}

/// Rodrigues vector (rad) of a rotation matrix.
pub fn rotvec_from_rotation(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix(r).scaled_axis()
}

/// Row-major array of a 3×3 matrix.
pub fn matrix_to_rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort() {
        let mut k = StereoRig::zed_mini_hd720().left;
        k.dist = [-0.17, 0.027, 0.001, -0.0005, 0.0];
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.5, 0.4), (0.8, 0.45)] {
            let p = k.project(&Vector3::new(x, y, 1.0)).unwrap();
            let (ux, uy) = k.undistort_pixel(p.x, p.y);
            assert!(
                (ux - x).abs() < 1e-9 && (uy - y).abs() < 1e-9,
                "{x} {y} → {ux} {uy}"
            );
        }
    }

    #[test]
    fn default_rig_is_valid() {
        let rig = StereoRig::zed_mini_hd720();
        rig.validate("default").unwrap();
        assert!((rig.baseline_m() - 0.063).abs() < 1e-12);
    }
}
