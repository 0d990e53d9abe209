//! The ZED factory calibration file `SN<serial>.conf` (INI, keys case-insensitive).
//!
//! Traps handled here (see the project's stereo reference):
//! - per-resolution sections `[LEFT_CAM_2K|FHD|HD|VGA]`, `[RIGHT_CAM_…]` and one `[STEREO]`;
//! - `TY`/`TZ` spelled per resolution (`TY_HD`) in older files and unsuffixed (`TY`) in newer
//!   ones; both are read, the suffixed spelling wins;
//! - the rotation is a Rodrigues vector ordered `[RX_<res>, CV_<res>, RZ_<res>]` (CV is the y
//!   component); whether it is right←left or its transpose is not documented, so the caller
//!   picks [`ZedRotation`] (check it once with [`row_misalignment_px`] on matched points);
//! - `Baseline`, `TY`, `TZ` are in millimetres; the translation in OpenCV's convention is
//!   `(−Baseline, TY, TZ)`.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Vector3;

use crate::camera::{matrix_to_rows, rotation_from_rotvec, ImageSize, Intrinsics, StereoRig};
use crate::{Result, StereoError};

/// The four ZED resolutions and their per-eye sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZedResolution {
    /// 2208×1242 per eye (side-by-side 4416×1242).
    Hd2k,
    /// 1920×1080 per eye (3840×1080).
    Hd1080,
    /// 1280×720 per eye (2560×720).
    Hd720,
    /// 672×376 per eye (1344×376).
    Vga,
}

impl ZedResolution {
    /// Every resolution, largest first.
    pub const ALL: [ZedResolution; 4] = [
        ZedResolution::Hd2k,
        ZedResolution::Hd1080,
        ZedResolution::Hd720,
        ZedResolution::Vga,
    ];

    /// Per-eye image size.
    pub fn size(self) -> ImageSize {
        let (width, height) = match self {
            ZedResolution::Hd2k => (2208, 1242),
            ZedResolution::Hd1080 => (1920, 1080),
            ZedResolution::Hd720 => (1280, 720),
            ZedResolution::Vga => (672, 376),
        };
        ImageSize { width, height }
    }

    /// The resolution whose side-by-side frame is `width`×`height`.
    pub fn from_side_by_side(width: u32, height: u32) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|r| r.size().width * 2 == width && r.size().height == height)
    }

    /// Suffix used by the conf file's section and key names.
    pub fn suffix(self) -> &'static str {
        match self {
            ZedResolution::Hd2k => "2k",
            ZedResolution::Hd1080 => "fhd",
            ZedResolution::Hd720 => "hd",
            ZedResolution::Vga => "vga",
        }
    }
}

/// How to read the conf file's rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZedRotation {
    /// `R = Rodrigues([RX, CV, RZ])` is right ← left (what Stereolabs' samples pass to OpenCV).
    AsIs,
    /// The file holds the transpose.
    Transposed,
}

/// A parsed `SN<serial>.conf`: sections → keys → values, all lower-case.
#[derive(Debug, Clone, Default)]
pub struct ZedConf {
    sections: HashMap<String, HashMap<String, f64>>,
    origin: String,
}

