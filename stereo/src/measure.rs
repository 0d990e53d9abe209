//! The measurement hpd needs: the target–tip vector in the camera frame and in the base
//! frame, with its uncertainty, from one or N still frames.
//!
//! Per frame: detection on the raw images of both eyes, undistortion + rectification of
//! the detected points (`undistortPoints` with R and P), the epipolar check (same
//! rectified row), triangulation by the paper's equations 2–3 and by `triangulatePoints`
//! as a cross-check, and a covariance propagated from the detections' own scatter.
//! Over N frames the rectified coordinates are averaged before triangulating.

use nalgebra::{Isometry3, Matrix2, Matrix3, Matrix3x4, Matrix4, Vector2, Vector3};
use serde::Serialize;

use crate::detect::{
    detect_cross_candidates, detect_cross_candidates_traced, detect_tip, detect_tip_traced, Coarse,
    CrossDetection, CrossTrace, DetectorConfig, LineFit, TipDetection, TipTrace,
};
use crate::image::GrayView;
use crate::source::FrameSource;
use crate::tag::{detect_tags, map_from_tag, TagDetection, TagDetectorConfig, TagTarget};
use crate::{
    CalibrationFile, Eye, Feature, Rectifier, Result, StereoError, StereoFrame, StereoRig,
};

/// What the measurer takes for the target.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum TargetKind {
    /// A dark cross on a light face (the paper's mark): its centre.
    #[default]
    Cross,
    /// A fiducial tag: its centre or a point at an offset on its plane; its corners also
    /// give the face's normal.
    Tag(TagTarget),
}

/// Settings of the measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasureConfig {
    /// Detector settings.
    pub detector: DetectorConfig,
    /// The target's kind.
    pub target: TargetKind,
    /// Tag detector settings (for a tag target).
    pub tag_detector: TagDetectorConfig,
    /// Largest accepted row difference of a feature after rectification (px).
    pub max_epipolar_px: f64,
    /// Largest accepted distance between equations 2–3 and `triangulatePoints` (m).
    pub cross_check_m: f64,
    /// 1-σ rotation uncertainty of the hand-eye transform (rad), added to the base-frame
    /// covariance.
    pub hand_eye_sigma_rad: f64,
    /// The live tip is trusted only this far (px) from the mark's lines in both eyes: on
    /// the dark arms the needle's taper cannot be told from them, and the calibrated tip
    /// (rigid on the flange with the camera) stands in.
    pub tip_clearance_px: f64,
    /// Largest accepted distance between a live tip clear of the mark and the calibrated
    /// tip (m): farther means the needle bent or slipped, and the reach must stop.
    pub tip_tolerance_m: f64,
    /// 1-σ of a detection's bias (px, per eye and axis): the part of its error that is the
    /// same in every frame of a still scene (the edge and taper models' misfit, the
    /// needle's shadow on a line), so averaging frames does not shrink it. Added to the
    /// mean's covariance, and to the calibrated tip's, whose views are one still needle.
    /// On the mock (`hpreach-sim bench stereo`, 3 frames, 100 mm) the live tip's error was
    /// twice its σ without it (58 % inside 3 σ); 0.04 px puts 100 % of 200 inside.
    pub detector_bias_px: f64,
    /// 1-σ of the cross mark's bias (px, per eye and axis) while the needle is near its
    /// lines: the needle's dark shaft and point over or beside a line pull the line fits
    /// by a fraction of a pixel, the same way in every still frame. Measured on contact
    /// scenes of the mock (`hpreach-sim bench stereo --contact`): without it the mark's
    /// error near the needle was 10–100 × its σ (0.036 mm RMS, 0.0014 mm without the
    /// needle drawn); 0.2 px puts 100 % of 200 contact scenes inside 3 σ.
    pub needle_bias_px: f64,
    /// 1-σ of a tag target point's bias (px, per eye and axis), in place of
    /// [`Self::detector_bias_px`] for a tag: the edge lines' misfit, the same in every
    /// still frame.
    pub tag_bias_px: f64,
}

impl Default for MeasureConfig {
    fn default() -> Self {
        MeasureConfig {
            detector: DetectorConfig::default(),
            target: TargetKind::Cross,
            tag_detector: TagDetectorConfig::default(),
            max_epipolar_px: 1.5,
            cross_check_m: 1e-6,
            hand_eye_sigma_rad: 0.05f64.to_radians(),
            tip_clearance_px: 12.0,
            tip_tolerance_m: 1e-3,
            detector_bias_px: 0.04,
            needle_bias_px: 0.2,
            tag_bias_px: 0.04,
        }
    }
}

/// One feature seen by both eyes, in rectified pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StereoPoint {
    /// Rectified left (u, v).
    pub left: (f64, f64),
    /// Rectified right (u, v).
    pub right: (f64, f64),
    /// Covariance of left (u, v) (px²).
    #[serde(skip)]
    pub cov_left: Matrix2<f64>,
    /// Covariance of right (u, v) (px²).
    #[serde(skip)]
    pub cov_right: Matrix2<f64>,
}

/// A tag's four corners seen by both eyes (rectified px), in aruco's order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagStereo {
    /// The tag's id.
    pub id: u32,
    /// Its corners.
    pub corners: [StereoPoint; 4],
}

/// One frame's detections.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameDetections {
    /// The target point: the cross mark's centre, or the tag's (offset) point.
    pub target: StereoPoint,
    /// The tag's corners, for a tag target.
    pub tag: Option<TagStereo>,
    /// The needle tip as seen; `None` where the calibrated tip stands in (the tip over
    /// the mark's lines, or not found with a calibration at hand).
    pub tip: Option<StereoPoint>,
    /// Whether the needle (seen, or the calibrated tip where it is not) comes near the
    /// mark's lines in either eye: the mark then carries [`MeasureConfig::needle_bias_px`].
    pub needle_near_mark: bool,
}

/// What one frame's detection went through, eye by eye (index 0 left, 1 right), as far
/// as it got: the evidence an overlay draws. Filled by [`StereoMeasurer::evidence`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DetectionTrace {
    /// The cross search in each eye.
    pub cross: [CrossTrace; 2],
    /// The tip search in each eye.
    pub tip: [TipTrace; 2],
    /// Why the cross search failed in an eye.
    pub cross_error: [Option<String>; 2],
    /// Why the tip search failed in an eye.
    pub tip_error: [Option<String>; 2],
    /// The mark both eyes agreed on (raw px), once associated.
    pub chosen: Option<[CrossDetection; 2]>,
    /// The live tip found in each eye, whether or not it was used.
    pub live_tip: [Option<TipDetection>; 2],
    /// Whether the live tip was used; `false` once the mark is found: the calibrated tip
    /// stood in (the live one over the mark's lines, or not found).
    pub live_tip_used: bool,
}

