//! `hpctl calib import-zed SN<serial>.conf --mode HD720`: the stereo section of the
//! calibration file from a ZED's factory calibration, the other sections (hand-eye, tip)
//! kept as they are.
//!
//! The factory file's convention is the one Stereolabs' own OpenCV calibration tool writes
//! and reads (see `hp_stereo::ZedConf`): R = Rodrigues([RX, CV, RZ]) is OpenCV's right ←
//! left, T = (−Baseline, TY, TZ) mm. The numbers are the raw (unrectified) ones the SDK
//! reports as `calibration_parameters_raw` for the same mode, not the SDK's self-calibrated
//! ones; for 5–20 cm work a `calib stereo` of the camera as mounted remains the better
//! calibration.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use hp_stereo::{CalibrationFile, StereoRig, StereoSection, ZedConf, ZedResolution, ZedRotation};
use serde_json::json;

/// Arguments of `hpctl calib import-zed`.
#[derive(Debug, Args)]
pub struct ImportZedArgs {
    /// The factory file, `SN<serial>.conf` (from `https://calib.stereolabs.com/?SN=<serial>`
    /// or `/usr/local/zed/settings/`).
    conf: PathBuf,
    /// The camera mode the cell uses: HD2K, HD1080, HD720 or VGA.
    #[arg(long, default_value = "HD720")]
    mode: String,
    /// Calibration file to update (created with only the stereo section if missing).
    #[arg(long, default_value = "calibration.json")]
    calib: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// What was imported, for the summary.
#[derive(Debug)]
struct Imported {
    mode: ZedResolution,
    rig: StereoRig,
}

impl Imported {
    fn rotation_deg(&self) -> f64 {
        hp_stereo::camera::rotvec_from_rotation(&self.rig.rotation_matrix())
            .norm()
            .to_degrees()
    }
}

fn import(args: &ImportZedArgs) -> Result<Imported> {
    let mode = ZedResolution::from_name(&args.mode).with_context(|| {
        format!(
            "--mode {:?} is no ZED mode: give HD2K, HD1080, HD720 or VGA",
            args.mode
        )
    })?;
    let conf = ZedConf::load(&args.conf)?;
    let rig = conf.rig(mode, ZedRotation::AsIs)?;
    // Read first, so that a calibration file that cannot be read is left as it is.
    let mut file = CalibrationFile::load_or_default(&args.calib).with_context(|| {
        format!(
            "reading {} (nothing was written; fix or move it, then import again)",
            args.calib.display()
        )
    })?;
    let name = args.conf.file_name().map_or_else(
        || args.conf.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    file.stereo = Some(StereoSection {
        rig,
        rms_px: 0.0,
        views: 0,
        source: format!("ZED factory file {name} at {}", mode.name()),
    });
    file.save(&args.calib)
        .with_context(|| format!("writing {}", args.calib.display()))?;
    Ok(Imported { mode, rig })
}

/// Runs `hpctl calib import-zed`.
pub fn run(args: ImportZedArgs) -> Result<ExitCode> {
    let done = import(&args)?;
    let rig = &done.rig;
    let baseline_mm = rig.baseline_m() * 1e3;
    if args.json {
        println!(
            "{}",
            json!({
                "mode": done.mode.name(),
                "width": rig.size.width, "height": rig.size.height,
                "baseline_mm": baseline_mm,
                "left": rig.left, "right": rig.right,
                "rotation_deg": done.rotation_deg(),
                "file": args.calib.display().to_string(),
            })
        );
    } else {
        println!(
            "imported {} at {}: {}x{} per eye, baseline {:.3} mm, focal {:.3} / {:.3} px \
             (left / right), rotation right←left {:.4}°",
            args.conf.display(),
            done.mode.name(),
            rig.size.width,
            rig.size.height,
            baseline_mm,
            rig.left.fx,
            rig.right.fx,
            done.rotation_deg()
        );
        println!("written to {} (other sections kept)", args.calib.display());
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hp_stereo::{write_zed_conf, HandEyeSection, RigidTransform, TipSection};

    fn args(conf: PathBuf, calib: PathBuf, mode: &str) -> ImportZedArgs {
        ImportZedArgs {
            conf,
            mode: mode.into(),
            calib,
            json: false,
        }
    }

    /// The mock camera's rig written as a factory file comes back through the import, and
    /// the hand-eye and tip sections stay as they were.
    #[test]
    fn the_mock_rig_as_a_factory_file_comes_back_and_the_other_sections_stay() {
        let dir = tempfile::tempdir().unwrap();
        let truth = StereoRig::zed_mini_hd720();
        let conf = dir.path().join("SN10027.conf");
        std::fs::write(&conf, write_zed_conf(&truth, ZedResolution::Hd720).unwrap()).unwrap();
        let calib = dir.path().join("calibration.json");
        let he = hp_stereo::default_hand_eye();
        let before = CalibrationFile {
            hand_eye: Some(HandEyeSection {
                flange_from_camera: RigidTransform::from_isometry(&he),
                method: "park".into(),
                poses_used: 12,
                poses_offered: 14,
                residual_rotation_deg: 0.01,
                residual_translation_mm: 0.05,
                disagreement: false,
                methods: Vec::new(),
                kinematics_checksum: Some([1, 2, 3, 4, 5, 6]),
            }),
            tip: Some(TipSection {
                in_flange_m: Some([0.0, 0.0, 0.0848]),
                ..Default::default()
            }),
            ..CalibrationFile::default()
        };
        before.save(&calib).unwrap();
        // As read back (JSON keeps the last bit only to within one ulp).
        let before = CalibrationFile::load(&calib).unwrap();
        let done = import(&args(conf.clone(), calib.clone(), "HD720")).unwrap();
        assert_eq!(done.mode, ZedResolution::Hd720);
        let after = CalibrationFile::load(&calib).unwrap();
        assert_eq!(after.hand_eye, before.hand_eye);
        assert_eq!(after.tip, before.tip);
        let s = after.stereo.unwrap();
        assert!(s.source.contains("SN10027.conf") && s.source.contains("HD720"));
        assert_eq!(
            (s.rig.size, s.rig.left, s.rig.right),
            (truth.size, truth.left, truth.right)
        );
        assert!((s.rig.translation() - truth.translation()).norm() < 1e-12);
        assert!(
            (s.rig.rotation_matrix() - truth.rotation_matrix())
                .abs()
                .max()
                < 1e-12
        );
        assert!(done.rotation_deg().abs() < 1e-9);

        // A calibration file that does not exist yet gets the stereo section alone.
        let fresh = dir.path().join("new.json");
        import(&args(conf.clone(), fresh.clone(), "hd720")).unwrap();
        let f = CalibrationFile::load(&fresh).unwrap();
        assert!(f.stereo.is_some() && f.hand_eye.is_none() && f.tip.is_none());
    }

    #[test]
    fn bad_input_is_refused_and_nothing_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let conf = dir.path().join("SN1.conf");
        let calib = dir.path().join("calibration.json");
        std::fs::write(
            &conf,
            write_zed_conf(&StereoRig::zed_mini_hd720(), ZedResolution::Hd720).unwrap(),
        )
        .unwrap();
        // An unknown mode, a mode the file has no sections for, a missing file.
        let err = import(&args(conf.clone(), calib.clone(), "HD1200")).unwrap_err();
        assert!(format!("{err:#}").contains("--mode"), "{err:#}");
        let err = import(&args(conf.clone(), calib.clone(), "VGA")).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("SN1.conf") && msg.contains("[LEFT_CAM_VGA]"),
            "{msg}"
        );
        assert!(import(&args(dir.path().join("SN2.conf"), calib.clone(), "HD720")).is_err());
        assert!(!calib.exists());
        // A broken key names the file, the section and the key.
        let text = std::fs::read_to_string(&conf).unwrap();
        std::fs::write(&conf, text.replace("Baseline=", "Baseline=x")).unwrap();
        let msg = format!(
            "{:#}",
            import(&args(conf, calib.clone(), "HD720")).unwrap_err()
        );
        assert!(
            msg.contains("SN1.conf") && msg.contains("[STEREO] Baseline"),
            "{msg}"
        );
        assert!(!calib.exists());
    }
}
