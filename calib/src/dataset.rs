//! Recorded calibration data in a folder, for offline calibration.
//!
//! # Layout
//! ```text
//! <dir>/capture.json   the index below
//! <dir>/000.png ...    side-by-side 8-bit grey frames (left eye in the left half), or
//!                      <stem>_left.png + <stem>_right.png pairs
//! ```
//! ```json
//! { "format": "hpreach-capture", "version": 1,
//!   "board": { "inner_cols": 9, "inner_rows": 6, "square_m": 0.008 },
//!   "frames": [ { "image": "000.png",
//!                 "base_from_flange": { "rotation": [[1,0,0],[0,1,0],[0,0,1]],
//!                                       "translation_m": [0.3, 0.0, 0.2] } } ] }
//! ```
//! `image` may be absent (pivot calibration needs poses only); `base_from_flange` may
//! be absent (stereo calibration needs images only). `right_image` names the right eye
//! when the frames are pairs of files.

use std::path::{Path, PathBuf};

use hp_stereo::{read_frame_files, write_atomically, RigidTransform, StereoFrame};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::board::BoardSpec;
use crate::{CalibError, Result};

/// One loaded entry: the frame (if the entry has an image) and the flange pose (if any).
pub type Entry = (Option<StereoFrame>, Option<Isometry3<f64>>);

/// Name of the index file.
pub const INDEX_FILE: &str = "capture.json";
const FORMAT: &str = "hpreach-capture";

/// One recorded frame or pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaptureEntry {
    /// Side-by-side image (or the left eye), relative to the folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<String>,
    /// The right eye's image when the frame is a pair of files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub right_image: Option<String>,
    /// Flange pose in the base frame when the frame was taken.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_from_flange: Option<RigidTransform>,
}

/// The index of a capture folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Capture {
    /// Always "hpreach-capture".
    pub format: String,
    /// Always 1.
    pub version: u32,
    /// The board, if the capture shows one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board: Option<BoardSpec>,
    /// The frames in order.
    pub frames: Vec<CaptureEntry>,
    /// The controller's KINEMATICS_INFO checksums while the poses were taken (a live
    /// capture through hpd records them): the hand-eye and pivot results hold only for
    /// those kinematics, and `hpctl doctor` compares them with the robot's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kinematics_checksum: Option<[u32; 6]>,
    /// The folder (not stored).
    #[serde(skip)]
    pub dir: PathBuf,
}

impl Capture {
    /// An empty capture in `dir`.
    pub fn new(dir: &Path, board: Option<BoardSpec>) -> Capture {
        Capture {
            format: FORMAT.into(),
            version: 1,
            board,
            frames: Vec::new(),
            kinematics_checksum: None,
            dir: dir.to_path_buf(),
        }
    }

    /// Writes `entries` as a new capture in `dir` (created if missing): each frame as a
    /// PNG as it comes, then the index, so a folder with an index is complete.
    pub fn write(
        dir: &Path,
        board: Option<BoardSpec>,
        entries: impl IntoIterator<Item = Entry>,
    ) -> Result<Capture> {
        std::fs::create_dir_all(dir).map_err(|source| CalibError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut capture = Capture::new(dir, board);
        for (frame, pose) in entries {
            capture.push_frame(frame.as_ref(), pose.as_ref())?;
        }
        capture.save()?;
        Ok(capture)
    }

    /// Reads `<dir>/capture.json`.
    pub fn load(dir: &Path) -> Result<Capture> {
        let path = dir.join(INDEX_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| CalibError::Io {
            path: path.clone(),
            source,
        })?;
        let bad = |reason: String| CalibError::BadDataset {
            path: path.clone(),
            reason,
        };
        let mut c: Capture = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if c.format != FORMAT || c.version != 1 {
            return Err(bad(format!("format {:?} version {}", c.format, c.version)));
        }
        for (i, f) in c.frames.iter().enumerate() {
            for name in [&f.image, &f.right_image].into_iter().flatten() {
                let p = Path::new(name);
                if p.is_absolute() || p.components().any(|c| c.as_os_str() == "..") {
                    return Err(bad(format!(
                        "frame {i}: image path {name:?} leaves the folder"
                    )));
                }
            }
            if let Some(t) = &f.base_from_flange {
                if !t
                    .rotation
                    .iter()
                    .flatten()
                    .chain(&t.translation_m)
                    .all(|v| v.is_finite())
                {
                    return Err(bad(format!("frame {i}: pose is not finite")));
                }
            }
        }
        c.dir = dir.to_path_buf();
        Ok(c)
    }

    /// Writes the index atomically.
    pub fn save(&self) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|e| CalibError::BadDataset {
            path: self.dir.join(INDEX_FILE),
            reason: e.to_string(),
        })?;
        write_atomically(&self.dir.join(INDEX_FILE), text.as_bytes())?;
        Ok(())
    }

    /// Stores a frame as `<index>.png` with an optional pose and appends it.
    pub fn push_frame(
        &mut self,
        frame: Option<&StereoFrame>,
        pose: Option<&Isometry3<f64>>,
    ) -> Result<()> {
        let image = match frame {
            Some(f) => {
                let name = format!("{:03}.png", self.frames.len());
                hp_stereo::write_side_by_side_png(f, &self.dir.join(&name))?;
                Some(name)
            }
            None => None,
        };
        self.frames.push(CaptureEntry {
            image,
            right_image: None,
            base_from_flange: pose.map(RigidTransform::from_isometry),
        });
        Ok(())
    }

    /// Loads the image of entry `i`, if it has one.
    pub fn frame(&self, i: usize) -> Result<Option<StereoFrame>> {
        let Some(e) = self.frames.get(i) else {
            return Ok(None);
        };
        let Some(img) = &e.image else {
            return Ok(None);
        };
        let right = e.right_image.as_ref().map(|r| self.dir.join(r));
        Ok(Some(read_frame_files(
            &self.dir.join(img),
            right.as_deref(),
        )?))
    }

    /// Every (frame, pose) in order; entries without an image give `None` frames.
    pub fn entries(&self) -> Result<Vec<Entry>> {
        (0..self.frames.len())
            .map(|i| {
                Ok((
                    self.frame(i)?,
                    self.frames[i].base_from_flange.map(|t| t.to_isometry()),
                ))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_capture_loads_back_with_its_frames_and_poses() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("new").join("folder");
        // A 3 × 1 pair, each eye its own grey levels.
        let frame = StereoFrame {
            width: 3,
            height: 1,
            left: vec![10, 20, 30],
            right: vec![200, 210, 220],
            sequence: 7,
            timestamp_ns: 0,
        };
        let pose = Isometry3::translation(0.3, -0.1, 0.2);
        let entries = vec![(Some(frame.clone()), None), (None, Some(pose))];
        let written = Capture::write(&sub, Some(BoardSpec::default()), entries).unwrap();
        assert_eq!(written.frames.len(), 2);
        let loaded = Capture::load(&sub).unwrap();
        assert_eq!(loaded.board, Some(BoardSpec::default()));
        let back = loaded.entries().unwrap();
        let f = back[0].0.as_ref().unwrap();
        assert_eq!((&f.left, &f.right), (&frame.left, &frame.right));
        assert!(back[0].1.is_none() && back[1].0.is_none());
        let p = back[1].1.unwrap();
        assert!((p.translation.vector - pose.translation.vector).norm() < 1e-12);
    }
}
