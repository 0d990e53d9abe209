//! Rectification of sparse points: raw pixels → rectified pixels with OpenCV's
//! `stereoRectify` (zero disparity, alpha 0) and `undistortPoints` with R and P.
//!
//! No image is remapped: detection runs on raw images and only the detected points are
//! mapped, which avoids the interpolation blur and bias of `remap`.

use nalgebra::{Matrix3, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Point2d, Size, TermCriteria, TermCriteria_Type, Vector};

use crate::camera::StereoRig;
use crate::cvx::{at, dist_mat, mat31, mat33, matrix3, points2d};
use crate::{Eye, Result, StereoError};

/// The rectified geometry of a rig and the mapping of raw points into it.
#[derive(Debug)]
pub struct Rectifier {
    rig: StereoRig,
    k: [Mat; 2],
    d: [Mat; 2],
    r: [Mat; 2],
    p: [Mat; 2],
    p_mats: [Mat; 2],
    r1: Matrix3<f64>,
    r2: Matrix3<f64>,
    f: f64,
    cx: f64,
    cy: f64,
    baseline_m: f64,
}

impl Rectifier {
    /// Computes the rectification of `rig`.
    pub fn new(rig: &StereoRig) -> Result<Self> {
        rig.validate("stereo rig")?;
        let k1 = mat33(&rig.left.matrix())?;
        let k2 = mat33(&rig.right.matrix())?;
        let d1 = dist_mat(&rig.left)?;
        let d2 = dist_mat(&rig.right)?;
        let size = Size::new(rig.size.width as i32, rig.size.height as i32);
        let (mut r1, mut r2, mut p1, mut p2, mut q) = (
            Mat::default(),
            Mat::default(),
            Mat::default(),
            Mat::default(),
            Mat::default(),
        );
        calib3d::stereo_rectify(
            &k1,
            &d1,
            &k2,
            &d2,
            size,
            &mat33(&rig.rotation_matrix())?,
            &mat31(&rig.translation())?,
            &mut r1,
            &mut r2,
            &mut p1,
            &mut p2,
            &mut q,
            calib3d::CALIB_ZERO_DISPARITY,
            0.0,
            size,
            None,
            None,
        )?;
        let f = at(&p1, 0, 0)?;
        let tx = at(&p2, 0, 3)?;
        let baseline_m = -tx / f;
        if !(f.is_finite() && f > 0.0 && baseline_m.is_finite() && baseline_m > 0.0) {
            return Err(StereoError::BadFile {
                path: "stereo rig".into(),
                reason: format!(
                    "rectification is not horizontal with the right eye at +x (f {f}, Tx {tx}); \
                     is the translation's sign right (OpenCV: about (−baseline, 0, 0))?"
                ),
            });
        }
        Ok(Rectifier {
            rig: *rig,
            r1: matrix3(&r1)?,
            r2: matrix3(&r2)?,
            cx: at(&p1, 0, 2)?,
            cy: at(&p1, 1, 2)?,
            k: [k1, k2],
            d: [d1, d2],
            r: [r1, r2],
            p_mats: [p1.clone(), p2.clone()],
            p: [p1, p2],
            f,
            baseline_m,
        })
    }

    /// The rig this was computed from.
    pub fn rig(&self) -> &StereoRig {
        &self.rig
    }

    /// Rectified focal length (px), the f of equations 2–3.
    pub fn focal_px(&self) -> f64 {
        self.f
    }

    /// Rectified principal point (px); the same for both eyes (zero disparity).
    pub fn principal_point(&self) -> (f64, f64) {
        (self.cx, self.cy)
    }

    /// Baseline of the rectified pair (m), the b of equation 2.
    pub fn baseline_m(&self) -> f64 {
        self.baseline_m
    }

    /// Rotation rectified-left ← left camera.
    pub fn r1(&self) -> &Matrix3<f64> {
        &self.r1
    }

    /// Projection matrices P1, P2 of the rectified pair.
    pub fn projections(&self) -> (&Mat, &Mat) {
        (&self.p_mats[0], &self.p_mats[1])
    }

