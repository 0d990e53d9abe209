//! hpreach's own calibration file (JSON), written by `hp-calib` and read by hpd.
//!
//! One file holds every calibration of a cell, each section optional and each carrying its
//! residual, so a reader can refuse a poor calibration. Writes are atomic: a temporary file
//! in the same folder, fsync, rename, fsync of the folder.
//!
//! # Format
//! ```json
//! { "format": "hpreach-calibration", "version": 1,
//!   "stereo":   { "rig": {...}, "rms_px": 0.04, "views": 12, "source": "stereoCalibrate" },
//!   "hand_eye": { "rotation": [[...]], "translation_m": [...], "method": "park", ... },
//!   "tip":      { "in_camera_m": [...], "camera_residual_m": 1e-5, ... } }
//! ```

use std::io::Write;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{matrix_to_rows, StereoRig};
use crate::{Result, StereoError};

/// The `format` tag of the file.
pub const CALIBRATION_FORMAT: &str = "hpreach-calibration";
/// The version this crate writes and reads.
pub const CALIBRATION_VERSION: u32 = 1;

/// A rigid transform stored as a row-major rotation and a translation (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RigidTransform {
    /// Rotation (row-major 3×3).
    pub rotation: [[f64; 3]; 3],
    /// Translation (m).
    pub translation_m: [f64; 3],
}

impl RigidTransform {
    /// From an isometry.
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        RigidTransform {
            rotation: matrix_to_rows(iso.rotation.to_rotation_matrix().matrix()),
            translation_m: iso.translation.vector.into(),
        }
    }

    /// As an isometry (the rotation re-orthonormalised).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let r = &self.rotation;
        let m = Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        );
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.translation_m)),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m)),
        )
    }
}

/// Stereo intrinsics and extrinsics with their quality.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StereoSection {
    /// The rig.
    pub rig: StereoRig,
    /// RMS reprojection error of the calibration (px).
    pub rms_px: f64,
    /// Number of image pairs used.
    pub views: usize,
    /// Where it came from ("stereoCalibrate", "SN12345.conf", …).
    pub source: String,
}

/// One hand-eye method's result, for comparison with the chosen one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandEyeMethodResult {
    /// Method name (tsai, park, horaud, andreff, daniilidis).
    pub method: String,
    /// Camera pose in the flange frame by this method (none when it failed).
    pub flange_from_camera: Option<RigidTransform>,
    /// Rotation difference to the chosen method (deg).
    pub rotation_diff_deg: Option<f64>,
    /// Translation difference to the chosen method (mm).
    pub translation_diff_mm: Option<f64>,
    /// Why the method failed, if it did (OpenCV 4.6's Andreff returns NaN on some sets).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// The hand-eye transform: the left camera's pose in the flange frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandEyeSection {
    /// Camera pose in the flange frame (OpenCV's cam2gripper).
    pub flange_from_camera: RigidTransform,
    /// The method chosen.
    pub method: String,
    /// Pose count used after dropping near-duplicate rotations.
    pub poses_used: usize,
    /// Pose count offered.
    pub poses_offered: usize,
    /// RMS rotation residual of AX = XB over the motion pairs (deg).
    pub residual_rotation_deg: f64,
    /// RMS translation residual of AX = XB over the motion pairs (mm).
    pub residual_translation_mm: f64,
    /// True when some method disagrees with the chosen one beyond the limits.
    pub disagreement: bool,
    /// Every method's result.
    pub methods: Vec<HandEyeMethodResult>,
    /// The controller's KINEMATICS_INFO checksums the flange poses were read with (none
    /// for a capture that did not record them): the result holds for those kinematics
    /// only, so `hpctl doctor` fails when the robot reports others.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kinematics_checksum: Option<[u32; 6]>,
}

