//! Fiducial targets: AprilTag 36h11 markers through OpenCV's aruco module.
//!
//! A tag is found and decoded by `aruco::detectMarkers` (its id names the target, so
//! several tags in view are told apart without a coarse estimate), its corners refined
//! by `cornerSubPix`. For the measurement the four outer edges of the black square are
//! then sampled at sub-pixel precision (the centroid of the intensity gradient across
//! each edge, re-centred until stable, unbiased under any symmetric blur) and the points
//! of each edge returned, so the caller fits straight lines *after* undistortion and
//! rectification, where the images of the square's edges are exactly straight: the
//! corners are the lines' intersections, the centre their diagonals' (both exact under
//! perspective), and the lines' scatter is the corners' uncertainty.
//!
//! The bitmap of a tag ([`TagBitmap`]) comes from the same dictionary through
//! `aruco::drawMarker`, so a rendered or printed tag and the detector agree by
//! construction.
//!
//! Corner order is aruco's: the printed tag's top-left, top-right, bottom-right,
//! bottom-left (clockwise as seen). The tag's own frame puts x from corner 0 to corner 1
//! ("right"), y from corner 3 to corner 0 ("up") and z out of the printed face.

use opencv::core::{Mat, Point2f, Ptr, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::detect::LineFit;
use crate::image::GrayView;
use crate::{Eye, Feature, Result, StereoError};

/// A tag family. Only AprilTag 36h11 for now: the family the field's tools default to, 587
/// codes with a minimum Hamming distance of 11 (no false decode in practice).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum TagFamily {
    /// AprilTag 36h11: 6 × 6 data bits inside a one-cell black border (8 × 8 cells).
    #[default]
    #[serde(rename = "apriltag_36h11")]
    AprilTag36h11,
}

impl TagFamily {
    /// The family's name as files and the command line spell it.
    pub fn name(self) -> &'static str {
        match self {
            TagFamily::AprilTag36h11 => "apriltag_36h11",
        }
    }

    /// Cells along the black square's edge (data bits plus the black border).
    pub fn cells(self) -> usize {
        match self {
            TagFamily::AprilTag36h11 => 8,
        }
    }

    /// Number of ids (0 to this − 1).
    pub fn codes(self) -> u32 {
        match self {
            TagFamily::AprilTag36h11 => 587,
        }
    }

    fn dictionary(self) -> Result<Ptr<opencv::aruco::Dictionary>> {
        let name = match self {
            TagFamily::AprilTag36h11 => {
                opencv::aruco::PREDEFINED_DICTIONARY_NAME::DICT_APRILTAG_36h11
            }
        };
        Ok(opencv::aruco::get_predefined_dictionary(name)?)
    }

    /// Checks that `id` is one of the family's codes.
    pub fn check_id(self, id: u32) -> Result<()> {
        if id < self.codes() {
            Ok(())
        } else {
            Err(StereoError::InvalidParameter {
                name: "tag id",
                value: id as f64,
                reason: "not a code of the tag family (apriltag_36h11 has ids 0 to 586)",
            })
        }
    }
}

impl std::fmt::Display for TagFamily {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for TagFamily {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "apriltag_36h11" | "tag36h11" | "36h11" => Ok(TagFamily::AprilTag36h11),
            _ => Err(format!("unknown tag family {s:?} (known: apriltag_36h11)")),
        }
    }
}

/// The black-and-white cells of one tag (border included), row by row from the printed
/// top-left. Small and `Copy`, so a scene can carry it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TagBitmap {
    /// Cells along an edge (8 for 36h11).
    pub cells: u8,
    /// Bit `row * cells + col` set where the cell is black.
    pub black: u64,
}

impl TagBitmap {
    /// The bitmap of `id` in `family`, drawn by OpenCV's own dictionary.
    pub fn new(family: TagFamily, id: u32) -> Result<TagBitmap> {
        family.check_id(id)?;
        let n = family.cells();
        let dict = family.dictionary()?;
        let mut img = Mat::default();
        // One pixel per cell, a one-cell border.
        opencv::aruco::draw_marker(&dict, id as i32, n as i32, &mut img, 1)?;
        if img.rows() != n as i32 || img.cols() != n as i32 {
            return Err(StereoError::Refinement {
                feature: Feature::Tag,
                eye: Eye::Left,
                reason: format!(
                    "drawMarker gave {}x{} cells, not {n}",
                    img.cols(),
                    img.rows()
                ),
            });
        }
        let mut black = 0u64;
        for r in 0..n {
            for c in 0..n {
                if *img.at_2d::<u8>(r as i32, c as i32)? < 128 {
                    black |= 1 << (r * n + c);
                }
            }
        }
        Ok(TagBitmap {
            cells: n as u8,
            black,
        })
    }

