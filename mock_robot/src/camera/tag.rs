//! A fiducial tag printed on a block's face, drawn like the cross: analytically.
//!
//! The tag is a union of axis-aligned square cells on the face. Convolved with the
//! renderer's Gaussian (defocus blur plus the pixel's area, mapped onto the face by the
//! local scale along each face axis), one black cell's coverage at a face point is the
//! product of two differences of the normal CDF, exactly; the tag's is their sum over
//! the black cells within reach of the blur. Edges therefore land where perspective puts
//! them with the renderer's sub-pixel accuracy.
//!
//! The bitmap is OpenCV's own (`hp_stereo::TagBitmap`, drawn by aruco's `drawMarker` from
//! the family's dictionary), so the renderer and the detector agree by construction.
//!
//! Face frame: the tag's centre at the origin, the printed tag's "right" along +x and its
//! "up" along +y, z out of the face (toward a camera that sees it): bitmap row 0 is at
//! the largest y, column 0 at the smallest x.

use hp_stereo::{StereoError, TagBitmap, TagFamily};
use nalgebra::Vector3;

use super::render::phi;

/// Where [`phi`] saturates (σ): cells farther than this from a point do not reach it.
const REACH_SIGMA: f64 = 8.5;

/// A tag on a face.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagMark {
    /// Its family.
    pub family: TagFamily,
    /// Its id.
    pub id: u32,
    /// Edge of the black square (m).
    pub size_m: f64,
    /// Its cells, from the family's dictionary.
    pub bitmap: TagBitmap,
}

impl TagMark {
    /// Tag `id` of `family` with a black square of `size_m`.
    pub fn new(family: TagFamily, id: u32, size_m: f64) -> Result<TagMark, StereoError> {
        if !(size_m.is_finite() && size_m > 0.0) {
            return Err(StereoError::InvalidParameter {
                name: "tag size",
                value: size_m,
                reason: "must be positive",
            });
        }
        Ok(TagMark {
            family,
            id,
            size_m,
            bitmap: TagBitmap::new(family, id)?,
        })
    }

    /// The black square's corners in the face frame (m), in aruco's order: the printed
    /// top-left, top-right, bottom-right, bottom-left.
    pub fn corners_face_m(&self) -> [Vector3<f64>; 4] {
        let a = self.size_m / 2.0;
        [
            Vector3::new(-a, a, 0.0),
            Vector3::new(a, a, 0.0),
            Vector3::new(a, -a, 0.0),
            Vector3::new(-a, -a, 0.0),
        ]
    }

    /// The share of black ink (0–1) at face point (`u`, `v`) (m), blurred by a Gaussian
    /// of 1/`sx` and 1/`sy` (m) along the face's x and y.
    pub fn coverage(&self, u: f64, v: f64, sx: f64, sy: f64) -> f64 {
        let n = self.bitmap.cells as i64;
        let cell = self.size_m / n as f64;
        let half = self.size_m / 2.0;
        // Column c spans x in [−half + c·cell, −half + (c+1)·cell]; row r spans y in
        // [half − (r+1)·cell, half − r·cell].
        let (reach_u, reach_v) = (REACH_SIGMA / sx, REACH_SIGMA / sy);
        let col = |x: f64| ((x + half) / cell).floor() as i64;
        let row = |y: f64| ((half - y) / cell).floor() as i64;
        let (c0, c1) = (col(u - reach_u).max(0), col(u + reach_u).min(n - 1));
        let (r0, r1) = (row(v + reach_v).max(0), row(v - reach_v).min(n - 1));
        if c0 > c1 || r0 > r1 {
            return 0.0;
        }
        let mut dark = 0.0;
        for r in r0..=r1 {
            let top = half - r as f64 * cell;
            let vr = phi((top - v) * sy) - phi((top - cell - v) * sy);
            if vr <= 0.0 {
                continue;
            }
            for c in c0..=c1 {
                if !self.bitmap.is_black(r, c) {
                    continue;
                }
                let left = -half + c as f64 * cell;
                let uc = phi((left + cell - u) * sx) - phi((left - u) * sx);
                dark += uc * vr;
            }
        }
        dark.clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sharp_coverage_follows_the_bitmap_and_blur_is_symmetric() {
        let t = TagMark::new(TagFamily::AprilTag36h11, 3, 0.016).unwrap();
        let cell = 0.002;
        let sharp = 1e6; // σ = 1 µm
        for r in 0..8 {
            for c in 0..8 {
                let (u, v) = (
                    -0.008 + (c as f64 + 0.5) * cell,
                    0.008 - (r as f64 + 0.5) * cell,
                );
                let want = if t.bitmap.is_black(r, c) { 1.0 } else { 0.0 };
                assert!(
                    (t.coverage(u, v, sharp, sharp) - want).abs() < 1e-9,
                    "{r} {c}"
                );
            }
        }
        // Outside: white. On the outer edge: half.
        assert!(t.coverage(0.0095, 0.0, sharp, sharp) < 1e-12);
        assert!((t.coverage(-0.008, 0.0, sharp, sharp) - 0.5).abs() < 1e-9);
        // The black border's edge: a blurred step is antisymmetric about it.
        let s = 1.0 / 2e-4;
        let (a, b) = (
            t.coverage(0.008 - 1e-4, 0.0, s, s),
            t.coverage(0.008 + 1e-4, 0.0, s, s),
        );
        assert!((a + b - 1.0).abs() < 1e-6, "{a} {b}");
        assert!(TagMark::new(TagFamily::AprilTag36h11, 3, 0.0).is_err());
    }
}