/// The needle tip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct TipSection {
    /// Tip in the left camera frame, triangulated over many frames (m).
    pub in_camera_m: Option<[f64; 3]>,
    /// RMS scatter of the per-frame tip about the mean (m).
    pub camera_residual_m: Option<f64>,
    /// Frames used for `in_camera_m`.
    pub camera_frames: Option<usize>,
    /// Tip in the flange frame by pivot calibration (m).
    pub in_flange_m: Option<[f64; 3]>,
    /// The fixed pivot point in the base frame (m).
    pub pivot_in_base_m: Option<[f64; 3]>,
    /// RMS residual of the pivot least squares (m).
    pub pivot_residual_m: Option<f64>,
    /// Poses used for the pivot calibration.
    pub pivot_poses: Option<usize>,
    /// The controller's KINEMATICS_INFO checksums the pivot poses were read with (see
    /// [`HandEyeSection::kinematics_checksum`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kinematics_checksum: Option<[u32; 6]>,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationFile {
    /// Always [`CALIBRATION_FORMAT`].
    pub format: String,
    /// Always [`CALIBRATION_VERSION`].
    pub version: u32,
    /// Stereo calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stereo: Option<StereoSection>,
    /// Hand-eye calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hand_eye: Option<HandEyeSection>,
    /// Needle tip calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip: Option<TipSection>,
}

impl Default for CalibrationFile {
    fn default() -> Self {
        CalibrationFile {
            format: CALIBRATION_FORMAT.into(),
            version: CALIBRATION_VERSION,
            stereo: None,
            hand_eye: None,
            tip: None,
        }
    }
}

impl CalibrationFile {
    /// Reads and validates a file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| StereoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// Reads a file, or an empty calibration when it does not exist yet.
    pub fn load_or_default(path: &Path) -> Result<Self> {
        if path.exists() {
            Self::load(path)
        } else {
            Ok(Self::default())
        }
    }

    /// Parses and validates JSON text; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self> {
        let bad = |reason: String| StereoError::BadFile {
            path: origin.to_string(),
            reason,
        };
        let file: CalibrationFile = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        if file.format != CALIBRATION_FORMAT || file.version != CALIBRATION_VERSION {
            return Err(bad(format!(
                "format {:?} version {} (expected {CALIBRATION_FORMAT:?} version \
                 {CALIBRATION_VERSION})",
                file.format, file.version
            )));
        }
        if let Some(s) = &file.stereo {
            s.rig.validate(origin)?;
        }
        if let Some(h) = &file.hand_eye {
            let t = &h.flange_from_camera;
            let m = t.to_isometry().rotation.to_rotation_matrix();
            let r = &t.rotation;
            let err = (0..3)
                .flat_map(|i| (0..3).map(move |j| (i, j)))
                .map(|(i, j)| (m[(i, j)] - r[i][j]).abs())
                .fold(0.0, f64::max);
            if !err.is_finite() || err > 1e-6 || !t.translation_m.iter().all(|v| v.is_finite()) {
                return Err(bad("hand_eye rotation is not a rotation".into()));
            }
        }
        Ok(file)
    }

    /// The hand-eye transform (camera pose in the flange frame), if calibrated.
    pub fn flange_from_camera(&self) -> Option<Isometry3<f64>> {
        self.hand_eye
            .as_ref()
            .map(|h| h.flange_from_camera.to_isometry())
    }

    /// Writes the file atomically: temp file, fsync, rename, fsync of the folder.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|e| StereoError::BadFile {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        write_atomically(path, text.as_bytes())
    }
}

/// Writes `bytes` to `path` so that a reader sees the old or the new file, never a mix.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |source| StereoError::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "calibration".into());
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_atomic_save() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("calibration.json");
        let file = CalibrationFile {
            stereo: Some(StereoSection {
                rig: StereoRig::zed_mini_hd720(),
                rms_px: 0.05,
                views: 10,
                source: "test".into(),
            }),
            tip: Some(TipSection {
                in_camera_m: Some([0.03, 0.02, 0.09]),
                ..Default::default()
            }),
            ..Default::default()
        };
        file.save(&path).unwrap();
        let back = CalibrationFile::load(&path).unwrap();
        assert_eq!(back, file);
        // No temp file left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn rejects_foreign_or_broken_files() {
        assert!(CalibrationFile::from_json("{}", "x").is_err());
        assert!(CalibrationFile::from_json("not json", "x").is_err());
        let wrong = r#"{"format":"other","version":1}"#;
        assert!(CalibrationFile::from_json(wrong, "x").is_err());
        let ok = r#"{"format":"hpreach-calibration","version":1}"#;
        assert!(CalibrationFile::from_json(ok, "x").is_ok());
    }
}