    /// Whether cell (`row`, `col`) is black; cells outside the tag are white.
    pub fn is_black(&self, row: i64, col: i64) -> bool {
        let n = self.cells as i64;
        (0..n).contains(&row) && (0..n).contains(&col) && self.black >> (row * n + col) & 1 == 1
    }
}

/// One tag in one raw image.
#[derive(Debug, Clone, PartialEq)]
pub struct TagDetection {
    /// The decoded id.
    pub id: u32,
    /// Corners from aruco with `cornerSubPix` (raw px), in aruco's order.
    pub corners: [(f64, f64); 4],
    /// Sub-pixel points on each edge of the black square (raw px): edge k runs from
    /// corner k to corner k + 1.
    pub edges: [Vec<(f64, f64)>; 4],
}

impl TagDetection {
    /// The corners from straight lines fitted to the edge points in raw pixels (corner k
    /// where edges k − 1 and k meet); `None` where an edge has too few points. Lens
    /// distortion bends the edges slightly: the measurer fits after rectification.
    pub fn refined_corners(&self) -> Option<[(f64, f64); 4]> {
        let fits: Vec<LineFit> = self
            .edges
            .iter()
            .map(|e| LineFit::fit(e))
            .collect::<Option<_>>()?;
        let mut out = [(0.0, 0.0); 4];
        for (k, c) in out.iter_mut().enumerate() {
            *c = fits[(k + 3) % 4].intersect(&fits[k])?;
        }
        Some(out)
    }
}

/// A tag as a measurement's target: which tag, and which point of its plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagTarget {
    /// Its family.
    pub family: TagFamily,
    /// Its id; `None` takes the one tag in view (or the one nearest a hint).
    pub id: Option<u32>,
    /// Edge of the black square (m); needed only for an offset.
    pub size_m: f64,
    /// The target point on the tag's plane from its centre, along the tag's x and y (m).
    pub offset_m: [f64; 2],
}

impl TagTarget {
    /// The centre of tag `id` of `family` (of `size_m`).
    pub fn centre(family: TagFamily, id: Option<u32>, size_m: f64) -> TagTarget {
        TagTarget {
            family,
            id,
            size_m,
            offset_m: [0.0, 0.0],
        }
    }

    /// Checks the id, the size and the offset.
    pub fn validate(&self) -> Result<()> {
        if let Some(id) = self.id {
            self.family.check_id(id)?;
        }
        let offset = self.offset_m[0] != 0.0 || self.offset_m[1] != 0.0;
        if !self
            .offset_m
            .iter()
            .all(|v| v.is_finite() && v.abs() <= 1.0)
        {
            return Err(StereoError::InvalidParameter {
                name: "tag target offset",
                value: self.offset_m[0].abs().max(self.offset_m[1].abs()),
                reason: "must be finite and within 1 m",
            });
        }
        if offset && !(self.size_m.is_finite() && self.size_m > 0.0) {
            return Err(StereoError::InvalidParameter {
                name: "tag size",
                value: self.size_m,
                reason: "a target offset from the tag's centre needs the tag's size (> 0)",
            });
        }
        Ok(())
    }

    /// The target point in tag units (the tag's edge = 1).
    pub fn offset_units(&self) -> (f64, f64) {
        if self.offset_m == [0.0, 0.0] {
            (0.0, 0.0)
        } else {
            (
                self.offset_m[0] / self.size_m,
                self.offset_m[1] / self.size_m,
            )
        }
    }
}

/// Settings of the tag detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagDetectorConfig {
    /// Smallest accepted edge of the black square in the image (px).
    pub min_side_px: f64,
    /// Fewest edge points kept per edge.
    pub min_edge_points: usize,
    /// Features closer than this to the image border are refused (px).
    pub border_margin_px: f64,
}

impl Default for TagDetectorConfig {
    fn default() -> Self {
        TagDetectorConfig {
            min_side_px: 16.0,
            min_edge_points: 6,
            border_margin_px: 6.0,
        }
    }
}

