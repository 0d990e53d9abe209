//! Sub-pixel detection on raw (unrectified) luma images.
//!
//! - **Target**: a bright block face with a dark cross mark (two lines crossing at its
//!   centre). Coarse: a bright region of the downsampled image whose ring around the
//!   centroid shows four dark dips. Fine: darkness-weighted centroids of profiles across
//!   each arm (unbiased under any symmetric blur), re-centred until stable; the points of
//!   each line are returned so the caller can fit straight lines *after* undistortion and
//!   rectification, where the images of the 3-D lines are exactly straight.
//! - **Needle tip**: a dark elongated region entering from the image border. Fine: the
//!   shaft axis from profile centroids, then the integrated darkness across the axis,
//!   which is proportional to the silhouette width whatever the blur; it falls linearly
//!   along the conical point, and its zero crossing is the apex.

use crate::image::{blobs, Background, Blob, GrayView, Small};
use crate::{Eye, Feature, Result, StereoError};

/// Settings of the detectors. The defaults fit the mock cell: mid-grey background, light
/// block face, dark cross lines and a dark needle. Contrasts are fractions of the local
/// background ([`Background`]), so that they hold wherever the light falls off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorConfig {
    /// A pixel brighter than the local background by this fraction of it is part of a
    /// block face: a face of the mock cell is 1.8 times its table in full light. (Under
    /// the realistic camera's lights 200 mm away it is as little as 1.15 times, or darker
    /// than the table when turned away: then the mark is searched for on its own.)
    pub bright_contrast: f64,
    /// A pixel darker than the local background by this fraction of it is part of the
    /// needle (the mock's needle is 0.3 of its table; 0.25 is the former 30 DN of 120).
    pub dark_contrast: f64,
    /// Smallest contrast in DN either way, whatever the background: in a dark corner a
    /// fraction of the background is below the noise.
    pub min_contrast_dn: f64,
    /// Downsampling factor of the coarse search.
    pub downsample: usize,
    /// Smallest block face accepted (full-resolution pixels).
    pub min_target_area_px: usize,
    /// Shortest visible needle accepted (px).
    pub min_needle_length_px: f64,
    /// Features closer than this to the image border are refused (px).
    pub border_margin_px: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            bright_contrast: 0.2,
            dark_contrast: 0.25,
            min_contrast_dn: 6.0,
            downsample: 4,
            min_target_area_px: 300,
            min_needle_length_px: 40.0,
            border_margin_px: 6.0,
        }
    }
}

/// Background grid: blocks of this many downsampled pixels (32 px at the default 4×).
const BACKGROUND_CELL: usize = 8;

/// A straight-line fit (total least squares).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    /// A point on the line (the centroid of the points).
    pub point: (f64, f64),
    /// Unit direction.
    pub dir: (f64, f64),
    /// RMS distance of the points from the line.
    pub rms: f64,
    /// Number of points.
    pub n: usize,
}

impl LineFit {
    /// Fits a line; `None` for fewer than 3 points or a degenerate spread.
    pub fn fit(pts: &[(f64, f64)]) -> Option<LineFit> {
        if pts.len() < 3 {
            return None;
        }
        let n = pts.len() as f64;
        let (mx, my) = pts
            .iter()
            .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
        let (mut xx, mut xy, mut yy) = (0.0, 0.0, 0.0);
        for p in pts {
            let (dx, dy) = (p.0 - mx, p.1 - my);
            xx += dx * dx;
            xy += dx * dy;
            yy += dy * dy;
        }
        let angle = 0.5 * (2.0 * xy).atan2(xx - yy);
        let dir = (angle.cos(), angle.sin());
        let normal = (-dir.1, dir.0);
        let ss: f64 = pts
            .iter()
            .map(|p| ((p.0 - mx) * normal.0 + (p.1 - my) * normal.1).powi(2))
            .sum();
        let spread = xx.max(yy);
        (spread > 1e-9).then_some(LineFit {
            point: (mx, my),
            dir,
            rms: (ss / (n - 2.0).max(1.0)).sqrt(),
            n: pts.len(),
        })
    }

    /// Unit normal.
    pub fn normal(&self) -> (f64, f64) {
        (-self.dir.1, self.dir.0)
    }

    /// Intersection with another line, or `None` when nearly parallel.
    pub fn intersect(&self, o: &LineFit) -> Option<(f64, f64)> {
        let (n1, n2) = (self.normal(), o.normal());
        let d1 = n1.0 * self.point.0 + n1.1 * self.point.1;
        let d2 = n2.0 * o.point.0 + n2.1 * o.point.1;
        let det = n1.0 * n2.1 - n1.1 * n2.0;
        if det.abs() < 0.1 {
            return None;
        }
        Some(((d1 * n2.1 - d2 * n1.1) / det, (n1.0 * d2 - n2.0 * d1) / det))
    }

    /// Signed distance of a point from the line.
    pub fn distance(&self, p: (f64, f64)) -> f64 {
        let n = self.normal();
        (p.0 - self.point.0) * n.0 + (p.1 - self.point.1) * n.1
    }
}

/// The cross mark in one raw image.
#[derive(Debug, Clone, PartialEq)]
pub struct CrossDetection {
    /// Centre (raw px), from lines fitted in raw coordinates.
    pub centre: (f64, f64),
    /// Sub-pixel points on each of the two lines (raw px).
    pub lines: [Vec<(f64, f64)>; 2],
}

/// The needle tip in one raw image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipDetection {
    /// Apex (raw px).
    pub tip: (f64, f64),
    /// Unit axis direction in the image, pointing from the shaft to the tip.
    pub axis: (f64, f64),
    /// 1-σ of the apex along the axis (px).
    pub sigma_along_px: f64,
    /// 1-σ of the apex across the axis (px).
    pub sigma_across_px: f64,
}

/// The coarse view of one image: the background under it and candidate regions.
#[derive(Debug, Clone)]
pub struct Coarse {
    small: Small,
    background: Background,
    bright: Vec<Blob>,
    dark: Vec<Blob>,
    cfg: DetectorConfig,
}

impl Coarse {
    /// Downsamples and segments an image: bright and dark regions against the local
    /// background.
    pub fn new(img: &GrayView, cfg: &DetectorConfig) -> Coarse {
        let small = Small::from(img, cfg.downsample.max(1));
        let background = Background::estimate(&small, BACKGROUND_CELL);
        let under = background.on(&small);
        let (rb, rd, floor) = (
            cfg.bright_contrast as f32,
            cfg.dark_contrast as f32,
            cfg.min_contrast_dn as f32,
        );
        let f2 = cfg.downsample.max(1).pow(2);
        let (bright_mask, dark_mask): (Vec<bool>, Vec<bool>) = small
            .data
            .iter()
            .zip(&under)
            .map(|(&v, &b)| {
                let v = v as f32;
                (v > b + (rb * b).max(floor), v < b - (rd * b).max(floor))
            })
            .unzip();
        let bright = blobs(
            &bright_mask,
            small.width,
            small.height,
            (cfg.min_target_area_px / f2).max(4),
        );
        let dark = blobs(&dark_mask, small.width, small.height, 6);
        Coarse {
            small,
            background,
            bright,
            dark,
            cfg: *cfg,
        }
    }