/// Where the needle tip of a measurement comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TipSource {
    /// Detected in these frames.
    Live,
    /// The tip calibration (`hpctl calib tip`): in some frame the live tip was over the
    /// mark or not found.
    Calibrated,
}

impl std::fmt::Display for TipSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TipSource::Live => "live",
            TipSource::Calibrated => "calibrated",
        })
    }
}

/// The needle tip in the left camera frame from a tip calibration. Camera and needle are
/// both rigid on the flange, so it holds until the needle bends, which the live tip
/// checks wherever it is clear of the mark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibratedTip {
    /// Tip position (m).
    pub position_m: Vector3<f64>,
    /// 1-σ uncertainty of the position per axis (m).
    pub sigma_m: f64,
}

/// A triangulated point in the left camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointEstimate {
    /// Position (m).
    pub position_m: Vector3<f64>,
    /// Covariance (m²).
    pub cov_m2: Matrix3<f64>,
    /// Row difference after rectification (px).
    pub epipolar_px: f64,
    /// Disparity (px).
    pub disparity_px: f64,
}

/// The result for hpd.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Cross-mark centre in the left camera frame.
    pub target: PointEstimate,
    /// Needle tip in the left camera frame.
    pub tip: PointEstimate,
    /// target − tip in the left camera frame (m).
    pub delta_camera_m: Vector3<f64>,
    /// Its covariance (m²).
    pub delta_cov_camera_m2: Matrix3<f64>,
    /// Frames averaged.
    pub frames: usize,
    /// Where the tip came from.
    pub tip_source: TipSource,
    /// The tag measured, for a tag target.
    pub tag_id: Option<u32>,
    /// The tag face's unit normal out of the printed face (left camera frame), from its
    /// four triangulated corners; for a tag target.
    pub target_normal: Option<Vector3<f64>>,
}

/// The target–tip vector in the robot base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseDelta {
    /// target − tip in the base frame (m).
    pub delta_m: Vector3<f64>,
    /// Its covariance (m²), including the hand-eye rotation uncertainty.
    pub cov_m2: Matrix3<f64>,
}

impl BaseDelta {
    /// 1-σ length of the uncertainty: √trace(cov) (m).
    pub fn sigma_m(&self) -> f64 {
        self.cov_m2.trace().max(0.0).sqrt()
    }
}

impl Measurement {
    /// 1-σ length of the camera-frame uncertainty: √trace(cov) (m).
    pub fn sigma_m(&self) -> f64 {
        self.delta_cov_camera_m2.trace().max(0.0).sqrt()
    }

    /// The tag face's normal in the base frame (for a tag target): the direction the
    /// needle should come in against.
    pub fn normal_in_base(
        &self,
        base_from_flange: &Isometry3<f64>,
        flange_from_camera: &Isometry3<f64>,
    ) -> Option<Vector3<f64>> {
        self.target_normal
            .map(|n| base_from_flange.rotation * flange_from_camera.rotation * n)
    }

    /// Rotates the vector into the base frame through the flange pose (from the robot)
    /// and the hand-eye transform (camera pose in the flange frame). Translations cancel
    /// in a difference vector: only the rotations matter.
    pub fn in_base(
        &self,
        base_from_flange: &Isometry3<f64>,
        flange_from_camera: &Isometry3<f64>,
        hand_eye_sigma_rad: f64,
    ) -> BaseDelta {
        let r = (base_from_flange.rotation * flange_from_camera.rotation).to_rotation_matrix();
        let r = r.matrix();
        let delta = r * self.delta_camera_m;
        let mut cov = r * self.delta_cov_camera_m2 * r.transpose();
        let len = delta.norm();
        if len > 0.0 {
            let u = delta / len;
            cov += (Matrix3::identity() - u * u.transpose()) * (hand_eye_sigma_rad * len).powi(2);
        }
        BaseDelta {
            delta_m: delta,
            cov_m2: cov,
        }
    }
}

/// Measures target and tip with one calibrated rig.
#[derive(Debug)]
pub struct StereoMeasurer {
    rect: Rectifier,
    cfg: MeasureConfig,
    calibrated_tip: Option<CalibratedTip>,
}

impl StereoMeasurer {
    /// A measurer for `rig`.
    pub fn new(rig: &StereoRig, cfg: MeasureConfig) -> Result<Self> {
        Ok(StereoMeasurer {
            rect: Rectifier::new(rig)?,
            cfg,
            calibrated_tip: None,
        })
    }

    /// A measurer from the stereo section of a calibration file, with the tip of its tip
    /// section (`in_camera_m`) when it has one.
    pub fn from_calibration(file: &CalibrationFile, cfg: MeasureConfig) -> Result<Self> {
        let stereo = file.stereo.as_ref().ok_or_else(|| StereoError::BadFile {
            path: "calibration".into(),
            reason: "no stereo section".into(),
        })?;
        let measurer = Self::new(&stereo.rig, cfg)?;
        let tip = file.tip.as_ref().and_then(|t| {
            let p = t.in_camera_m?;
            Some(measurer.calibrated_tip_from(
                Vector3::from(p),
                t.camera_residual_m,
                t.camera_frames,
            ))
        });
        match tip {
            Some(t) => measurer.with_calibrated_tip(t),
            None => Ok(measurer),
        }
    }

    /// Uses `tip` where the live tip cannot be trusted. It must be finite and in front of
    /// the camera.
    pub fn with_calibrated_tip(mut self, tip: CalibratedTip) -> Result<Self> {
        if !(tip.position_m.iter().all(|v| v.is_finite()) && tip.position_m.z > 0.0) {
            return Err(StereoError::InvalidParameter {
                name: "calibrated tip",
                value: tip.position_m.z,
                reason: "must be finite and in front of the camera (z > 0)",
            });
        }
        if !(tip.sigma_m.is_finite() && tip.sigma_m >= 0.0) {
            return Err(StereoError::InvalidParameter {
                name: "calibrated tip sigma",
                value: tip.sigma_m,
                reason: "must be finite and not negative",
            });
        }
        self.calibrated_tip = Some(tip);
        Ok(self)
    }