impl ZedConf {
    /// Reads and parses a file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| StereoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses the INI text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let mut conf = ZedConf {
            origin: origin.to_string(),
            ..Default::default()
        };
        let mut current = String::new();
        for (n, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
                continue;
            }
            if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                current = name.trim().to_ascii_lowercase();
                conf.sections.entry(current.clone()).or_default();
                continue;
            }
            let Some((key, value)) = line.split_once('=') else {
                return Err(conf.bad(format!("line {}: expected key=value: {line:?}", n + 1)));
            };
            let value: f64 = value
                .trim()
                .parse()
                .map_err(|_| conf.bad(format!("line {}: not a number: {line:?}", n + 1)))?;
            if !value.is_finite() {
                return Err(conf.bad(format!("line {}: not finite: {line:?}", n + 1)));
            }
            conf.sections
                .entry(current.clone())
                .or_default()
                .insert(key.trim().to_ascii_lowercase(), value);
        }
        Ok(conf)
    }

    fn bad(&self, reason: String) -> StereoError {
        StereoError::BadFile {
            path: self.origin.clone(),
            reason,
        }
    }

    fn get(&self, section: &str, key: &str) -> Option<f64> {
        self.sections.get(section)?.get(key).copied()
    }

    fn need(&self, section: &str, key: &str) -> Result<f64> {
        self.get(section, key)
            .ok_or_else(|| self.bad(format!("missing [{section}] {key}")))
    }

    /// The resolutions this file has both camera sections for.
    pub fn resolutions(&self) -> Vec<ZedResolution> {
        ZedResolution::ALL
            .into_iter()
            .filter(|r| {
                let s = r.suffix();
                self.sections.contains_key(&format!("left_cam_{s}"))
                    && self.sections.contains_key(&format!("right_cam_{s}"))
            })
            .collect()
    }

    fn eye(&self, section: &str) -> Result<Intrinsics> {
        let k = Intrinsics {
            fx: self.need(section, "fx")?,
            fy: self.need(section, "fy")?,
            cx: self.need(section, "cx")?,
            cy: self.need(section, "cy")?,
            dist: [
                self.get(section, "k1").unwrap_or(0.0),
                self.get(section, "k2").unwrap_or(0.0),
                self.get(section, "p1").unwrap_or(0.0),
                self.get(section, "p2").unwrap_or(0.0),
                self.get(section, "k3").unwrap_or(0.0),
            ],
        };
        k.validate(&self.origin)?;
        Ok(k)
    }

    /// The rig of one resolution.
    pub fn rig(&self, res: ZedResolution, rotation: ZedRotation) -> Result<StereoRig> {
        let s = res.suffix();
        let left = self.eye(&format!("left_cam_{s}"))?;
        let right = self.eye(&format!("right_cam_{s}"))?;
        let st = "stereo";
        let baseline_mm = self.need(st, "baseline")?;
        if baseline_mm <= 0.0 {
            return Err(self.bad(format!("Baseline {baseline_mm} mm is not positive")));
        }
        // Older files: TY_HD; newer: TY. The suffixed one is specific, so it wins.
        let either = |key: &str| {
            self.get(st, &format!("{key}_{s}"))
                .or_else(|| self.get(st, key))
                .unwrap_or(0.0)
        };
        let ty_mm = either("ty");
        let tz_mm = either("tz");
        let rotvec = Vector3::new(either("rx"), either("cv"), either("rz"));
        let r = rotation_from_rotvec(&rotvec);
        let r = match rotation {
            ZedRotation::AsIs => r,
            ZedRotation::Transposed => r.transpose(),
        };
        let rig = StereoRig {
            size: res.size(),
            left,
            right,
            rotation: matrix_to_rows(&r),
            translation_m: [-baseline_mm * 1e-3, ty_mm * 1e-3, tz_mm * 1e-3],
        };
        rig.validate(&self.origin)?;
        Ok(rig)
    }
}