    /// The background grey level: the median of the local background.
    pub fn background(&self) -> f64 {
        self.background.median()
    }

    /// The local background at a full-resolution point.
    pub fn background_at(&self, p: (f64, f64)) -> f64 {
        self.background.at(p.0, p.1)
    }

    /// The least grey level of a face around `p`: brighter than the local background by
    /// half the coarse stage's contrast (a ring is sampled on the face, clear of its blur).
    fn min_face_at(&self, p: (f64, f64)) -> f64 {
        let b = self.background_at(p);
        b + (0.5 * self.cfg.bright_contrast * b).max(self.cfg.min_contrast_dn)
    }
}

fn err(feature: Feature, eye: Eye, reason: impl Into<String>) -> StereoError {
    StereoError::Refinement {
        feature,
        eye,
        reason: reason.into(),
    }
}

/// One profile across a dark line.
#[derive(Debug, Clone, Copy)]
struct LineProfile {
    /// Darkness-weighted centroid offset along the normal (px).
    offset: f64,
    /// Integrated darkness.
    mass: f64,
    /// Darkest sample below the background.
    peak: f64,
    /// Difference of the two sides' backgrounds: something else dark at one side.
    asymmetry: f64,
}

/// A point found on a cross arm, its profile, and which half of the arm (0 or 1).
type ArmSample = ((f64, f64), LineProfile, usize);

/// Darkness-weighted centroid of a profile across a line through `c` with normal `n`,
/// `half` px either side; background from the two outermost samples each side. (A straight
/// line between the sides would take out a light gradient's pull, but the slope of four
/// samples adds more noise to each centroid than the realistic camera's gradient bias.)
#[inline]
fn profile(img: &GrayView, c: (f64, f64), n: (f64, f64), half: i32) -> Option<LineProfile> {
    let mut vals = [0.0f64; 128];
    let len = (2 * half + 1) as usize;
    if len > vals.len() || len < 7 {
        return None;
    }
    for (k, t) in (-half..=half).enumerate() {
        let t = t as f64;
        vals[k] = img.sample(c.0 + t * n.0, c.1 + t * n.1)?;
    }
    let (lo, hi) = (
        0.5 * (vals[0] + vals[1]),
        0.5 * (vals[len - 1] + vals[len - 2]),
    );
    let bg = 0.5 * (lo + hi);
    let (mut m0, mut m1, mut peak) = (0.0, 0.0, 0.0f64);
    for (k, v) in vals[2..len - 2].iter().enumerate() {
        let t = (k as i32 + 2 - half) as f64;
        let d = bg - v;
        m0 += d;
        m1 += d * t;
        peak = peak.max(d);
    }
    (m0 > 0.0).then(|| LineProfile {
        offset: m1 / m0,
        mass: m0,
        peak,
        asymmetry: (lo - hi).abs(),
    })
}

/// Finds the cross mark. Errors name the eye: not seen, ambiguous, at the border, or a
/// refinement that does not converge.
pub fn detect_cross(
    img: &GrayView,
    coarse: &Coarse,
    eye: Eye,
    cfg: &DetectorConfig,
) -> Result<CrossDetection> {
    detect_cross_near(img, coarse, eye, cfg, None)
}

/// Like [`detect_cross`], but only candidates within `hint.1` px of the raw image point
/// `hint.0` count: how one target is picked when several blocks are in view.
pub fn detect_cross_near(
    img: &GrayView,
    coarse: &Coarse,
    eye: Eye,
    cfg: &DetectorConfig,
    hint: Option<((f64, f64), f64)>,
) -> Result<CrossDetection> {
    let mut found = detect_cross_candidates(img, coarse, eye, cfg, hint, &[])?;
    match found.len() {
        1 => Ok(found.remove(0)),
        count => Err(StereoError::Ambiguous {
            feature: Feature::Target,
            eye,
            count,
        }),
    }
}

/// Every cross mark within `hint.1` px of `hint.0` (all of the image without a hint),
/// refined; faces side by side in the image may give several. Stereo association picks
/// among them. `seeds` are raw points where a mark may be (the needle's point, which
/// near contact is on the mark while its dark shaft hides the mark's own dark region).
/// An error when there is none says why the likeliest one failed.
pub fn detect_cross_candidates(
    img: &GrayView,
    coarse: &Coarse,
    eye: Eye,
    cfg: &DetectorConfig,
    hint: Option<((f64, f64), f64)>,
    seeds: &[(f64, f64)],
) -> Result<Vec<CrossDetection>> {
    cross_candidates(img, coarse, eye, cfg, hint, seeds, None)
}

/// What the cross search went through in one image, for a person to see (an overlay):
/// the regions searched, the rings that looked like a cross, and what refining each gave.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CrossTrace {
    /// The search circle in raw px (centre, radius), when a hint limited it.
    pub hint: Option<((f64, f64), f64)>,
    /// Bright regions searched for a mark: boxes (x0, y0, x1, y1) in raw px.
    pub faces: Vec<(f64, f64, f64, f64)>,
    /// Candidates: ring centres (raw px) and radii (px) that crossed four dark arms.
    pub rings: Vec<((f64, f64), f64)>,
    /// Each candidate refined: the mark, or why refinement refused it.
    pub refined: Vec<std::result::Result<CrossDetection, String>>,
}

/// [`detect_cross_candidates`] that also fills `trace` with what it went through. The
/// reach calls the untraced one; this is for overlays and diagnosis.
pub fn detect_cross_candidates_traced(
    img: &GrayView,
    coarse: &Coarse,
    eye: Eye,
    cfg: &DetectorConfig,
    hint: Option<((f64, f64), f64)>,
    seeds: &[(f64, f64)],
    trace: &mut CrossTrace,
) -> Result<Vec<CrossDetection>> {
    cross_candidates(img, coarse, eye, cfg, hint, seeds, Some(trace))
}

