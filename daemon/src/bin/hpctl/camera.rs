//! `hpctl camera snapshot`: both eyes as PNG, from hpd's camera (`capture`) or from a
//! recorded capture folder (`--from`), and with `--overlay` what the detector found drawn
//! on them (`hp_stereo::overlay`).
//!
//! Detection runs here, with the measurer hpd builds from the same calibration
//! (`hp_daemon::camera::stereo_measurer`), so the picture shows what a reach would measure
//! in that frame. Exit codes: 0 written (and measured, with `--overlay`), 1 written but the
//! detection failed in some frame (the error names the eye), 2 nothing written.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, ensure, Context, Result};
use clap::{Args, Subcommand};
use hp_calib::Capture;
use hp_daemon::camera::{load_calibration, stereo_measurer};
use hp_daemon::client::Connection;
use hp_daemon::Config;
use hp_stereo::overlay::{draw, gray, write_png};
use hp_stereo::{
    CalibrationFile, Evidence, Eye, Isometry3, MeasureConfig, StereoFrame, StereoMeasurer, Vector3,
};
use serde_json::{json, Value};

/// `hpctl camera …`.
#[derive(Debug, Subcommand)]
pub enum CameraCommand {
    /// Both eyes as PNG (LEFT/RIGHT of hpd's camera now, or of a capture folder with
    /// --from); with --overlay, the detection drawn on them and the measurement written in
    /// the corner.
    Snapshot(SnapshotArgs),
}