    /// The calibrated tip of a tip calibration: the mean of `frames` views with the
    /// per-view RMS `residual_m` (20 µm per axis when the file does not say). The views
    /// are one still needle, so the mean's noise shrinks by √N but the detector's bias
    /// ([`MeasureConfig::detector_bias_px`], triangulated at the tip) stays in it.
    pub fn calibrated_tip_from(
        &self,
        position_m: Vector3<f64>,
        residual_m: Option<f64>,
        frames: Option<usize>,
    ) -> CalibratedTip {
        let noise_m = match (residual_m, frames) {
            (Some(r), Some(n)) if n > 0 && r.is_finite() => r / (n as f64).sqrt(),
            _ => 20e-6,
        };
        let bias_m2 = self
            .rect
            .rig()
            .project_both(&position_m)
            .and_then(|(l, r)| {
                let l = self.rect.rectify_points(Eye::Left, &[(l.x, l.y)]).ok()?;
                let r = self.rect.rectify_points(Eye::Right, &[(r.x, r.y)]).ok()?;
                let p = StereoPoint {
                    left: l[0],
                    right: r[0],
                    cov_left: Matrix2::zeros(),
                    cov_right: Matrix2::zeros(),
                };
                Some(self.bias_cov(&p)?.trace() / 3.0)
            })
            .unwrap_or(0.0);
        CalibratedTip {
            position_m,
            sigma_m: (noise_m.powi(2) + bias_m2).sqrt(),
        }
    }

    /// The covariance (m², left camera frame) of the detector's bias at `p`: the bias in
    /// both eyes' pixels, triangulated; `None` where `p` does not triangulate.
    fn bias_cov(&self, p: &StereoPoint) -> Option<Matrix3<f64>> {
        self.bias_cov_px(p, self.cfg.detector_bias_px)
    }

    /// [`Self::bias_cov`] for a bias of `bias_px` in each eye and axis.
    fn bias_cov_px(&self, p: &StereoPoint, bias_px: f64) -> Option<Matrix3<f64>> {
        let b2 = bias_px.powi(2);
        let q = StereoPoint {
            cov_left: Matrix2::identity() * b2,
            cov_right: Matrix2::identity() * b2,
            ..*p
        };
        self.triangulate_checked(Feature::Target, &q, false)
            .ok()
            .map(|e| e.cov_m2)
    }

    /// The calibrated tip in use, if any.
    pub fn calibrated_tip(&self) -> Option<&CalibratedTip> {
        self.calibrated_tip.as_ref()
    }

    /// The rectification in use.
    pub fn rectifier(&self) -> &Rectifier {
        &self.rect
    }

    /// The settings.
    pub fn config(&self) -> &MeasureConfig {
        &self.cfg
    }