/// Finds and decodes every tag of `family` in a raw grey image. Tags too small, too near
/// the border or whose edges cannot be refined are left out (logged at debug).
pub fn detect_tags(
    img: &GrayView,
    family: TagFamily,
    cfg: &TagDetectorConfig,
) -> Result<Vec<TagDetection>> {
    let mat = Mat::new_rows_cols_with_data(img.height as i32, img.width as i32, img.data)?;
    let dict = family.dictionary()?;
    let mut params = opencv::aruco::DetectorParameters::create()?;
    params.set_corner_refinement_method(
        opencv::aruco::CornerRefineMethod::CORNER_REFINE_SUBPIX as i32,
    );
    params.set_corner_refinement_win_size(4);
    params.set_corner_refinement_max_iterations(50);
    params.set_corner_refinement_min_accuracy(0.01);
    let mut corners: Vector<Vector<Point2f>> = Vector::new();
    let mut ids: Vector<i32> = Vector::new();
    let mut rejected: Vector<Vector<Point2f>> = Vector::new();
    opencv::aruco::detect_markers(&mat, &dict, &mut corners, &mut ids, &params, &mut rejected)?;
    let mut out = Vec::new();
    for (quad, id) in corners.iter().zip(ids.iter()) {
        if quad.len() != 4 || id < 0 {
            continue;
        }
        let mut c = [(0.0, 0.0); 4];
        for (k, p) in quad.iter().enumerate() {
            c[k] = (p.x as f64, p.y as f64);
        }
        let m = cfg.border_margin_px;
        let inside = c.iter().all(|p| {
            p.0 >= m
                && p.1 >= m
                && p.0 <= img.width as f64 - 1.0 - m
                && p.1 <= img.height as f64 - 1.0 - m
        });
        let shortest = (0..4)
            .map(|k| dist(c[k], c[(k + 1) % 4]))
            .fold(f64::INFINITY, f64::min);
        if !inside || shortest < cfg.min_side_px {
            tracing::debug!(id, shortest, inside, "tag too small or at the border");
            continue;
        }
        match refine_edges(img, &c, family.cells() as f64, cfg) {
            Some(edges) => out.push(TagDetection {
                id: id as u32,
                corners: c,
                edges,
            }),
            None => tracing::debug!(id, "tag edges not refined"),
        }
    }
    Ok(out)
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// Sub-pixel points on the four outer edges of the black square.
fn refine_edges(
    img: &GrayView,
    c: &[(f64, f64); 4],
    cells: f64,
    cfg: &TagDetectorConfig,
) -> Option<[Vec<(f64, f64)>; 4]> {
    let centre = (
        c.iter().map(|p| p.0).sum::<f64>() / 4.0,
        c.iter().map(|p| p.1).sum::<f64>() / 4.0,
    );
    let mut edges: [Vec<(f64, f64)>; 4] = Default::default();
    for k in 0..4 {
        let (a, b) = (c[k], c[(k + 1) % 4]);
        let len = dist(a, b);
        let dir = ((b.0 - a.0) / len, (b.1 - a.1) / len);
        // Outward normal: away from the tag's centre.
        let mut n = (-dir.1, dir.0);
        let mid = ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0);
        if (mid.0 - centre.0) * n.0 + (mid.1 - centre.1) * n.1 < 0.0 {
            n = (-n.0, -n.1);
        }
        // The black border is one cell wide: its extent across this edge is the distance
        // to the opposite edge over the cells; the window stays inside it (and inside the
        // same width of white margin outside).
        let (oa, ob) = (c[(k + 2) % 4], c[(k + 3) % 4]);
        let across = |p: (f64, f64)| ((p.0 - a.0) * n.0 + (p.1 - a.1) * n.1).abs();
        let cell = across(oa).min(across(ob)) / cells;
        let half = (0.45 * cell).clamp(1.0, 6.0);
        if cell < 2.0 {
            return None;
        }
        // Keep the profiles clear of the corners: there the other edge's blur bends them.
        let margin = ((2.5 + half) / len).max(0.08);
        let samples = ((len * (1.0 - 2.0 * margin)) / 1.0).floor().max(2.0) as usize;
        let mut pts = Vec::with_capacity(samples);
        let mut contrasts = Vec::with_capacity(samples);
        for i in 0..samples {
            let t = margin + (1.0 - 2.0 * margin) * (i as f64 + 0.5) / samples as f64;
            let p = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            if let Some((s, contrast)) = edge_offset(img, p, n, half) {
                pts.push((p.0 + n.0 * s, p.1 + n.1 * s));
                contrasts.push(contrast);
            }
        }
        // Drop points whose step is much weaker than the edge's typical one (the needle
        // or a shadow across the edge).
        let mut sorted = contrasts.clone();
        sorted.sort_by(f64::total_cmp);
        let median = *sorted.get(sorted.len() / 2)?;
        let kept: Vec<(f64, f64)> = pts
            .into_iter()
            .zip(contrasts)
            .filter(|(_, c)| *c > 0.6 * median)
            .map(|(p, _)| p)
            .collect();
        if kept.len() < cfg.min_edge_points {
            return None;
        }
        // One pass of outlier rejection against a line through the kept points.
        let fit = LineFit::fit(&kept)?;
        let limit = (3.0 * fit.rms).max(0.3);
        let kept: Vec<(f64, f64)> = kept
            .into_iter()
            .filter(|p| fit.distance(*p).abs() <= limit)
            .collect();
        if kept.len() < cfg.min_edge_points {
            return None;
        }
        edges[k] = kept;
    }
    Some(edges)
}

