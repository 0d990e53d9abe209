//! What the measurement saw in one frame, for a person to check: every step of the
//! detection in raw pixels ([`DetectionTrace`]), the rectified rows of the pair, the
//! calibrated tip's place and the measurement (or why there is none). [`crate::overlay`]
//! draws it. Computing it runs the detection once more with tracing on: it is for
//! snapshots and diagnosis, never on the reach's path.

use nalgebra::Vector3;

use crate::detect::{
    detect_cross_candidates_traced, detect_tip_traced, Coarse, CrossDetection, DetectorConfig,
};
use crate::image::GrayView;
use crate::measure::DetectionTrace;
use crate::{
    Eye, Feature, Measurement, Result, StereoError, StereoFrame, StereoMeasurer, StereoPoint,
};

/// One feature's rectified row in the other eye: where the pair's geometry says it must be.
#[derive(Debug, Clone, PartialEq)]
pub struct EpipolarRows {
    /// Per eye (0 left, 1 right), the rectified row of the feature as found in the other
    /// eye, mapped back to raw px (a polyline across the image; curved by the distortion).
    pub rows: [Vec<(f64, f64)>; 2],
    /// Row of the left detection − row of the right one after rectification (px): 0 for
    /// a perfect pair.
    pub error_px: f64,
}

/// The evidence of one frame. Pixel coordinates are raw (as in the image), per eye
/// index 0 left, 1 right.
#[derive(Debug)]
pub struct Evidence {
    /// One eye's width and height (px).
    pub size: (u32, u32),
    /// What the detection went through.
    pub trace: DetectionTrace,
    /// The mark's rows, when both eyes found it.
    pub target_rows: Option<EpipolarRows>,
    /// The live tip's rows, when both eyes found it.
    pub tip_rows: Option<EpipolarRows>,
    /// Where the calibrated tip projects, when the calibration has one.
    pub calibrated_tip_px: Option<[(f64, f64); 2]>,
    /// The measurement of this one frame, or the first error on the way (it names the eye
    /// and the feature).
    pub measurement: Result<Measurement>,
}

impl StereoMeasurer {
    /// Detects and measures one frame as [`Self::detect_near`] and
    /// [`Self::measure_detections`] do, keeping what each step found. Never fails as a
    /// whole: a step that fails leaves what came before it and its error in
    /// [`Evidence::measurement`].
    pub fn evidence(&self, frame: &StereoFrame, hint: Option<(Vector3<f64>, f64)>) -> Evidence {
        let mut trace = DetectionTrace::default();
        let measurement = self
            .detect_traced(frame, hint, Some(&mut trace))
            .and_then(|d| self.measure_detections(&[d]));
        let target_rows = trace
            .chosen
            .as_ref()
            .and_then(|[l, r]| self.cross_point(l, r).ok())
            .map(|p| self.rows(&p));
        let tip_rows = match &trace.live_tip {
            [Some(l), Some(r)] => self.tip_point(l, r).ok().map(|p| self.rows(&p)),
            _ => None,
        };
        let calibrated_tip_px = self.calibrated_tip().and_then(|t| {
            let (l, r) = self.rectifier().rig().project_both(&t.position_m)?;
            Some([(l.x, l.y), (r.x, r.y)])
        });
        Evidence {
            size: (frame.width, frame.height),
            trace,
            target_rows,
            tip_rows,
            calibrated_tip_px,
            measurement,
        }
    }

    /// The rectified rows of a stereo point, each drawn in the other eye.
    fn rows(&self, p: &StereoPoint) -> EpipolarRows {
        let rect = self.rectifier();
        let w = f64::from(rect.rig().size.width);
        let h = f64::from(rect.rig().size.height);
        let row = |eye: Eye, v: f64| -> Vec<(f64, f64)> {
            // Rectified columns a little beyond the image: the raw image's corners map
            // outside the rectified one.
            let n = 64;
            (0..=n)
                .filter_map(|k| {
                    let u = -0.1 * w + 1.2 * w * f64::from(k) / f64::from(n);
                    rect.unrectify_point(eye, (u, v))
                })
                .filter(|q| q.0 >= -w && q.0 <= 2.0 * w && q.1 >= -h && q.1 <= 2.0 * h)
                .collect()
        };
        EpipolarRows {
            rows: [row(Eye::Left, p.right.1), row(Eye::Right, p.left.1)],
            error_px: p.left.1 - p.right.1,
        }
    }
}

impl Evidence {
    /// Each eye's own detections without a calibration: the searches, the candidates, a
    /// mark where an eye has exactly one, the live tips. Nothing is triangulated, so
    /// [`Evidence::measurement`] says a calibration is needed. Fails only on a frame
    /// whose buffers do not match its size.
    pub fn uncalibrated(frame: &StereoFrame, cfg: &DetectorConfig) -> Result<Evidence> {
        let (w, h) = (frame.width as usize, frame.height as usize);
        let mut trace = DetectionTrace::default();
        let mut marks = Vec::new();
        for (i, eye) in [Eye::Left, Eye::Right].into_iter().enumerate() {
            let img = GrayView::new(w, h, frame.eye(eye)).ok_or_else(|| {
                StereoError::NoFrame(format!("the {eye} eye does not match {w}x{h}"))
            })?;
            let coarse = Coarse::new(&img, cfg);
            let cross = detect_cross_candidates_traced(
                &img,
                &coarse,
                eye,
                cfg,
                None,
                &[],
                &mut trace.cross[i],
            );
            match cross {
                Ok(mut c) if c.len() == 1 => marks.push(c.remove(0)),
                Ok(c) => {
                    trace.cross_error[i] = Some(
                        StereoError::Ambiguous {
                            feature: Feature::Target,
                            eye,
                            count: c.len(),
                        }
                        .to_string(),
                    )
                }
                Err(e) => trace.cross_error[i] = Some(e.to_string()),
            }
            match detect_tip_traced(&img, &coarse, eye, cfg, &mut trace.tip[i]) {
                Ok(t) => trace.live_tip[i] = Some(t),
                Err(e) => trace.tip_error[i] = Some(e.to_string()),
            }
        }
        if let Ok(chosen) = <[CrossDetection; 2]>::try_from(marks) {
            trace.chosen = Some(chosen);
        }
        trace.live_tip_used = true;
        Ok(Evidence {
            size: (frame.width, frame.height),
            trace,
            target_rows: None,
            tip_rows: None,
            calibrated_tip_px: None,
            measurement: Err(StereoError::BadFile {
                path: "calibration".into(),
                reason: "none: each eye's detections are shown, nothing is triangulated \
                         (`hpctl calib stereo` makes one)"
                    .into(),
            }),
        })
    }

    /// The first error of the frame, naming the eye where it has one.
    pub fn error(&self) -> Option<&crate::StereoError> {
        self.measurement.as_ref().err()
    }
}