    /// Maps raw (distorted) pixels of one eye to rectified pixels.
    pub fn rectify_points(&self, eye: Eye, raw: &[(f64, f64)]) -> Result<Vec<(f64, f64)>> {
        if raw.is_empty() {
            return Ok(Vec::new());
        }
        let i = match eye {
            Eye::Left => 0,
            Eye::Right => 1,
        };
        let src = points2d(raw);
        let mut dst: Vector<Point2d> = Vector::new();
        // undistortPoints stops after 5 iterations in OpenCV 4.6, which leaves ~0.1 px at
        // the image corners with ZED lenses; iterate to convergence instead.
        let criteria = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            200,
            1e-14,
        )?;
        calib3d::undistort_points_iter(
            &src, &mut dst, &self.k[i], &self.d[i], &self.r[i], &self.p[i], criteria,
        )?;
        Ok(dst.iter().map(|p| (p.x, p.y)).collect())
    }

    /// The inverse of [`Self::rectify_points`] for one point: a rectified pixel of `eye`
    /// back to its raw (distorted) pixel; `None` for a ray that does not leave the camera
    /// forward. Draws a rectified row (an epipolar line) on a raw image.
    pub fn unrectify_point(&self, eye: Eye, rectified: (f64, f64)) -> Option<(f64, f64)> {
        let (r, intrinsics) = match eye {
            Eye::Left => (&self.r1, &self.rig.left),
            Eye::Right => (&self.r2, &self.rig.right),
        };
        let ray = Vector3::new(
            (rectified.0 - self.cx) / self.f,
            (rectified.1 - self.cy) / self.f,
            1.0,
        );
        let p = intrinsics.project(&(r.transpose() * ray))?;
        Some((p.x, p.y))
    }

    /// Equations 2–3 of the paper on a rectified pair: depth from disparity, then x, y by
    /// the pinhole model. Returns the point in the rectified-left frame (m).
    pub fn triangulate_rectified(&self, l: (f64, f64), r: (f64, f64)) -> Vector3<f64> {
        let disparity = l.0 - r.0;
        let z = self.f * self.baseline_m / disparity;
        let v = 0.5 * (l.1 + r.1);
        Vector3::new((l.0 - self.cx) * z / self.f, (v - self.cy) * z / self.f, z)
    }

    /// Rectified-left frame → left camera frame.
    pub fn to_camera(&self, p_rect: &Vector3<f64>) -> Vector3<f64> {
        self.r1.transpose() * p_rect
    }

    /// Left camera frame → rectified-left frame.
    pub fn to_rectified(&self, p_cam: &Vector3<f64>) -> Vector3<f64> {
        self.r1 * p_cam
    }

    /// OpenCV's `triangulatePoints` with P1, P2 (the cross-check of equations 2–3); the
    /// point in the rectified-left frame (m).
    pub fn triangulate_opencv(&self, l: (f64, f64), r: (f64, f64)) -> Result<Vector3<f64>> {
        let a = points2d(&[l]);
        let b = points2d(&[r]);
        let mut out = Mat::default();
        calib3d::triangulate_points(&self.p[0], &self.p[1], &a, &b, &mut out)?;
        let w = at(&out, 3, 0)?;
        Ok(Vector3::new(
            at(&out, 0, 0)? / w,
            at(&out, 1, 0)? / w,
            at(&out, 2, 0)? / w,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{matrix_to_rows, rotation_from_rotvec};

    fn rig() -> StereoRig {
        let mut rig = StereoRig::zed_mini_hd720();
        rig.left.dist = [-0.17, 0.027, 0.0004, -0.0003, 0.0];
        rig.right.dist = [-0.16, 0.025, -0.0002, 0.0001, 0.0];
        rig.right.fx = 702.0;
        rig.right.cx = 648.0;
        rig.rotation = matrix_to_rows(&rotation_from_rotvec(&Vector3::new(0.002, 0.006, -0.001)));
        rig.translation_m = [-0.0628, 0.0001, -0.00003];
        rig
    }

    #[test]
    fn rectified_rows_agree_and_both_triangulations_match() {
        let rig = rig();
        let rect = Rectifier::new(&rig).unwrap();
        assert!((rect.baseline_m() - rig.baseline_m()).abs() < 1e-9);
        for p in [
            Vector3::new(0.03, 0.02, 0.09),
            Vector3::new(-0.01, -0.03, 0.18),
            Vector3::new(0.07, 0.05, 0.15),
        ] {
            let (l, r) = rig.project_both(&p).unwrap();
            let lr = rect.rectify_points(Eye::Left, &[(l.x, l.y)]).unwrap()[0];
            let rr = rect.rectify_points(Eye::Right, &[(r.x, r.y)]).unwrap()[0];
            assert!((lr.1 - rr.1).abs() < 1e-6, "rows {lr:?} {rr:?}");
            // And back to the raw pixels.
            for (eye, raw, rect_px) in [(Eye::Left, l, lr), (Eye::Right, r, rr)] {
                let back = rect.unrectify_point(eye, rect_px).unwrap();
                assert!(
                    (back.0 - raw.x).hypot(back.1 - raw.y) < 1e-6,
                    "{eye}: {back:?} vs {raw:?}"
                );
            }
            let eq = rect.to_camera(&rect.triangulate_rectified(lr, rr));
            let cv = rect.to_camera(&rect.triangulate_opencv(lr, rr).unwrap());
            assert!((eq - p).norm() < 1e-8, "{eq} vs {p}");
            assert!((cv - p).norm() < 1e-8, "{cv} vs {p}");
        }
    }

    #[test]
    fn wrong_translation_sign_is_refused() {
        let mut rig = rig();
        rig.translation_m[0] = 0.0628;
        assert!(Rectifier::new(&rig).is_err());
    }
}