/// The edge's offset along `n` from `p` (px), dark inside to light outside: the centroid
/// of the positive intensity gradient in a window of ±`half`, re-centred until stable;
/// and the step's contrast (DN). `None` off the image or without a step.
fn edge_offset(img: &GrayView, p: (f64, f64), n: (f64, f64), half: f64) -> Option<(f64, f64)> {
    let step = 0.25;
    let mut s0 = 0.0;
    let mut last = (0.0, 0.0);
    for _ in 0..4 {
        let k = (half / step).round() as i32;
        let mut prev = img.sample(
            p.0 + n.0 * (s0 - half - step),
            p.1 + n.1 * (s0 - half - step),
        )?;
        let (mut sw, mut w) = (0.0, 0.0);
        for i in -k..=k {
            let s = s0 + i as f64 * step;
            let v = img.sample(p.0 + n.0 * s, p.1 + n.1 * s)?;
            let g = v - prev;
            prev = v;
            // The difference is centred half a step back.
            if g > 0.0 {
                sw += g * (s - step / 2.0);
                w += g;
            }
        }
        if w < 10.0 {
            return None;
        }
        let s = sw / w;
        if (s - s0).abs() > half {
            return None;
        }
        last = (s, w);
        if (s - s0).abs() < 0.01 {
            break;
        }
        s0 = s;
    }
    Some(last)
}

/// Where the projective map taking the unit square's corners (−½, ½), (½, ½), (½, −½),
/// (−½, −½) (the tag frame, in units of the tag's size) to `corners` puts (`x`, `y`):
/// the image of a point on the tag's plane. `None` for a degenerate quadrilateral.
pub fn map_from_tag(corners: &[(f64, f64); 4], x: f64, y: f64) -> Option<(f64, f64)> {
    let src = [(-0.5, 0.5), (0.5, 0.5), (0.5, -0.5), (-0.5, -0.5)];
    let h = homography(&src, corners)?;
    let w = h[6] * x + h[7] * y + 1.0;
    if w.abs() < 1e-12 {
        return None;
    }
    Some((
        (h[0] * x + h[1] * y + h[2]) / w,
        (h[3] * x + h[4] * y + h[5]) / w,
    ))
}

/// The homography (h33 = 1) from four point pairs, by the direct linear 8 × 8 solve.
fn homography(src: &[(f64, f64); 4], dst: &[(f64, f64); 4]) -> Option<[f64; 8]> {
    let mut a = nalgebra::SMatrix::<f64, 8, 8>::zeros();
    let mut b = nalgebra::SVector::<f64, 8>::zeros();
    for k in 0..4 {
        let ((x, y), (u, v)) = (src[k], dst[k]);
        let r = 2 * k;
        a.row_mut(r)
            .copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y]);
        a.row_mut(r + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y]);
        b[r] = u;
        b[r + 1] = v;
    }
    let h = a.lu().solve(&b)?;
    Some([h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bitmaps_come_from_the_dictionary_with_a_black_border() {
        let a = TagBitmap::new(TagFamily::AprilTag36h11, 0).unwrap();
        let b = TagBitmap::new(TagFamily::AprilTag36h11, 1).unwrap();
        assert_eq!(a.cells, 8);
        assert_ne!(a.black, b.black);
        for i in 0..8 {
            for (r, c) in [(0, i), (7, i), (i, 0), (i, 7)] {
                assert!(a.is_black(r, c), "border cell {r},{c}");
            }
        }
        assert!(!a.is_black(-1, 3) && !a.is_black(3, 8));
        let e = TagBitmap::new(TagFamily::AprilTag36h11, 587).unwrap_err();
        assert!(e.to_string().contains("tag id"), "{e}");
    }

    #[test]
    fn the_square_maps_onto_its_corners_and_the_centre_onto_the_diagonals() {
        let c = [(10.0, 12.0), (110.0, 20.0), (100.0, 90.0), (20.0, 120.0)];
        let p = map_from_tag(&c, -0.5, 0.5).unwrap();
        assert!(dist(p, c[0]) < 1e-9);
        let m = map_from_tag(&c, 0.0, 0.0).unwrap();
        // On both diagonals.
        let d1 = LineFit::fit(&[c[0], m, c[2]]).unwrap();
        let d2 = LineFit::fit(&[c[1], m, c[3]]).unwrap();
        assert!(d1.rms < 1e-9 && d2.rms < 1e-9);
    }

    #[test]
    fn families_parse_by_name() {
        assert_eq!(
            "apriltag_36h11".parse::<TagFamily>(),
            Ok(TagFamily::AprilTag36h11)
        );
        assert!("aruco_4x4"
            .parse::<TagFamily>()
            .unwrap_err()
            .contains("apriltag_36h11"));
    }
}
