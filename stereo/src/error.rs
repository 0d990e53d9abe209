//! The one error type of the stereo crate.

use std::path::PathBuf;

/// Which eye of the stereo pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Eye {
    /// The left camera (the reference frame of all measurements).
    Left,
    /// The right camera.
    Right,
}

impl std::fmt::Display for Eye {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Eye::Left => "left",
            Eye::Right => "right",
        })
    }
}

/// What a detector was looking for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feature {
    /// The target's cross mark.
    Target,
    /// The needle tip.
    Tip,
    /// The target's fiducial tag.
    Tag,
}

impl std::fmt::Display for Feature {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Feature::Target => "target cross mark",
            Feature::Tip => "needle tip",
            Feature::Tag => "target tag",
        })
    }
}

/// Everything that can go wrong in hp-stereo. Variants carry the numbers.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StereoError {
    /// An OpenCV call failed.
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A socket or stream failed.
    #[error("camera transport: {0}")]
    Transport(#[from] std::io::Error),
    /// A calibration or configuration file is malformed.
    #[error("{path}: {reason}")]
    BadFile {
        /// The file (or a description of the input).
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A frame on the wire is malformed.
    #[error("camera wire: {0}")]
    Wire(String),
    /// The camera server answered a request with an error.
    #[error("camera server: {0}")]
    Server(String),
    /// A frame does not have the size the calibration expects.
    #[error("frame is {got_w}x{got_h} per eye, calibration is {want_w}x{want_h}")]
    SizeMismatch {
        /// Frame width per eye.
        got_w: u32,
        /// Frame height.
        got_h: u32,
        /// Calibrated width per eye.
        want_w: u32,
        /// Calibrated height.
        want_h: u32,
    },
    /// A camera gives frames of another size than the calibration's.
    #[error(
        "{device} gives {got_w}x{got_h} frames, but the calibration is for {want_w}x{want_h} \
         side by side (two {}x{want_h} eyes): set the camera to that size, or calibrate it at \
         its own with `hpctl calib stereo`",
        want_w / 2
    )]
    DeviceSize {
        /// The device (`/dev/video2`).
        device: String,
        /// Width of the device's side-by-side frame (px).
        got_w: u32,
        /// Its height (px).
        got_h: u32,
        /// Side-by-side width the calibration needs (two eyes, px).
        want_w: u32,
        /// Height the calibration needs (px).
        want_h: u32,
    },
    /// No frame could be read (device unplugged, end of a recording …).
    #[error("no frame: {0}")]
    NoFrame(String),
    /// A feature was not found in one eye.
    #[error("{feature} not seen in the {eye} image")]
    NotSeen {
        /// What was looked for.
        feature: Feature,
        /// Where.
        eye: Eye,
    },
    /// More than one candidate for a feature.
    #[error("{feature} ambiguous in the {eye} image: {count} candidates")]
    Ambiguous {
        /// What was looked for.
        feature: Feature,
        /// Where.
        eye: Eye,
        /// How many candidates were found.
        count: usize,
    },
    /// A feature is seen by one camera only, or too close to an image border to refine.
    #[error("{feature} outside the overlap of the two views: {detail}")]
    OutsideOverlap {
        /// What was looked for.
        feature: Feature,
        /// Which eye misses it and why.
        detail: String,
    },
    /// The sub-pixel refinement did not find a consistent fit.
    #[error("{feature} refinement failed in the {eye} image: {reason}")]
    Refinement {
        /// What was refined.
        feature: Feature,
        /// Where.
        eye: Eye,
        /// Why.
        reason: String,
    },
    /// The live tip, clear of the mark, is not where the tip calibration put it.
    #[error(
        "the needle tip is {:.2} mm from its calibrated place (limit {:.2} mm): the needle bent or slipped; recalibrate it with `hpctl calib tip`",
        distance_m * 1e3,
        tolerance_m * 1e3
    )]
    TipMoved {
        /// Distance between the live and the calibrated tip (m).
        distance_m: f64,
        /// The configured limit (m).
        tolerance_m: f64,
    },
    /// Left and right detections are not on the same rectified row.
    #[error("{feature}: epipolar mismatch of {dv_px:.3} px (limit {limit_px:.3} px)")]
    Epipolar {
        /// Which feature.
        feature: Feature,
        /// Row difference after rectification (px).
        dv_px: f64,
        /// The configured limit (px).
        limit_px: f64,
    },
    /// The disparity is not positive (point behind the rig or mismatched).
    #[error("{feature}: disparity {disparity_px:.3} px is not positive")]
    Disparity {
        /// Which feature.
        feature: Feature,
        /// The disparity (px).
        disparity_px: f64,
    },
    /// Triangulation by equations 2–3 and by triangulatePoints disagree.
    #[error("triangulation cross-check failed: {diff_m:e} m apart")]
    CrossCheck {
        /// Distance between the two results (m).
        diff_m: f64,
    },
    /// The tags in view do not name one target.
    #[error("tags {ids:?}: {detail}")]
    TagIds {
        /// The ids concerned.
        ids: Vec<u32>,
        /// What is wrong and what to do.
        detail: String,
    },
    /// A parameter is out of range.
    #[error("invalid {name}: {value} ({reason})")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        reason: &'static str,
    },
}

/// Result alias of the crate.
pub type Result<T, E = StereoError> = std::result::Result<T, E>;