/// Arguments of `hpctl camera snapshot`.
#[derive(Debug, Args)]
pub struct SnapshotArgs {
    /// Folder to write into (created if missing): `<name>-left.png`, `<name>-right.png`,
    /// and with --overlay `<name>-left-overlay.png`, `<name>-right-overlay.png`; `<name>`
    /// is `snapshot` for hpd's frame, the frame's number (`003`) with --from.
    #[arg(long)]
    out: PathBuf,
    /// Draw the detection: the regions searched, the cross candidates, the line points and
    /// fits, the mark centre, the needle tip (live or calibrated), the rectified rows, and
    /// target − tip with its 1-σ.
    #[arg(long)]
    overlay: bool,
    /// A capture folder (capture.json + PNGs, from `hpctl calib … --live` or `hpreach-sim
    /// calib record-mock`) instead of hpd's camera.
    #[arg(long)]
    from: Option<PathBuf>,
    /// With --from: only this frame (its number in capture.json); default every frame.
    #[arg(long, requires = "from")]
    frame: Option<usize>,
    /// Look for the mark near this target (X Y Z, mm, base frame), as a reach to it does;
    /// needed when several marks are in view. Needs the frame's flange pose and a hand-eye.
    #[arg(long, num_args = 3, value_names = ["X", "Y", "Z"], allow_negative_numbers = true)]
    near: Option<Vec<f64>>,
    /// The calibration to detect with (default: camera.calibration of hpd's configuration).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// hpd's configuration file, for camera.calibration and camera.search_radius_m
    /// (default /etc/hpreach/hpd.toml if it exists, else the built-in defaults).
    #[arg(long)]
    config: Option<PathBuf>,
    /// hpd's control socket.
    #[arg(long, env = "HPREACH_SOCKET", default_value = hp_daemon::DEFAULT_SOCKET)]
    socket: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `hpctl camera …`.
pub fn run(cmd: CameraCommand) -> Result<ExitCode> {
    match cmd {
        CameraCommand::Snapshot(a) => snapshot(a),
    }
}

/// One frame to write: its file stem, the pixels, the flange pose it was taken at.
struct Shot {
    name: String,
    frame: StereoFrame,
    base_from_flange: Option<Isometry3<f64>>,
}

/// The calibration to detect with, and where it came from.
struct Calibration {
    path: PathBuf,
    file: CalibrationFile,
    measurer: StereoMeasurer,
}

fn snapshot(a: SnapshotArgs) -> Result<ExitCode> {
    let near_m = match &a.near {
        Some(v) => {
            ensure!(
                v.len() == 3 && v.iter().all(|x| x.is_finite()),
                "--near needs three finite numbers (X Y Z in mm), got {v:?}"
            );
            Some(Vector3::new(v[0], v[1], v[2]) * 1e-3)
        }
        None => None,
    };
    let (config, _) = Config::load(a.config.as_deref()).context("hpd's configuration")?;
    let calibration = match a.calibration.clone().or(config.camera.calibration.clone()) {
        Some(path) if a.overlay => {
            let file = load_calibration(&path)?;
            let measurer = stereo_measurer(&file, &path)?;
            Some(Calibration {
                path,
                file,
                measurer,
            })
        }
        _ => None,
    };
    if near_m.is_some()
        && calibration
            .as_ref()
            .and_then(|c| c.file.flange_from_camera())
            .is_none()
    {
        bail!(
            "--near needs --overlay and a calibration with a hand-eye section (hpctl calib \
             handeye) to place the target in the image"
        );
    }
    let shots = match &a.from {
        Some(dir) => from_capture(dir, a.frame)?,
        None => vec![from_hpd(&a.socket)?],
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    if a.overlay && calibration.is_none() {
        eprintln!(
            "hpctl: no calibration (camera.calibration in hpd's configuration, or \
             --calibration FILE): the overlay shows each eye's own detections, nothing is \
             triangulated or measured"
        );
    }
    let mut failed = false;
    let mut reports = Vec::new();
    for shot in &shots {
        let mut files = Vec::new();
        for eye in [Eye::Left, Eye::Right] {
            let path = a.out.join(format!("{}-{eye}.png", shot.name));
            write_png(&gray(&shot.frame, eye)?, &path)
                .with_context(|| format!("writing {}", path.display()))?;
            files.push(path);
        }
        let mut report = json!({"name": shot.name, "frame_sequence": shot.frame.sequence});
        if a.overlay {
            let evidence = match &calibration {
                Some(c) => {
                    let hint = near_m.and_then(|t| hint(c, &config, shot, &t));
                    c.measurer.evidence(&shot.frame, hint)
                }
                None => Evidence::uncalibrated(&shot.frame, &MeasureConfig::default().detector)?,
            };
            let [l, r] = draw(&shot.frame, &evidence, &shot.name)?;
            for (eye, img) in [(Eye::Left, l), (Eye::Right, r)] {
                let path = a.out.join(format!("{}-{eye}-overlay.png", shot.name));
                write_png(&img, &path).with_context(|| format!("writing {}", path.display()))?;
                files.push(path);
            }
            let (measured, errors) = describe(&evidence, calibration.as_ref(), shot);
            failed |= !errors.is_empty();
            for e in &errors {
                eprintln!("hpctl: {}: {e}", shot.name);
            }
            report["measurement"] = measured;
            report["errors"] = json!(errors);
        }
        report["files"] = json!(files);
        if !a.json {
            print_text(&report);
        }
        reports.push(report);
    }
    if a.json {
        println!(
            "{}",
            json!({
                "ok": !failed,
                "out": a.out,
                "calibration": calibration.as_ref().map(|c| &c.path),
                "frames": reports,
            })
        );
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// hpd's camera, now: one `capture` (the frame and the flange pose it was taken at).
fn from_hpd(socket: &Path) -> Result<Shot> {
    let mut conn = Connection::open(socket)?;
    let (frame, base_from_flange, _) = crate::calib_live::capture(&mut conn)
        .context("capturing a frame through hpd (is a camera configured?)")?;
    Ok(Shot {
        name: "snapshot".into(),
        frame,
        base_from_flange: Some(base_from_flange),
    })
}

/// The frames of a capture folder (all, or `only`).
fn from_capture(dir: &Path, only: Option<usize>) -> Result<Vec<Shot>> {
    let capture = Capture::load(dir)?;
    let n = capture.frames.len();
    let indices: Vec<usize> = match only {
        Some(i) if i >= n => bail!(
            "--frame {i}: {} has {n} frames (0 to {})",
            dir.display(),
            n.saturating_sub(1)
        ),
        Some(i) => vec![i],
        None => (0..n).collect(),
    };
    let mut shots = Vec::new();
    for i in indices {
        let Some(frame) = capture.frame(i)? else {
            if only.is_some() {
                bail!("frame {i} of {} has no image (a pose only)", dir.display());
            }
            continue;
        };
        shots.push(Shot {
            name: format!("{i:03}"),
            frame,
            base_from_flange: capture.frames[i].base_from_flange.map(|t| t.to_isometry()),
        });
    }
    ensure!(
        !shots.is_empty(),
        "{} has no frame with an image",
        dir.display()
    );
    Ok(shots)
}

/// Where `target` (base frame) should appear in the left camera frame of `shot`, with
/// hpd's search radius: the hint a reach to it gives the detector.
fn hint(
    c: &Calibration,
    config: &Config,
    shot: &Shot,
    target: &Vector3<f64>,
) -> Option<(Vector3<f64>, f64)> {
    let base_from_camera = shot.base_from_flange? * c.file.flange_from_camera()?;
    let p = base_from_camera
        .inverse_transform_point(&(*target).into())
        .coords;
    Some((p, config.camera.search_radius_m))
}

/// The measurement as JSON (mm) and the errors of the frame, each naming its eye.
fn describe(ev: &Evidence, c: Option<&Calibration>, shot: &Shot) -> (Value, Vec<String>) {
    let t = &ev.trace;
    let mut errors = Vec::new();
    for (i, eye) in ["left", "right"].iter().enumerate() {
        if let Some(e) = &t.cross_error[i] {
            errors.push(format!("mark in the {eye} eye: {e}"));
        }
    }
    let measured = match (&ev.measurement, c) {
        (Ok(m), _) => {
            let sd = |cov: &hp_stereo::Matrix3<f64>| {
                let d = cov.diagonal();
                [d.x, d.y, d.z].map(|v| v.max(0.0).sqrt() * 1e3)
            };
            let mut out = json!({
                "delta_camera_mm": (m.delta_camera_m * 1e3).as_slice(),
                "sigma_mm": m.sigma_m() * 1e3,
                "sigma_axes_camera_mm": sd(&m.delta_cov_camera_m2),
                "tip_source": m.tip_source.to_string(),
                "target_camera_mm": (m.target.position_m * 1e3).as_slice(),
                "tip_camera_mm": (m.tip.position_m * 1e3).as_slice(),
                "epipolar_target_px": ev.target_rows.as_ref().map(|r| r.error_px),
                "epipolar_tip_px": ev.tip_rows.as_ref().map(|r| r.error_px),
            });
            let cal = c.and_then(|c| Some((c.file.flange_from_camera()?, c)));
            if let (Some(base_from_flange), Some((flange_from_camera, c))) =
                (shot.base_from_flange, cal)
            {
                let sigma = c.measurer.config().hand_eye_sigma_rad;
                let b = m.in_base(&base_from_flange, &flange_from_camera, sigma);
                out["delta_base_mm"] = json!((b.delta_m * 1e3).as_slice());
                out["sigma_base_mm"] = json!(b.sigma_m() * 1e3);
            }
            out
        }
        (Err(e), Some(_)) => {
            errors.push(e.to_string());
            Value::Null
        }
        // Without a calibration there is nothing to measure: only the eyes' own searches
        // can fail.
        (Err(_), None) => {
            for (i, eye) in ["left", "right"].iter().enumerate() {
                if let Some(e) = &t.tip_error[i] {
                    errors.push(format!("needle tip in the {eye} eye: {e}"));
                }
            }
            Value::Null
        }
    };
    errors.dedup();
    (measured, errors)
}

fn print_text(r: &Value) {
    let name = r["name"].as_str().unwrap_or("?");
    if let Some(files) = r["files"].as_array() {
        let names: Vec<&str> = files.iter().filter_map(|f| f.as_str()).collect();
        println!("{name}: wrote {}", names.join(", "));
    }
    let m = &r["measurement"];
    let v = |k: &str| -> Option<Vec<f64>> {
        m[k].as_array()
            .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
    };
    if let Some(d) = v("delta_camera_mm") {
        println!(
            "  target - tip (camera): [{:.3}, {:.3}, {:.3}] mm, 1-sigma {:.4} mm, tip {}",
            d[0],
            d[1],
            d[2],
            m["sigma_mm"].as_f64().unwrap_or(f64::NAN),
            m["tip_source"].as_str().unwrap_or("?")
        );
    }
    if let Some(d) = v("delta_base_mm") {
        println!(
            "  target - tip (base):   [{:.3}, {:.3}, {:.3}] mm, 1-sigma {:.4} mm",
            d[0],
            d[1],
            d[2],
            m["sigma_base_mm"].as_f64().unwrap_or(f64::NAN)
        );
    }
    let px = |k: &str| {
        m[k].as_f64()
            .map(|x| format!("{x:+.3} px"))
            .unwrap_or("-".into())
    };
    if !m.is_null() {
        println!(
            "  epipolar (left row - right row): mark {}, tip {}",
            px("epipolar_target_px"),
            px("epipolar_tip_px")
        );
    }
}