    fn views<'a>(&self, frame: &'a StereoFrame) -> Result<[GrayView<'a>; 2]> {
        let s = self.rect.rig().size;
        if frame.width != s.width || frame.height != s.height {
            return Err(StereoError::SizeMismatch {
                got_w: frame.width,
                got_h: frame.height,
                want_w: s.width,
                want_h: s.height,
            });
        }
        let (w, h) = (frame.width as usize, frame.height as usize);
        let bad = || StereoError::NoFrame("frame buffer does not match its size".into());
        Ok([
            GrayView::new(w, h, &frame.left).ok_or_else(bad)?,
            GrayView::new(w, h, &frame.right).ok_or_else(bad)?,
        ])
    }

    /// Detects target and tip in both eyes of one frame. Exactly one target block must be
    /// in view; with several, use [`Self::detect_near`].
    pub fn detect(&self, frame: &StereoFrame) -> Result<FrameDetections> {
        self.detect_near(frame, None)
    }

    /// Detects the tip and the target expected near `hint` = (a point in the left camera
    /// frame, a radius in m), e.g. the commanded target mapped through the nominal
    /// kinematics and the hand-eye. Blocks farther than the radius (in each image) are
    /// ignored; two inside it are ambiguous.
    pub fn detect_near(
        &self,
        frame: &StereoFrame,
        hint: Option<(Vector3<f64>, f64)>,
    ) -> Result<FrameDetections> {
        self.detect_traced(frame, hint, None)
    }

    /// [`Self::detect_near`], filling `trace` (when given) with what each step found, as
    /// far as it got: the overlay's source. The reach passes `None`.
    pub(crate) fn detect_traced(
        &self,
        frame: &StereoFrame,
        hint: Option<(Vector3<f64>, f64)>,
        mut trace: Option<&mut DetectionTrace>,
    ) -> Result<FrameDetections> {
        let views = self.views(frame)?;
        let d = &self.cfg.detector;
        let coarse = [Coarse::new(&views[0], d), Coarse::new(&views[1], d)];
        let rig = self.rect.rig();
        let hints = match hint {
            None => [None, None],
            Some((p, radius_m)) => {
                if !(p.iter().all(|v| v.is_finite()) && radius_m.is_finite() && radius_m > 0.0) {
                    return Err(StereoError::InvalidParameter {
                        name: "target hint",
                        value: radius_m,
                        reason: "the point must be finite and the radius positive",
                    });
                }
                let (l, r) = rig.project_both(&p).ok_or(StereoError::OutsideOverlap {
                    feature: Feature::Target,
                    detail: "the expected target is behind the camera".into(),
                })?;
                let px = radius_m * rig.left.fx / p.z.max(1e-3);
                [Some(((l.x, l.y), px)), Some(((r.x, r.y), px))]
            }
        };
        let eyes = [Eye::Left, Eye::Right];
        // The needle first: its trace is wanted even when the mark is not found.
        let tip_in = |i: usize, t: Option<&mut TipTrace>| {
            let (v, c, e) = (&views[i], &coarse[i], eyes[i]);
            match t {
                None => detect_tip(v, c, e, d),
                Some(t) => detect_tip_traced(v, c, e, d, t),
            }
        };
        let tip = match trace.as_deref_mut() {
            None => [tip_in(0, None), tip_in(1, None)],
            Some(t) => {
                let [t0, t1] = &mut t.tip;
                [tip_in(0, Some(t0)), tip_in(1, Some(t1))]
            }
        };
        if let Some(t) = trace.as_deref_mut() {
            for (i, found) in tip.iter().enumerate() {
                t.tip_error[i] = found.as_ref().err().map(|e| e.to_string());
                t.live_tip[i] = found.as_ref().ok().copied();
            }
        }
        let (target, tag, marks) = match self.cfg.target {
            TargetKind::Cross => {
                // Near contact the mark is where the needle's point is.
                let seeds = match self
                    .calibrated_tip
                    .and_then(|t| rig.project_both(&t.position_m))
                {
                    Some((l, r)) => [vec![(l.x, l.y)], vec![(r.x, r.y)]],
                    None => [Vec::new(), Vec::new()],
                };
                let cross_in = |i: usize, t: Option<&mut CrossTrace>| {
                    let (v, c, e) = (&views[i], &coarse[i], eyes[i]);
                    match t {
                        None => detect_cross_candidates(v, c, e, d, hints[i], &seeds[i]),
                        Some(t) => {
                            detect_cross_candidates_traced(v, c, e, d, hints[i], &seeds[i], t)
                        }
                    }
                };
                let cross = match trace.as_deref_mut() {
                    None => [cross_in(0, None), cross_in(1, None)],
                    Some(t) => {
                        let [c0, c1] = &mut t.cross;
                        [cross_in(0, Some(c0)), cross_in(1, Some(c1))]
                    }
                };
                if let Some(t) = trace.as_deref_mut() {
                    for (error, found) in t.cross_error.iter_mut().zip(&cross) {
                        *error = found.as_ref().err().map(|e| e.to_string());
                    }
                }
                let [cl, cr] = cross;
                let (cl, cr) = both(Feature::Target, cl, cr)?;
                let (cl, cr) = self.associate(cl, cr, hint.map(|h| h.0))?;
                if let Some(t) = trace.as_deref_mut() {
                    t.chosen = Some([cl.clone(), cr.clone()]);
                }
                let marks = [
                    cl.lines.iter().flatten().copied().collect::<Vec<_>>(),
                    cr.lines.iter().flatten().copied().collect::<Vec<_>>(),
                ];
                (self.cross_point(&cl, &cr)?, None, marks)
            }
            TargetKind::Tag(t) => {
                let (target, tag, marks) = self.detect_tag_pair(&views, &t, hint.map(|h| h.0))?;
                (target, Some(tag), marks)
            }
        };
        let (ml, mr) = (&marks[0][..], &marks[1][..]);
        let [tl, tr] = tip;
        let live = both(Feature::Tip, tl, tr);
        let needle_near_mark = match (&live, &self.calibrated_tip) {
            (Ok((tl, tr)), _) => !(self.clear_of_mark(tl, ml) && self.clear_of_mark(tr, mr)),
            (Err(_), Some(cal)) => self.calibrated_near_mark(cal, ml, mr),
            (Err(_), None) => false,
        };
        let tip = match (&self.calibrated_tip, live) {
            (None, live) => {
                let (tl, tr) = live?;
                Some(self.tip_point(&tl, &tr)?)
            }
            (Some(_), Err(e)) => {
                tracing::debug!(error = %e, "live tip not found; the calibrated tip stands in");
                None
            }
            (Some(cal), Ok((tl, tr))) => {
                let clear = self.clear_of_mark(&tl, ml) && self.clear_of_mark(&tr, mr);
                let live = if clear {
                    self.tip_point(&tl, &tr).and_then(|p| {
                        let seen = self.triangulate(Feature::Tip, &p)?;
                        Ok((p, seen))
                    })
                } else {
                    Err(StereoError::NotSeen {
                        feature: Feature::Tip,
                        eye: Eye::Left,
                    })
                };
                match live {
                    Ok((p, seen)) => {
                        let off = (seen.position_m - cal.position_m).norm();
                        if off > self.cfg.tip_tolerance_m {
                            return Err(StereoError::TipMoved {
                                distance_m: off,
                                tolerance_m: self.cfg.tip_tolerance_m,
                            });
                        }
                        Some(p)
                    }
                    // Over the mark, or the two eyes' tips do not triangulate (one eye
                    // took something else for it): the calibrated tip stands in.
                    Err(e) => {
                        tracing::debug!(error = %e, "live tip not used; the calibrated tip stands in");
                        None
                    }
                }
            }
        };
        if let Some(t) = trace {
            t.live_tip_used = tip.is_some();
        }
        Ok(FrameDetections {
            target,
            tag,
            tip,
            needle_near_mark,
        })
    }

    pub(crate) fn cross_point(
        &self,
        cl: &CrossDetection,
        cr: &CrossDetection,
    ) -> Result<StereoPoint> {
        let (left, cov_left) = self.rectified_cross(Eye::Left, &cl.lines)?;
        let (right, cov_right) = self.rectified_cross(Eye::Right, &cr.lines)?;
        Ok(StereoPoint {
            left,
            right,
            cov_left,
            cov_right,
        })
    }

    /// The one mark both eyes see: of the candidate pairs on the same rectified row with a
    /// positive disparity, the one nearest the expected point (or the best row match
    /// without a hint). Several marks in one eye are not an error while only one pairs up.
    fn associate(
        &self,
        left: Vec<CrossDetection>,
        right: Vec<CrossDetection>,
        expected: Option<Vector3<f64>>,
    ) -> Result<(CrossDetection, CrossDetection)> {
        if left.len() == 1 && right.len() == 1 {
            return Ok((left[0].clone(), right[0].clone()));
        }
        let mut best: Option<(f64, usize, usize)> = None;
        let mut consistent = 0;
        for (i, l) in left.iter().enumerate() {
            for (j, r) in right.iter().enumerate() {
                let Ok(p) = self.cross_point(l, r) else {
                    continue;
                };
                let Ok(est) = self.triangulate(Feature::Target, &p) else {
                    continue;
                };
                consistent += 1;
                let score = match expected {
                    Some(e) => (est.position_m - e).norm(),
                    None => est.epipolar_px.abs(),
                };
                if best.is_none_or(|(b, _, _)| score < b) {
                    best = Some((score, i, j));
                }
            }
        }
        match best {
            Some((_, i, j)) if expected.is_some() || consistent == 1 => {
                Ok((left[i].clone(), right[j].clone()))
            }
            Some(_) => Err(StereoError::Ambiguous {
                feature: Feature::Target,
                eye: if left.len() >= right.len() {
                    Eye::Left
                } else {
                    Eye::Right
                },
                count: left.len().max(right.len()),
            }),
            // No pair agrees: the closest rows, for the triangulation to report.
            None => {
                let mut closest: Option<(f64, usize, usize)> = None;
                for (i, l) in left.iter().enumerate() {
                    for (j, r) in right.iter().enumerate() {
                        let p = self.cross_point(l, r)?;
                        let dv = (p.left.1 - p.right.1).abs();
                        if closest.is_none_or(|(b, _, _)| dv < b) {
                            closest = Some((dv, i, j));
                        }
                    }
                }
                let (_, i, j) = closest.ok_or(StereoError::NotSeen {
                    feature: Feature::Target,
                    eye: Eye::Left,
                })?;
                Ok((left[i].clone(), right[j].clone()))
            }
        }
    }

    /// Whether the needle near its tip (the tip and the shaft the refinement reads behind
    /// it) stays `tip_clearance_px` away from every point found on the mark's lines (or a
    /// tag's edges).
    fn clear_of_mark(&self, tip: &TipDetection, mark: &[(f64, f64)]) -> bool {
        // The refinement reads 60 px of shaft behind the tip and a window of some 30 px
        // across: keep the lines that far and the clearance away.
        let (reach, half_width) = (80.0, 15.0);
        let limit = half_width + self.cfg.tip_clearance_px;
        let a = tip.axis;
        mark.iter().all(|p| {
            let d = (p.0 - tip.tip.0, p.1 - tip.tip.1);
            // Behind the tip is against the axis (the axis points toward the apex).
            let along = -(d.0 * a.0 + d.1 * a.1);
            let across = (d.0 * a.1 - d.1 * a.0).abs();
            let ahead = (-along).max(0.0);
            let behind = (along - reach).max(0.0);
            let gap = if along < 0.0 {
                (ahead * ahead + across * across).sqrt()
            } else if behind > 0.0 {
                (behind * behind + across * across).sqrt()
            } else {
                across
            };
            gap > limit
        })
    }

    /// Whether the calibrated tip projects within the needle's reach of the mark's lines
    /// in either eye (the live needle not found, it may be hiding them).
    fn calibrated_near_mark(
        &self,
        cal: &CalibratedTip,
        ml: &[(f64, f64)],
        mr: &[(f64, f64)],
    ) -> bool {
        let Some((l, r)) = self.rect.rig().project_both(&cal.position_m) else {
            return false;
        };
        // The shaft read behind the tip and the window across it, as in `clear_of_mark`.
        let limit = 80.0 + 15.0 + self.cfg.tip_clearance_px;
        let near = |m: &[(f64, f64)], t: (f64, f64)| {
            m.iter().any(|p| (p.0 - t.0).hypot(p.1 - t.1) < limit)
        };
        near(ml, (l.x, l.y)) || near(mr, (r.x, r.y))
    }

    pub(crate) fn tip_point(&self, tl: &TipDetection, tr: &TipDetection) -> Result<StereoPoint> {
        let (left, cov_left) = self.rectified_tip(Eye::Left, tl)?;
        let (right, cov_right) = self.rectified_tip(Eye::Right, tr)?;
        Ok(StereoPoint {
            left,
            right,
            cov_left,
            cov_right,
        })
    }

    /// Detects the needle tip alone in both eyes (no target needed): for tip calibration.
    pub fn detect_tip(&self, frame: &StereoFrame) -> Result<StereoPoint> {
        let views = self.views(frame)?;
        let d = &self.cfg.detector;
        let tl = detect_tip(&views[0], &Coarse::new(&views[0], d), Eye::Left, d);
        let tr = detect_tip(&views[1], &Coarse::new(&views[1], d), Eye::Right, d);
        let (tl, tr) = both(Feature::Tip, tl, tr)?;
        self.tip_point(&tl, &tr)
    }

    /// The needle tip in the camera frame from N frames, each triangulated; returns the
    /// mean, the per-frame points (for residuals) and the mean's covariance.
    pub fn measure_tip(
        &self,
        frames: &[StereoFrame],
    ) -> Result<(PointEstimate, Vec<Vector3<f64>>)> {
        if frames.is_empty() {
            return Err(StereoError::NoFrame("no frames to measure".into()));
        }
        let per: Vec<PointEstimate> = frames
            .iter()
            .map(|f| self.triangulate(Feature::Tip, &self.detect_tip(f)?))
            .collect::<Result<_>>()?;
        let n = per.len() as f64;
        let mean = per
            .iter()
            .fold(Vector3::zeros(), |a, p| a + p.position_m / n);
        let pts: Vec<Vector3<f64>> = per.iter().map(|p| p.position_m).collect();
        let propagated = per.iter().fold(Matrix3::zeros(), |a, p| a + p.cov_m2) / (n * n);
        let cov = if per.len() >= 5 {
            wider(scatter(pts.iter().copied(), &mean) / n, propagated)
        } else {
            propagated
        };
        Ok((
            PointEstimate {
                position_m: mean,
                cov_m2: cov,
                epipolar_px: per
                    .iter()
                    .map(|p| p.epipolar_px)
                    .fold(0.0, |a: f64, b| a.max(b.abs())),
                disparity_px: per.iter().map(|p| p.disparity_px).sum::<f64>() / n,
            },
            pts,
        ))
    }

    fn rectified_cross(
        &self,
        eye: Eye,
        lines: &[Vec<(f64, f64)>; 2],
    ) -> Result<((f64, f64), Matrix2<f64>)> {
        let refine = |reason: &str| StereoError::Refinement {
            feature: Feature::Target,
            eye,
            reason: reason.into(),
        };
        let a = self.rect.rectify_points(eye, &lines[0])?;
        let b = self.rect.rectify_points(eye, &lines[1])?;
        let fa = LineFit::fit(&a).ok_or_else(|| refine("line 0 degenerate"))?;
        let fb = LineFit::fit(&b).ok_or_else(|| refine("line 1 degenerate"))?;
        let c = fa
            .intersect(&fb)
            .ok_or_else(|| refine("lines nearly parallel after rectification"))?;
        // Each line's offset is known to rms/√n; the point solves N·p = d.
        let (na, nb) = (fa.normal(), fb.normal());
        let n = Matrix2::new(na.0, na.1, nb.0, nb.1);
        let ninv = n
            .try_inverse()
            .ok_or_else(|| refine("singular intersection"))?;
        let s = Matrix2::new(
            fa.rms.powi(2) / fa.n as f64,
            0.0,
            0.0,
            fb.rms.powi(2) / fb.n as f64,
        );
        Ok((c, ninv * s * ninv.transpose()))
    }

    fn rectified_tip(&self, eye: Eye, tip: &TipDetection) -> Result<((f64, f64), Matrix2<f64>)> {
        // Map the tip and a point one pixel along the axis to get the local scale.
        let a = tip.axis;
        let pts = self.rect.rectify_points(
            eye,
            &[
                tip.tip,
                (tip.tip.0 + a.0, tip.tip.1 + a.1),
                (tip.tip.0 - a.1, tip.tip.1 + a.0),
            ],
        )?;
        let along = (pts[1].0 - pts[0].0, pts[1].1 - pts[0].1);
        let across = (pts[2].0 - pts[0].0, pts[2].1 - pts[0].1);
        let j = Matrix2::new(along.0, across.0, along.1, across.1);
        let s = Matrix2::new(
            tip.sigma_along_px.powi(2),
            0.0,
            0.0,
            tip.sigma_across_px.powi(2),
        );
        Ok((pts[0], j * s * j.transpose()))
    }

    /// Triangulates one stereo point: equations 2–3, checked against `triangulatePoints`.
    pub fn triangulate(&self, feature: Feature, p: &StereoPoint) -> Result<PointEstimate> {
        self.triangulate_checked(feature, p, true)
    }

    fn triangulate_checked(
        &self,
        feature: Feature,
        p: &StereoPoint,
        epipolar: bool,
    ) -> Result<PointEstimate> {
        let dv = p.left.1 - p.right.1;
        // The limit grows with the detections' own row uncertainty (4 σ).
        let sigma_dv = (p.cov_left[(1, 1)] + p.cov_right[(1, 1)]).max(0.0).sqrt();
        let limit = self.cfg.max_epipolar_px.max(4.0 * sigma_dv);
        if epipolar && dv.abs() > limit {
            return Err(StereoError::Epipolar {
                feature,
                dv_px: dv,
                limit_px: limit,
            });
        }
        let d = p.left.0 - p.right.0;
        if d.is_nan() || d <= 0.0 {
            return Err(StereoError::Disparity {
                feature,
                disparity_px: d,
            });
        }
        let rect = self.rect.triangulate_rectified(p.left, p.right);
        // triangulatePoints minimises differently when the rows differ; compare on the
        // common row so the check tests the geometry, not the noise.
        let v = 0.5 * (p.left.1 + p.right.1);
        let cv = self
            .rect
            .triangulate_opencv((p.left.0, v), (p.right.0, v))?;
        let diff = (cv - rect).norm();
        if diff.is_nan() || diff > self.cfg.cross_check_m {
            return Err(StereoError::CrossCheck { diff_m: diff });
        }
        let f = self.rect.focal_px();
        let (cx, cy) = self.rect.principal_point();
        let z = rect.z;
        let dz_dul = -z / d;
        let dz_dur = z / d;
        let mut jac = Matrix3x4::zeros(); // columns ul, vl, ur, vr
        jac[(2, 0)] = dz_dul;
        jac[(2, 2)] = dz_dur;
        jac[(0, 0)] = z / f + (p.left.0 - cx) / f * dz_dul;
        jac[(0, 2)] = (p.left.0 - cx) / f * dz_dur;
        jac[(1, 0)] = (v - cy) / f * dz_dul;
        jac[(1, 2)] = (v - cy) / f * dz_dur;
        jac[(1, 1)] = z / (2.0 * f);
        jac[(1, 3)] = z / (2.0 * f);
        let mut sigma = Matrix4::zeros();
        sigma.fixed_view_mut::<2, 2>(0, 0).copy_from(&p.cov_left);
        sigma.fixed_view_mut::<2, 2>(2, 2).copy_from(&p.cov_right);
        let cov_rect = jac * sigma * jac.transpose();
        let r1 = self.rect.r1();
        Ok(PointEstimate {
            position_m: self.rect.to_camera(&rect),
            cov_m2: r1.transpose() * cov_rect * r1,
            epipolar_px: dv,
            disparity_px: d,
        })
    }

    /// Measures from one frame.
    pub fn measure_frame(&self, frame: &StereoFrame) -> Result<Measurement> {
        self.measure(std::slice::from_ref(frame))
    }

    /// Measures from N still frames: detections averaged in rectified pixels, then
    /// triangulated. The covariance is the detections' own propagated noise over N (or,
    /// from 5 frames on, the scatter of the per-frame points over N when that is wider),
    /// plus the detector's bias, which N still frames share.
    pub fn measure(&self, frames: &[StereoFrame]) -> Result<Measurement> {
        if frames.is_empty() {
            return Err(StereoError::NoFrame("no frames to measure".into()));
        }
        let dets: Vec<FrameDetections> = frames
            .iter()
            .map(|f| self.detect(f))
            .collect::<Result<_>>()?;
        self.measure_detections(&dets)
    }

    /// [`Self::measure`] for the target expected near `hint` (see [`Self::detect_near`]).
    pub fn measure_near(
        &self,
        frames: &[StereoFrame],
        hint: (Vector3<f64>, f64),
    ) -> Result<Measurement> {
        if frames.is_empty() {
            return Err(StereoError::NoFrame("no frames to measure".into()));
        }
        let dets: Vec<FrameDetections> = frames
            .iter()
            .map(|f| self.detect_near(f, Some(hint)))
            .collect::<Result<_>>()?;
        self.measure_detections(&dets)
    }

    /// Grabs `discard` frames and throws them away (stale buffers after motion), then
    /// measures over `n` frames.
    pub fn measure_from(
        &self,
        source: &mut dyn FrameSource,
        n: usize,
        discard: usize,
    ) -> Result<Measurement> {
        for _ in 0..discard {
            source.grab()?;
        }
        let frames: Vec<StereoFrame> = (0..n.max(1))
            .map(|_| source.grab())
            .collect::<Result<_>>()?;
        self.measure(&frames)
    }

    /// Averages detections and triangulates (the second half of [`Self::measure`]).
    pub fn measure_detections(&self, dets: &[FrameDetections]) -> Result<Measurement> {
        let n = dets.len();
        if n == 0 {
            return Err(StereoError::NoFrame("no detections".into()));
        }
        let feature = self.target_feature();
        let mean_target = mean_point(dets.iter().map(|d| &d.target));
        let mut target = self.triangulate(feature, &mean_target)?;
        if n >= 5 {
            let per: Vec<Vector3<f64>> = dets
                .iter()
                .map(|d| {
                    Ok(self
                        .triangulate_checked(feature, &d.target, false)?
                        .position_m)
                })
                .collect::<Result<_>>()?;
            let spread = scatter(per.iter().copied(), &target.position_m) / n as f64;
            target.cov_m2 = wider(spread, target.cov_m2);
        }
        // The needle near the lines in any frame: the mark's bias near the needle.
        let own_bias_px = match self.cfg.target {
            TargetKind::Cross => self.cfg.detector_bias_px,
            TargetKind::Tag(_) => self.cfg.tag_bias_px,
        };
        let bias_px = if dets.iter().any(|d| d.needle_near_mark) {
            own_bias_px.hypot(self.cfg.needle_bias_px)
        } else {
            own_bias_px
        };
        target.cov_m2 += self
            .bias_cov_px(&mean_target, bias_px)
            .unwrap_or_else(Matrix3::zeros);
        // One source for every frame: live only when each frame saw the tip clear.
        let live: Option<Vec<StereoPoint>> = dets.iter().map(|d| d.tip).collect();
        let (tip, tip_source) = match (live, &self.calibrated_tip) {
            (Some(tips), _) => (self.live_tip(&tips)?, TipSource::Live),
            (None, Some(cal)) => {
                let tip = PointEstimate {
                    position_m: cal.position_m,
                    cov_m2: Matrix3::identity() * cal.sigma_m.powi(2),
                    epipolar_px: 0.0,
                    disparity_px: self.rect.focal_px() * self.rect.baseline_m() / cal.position_m.z,
                };
                (tip, TipSource::Calibrated)
            }
            (None, None) => {
                return Err(StereoError::NotSeen {
                    feature: Feature::Tip,
                    eye: Eye::Left,
                })
            }
        };
        let (tag_id, target_normal) = self.tag_normal(dets)?;
        Ok(Measurement {
            delta_camera_m: target.position_m - tip.position_m,
            delta_cov_camera_m2: target.cov_m2 + tip.cov_m2,
            target,
            tip,
            frames: n,
            tip_source,
            tag_id,
            target_normal,
        })
    }

    /// The feature the target is, for errors.
    fn target_feature(&self) -> Feature {
        match self.cfg.target {
            TargetKind::Cross => Feature::Target,
            TargetKind::Tag(_) => Feature::Tag,
        }
    }

    /// The tag's id and its face's normal over N frames: each corner averaged in
    /// rectified pixels and triangulated, the normal across the diagonals. `(None, None)`
    /// for a cross target.
    fn tag_normal(&self, dets: &[FrameDetections]) -> Result<(Option<u32>, Option<Vector3<f64>>)> {
        let Some(tags) = dets
            .iter()
            .map(|d| d.tag)
            .collect::<Option<Vec<TagStereo>>>()
        else {
            return Ok((None, None));
        };
        let Some(first) = tags.first() else {
            return Ok((None, None));
        };
        if let Some(other) = tags.iter().find(|t| t.id != first.id) {
            return Err(StereoError::TagIds {
                ids: vec![first.id, other.id],
                detail: "the frames of one measurement saw different tags".into(),
            });
        }
        let mut c = [Vector3::zeros(); 4];
        for (k, corner) in c.iter_mut().enumerate() {
            let m = mean_point(tags.iter().map(|t| &t.corners[k]));
            *corner = self
                .triangulate_checked(Feature::Tag, &m, false)?
                .position_m;
        }
        let n = (c[3] - c[1]).cross(&(c[2] - c[0]));
        let n = n
            .try_normalize(1e-12)
            .ok_or_else(|| StereoError::Refinement {
                feature: Feature::Tag,
                eye: Eye::Left,
                reason: "the triangulated corners are degenerate".into(),
            })?;
        Ok((Some(first.id), Some(n)))
    }

    /// The target tag seen by both eyes: its target point, its corners and the points on
    /// its edges (raw px, for the needle's clearance). Tags of another id are ignored;
    /// without an id the one tag in view, or the one nearest `expected`.
    fn detect_tag_pair(
        &self,
        views: &[GrayView; 2],
        t: &TagTarget,
        expected: Option<Vector3<f64>>,
    ) -> Result<(StereoPoint, TagStereo, MarkPoints)> {
        t.validate()?;
        let cfg = &self.cfg.tag_detector;
        let find = |i: usize, eye: Eye| -> Result<Vec<TagDetection>> {
            let found: Vec<TagDetection> = detect_tags(&views[i], t.family, cfg)?
                .into_iter()
                .filter(|d| t.id.is_none_or(|id| d.id == id))
                .collect();
            if found.is_empty() {
                return Err(StereoError::NotSeen {
                    feature: Feature::Tag,
                    eye,
                });
            }
            Ok(found)
        };
        let (left, right) = both(Feature::Tag, find(0, Eye::Left), find(1, Eye::Right))?;
        for (eye, dets) in [(Eye::Left, &left), (Eye::Right, &right)] {
            let mut ids: Vec<u32> = dets.iter().map(|d| d.id).collect();
            ids.sort_unstable();
            if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
                return Err(StereoError::TagIds {
                    ids: vec![w[0]],
                    detail: format!(
                        "the {eye} image shows this id twice; give every tag in view its own id"
                    ),
                });
            }
        }
        let pairs: Vec<(&TagDetection, &TagDetection)> = left
            .iter()
            .flat_map(|a| {
                right
                    .iter()
                    .filter(move |b| b.id == a.id)
                    .map(move |b| (a, b))
            })
            .collect();
        let pair = match (pairs.len(), expected) {
            (0, _) => {
                return Err(StereoError::OutsideOverlap {
                    feature: Feature::Tag,
                    detail: format!(
                        "no tag id seen by both cameras (left {:?}, right {:?})",
                        left.iter().map(|d| d.id).collect::<Vec<_>>(),
                        right.iter().map(|d| d.id).collect::<Vec<_>>()
                    ),
                })
            }
            (1, _) => pairs[0],
            (_, Some(e)) => {
                let mut best: Option<(f64, (&TagDetection, &TagDetection))> = None;
                for p in &pairs {
                    let Ok((sp, _)) = self.tag_point(p.0, p.1, t) else {
                        continue;
                    };
                    let Ok(est) = self.triangulate(Feature::Tag, &sp) else {
                        continue;
                    };
                    let d = (est.position_m - e).norm();
                    if best.is_none_or(|(b, _)| d < b) {
                        best = Some((d, *p));
                    }
                }
                best.map(|b| b.1).unwrap_or(pairs[0])
            }
            (_, None) => {
                return Err(StereoError::TagIds {
                    ids: pairs.iter().map(|p| p.0.id).collect(),
                    detail: "several tags in view; name the target's tag id".into(),
                })
            }
        };
        let (target, tag) = self.tag_point(pair.0, pair.1, t)?;
        let marks = [
            pair.0.edges.iter().flatten().copied().collect(),
            pair.1.edges.iter().flatten().copied().collect(),
        ];
        Ok((target, tag, marks))
    }

    /// The target point and the corners of one tag seen by both eyes.
    fn tag_point(
        &self,
        l: &TagDetection,
        r: &TagDetection,
        t: &TagTarget,
    ) -> Result<(StereoPoint, TagStereo)> {
        let off = t.offset_units();
        let (lp, lcov) = self.rectified_tag(Eye::Left, l, off)?;
        let (rp, rcov) = self.rectified_tag(Eye::Right, r, off)?;
        let point = |k: usize| StereoPoint {
            left: lp[k],
            right: rp[k],
            cov_left: lcov[k],
            cov_right: rcov[k],
        };
        Ok((
            point(4),
            TagStereo {
                id: l.id,
                corners: [point(0), point(1), point(2), point(3)],
            },
        ))
    }

    /// One eye's tag in rectified pixels: straight lines fitted to each edge's points,
    /// the corners where they meet and the target point (`off` in tag units) through the
    /// homography of the corners. Returns the 4 corners and the point (index 4), with
    /// covariances propagated from each line's offset (rms²/n) and angle (rms²/Σt²).
    #[allow(clippy::type_complexity)]
    fn rectified_tag(
        &self,
        eye: Eye,
        det: &TagDetection,
        off: (f64, f64),
    ) -> Result<([(f64, f64); 5], [Matrix2<f64>; 5])> {
        let refine = |reason: String| StereoError::Refinement {
            feature: Feature::Tag,
            eye,
            reason,
        };
        let mut lines = Vec::with_capacity(4);
        for (k, e) in det.edges.iter().enumerate() {
            let pts = self.rect.rectify_points(eye, e)?;
            let fit = LineFit::fit(&pts).ok_or_else(|| refine(format!("edge {k} degenerate")))?;
            let st2: f64 = pts
                .iter()
                .map(|p| {
                    ((p.0 - fit.point.0) * fit.dir.0 + (p.1 - fit.point.1) * fit.dir.1).powi(2)
                })
                .sum();
            let var_d = fit.rms.powi(2) / fit.n as f64;
            let var_angle = fit.rms.powi(2) / st2.max(1e-9);
            lines.push((fit, var_d, var_angle));
        }
        // Each line shifted along its normal by p[2k] and turned about its centroid by
        // p[2k + 1].
        let eval = |p: &[f64; 8]| -> Option<[(f64, f64); 5]> {
            let mut fits = [lines[0].0; 4];
            for (k, f) in fits.iter_mut().enumerate() {
                let base = lines[k].0;
                let n = base.normal();
                let (c, s) = (p[2 * k + 1].cos(), p[2 * k + 1].sin());
                f.point = (base.point.0 + n.0 * p[2 * k], base.point.1 + n.1 * p[2 * k]);
                f.dir = (
                    base.dir.0 * c - base.dir.1 * s,
                    base.dir.0 * s + base.dir.1 * c,
                );
            }
            let mut c = [(0.0, 0.0); 4];
            for (k, corner) in c.iter_mut().enumerate() {
                *corner = fits[(k + 3) % 4].intersect(&fits[k])?;
            }
            let t = map_from_tag(&c, off.0, off.1)?;
            Some([c[0], c[1], c[2], c[3], t])
        };
        let degenerate = || refine("the edges do not form a quadrilateral".into());
        let base = eval(&[0.0; 8]).ok_or_else(degenerate)?;
        let mut cov = [Matrix2::zeros(); 5];
        for j in 0..8 {
            let (k, angle) = (j / 2, j % 2 == 1);
            let (var, h) = if angle {
                (lines[k].2, 1e-6)
            } else {
                (lines[k].1, 1e-4)
            };
            let mut p = [0.0; 8];
            p[j] = h;
            let plus = eval(&p).ok_or_else(degenerate)?;
            p[j] = -h;
            let minus = eval(&p).ok_or_else(degenerate)?;
            for i in 0..5 {
                let g = Vector2::new(
                    (plus[i].0 - minus[i].0) / (2.0 * h),
                    (plus[i].1 - minus[i].1) / (2.0 * h),
                );
                cov[i] += g * g.transpose() * var;
            }
        }
        Ok((base, cov))
    }

    /// The live tip over N frames: averaged in rectified pixels, then triangulated; the
    /// covariance is the per-frame scatter over N from 5 frames on.
    fn live_tip(&self, tips: &[StereoPoint]) -> Result<PointEstimate> {
        let n = tips.len();
        let k = n as f64;
        let mean = mean_point(tips.iter());
        let mut tip = self.triangulate(Feature::Tip, &mean)?;
        if n >= 5 {
            let per: Vec<Vector3<f64>> = tips
                .iter()
                .map(|p| Ok(self.triangulate_checked(Feature::Tip, p, false)?.position_m))
                .collect::<Result<_>>()?;
            tip.cov_m2 = wider(
                scatter(per.iter().copied(), &tip.position_m) / k,
                tip.cov_m2,
            );
        }
        tip.cov_m2 += self.bias_cov(&mean).unwrap_or_else(Matrix3::zeros);
        Ok(tip)
    }
}

