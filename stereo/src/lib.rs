//! Stereo vision for hpreach: frame sources, ZED calibration files, rectification,
//! sub-pixel detection of the target cross mark and the needle tip, triangulation.
//!
//! # Layout
//! - [`FrameSource`] and its implementations: [`UvcStereoSource`] (a ZED or any other
//!   side-by-side UVC stereo camera on V4L2, raw YUYV, luma only), [`ImagePairSource`] and [`VideoFileSource`] (replay),
//!   [`MockCameraSource`] (the mock ZED Mini over TCP, protocol in [`wire`]).
//! - [`StereoRig`], [`Intrinsics`]: the camera model, [`default_hand_eye`] its nominal
//!   mount on the flange; [`ZedConf`] reads a factory `SN<serial>.conf`; [`CalibrationFile`]
//!   is hpreach's own calibration (written by `hp-calib`, atomic writes).
//! - [`Rectifier`]: sparse rectification with OpenCV and triangulation by the paper's
//!   equations 2–3, cross-checked with `triangulatePoints`.
//! - [`detect`]: sub-pixel detection on raw luma (the cross and the needle tip); [`tag`]:
//!   AprilTag 36h11 fiducials through OpenCV's aruco module, the other kind of target
//!   ([`TargetKind`]).
//! - [`StereoMeasurer`]: the measurement hpd calls, [`Measurement`] and [`BaseDelta`];
//!   [`coverage`]: whether their covariances hold the true errors as often as they claim.
//! - [`Evidence`] ([`StereoMeasurer::evidence`]): what the detection of one frame went
//!   through, step by step, and [`overlay`], which draws it on the eyes for a person.
//!
//! Frames: the left camera's optical frame (x right, y down, z forward) is the camera
//! frame of every result. Units: metres inside, pixels for image coordinates.
//!
//! # Example
//! ```no_run
//! use hp_stereo::{CalibrationFile, FrameSource, MeasureConfig, MockCameraSource, StereoMeasurer};
//! # fn main() -> Result<(), hp_stereo::StereoError> {
//! let calib = CalibrationFile::load("calibration.json".as_ref())?;
//! let measurer = StereoMeasurer::from_calibration(&calib, MeasureConfig::default())?;
//! let addr = "127.0.0.1:30010".parse().unwrap();
//! let mut camera = MockCameraSource::connect(addr, std::time::Duration::from_secs(2))?;
//! let m = measurer.measure_from(&mut camera, 10, 2)?;
//! println!("target − tip = {:?} m ± {:.3} mm", m.delta_camera_m, m.sigma_m() * 1e3);
//! # Ok(()) }
//! ```
#![deny(missing_docs)]

mod calib_file;
pub mod camera;
pub mod coverage;
mod cvx;
pub mod detect;
mod error;
mod evidence;
mod frame;
pub mod image;
mod measure;
pub mod overlay;
mod rectify;
mod source;
pub mod tag;
pub mod wire;
mod zed_conf;

pub use calib_file::{
    write_atomically, CalibrationFile, HandEyeMethodResult, HandEyeSection, RigidTransform,
    StereoSection, TipSection, CALIBRATION_FORMAT, CALIBRATION_VERSION,
};
pub use camera::{default_hand_eye, ImageSize, Intrinsics, StereoRig};
pub use error::{Eye, Feature, Result, StereoError};
pub use evidence::{EpipolarRows, Evidence};
pub use frame::{PixelFormat, StereoFrame};
pub use measure::{
    BaseDelta, CalibratedTip, DetectionTrace, FrameDetections, MeasureConfig, Measurement,
    PointEstimate, StereoMeasurer, StereoPoint, TagStereo, TargetKind, TipSource,
};
pub use rectify::Rectifier;
pub use source::{
    check_device_size, frame_from_mat, read_frame_files, read_gray, write_side_by_side_png,
    FrameSource, ImagePairSource, MockCameraSource, UvcStereoSource, UvcZedSource, VideoFileSource,
};
pub use tag::{TagBitmap, TagFamily, TagTarget};
pub use zed_conf::{row_misalignment_px, write_zed_conf, ZedConf, ZedResolution, ZedRotation};

/// OpenCV helpers shared with `hp-calib` (matrix conversions).
pub mod cv {
    pub use crate::cvx::*;
}

/// The nalgebra types of the public API.
pub use nalgebra::{Isometry3, Matrix2, Matrix3, Point2, Vector3};