/// RMS row misalignment (px) of matched raw points after rectifying with `rig`: near 0 for
/// the right reading of the conf file's rotation, a few px for the wrong one.
pub fn row_misalignment_px(
    rig: &StereoRig,
    left_px: &[(f64, f64)],
    right_px: &[(f64, f64)],
) -> Result<f64> {
    let rect = crate::Rectifier::new(rig)?;
    let l = rect.rectify_points(crate::Eye::Left, left_px)?;
    let r = rect.rectify_points(crate::Eye::Right, right_px)?;
    let n = l.len().min(r.len()).max(1) as f64;
    let sum: f64 = l.iter().zip(&r).map(|(a, b)| (a.1 - b.1).powi(2)).sum();
    Ok((sum / n).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Shaped like a real ZED Mini file (newer style: unsuffixed TY/TZ).
    const NEW_STYLE: &str = "\
[LEFT_CAM_2K]
fx=1398.03
fy=1398.03
cx=1104.5
cy=623.9
k1=-0.171
k2=0.0264

[LEFT_CAM_HD]
fx=699.015
fy=699.015
cx=640.25
cy=351.95
k1=-0.171
k2=0.0264
p1=0.0001
p2=-0.0002
k3=0

[RIGHT_CAM_HD]
fx=701.2
fy=701.2
cx=648.9
cy=362.1
k1=-0.169
k2=0.0259

[RIGHT_CAM_2K]
fx=1402.4
fy=1402.4
cx=1120.8
cy=645.2

[STEREO]
Baseline=62.8212
TY=-0.0812117
TZ=-0.0304459
CV_2K=0.0061
CV_HD=0.0061
RX_HD=-0.0021
RZ_HD=0.0013
";

    #[test]
    fn reads_new_style_file() {
        let conf = ZedConf::parse(NEW_STYLE, "SN1.conf").unwrap();
        assert_eq!(
            conf.resolutions(),
            vec![ZedResolution::Hd2k, ZedResolution::Hd720]
        );
        let rig = conf.rig(ZedResolution::Hd720, ZedRotation::AsIs).unwrap();
        assert_eq!(rig.size.width, 1280);
        assert!((rig.left.fx - 699.015).abs() < 1e-12);
        assert!((rig.translation_m[0] + 0.0628212).abs() < 1e-12);
        assert!((rig.translation_m[1] + 0.0812117e-3).abs() < 1e-15);
        assert_eq!(rig.right.dist[2], 0.0);
        let r = rig.rotation_matrix();
        let expect = rotation_from_rotvec(&Vector3::new(-0.0021, 0.0061, 0.0013));
        assert!((r - expect).abs().max() < 1e-15);
        let t = conf
            .rig(ZedResolution::Hd720, ZedRotation::Transposed)
            .unwrap();
        assert!((t.rotation_matrix() - expect.transpose()).abs().max() < 1e-15);
    }

    #[test]
    fn suffixed_ty_wins_over_plain() {
        let old = NEW_STYLE.replace("TY=-0.0812117", "TY=5\nTY_HD=-0.25");
        let conf = ZedConf::parse(&old, "old").unwrap();
        let rig = conf.rig(ZedResolution::Hd720, ZedRotation::AsIs).unwrap();
        assert!((rig.translation_m[1] + 0.25e-3).abs() < 1e-15);
        // 2K has no TY_2K: falls back to the plain key.
        let conf =
            ZedConf::parse(&old.replace("[RIGHT_CAM_2K]", "[RIGHT_CAM_2K]\nk1=0"), "x").unwrap();
        let rig2k = conf.rig(ZedResolution::Hd2k, ZedRotation::AsIs).unwrap();
        assert!((rig2k.translation_m[1] - 5e-3).abs() < 1e-15);
    }

    #[test]
    fn rejects_bad_input() {
        assert!(ZedConf::parse("[STEREO]\nBaseline=abc\n", "x").is_err());
        assert!(ZedConf::parse("[STEREO]\nBaseline\n", "x").is_err());
        let conf = ZedConf::parse("[LEFT_CAM_HD]\nfx=1\n", "x").unwrap();
        let err = conf
            .rig(ZedResolution::Hd720, ZedRotation::AsIs)
            .unwrap_err();
        assert!(err.to_string().contains("missing"), "{err}");
        let neg = NEW_STYLE.replace("Baseline=62.8212", "Baseline=-1");
        let conf = ZedConf::parse(&neg, "x").unwrap();
        assert!(conf.rig(ZedResolution::Hd720, ZedRotation::AsIs).is_err());
    }

    #[test]
    fn row_misalignment_tells_the_rotation_from_its_transpose() {
        use crate::camera::StereoRig;
        let conf = ZedConf::parse(NEW_STYLE, "SN1.conf").unwrap();
        let truth = conf.rig(ZedResolution::Hd720, ZedRotation::AsIs).unwrap();
        // Matched points as the true rig sees them.
        let mut left = Vec::new();
        let mut right = Vec::new();
        for i in 0..5 {
            for j in 0..4 {
                let p = Vector3::new(-0.05 + 0.03 * i as f64, -0.04 + 0.025 * j as f64, 0.6);
                let (l, r) = truth.project_both(&p).unwrap();
                left.push((l.x, l.y));
                right.push((r.x, r.y));
            }
        }
        let good = row_misalignment_px(&truth, &left, &right).unwrap();
        let wrong: StereoRig = conf
            .rig(ZedResolution::Hd720, ZedRotation::Transposed)
            .unwrap();
        let bad = row_misalignment_px(&wrong, &left, &right).unwrap();
        assert!(good < 1e-6, "{good}");
        assert!(bad > 1.0, "{bad}");
    }

    #[test]
    fn side_by_side_sizes() {
        assert_eq!(
            ZedResolution::from_side_by_side(2560, 720),
            Some(ZedResolution::Hd720)
        );
        assert_eq!(
            ZedResolution::from_side_by_side(4416, 1242),
            Some(ZedResolution::Hd2k)
        );
        assert_eq!(
            ZedResolution::from_side_by_side(3840, 1080),
            Some(ZedResolution::Hd1080)
        );
        assert_eq!(
            ZedResolution::from_side_by_side(1344, 376),
            Some(ZedResolution::Vga)
        );
        assert_eq!(ZedResolution::from_side_by_side(640, 480), None);
    }
}