/// Points found on the mark in each eye (raw px): the cross's lines or a tag's edges.
type MarkPoints = [Vec<(f64, f64)>; 2];

/// The mean of N detections of one feature; the covariance of the mean is Σ cov / N².
fn mean_point<'a>(points: impl ExactSizeIterator<Item = &'a StereoPoint>) -> StereoPoint {
    let k = points.len().max(1) as f64;
    let mut m = StereoPoint {
        left: (0.0, 0.0),
        right: (0.0, 0.0),
        cov_left: Matrix2::zeros(),
        cov_right: Matrix2::zeros(),
    };
    for p in points {
        m.left.0 += p.left.0 / k;
        m.left.1 += p.left.1 / k;
        m.right.0 += p.right.0 / k;
        m.right.1 += p.right.1 / k;
        m.cov_left += p.cov_left / (k * k);
        m.cov_right += p.cov_right / (k * k);
    }
    m
}

/// Of two covariances of one mean, the one with the larger trace: the scatter of 5 or 10
/// frames is itself uncertain (4–9 degrees of freedom) and, by chance, often smaller than
/// the detections' own propagated noise.
fn wider(a: Matrix3<f64>, b: Matrix3<f64>) -> Matrix3<f64> {
    if a.trace() >= b.trace() {
        a
    } else {
        b
    }
}

fn scatter(points: impl Iterator<Item = Vector3<f64>>, mean: &Vector3<f64>) -> Matrix3<f64> {
    let mut cov = Matrix3::zeros();
    let mut k = 0usize;
    for p in points {
        let d = p - mean;
        cov += d * d.transpose();
        k += 1;
    }
    cov / (k.max(2) - 1) as f64
}

/// Both eyes must see a feature; one eye only means it is outside the common field.
fn both<T>(feature: Feature, l: Result<T>, r: Result<T>) -> Result<(T, T)> {
    match (l, r) {
        (Ok(a), Ok(b)) => Ok((a, b)),
        (Ok(_), Err(StereoError::NotSeen { .. })) => Err(StereoError::OutsideOverlap {
            feature,
            detail: "seen by the left camera only".into(),
        }),
        (Err(StereoError::NotSeen { .. }), Ok(_)) => Err(StereoError::OutsideOverlap {
            feature,
            detail: "seen by the right camera only".into(),
        }),
        (Err(e), _) | (_, Err(e)) => Err(e),
    }
}