fn cross_candidates(
    img: &GrayView,
    coarse: &Coarse,
    eye: Eye,
    cfg: &DetectorConfig,
    hint: Option<((f64, f64), f64)>,
    seeds: &[(f64, f64)],
    mut trace: Option<&mut CrossTrace>,
) -> Result<Vec<CrossDetection>> {
    let f = Feature::Target;
    let mut found = Vec::new();
    if let Some(t) = trace.as_deref_mut() {
        t.hint = hint;
    }
    // Within the hint's radius, if there is one.
    let near = |p: &(f64, f64)| match hint {
        Some(((hx, hy), r)) => (p.0 - hx).powi(2) + (p.1 - hy).powi(2) <= r * r,
        None => true,
    };
    // The faces, then, when no face holds a mark, the dark marks on their own: a face
    // turned far from the lights is no brighter than the table, but its mark is dark.
    let regions = coarse
        .bright
        .iter()
        .map(|b| (b, true))
        .chain(coarse.dark.iter().map(|b| (b, false)));
    for (blob, is_face) in regions {
        let ((_, _), elong) = blob.principal_axis();
        let (bw, bh) = (blob.bbox.2 - blob.bbox.0 + 1, blob.bbox.3 - blob.bbox.1 + 1);
        let fill = blob.area as f64 / (bw * bh) as f64;
        let k = coarse.small.factor;
        let side = if is_face {
            // A face at a steep slant is a thin sheared parallelogram: little of its
            // bounding box is face.
            if elong > MAX_FACE_ELONGATION || fill < 0.1 {
                continue;
            }
            ((blob.area * k.pow(2)) as f64).sqrt()
        } else {
            // A mark alone: compact, inside the image; its face is some 1.4 times its
            // arms' span (the mock's 20 mm face, 14 mm cross).
            if !found.is_empty() || blob.touches_border || elong > MAX_MARK_ELONGATION {
                continue;
            }
            1.4 * (k * bw.max(bh)) as f64
        };
        let c = coarse.small.to_full(blob.centroid.0, blob.centroid.1);
        // The mark's arms may end anywhere inside the face: try rings of several radii
        // and keep the first that crosses four arms. Start from the dark marks inside
        // the face (a cross's centroid is its centre), nearest first, then from the
        // face's own centroid.
        let (x0, y0, x1, y1) = blob.bbox;
        if let Some(t) = trace.as_deref_mut() {
            let (ax, ay) = coarse.small.to_full(x0 as f64 - 0.5, y0 as f64 - 0.5);
            let (bx, by) = coarse.small.to_full(x1 as f64 + 0.5, y1 as f64 + 0.5);
            t.faces.push((ax, ay, bx, by));
        }
        let mut starts: Vec<(f64, f64)> = coarse
            .dark
            .iter()
            .filter(|d| {
                let (x, y) = d.centroid;
                !d.touches_border
                    && x > x0 as f64
                    && x < x1 as f64
                    && y > y0 as f64
                    && y < y1 as f64
            })
            .map(|d| coarse.small.to_full(d.centroid.0, d.centroid.1))
            .collect();
        // Faces side by side merge into one bright region with several marks: with a
        // hint, the marks nearest to it come first and only those near it count.
        let from = hint.map(|h| h.0).unwrap_or(c);
        starts.push(c);
        let (fx0, fy0) = coarse.small.to_full(x0 as f64, y0 as f64);
        let (fx1, fy1) = coarse.small.to_full(x1 as f64 + 1.0, y1 as f64 + 1.0);
        let in_face = |p: &(f64, f64)| p.0 > fx0 && p.0 < fx1 && p.1 > fy0 && p.1 < fy1;
        // The expected place itself: the mark's own dark region may have merged with
        // the needle's, which reaches the border and is no start.
        if let Some((h, _)) = hint {
            // And a few points around it: the hint is millimetres off, and a ring must
            // cross all four arms, of which one may be short in a slanted view.
            for (dx, dy) in [(0.0, 0.0), (-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)] {
                let p = (h.0 + 16.0 * dx, h.1 + 16.0 * dy);
                if in_face(&p) {
                    starts.push(p);
                }
            }
        }
        starts.retain(|p| near(p));
        starts.sort_by(|a, b| {
            let d = |p: &(f64, f64)| (p.0 - from.0).powi(2) + (p.1 - from.1).powi(2);
            d(a).total_cmp(&d(b))
        });
        // The seeds first.
        let seeded: Vec<(f64, f64)> = seeds
            .iter()
            .copied()
            .filter(|p| in_face(p) && near(p))
            .collect();
        starts.splice(0..0, seeded);
        // Rings are circles, then ellipses shaped like the face: on a face seen at a
        // steep slant the ellipse is the image of a circle on the face, which crosses
        // the four arms a quarter turn apart where a circle small enough to stay on the
        // narrow face finds a squeezed X's arms merged.
        let mut shapes = vec![IDENTITY];
        if elong > 1.3 {
            shapes.extend(face_shape(blob.cov));
        }
        // A face is brighter than the table; a mark alone says nothing of its face.
        let min_face = |p: (f64, f64)| {
            if is_face {
                coarse.min_face_at(p)
            } else {
                f64::NEG_INFINITY
            }
        };
        // Every mark of the region, once: rings from starts on the same mark meet.
        let mut rings: Vec<((f64, f64), Ring)> = Vec::new();
        for &start in &starts {
            let ring = shapes
                .iter()
                .find_map(|shape| {
                    RING_FRACTIONS
                        .iter()
                        .find_map(|k| ring_search(img, start, k * side, shape, min_face(start)))
                })
                .filter(|(centre, _)| near(centre));
            // Rings from starts on the same mark meet; refinement tells the rest apart.
            if let Some((c, ring)) = ring {
                let new = rings
                    .iter()
                    .all(|(o, _)| (o.0 - c.0).powi(2) + (o.1 - c.1).powi(2) > 1.0);
                if new {
                    rings.push((c, ring));
                }
            }
        }
        for (c, ring) in rings {
            if let Some(t) = trace.as_deref_mut() {
                t.rings.push((c, ring.radius));
            }
            found.push((blob, c, side, ring));
        }
    }
    if found.is_empty() {
        return Err(StereoError::NotSeen { feature: f, eye });
    }
    let mut out = Vec::new();
    let mut first_error = None;
    for (blob, c, side, ring) in found {
        // A face merged with its neighbours in the image may touch the border while its
        // mark is well inside: only a mark that cannot be refined there is refused.
        // A steeply slanted face is long and narrow: its arms may be longer than its
        // mean size along the long way.
        let (x0, y0, x1, y1) = blob.bbox;
        let k = coarse.small.factor as f64;
        let diag = k * (((x1 - x0 + 1).pow(2) + (y1 - y0 + 1).pow(2)) as f64).sqrt();
        let reach = arm_reach(img, c, &ring, (0.45 * side).max(0.3 * diag));
        let det = match refine_cross(img, c, side, reach, ring.dirs, eye) {
            Err(_) if blob.touches_border => Err(StereoError::OutsideOverlap {
                feature: f,
                detail: format!("the block is cut by the {eye} image border"),
            }),
            r => r,
        };
        let m = cfg.border_margin_px;
        let det = det.and_then(|det| {
            let (x, y) = det.centre;
            if x < m || y < m || x > img.width as f64 - 1.0 - m || y > img.height as f64 - 1.0 - m {
                Err(StereoError::OutsideOverlap {
                    feature: f,
                    detail: format!("the cross is at the {eye} image border ({x:.1}, {y:.1})"),
                })
            } else {
                Ok(det)
            }
        });
        if let Some(t) = trace.as_deref_mut() {
            t.refined.push(match &det {
                Ok(d) => Ok(d.clone()),
                Err(e) => Err(e.to_string()),
            });
        }
        match det {
            Ok(d) => {
                let seen = out.iter().any(|o: &CrossDetection| {
                    (o.centre.0 - d.centre.0).powi(2) + (o.centre.1 - d.centre.1).powi(2) < 9.0
                });
                if !seen {
                    out.push(d);
                }
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    match (out.is_empty(), first_error) {
        (true, Some(e)) => Err(e),
        _ => Ok(out),
    }
}

/// Longest face accepted, as the ratio of its major to minor standard deviation: a
/// square face seen some 85° from its normal.
const MAX_FACE_ELONGATION: f64 = 12.0;

/// Longest dark region taken for a mark on its own (major to minor standard deviation):
/// a cross seen some 70° from its normal.
const MAX_MARK_ELONGATION: f64 = 6.0;

/// Ring radii tried around a face's centre, as fractions of the face side.
const RING_FRACTIONS: [f64; 5] = [0.15, 0.1, 0.2, 0.25, 0.3];

/// A ring of radius `r` around `c0` that crosses four arms, re-centred on the crossing
/// of the lines through opposite dips (a face's centroid is off its mark in perspective,
/// or when the needle hides part of the face): the centre and the ring.
fn ring_search(
    img: &GrayView,
    c0: (f64, f64),
    r: f64,
    shape: &Shape,
    min_face: f64,
) -> Option<((f64, f64), Ring)> {
    let mut c = c0;
    for _ in 0..6 {
        let ring = ring_directions(img, c, r, shape, min_face, N_RING / 4)?;
        let at = |a: f64| {
            let u = shape.apply((a.cos(), a.sin()));
            (c.0 + r * u.0, c.1 + r * u.1)
        };
        let [p0, p1, p2, p3] = ring.dips.map(at);
        let l0 = LineFit::fit(&[p0, mid(p0, p2), p2])?;
        let l1 = LineFit::fit(&[p1, mid(p1, p3), p3])?;
        let next = l0.intersect(&l1)?;
        let moved = ((next.0 - c.0).powi(2) + (next.1 - c.1).powi(2)).sqrt();
        if moved > r {
            return None;
        }
        c = next;
        if moved < 0.5 {
            let ring = ring_directions(img, c, r, shape, min_face, N_RING / 10)?;
            return Some((c, ring));
        }
    }
    None
}

fn mid(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    (0.5 * (a.0 + b.0), 0.5 * (a.1 + b.1))
}

/// Samples on a ring.
const N_RING: usize = 180;

/// A ring's shape: the linear map (row-major 2×2, determinant 1) of the unit circle.
#[derive(Debug, Clone, Copy)]
struct Shape([f64; 4]);

/// The circle.
const IDENTITY: Shape = Shape([1.0, 0.0, 0.0, 1.0]);

impl Shape {
    fn apply(&self, u: (f64, f64)) -> (f64, f64) {
        let m = self.0;
        (m[0] * u.0 + m[1] * u.1, m[2] * u.0 + m[3] * u.1)
    }

    /// The shortest semi-axis.
    fn inner(&self) -> f64 {
        let m = self.0;
        // Singular values of a 2×2 matrix.
        let (a, b) = (
            (m[0] + m[3]).hypot(m[2] - m[1]),
            (m[0] - m[3]).hypot(m[2] + m[1]),
        );
        0.5 * (a - b).abs()
    }
}

/// The ellipse of a face's pixel covariance (xx, xy, yy) with the area of the unit circle:
/// the symmetric square root, scaled to determinant 1. `None` when degenerate.
fn face_shape(cov: (f64, f64, f64)) -> Option<Shape> {
    let (xx, xy, yy) = cov;
    let det = xx * yy - xy * xy;
    if det.is_nan() || det <= 1e-12 {
        return None;
    }
    let sd = det.sqrt();
    let t = (xx + yy + 2.0 * sd).sqrt();
    let k = 1.0 / (t * sd.sqrt());
    Some(Shape([(xx + sd) * k, xy * k, xy * k, (yy + sd) * k]))
}

/// Sine of the smallest angle between the two lines of a mark accepted (about 7°): a
/// face seen at a steep slant squeezes its cross into a narrow X.
const MIN_CROSSING_SIN: f64 = 0.12;

/// Largest angle (sine) between the two halves of one line fitted apart (3.4°).
const MAX_HALF_BEND_SIN: f64 = 0.06;

/// Fewest ring samples between neighbouring dips of a mark (8°).
const MIN_DIP_SEPARATION: usize = N_RING / 45;

/// Directions (rad) of the two lines of a cross around `c`, from the dips of a ring of
/// radius `r`: of the deep dips (the needle may add one), the four that pair into two
/// lines through `c`. `None` when the ring does not look like a cross.
fn ring_directions(
    img: &GrayView,
    c: (f64, f64),
    r: f64,
    shape: &Shape,
    min_face: f64,
    tolerance: usize,
) -> Option<Ring> {
    const N: usize = N_RING;
    let mut ring = [0.0f64; N];
    for (k, v) in ring.iter_mut().enumerate() {
        let a = k as f64 * std::f64::consts::TAU / N as f64;
        let u = shape.apply((a.cos(), a.sin()));
        *v = img.sample(c.0 + r * u.0, c.1 + r * u.1)?;
    }
    let mut sorted = ring;
    sorted.sort_by(f64::total_cmp);
    let face = sorted[N * 3 / 4];
    if face < min_face {
        return None;
    }
    // Smoothed ring, then its separated deep minima.
    let smooth: Vec<f64> = (0..N)
        .map(|k| (ring[(k + N - 1) % N] + 2.0 * ring[k] + ring[(k + 1) % N]) / 4.0)
        .collect();
    let depth_needed = face - 0.3 * (face - sorted[0]).max(20.0);
    let sep = |a: usize, b: usize| {
        let d = a.abs_diff(b);
        d.min(N - d)
    };
    let dark = |k: usize| smooth[k % N] < depth_needed;
    let dark_count = (0..N).filter(|&k| dark(k)).count();
    // Arms are narrow: a ring that is dark over much of its length (a checkerboard
    // corner, a shadowed face) is no cross.
    if dark_count > N * 2 / 5 || dark_count == N {
        return None;
    }
    // Each run of dark samples between stretches of face is one dip, at its darkest
    // sample: two arms a few degrees apart (a narrow X on a steeply slanted face) stay
    // two dips as long as face shows between them, and one wide arm stays one.
    let start = (0..N).find(|&k| !dark(k))?;
    let mut runs: Vec<usize> = Vec::new();
    let mut k = start;
    while k < start + N {
        if dark(k) {
            let mut best = k % N;
            while k < start + N && dark(k) {
                if smooth[k % N] < smooth[best] {
                    best = k % N;
                }
                k += 1;
            }
            runs.push(best);
        } else {
            k += 1;
        }
    }
    // The eight deepest.
    runs.sort_by(|&a, &b| smooth[a].total_cmp(&smooth[b]));
    runs.truncate(8);
    let mut cands = runs;
    if cands.len() < 4 {
        return None;
    }
    cands.sort_unstable();
    // The four whose opposite dips are closest to half a turn apart.
    let mut best: Option<(usize, [usize; 4])> = None;
    let m = cands.len();
    for i in 0..m {
        for j in i + 1..m {
            for k in j + 1..m {
                for l in k + 1..m {
                    let q = [cands[i], cands[j], cands[k], cands[l]];
                    if (0..4).any(|t| sep(q[t], q[(t + 1) % 4]) < MIN_DIP_SEPARATION) {
                        continue;
                    }
                    let bad = sep(q[0], q[2]).abs_diff(N / 2) + sep(q[1], q[3]).abs_diff(N / 2);
                    if best.is_none_or(|(b, _)| bad < b) {
                        best = Some((bad, q));
                    }
                }
            }
        }
    }
    let (bad, mut picks) = best?;
    if bad > tolerance {
        return None;
    }
    picks.sort_unstable();
    // A dip between samples: the vertex of the parabola through its three samples. The
    // centre found from whole samples would hop between positions a pixel apart.
    let fine = |k: usize| {
        let (a, b, c) = (smooth[(k + N - 1) % N], smooth[k], smooth[(k + 1) % N]);
        let den = a - 2.0 * b + c;
        let off = if den > 1e-9 {
            (0.5 * (a - c) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        (k as f64 + off) * std::f64::consts::TAU / N as f64
    };
    // Dips 0 and 2 are one line, 1 and 3 the other.
    let pair = |a: usize, b: usize| {
        let (x, y) = (fine(a).cos() - fine(b).cos(), fine(a).sin() - fine(b).sin());
        let (x, y) = shape.apply((x, y));
        y.atan2(x)
    };
    let a = pair(picks[0], picks[2]);
    let b = pair(picks[1], picks[3]);
    let diff = (a - b).sin().abs();
    (diff > MIN_CROSSING_SIN).then_some(Ring {
        dirs: [a, b],
        dips: picks.map(fine),
        radius: r * shape.inner(),
        threshold: 0.5 * (face + sorted[0]),
    })
}

/// A ring around a face centre that crossed the four arms of a mark.
#[derive(Debug, Clone, Copy)]
struct Ring {
    /// Directions of the two lines (rad).
    dirs: [f64; 2],
    /// Angles of the four dips, in order round the ring (rad).
    dips: [f64; 4],
    /// Its smallest distance from the centre (px): on all four arms.
    radius: f64,
    /// Grey level half way between the face and the lines.
    threshold: f64,
}

/// How far from `c` each half-arm reaches (px), by line and half (the half against the
/// line's direction first): each walked outward from the ring until no pixel near the
/// arm is darker than half way between face and line, at most `limit`.
fn arm_reach(img: &GrayView, c: (f64, f64), ring: &Ring, limit: f64) -> [[f64; 2]; 2] {
    let mut reach = [[limit; 2]; 2];
    for (li, a) in ring.dirs.into_iter().enumerate() {
        for (side_ix, sign) in [-1.0, 1.0].into_iter().enumerate() {
            let d = (sign * a.cos(), sign * a.sin());
            let n = (-d.1, d.0);
            let mut s = ring.radius;
            while s < limit {
                // Across the arm: wide enough for the ring's direction error.
                let w = 3.0 + 0.05 * s;
                let dark = (-4..=4).any(|k| {
                    let t = k as f64 * w / 4.0;
                    img.sample(c.0 + s * d.0 + t * n.0, c.1 + s * d.1 + t * n.1)
                        .is_some_and(|v| v < ring.threshold)
                });
                if !dark {
                    break;
                }
                s += 1.0;
            }
            reach[li][side_ix] = s;
        }
    }
    reach
}

fn refine_cross(
    img: &GrayView,
    c0: (f64, f64),
    side: f64,
    reach: [[f64; 2]; 2],
    dirs: [f64; 2],
    eye: Eye,
) -> Result<CrossDetection> {
    let f = Feature::Target;
    let mut centre = c0;
    let mut dir = dirs.map(|a| (a.cos(), a.sin()));
    let ring_dir = dir;
    // Keep clear of the blurred ends of the arms: each line's own reach (a steeply
    // slanted face has short arms beside long ones). The halves of a line are alike
    // but for perspective; one that reaches much farther is continued by something
    // dark, the needle lying along it.
    let s_out = reach.map(|r| {
        let short = r[0].min(r[1]);
        r.map(|v| v.min(1.5 * short) - 4.0)
    });
    // And of the centre, as far as the face's size says.
    let s_centre = 0.07 * side + 3.0;
    let wide = (0.06 * side + 4.0).clamp(5.0, 60.0) as i32;
    let mut half = [wide; 2];
    // Half-width of each line's darkness (px): a guess from the face's size, then mass
    // over peak darkness.
    let mut line_half = [0.02 * side + 2.0; 2];
    let mut lines: [Vec<(f64, f64)>; 2] = [Vec::new(), Vec::new()];
    for pass in 0..5 {
        // Profiles across both lines, each tagged with its half-arm (line, side).
        let mut found: [Vec<ArmSample>; 2] = [Vec::new(), Vec::new()];
        let sin_cross = (dir[0].0 * dir[1].1 - dir[0].1 * dir[1].0)
            .abs()
            .max(MIN_CROSSING_SIN);
        for li in 0..2 {
            let (d, e) = (dir[li], dir[1 - li]);
            let n = (-d.1, d.0);
            // Profiles run along the other line, not across this one: they never meet
            // the other line, however narrow the X of a steeply slanted face, and the
            // centroid of a straight line's darkness is on it along any direction.
            let along = if e.0 * n.0 + e.1 * n.1 >= 0.0 {
                e
            } else {
                (-e.0, -e.1)
            };
            let window = ((half[li] as f64 / sin_cross).ceil() as i32).min(63);
            // Where such a profile clears the other line's darkness.
            let clear = (line_half[1 - li] + 1.5) / sin_cross;
            for (side_ix, sign) in [-1.0, 1.0].into_iter().enumerate() {
                let out = s_out[li][side_ix];
                let s_in = clear.max(s_centre.min(0.4 * out));
                // Short arms get profiles every half pixel.
                let step = if out - s_in < 12.0 { 0.5 } else { 1.0 };
                let steps = ((out - s_in) / step).max(1.0) as i32;
                for k in 0..=steps {
                    let s = sign * (s_in + k as f64 * step);
                    let p = (centre.0 + s * d.0, centre.1 + s * d.1);
                    if let Some(pr) = profile(img, p, along, window) {
                        let at = (p.0 + pr.offset * along.0, p.1 + pr.offset * along.1);
                        found[li].push((at, pr, side_ix));
                    }
                }
            }
        }
        // The two halves of a line are alike. Where the needle lies along one or crosses
        // it, that half's profiles vary (darker where the needle is inside the window,
        // lighter where it darkens the window's edge): the steadier half is the
        // reference, and the other half is left out when its typical mass differs.
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(0.0)
        };
        // Per half: (median mass, median absolute deviation over the median).
        let mut half_mass = [[(0.0f64, f64::INFINITY); 2]; 2];
        for (li, fl) in found.iter().enumerate() {
            for (side_ix, m) in half_mass[li].iter_mut().enumerate() {
                let masses: Vec<f64> = fl
                    .iter()
                    .filter(|x| x.2 == side_ix)
                    .map(|x| x.1.mass)
                    .collect();
                // A half out of the image or hidden has no say.
                if masses.len() >= 5 {
                    let mid = median(masses.clone());
                    let mad = median(masses.iter().map(|v| (v - mid).abs()).collect());
                    *m = (mid, mad / mid.max(1e-9));
                }
            }
        }
        let mut fits = Vec::with_capacity(2);
        for (li, fl) in found.iter().enumerate() {
            let [a, b] = half_mass[li];
            let (reference, spread) = if a.1 <= b.1 { a } else { b };
            if !spread.is_finite() {
                return Err(err(f, eye, format!("line {li} is not seen")));
            }
            let peak = median(fl.iter().map(|x| x.1.peak).collect());
            // Keep profiles that saw the line alone: mass near the typical one and the
            // same background both sides (the needle or another mark at one side pulls
            // the centroid toward it). Loose on the wide first pass, tight after.
            let (band, asym) = if pass == 0 {
                (0.5, f64::INFINITY)
            } else {
                (0.2, (0.1 * peak).max(3.0))
            };
            // Perspective makes the halves differ by a few per cent.
            let usable =
                |side_ix: usize| (half_mass[li][side_ix].0 - reference).abs() < 0.15 * reference;
            let mut kept: Vec<((f64, f64), usize)> = fl
                .iter()
                .filter(|(_, pr, side_ix)| {
                    usable(*side_ix)
                        && (pr.mass - reference).abs() < band * reference
                        && pr.asymmetry < asym
                })
                .map(|(p, _, side_ix)| (*p, *side_ix))
                .collect();
            // The two halves of a line are one straight line. Where they bend, one
            // follows the needle leaving the centre beside the arm or carrying on from
            // its end. Which half stays is voted: the one along the line the ring found
            // through opposite dips, the one whose mass is steadier, and, when one half
            // reaches much farther (continued by the needle), the shorter one; with no
            // majority, the steadier.
            let half_fit = |ix: usize| {
                let pts: Vec<(f64, f64)> = kept.iter().filter(|k| k.1 == ix).map(|k| k.0).collect();
                (pts.len() >= 5).then(|| LineFit::fit(&pts)).flatten()
            };
            if let (Some(h0), Some(h1)) = (half_fit(0), half_fit(1)) {
                let sin = |u: (f64, f64), v: (f64, f64)| (u.0 * v.1 - u.1 * v.0).abs();
                if sin(h0.dir, h1.dir) > MAX_HALF_BEND_SIN {
                    let ring = ring_dir[li];
                    let along_ring = usize::from(sin(h0.dir, ring) > sin(h1.dir, ring));
                    let steadier = usize::from(a.1 > b.1);
                    let [r0, r1] = reach[li];
                    let shorter = if r0 < 0.75 * r1 {
                        Some(0)
                    } else if r1 < 0.75 * r0 {
                        Some(1)
                    } else {
                        None
                    };
                    let keep = match shorter {
                        Some(k) if k == along_ring => k,
                        _ => steadier,
                    };
                    kept.retain(|k| k.1 == keep);
                }
            }
            let kept: Vec<(f64, f64)> = kept.into_iter().map(|k| k.0).collect();
            // From the second pass on, the window hugs the line: its width is mass over
            // peak darkness, plus room for the blur.
            // (Across the line: the profiles cross it at a slant.)
            if peak > 5.0 {
                let width = reference / peak * sin_cross;
                half[li] = ((0.5 * width + 6.0).ceil() as i32).clamp(5, wide);
                line_half[li] = 0.5 * width + 2.0;
            }
            let fit = LineFit::fit(&kept).ok_or_else(|| err(f, eye, "too few line points"))?;
            // Drop outliers (occlusion by the needle, specks) and refit.
            let lim = (3.0 * fit.rms).max(0.3);
            let kept: Vec<(f64, f64)> = kept
                .into_iter()
                .filter(|p| fit.distance(*p).abs() < lim)
                .collect();
            let fit = LineFit::fit(&kept).ok_or_else(|| err(f, eye, "too few line points"))?;
            if fit.n < 8 {
                return Err(err(f, eye, format!("only {} points on line {li}", fit.n)));
            }
            lines[li] = kept;
            fits.push(fit);
        }
        let c = fits[0]
            .intersect(&fits[1])
            .ok_or_else(|| err(f, eye, "the two lines are nearly parallel"))?;
        let moved = ((c.0 - centre.0).powi(2) + (c.1 - centre.1).powi(2)).sqrt();
        if moved > 0.25 * side {
            return Err(err(f, eye, format!("centre ran away by {moved:.1} px")));
        }
        centre = c;
        // Same sense as before: the halves (and their reaches) keep their sides.
        for (d, fit) in dir.iter_mut().zip(&fits) {
            let sense = if fit.dir.0 * d.0 + fit.dir.1 * d.1 < 0.0 {
                -1.0
            } else {
                1.0
            };
            *d = (sense * fit.dir.0, sense * fit.dir.1);
        }
        if pass >= 2 && moved < 1e-3 {
            break;
        }
    }
    Ok(CrossDetection { centre, lines })
}

/// Finds the needle tip.
pub fn detect_tip(
    img: &GrayView,
    coarse: &Coarse,
    eye: Eye,
    cfg: &DetectorConfig,
) -> Result<TipDetection> {
    find_tip(img, coarse, eye, cfg, None)
}

/// What the tip search went through in one image, for a person to see.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TipTrace {
    /// Dark elongated regions from the border long enough to be the needle: the coarse
    /// end of each (raw px) and its direction toward the point.
    pub candidates: Vec<((f64, f64), (f64, f64))>,
}

/// [`detect_tip`] that also fills `trace` (for overlays and diagnosis).
pub fn detect_tip_traced(
    img: &GrayView,
    coarse: &Coarse,
    eye: Eye,
    cfg: &DetectorConfig,
    trace: &mut TipTrace,
) -> Result<TipDetection> {
    find_tip(img, coarse, eye, cfg, Some(trace))
}

fn find_tip(
    img: &GrayView,
    coarse: &Coarse,
    eye: Eye,
    cfg: &DetectorConfig,
    trace: Option<&mut TipTrace>,
) -> Result<TipDetection> {
    let f = Feature::Tip;
    let scale = coarse.small.factor as f64;
    let mut found = Vec::new();
    for blob in &coarse.dark {
        let (axis, elong) = blob.principal_axis();
        if !blob.touches_border || elong < 4.0 {
            continue;
        }
        // Extent along the axis; the tip is the end away from the border.
        let proj = |p: &(u16, u16)| {
            (p.0 as f64 - blob.centroid.0) * axis.0 + (p.1 as f64 - blob.centroid.1) * axis.1
        };
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for p in &blob.pixels {
            let s = proj(p);
            lo = lo.min(s);
            hi = hi.max(s);
        }
        if (hi - lo) * scale < cfg.min_needle_length_px {
            continue;
        }
        let end = |s: f64| (blob.centroid.0 + s * axis.0, blob.centroid.1 + s * axis.1);
        let border = |p: (f64, f64)| {
            let (w, h) = (
                coarse.small.width as f64 - 1.0,
                coarse.small.height as f64 - 1.0,
            );
            p.0.min(p.1).min(w - p.0).min(h - p.1)
        };
        let (tip_s, dir) = if border(end(hi)) >= border(end(lo)) {
            (hi, axis)
        } else {
            (lo, (-axis.0, -axis.1))
        };
        let width = blob.area as f64 / (hi - lo).max(1.0) * scale;
        let tip = coarse.small.to_full(end(tip_s).0, end(tip_s).1);
        found.push((tip, dir, width, border(end(tip_s)) * scale));
    }
    if let Some(t) = trace {
        t.candidates = found.iter().map(|c| (c.0, c.1)).collect();
    }
    let (tip, dir, width, border_px) = match found.len() {
        0 => return Err(StereoError::NotSeen { feature: f, eye }),
        1 => found[0],
        count => {
            return Err(StereoError::Ambiguous {
                feature: f,
                eye,
                count,
            })
        }
    };
    if border_px < cfg.border_margin_px + 10.0 {
        return Err(StereoError::OutsideOverlap {
            feature: f,
            detail: format!("the tip is at the {eye} image border ({border_px:.0} px)"),
        });
    }
    refine_tip(img, tip, dir, width, eye)
}

/// Raw sums of one profile across the needle: Σv, Σt·v, Σt, count over the inner
/// samples, the mean of the three outermost samples each side (local background), the
/// difference of the two sides' means, and Σt².
#[inline]
fn profile_sums(img: &GrayView, c: (f64, f64), n: (f64, f64), half: i32) -> Option<[f64; 7]> {
    let mut vals = [0.0f64; 160];
    let len = (2 * half + 1) as usize;
    if len > vals.len() || len < 9 {
        return None;
    }
    for (k, t) in (-half..=half).enumerate() {
        let t = t as f64;
        vals[k] = img.sample(c.0 + t * n.0, c.1 + t * n.1)?;
    }
    let (lo, hi) = (
        vals[..3].iter().sum::<f64>() / 3.0,
        vals[len - 3..].iter().sum::<f64>() / 3.0,
    );
    let mut out = [0.0, 0.0, 0.0, 0.0, 0.5 * (lo + hi), lo - hi, 0.0];
    for (k, v) in vals[3..len - 3].iter().enumerate() {
        let t = (k as i32 + 3 - half) as f64;
        out[0] += v;
        out[1] += t * v;
        out[2] += t;
        out[3] += 1.0;
        out[6] += t * t;
    }
    Some(out)
}

/// One sample along the needle: position along the axis, centroid point, mass, and its
/// own background (mean of both sides, difference of the sides).
#[derive(Debug, Clone, Copy)]
struct AxisSample {
    s: f64,
    point: (f64, f64),
    mass: f64,
    background: f64,
    sides: f64,
}

/// Profiles along `dir` from `tip`, with the background smoothed over neighbouring
/// profiles (it varies slowly, and its noise times the window width dominates the mass),
/// and its slope across the needle taken out of the centroid.
fn axis_samples(
    img: &GrayView,
    tip: (f64, f64),
    dir: (f64, f64),
    half: i32,
    back: f64,
    ahead: f64,
) -> Vec<AxisSample> {
    let n = (-dir.1, dir.0);
    let mut raw: Vec<(f64, (f64, f64), [f64; 7])> = Vec::new();
    let mut s = -back;
    while s <= ahead {
        let c = (tip.0 + s * dir.0, tip.1 + s * dir.1);
        match profile_sums(img, c, n, half) {
            Some(p) => raw.push((s, c, p)),
            None if s > 0.0 => break,
            None => {}
        }
        s += 0.5;
    }
    let k = 10usize;
    (0..raw.len())
        .map(|i| {
            let lo = i.saturating_sub(k);
            let hi = (i + k + 1).min(raw.len());
            let m = (hi - lo) as f64;
            let bg = raw[lo..hi].iter().map(|r| r.2[4]).sum::<f64>() / m;
            // The sides' means sit at ±(half − 1): the background's slope across.
            let slope =
                -raw[lo..hi].iter().map(|r| r.2[5]).sum::<f64>() / m / (2 * half - 2) as f64;
            let (s, c, p) = raw[i];
            let mass = p[3] * bg - p[0];
            let t = if mass.abs() > 1e-9 {
                (bg * p[2] + slope * p[6] - p[1]) / mass
            } else {
                0.0
            };
            AxisSample {
                s,
                point: (c.0 + t * n.0, c.1 + t * n.1),
                mass,
                background: p[4],
                sides: p[5],
            }
        })
        .collect()
}

/// Passes of the tip refinement, walking on included.
const PASSES: usize = 10;

fn refine_tip(
    img: &GrayView,
    tip0: (f64, f64),
    dir0: (f64, f64),
    width: f64,
    eye: Eye,
) -> Result<TipDetection> {
    let f = Feature::Tip;
    let mut half = (width + 6.0).clamp(8.0, 60.0) as i32;
    let mut tip = tip0;
    let mut dir = dir0;
    let mut result = None;
    let mut settled = 0;
    for pass in 0..PASSES {
        let back = 60.0;
        let ahead = half as f64 + 10.0;
        let prof = axis_samples(img, tip, dir, half, back, ahead);
        if prof.len() < 40 {
            return Err(err(f, eye, "needle profiles leave the image"));
        }
        // Shaft mass just behind the point: the median of 20 px of shaft, starting
        // 40 px behind the current tip estimate (perspective makes it grow farther back).
        let mut near: Vec<f64> = prof
            .iter()
            .filter(|p| p.s > -back && p.s < -back + 20.0)
            .map(|p| p.mass)
            .collect();
        near.sort_by(f64::total_cmp);
        let a0 = *near
            .get(near.len() / 2)
            .ok_or_else(|| err(f, eye, "no shaft behind the tip"))?;
        if a0 <= 0.0 {
            return Err(err(f, eye, "no dark shaft"));
        }
        // Axis: centroids of the shaft part.
        let axis_pts: Vec<(f64, f64)> = prof
            .iter()
            .filter(|p| p.s < -back + 40.0 && p.mass > 0.7 * a0)
            .map(|p| p.point)
            .collect();
        let axis = LineFit::fit(&axis_pts).ok_or_else(|| err(f, eye, "no axis"))?;
        let mut adir = axis.dir;
        if adir.0 * dir.0 + adir.1 * dir.1 < 0.0 {
            adir = (-adir.0, -adir.1);
        }
        // The taper: the first descent below half the shaft mass, and the samples
        // between 20 % and 80 % of it around that point.
        let Some(mid) = prof
            .iter()
            .position(|p| p.s > -back + 20.0 && p.mass < 0.5 * a0)
        else {
            // The coarse end falls short where the needle is over a bright face (the
            // downsampled needle is no darker than the table there): walk on.
            let last = prof[prof.len() - 1].s;
            if pass + 1 < PASSES && last > 10.0 {
                tip = (tip.0 + (last - 10.0) * dir.0, tip.1 + (last - 10.0) * dir.1);
                dir = adir;
                continue;
            }
            return Err(err(f, eye, "the shaft does not end"));
        };
        let mut lo = mid;
        while lo > 0 && prof[lo - 1].mass < 0.8 * a0 {
            lo -= 1;
        }
        let mut hi = mid;
        while hi + 1 < prof.len() && prof[hi + 1].mass > 0.2 * a0 {
            hi += 1;
        }
        let taper: Vec<(f64, f64)> = prof[lo..=hi].iter().map(|p| (p.s, p.mass)).collect();
        if taper.len() < 5 {
            return Err(err(f, eye, format!("taper of {} samples", taper.len())));
        }
        let (slope, icept, rms) = linear_fit(&taper);
        if slope >= -1e-6 {
            return Err(err(f, eye, "mass does not fall toward the tip"));
        }
        // The mass is darkness below one background per profile, smoothed along the
        // axis: where a face's edge runs under the point (the background steps along
        // or across the needle) the taper is not the needle's, and the apex found
        // would be millimetres off.
        let (from, to) = (taper[0].0 - 20.0, taper[taper.len() - 1].0 + 10.0);
        let around: Vec<&AxisSample> = prof.iter().filter(|p| p.s >= from && p.s <= to).collect();
        let (bg_lo, bg_hi) = around.iter().fold((f64::MAX, f64::MIN), |a, p| {
            (a.0.min(p.background), a.1.max(p.background))
        });
        let sides = around.iter().map(|p| p.sides.abs()).fold(0.0, f64::max);
        let uneven = (bg_hi - bg_lo).max(sides);
        // A ground point is rounded: the cone's line meets zero some way ahead of the
        // real end (0.9 mm for a 0.1 mm radius on this 5.7° cone), and the mass drops
        // from the line to nothing at the end instead. Where it falls to half the line,
        // well above the noise, is the end (a blurred step is at half height at its
        // edge); a sharp point never leaves the line so far above zero.
        let s_line = -icept / slope;
        let ramp = |s: f64| slope * s + icept;
        let ahead: Vec<(f64, f64)> = prof
            .iter()
            .filter(|p| p.s > taper[taper.len() - 1].0 - 4.0 && p.s < s_line)
            .map(|p| (p.s, p.mass / ramp(p.s).max(1e-9)))
            .collect();
        let blunt = ahead.windows(3).find_map(|w| {
            let (s0, q0) = w[0];
            let (s1, q1) = w[1];
            (q0 >= 0.5 && q1 < 0.5 && w[2].1 < 0.5 && ramp(s1) > (4.0 * rms).max(0.12 * a0))
                .then(|| s0 + (q0 - 0.5) / (q0 - q1).max(1e-9) * (s1 - s0))
        });
        let s_apex = blunt.unwrap_or(s_line);
        let along0 = (tip.0 + s_apex * dir.0, tip.1 + s_apex * dir.1);
        let d = axis.distance(along0);
        let nn = axis.normal();
        let apex = (along0.0 - d * nn.0, along0.1 - d * nn.1);
        let moved = ((apex.0 - tip.0).powi(2) + (apex.1 - tip.1).powi(2)).sqrt();
        let m = taper.len() as f64;
        let span = (taper[taper.len() - 1].0 - taper[0].0).max(1e-6);
        let centre = 0.5 * (taper[0].0 + taper[taper.len() - 1].0);
        // Samples 0.5 px apart share pixels through bilinear interpolation and a smoothed
        // background: count one independent sample per 3 px (checked against the
        // scatter over noisy renders).
        let m_eff = (m / 6.0).max(2.0);
        let sigma_along = rms / slope.abs()
            * (1.0 / m_eff + 12.0 * (s_apex - centre).powi(2) / (m_eff * span * span)).sqrt();
        let sigma_across = axis.rms / (axis.n as f64 / 2.0).max(1.0).sqrt();
        result = Some((
            TipDetection {
                tip: apex,
                axis: adir,
                sigma_along_px: sigma_along,
                sigma_across_px: sigma_across,
            },
            uneven,
        ));
        // Narrow the window to the needle near the tip: mass / peak darkness ≈ width.
        let probe = (tip.0 - 50.0 * adir.0, tip.1 - 50.0 * adir.1);
        let on_axis = (
            probe.0 - axis.distance(probe) * nn.0,
            probe.1 - axis.distance(probe) * nn.1,
        );
        let side = |k: f64| img.sample(on_axis.0 + k * nn.0, on_axis.1 + k * nn.1);
        if let (Some(c), Some(a), Some(b)) = (side(0.0), side(half as f64), side(-(half as f64))) {
            let peak = 0.5 * (a + b) - c;
            if peak > 5.0 {
                let w = a0 / peak;
                half = (0.5 * w + 7.0).ceil() as i32;
            }
        }
        half = half.clamp(8, 60);
        tip = apex;
        dir = adir;
        settled += 1;
        if settled >= 2 && moved < 1e-3 {
            break;
        }
    }
    match result {
        Some((tip, uneven)) if uneven <= TIP_MAX_UNEVEN_DN => Ok(tip),
        Some((_, uneven)) => Err(err(
            f,
            eye,
            format!("the background under the point changes by {uneven:.0} DN"),
        )),
        None => Err(err(f, eye, "no result")),
    }
}

/// Largest change of the background around the needle's point (DN) for an apex to be
/// trusted: the noise of a profile's background is about 1 DN.
const TIP_MAX_UNEVEN_DN: f64 = 20.0;

/// Least squares y = a·x + b; returns (a, b, rms residual).
fn linear_fit(pts: &[(f64, f64)]) -> (f64, f64, f64) {
    let n = pts.len() as f64;
    let (mx, my) = pts
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for p in pts {
        sxx += (p.0 - mx).powi(2);
        sxy += (p.0 - mx) * (p.1 - my);
    }
    let a = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    let b = my - a * mx;
    let ss: f64 = pts.iter().map(|p| (p.1 - a * p.0 - b).powi(2)).sum();
    (a, b, (ss / (n - 2.0).max(1.0)).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_fit_and_intersection() {
        let a: Vec<(f64, f64)> = (0..20).map(|i| (i as f64, 2.0 + 0.5 * i as f64)).collect();
        let b: Vec<(f64, f64)> = (0..20).map(|i| (3.0, i as f64)).collect();
        let fa = LineFit::fit(&a).unwrap();
        let fb = LineFit::fit(&b).unwrap();
        assert!(fa.rms < 1e-12);
        let p = fa.intersect(&fb).unwrap();
        assert!(
            (p.0 - 3.0).abs() < 1e-9 && (p.1 - 3.5).abs() < 1e-9,
            "{p:?}"
        );
        assert!(LineFit::fit(&a[..2]).is_none());
        assert!(fa.intersect(&fa).is_none());
    }

    #[test]
    fn blank_image_sees_nothing() {
        let data = vec![120u8; 200 * 100];
        let img = GrayView::new(200, 100, &data).unwrap();
        let cfg = DetectorConfig::default();
        let coarse = Coarse::new(&img, &cfg);
        assert!(matches!(
            detect_cross(&img, &coarse, Eye::Left, &cfg),
            Err(StereoError::NotSeen { .. })
        ));
        assert!(matches!(
            detect_tip(&img, &coarse, Eye::Right, &cfg),
            Err(StereoError::NotSeen { .. })
        ));
    }
}
