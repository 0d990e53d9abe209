//! `hpctl calib stereo|handeye|tip|import-zed`: calibrations from a folder of recorded data, recorded
//! first through hpd with `--live` (the arm moves round the board; see `calib_live.rs`) or
//! earlier (offline); `hpreach-sim calib record-mock` records such a folder straight from the
//! simulated ZED Mini's renderer.
//!
//! Folder layout (see `hp_calib::Capture`): `capture.json` (board, frames, flange poses)
//! beside side-by-side 8-bit PNG frames. Results go into one calibration file (JSON),
//! written atomically, each section with its residuals. A live board capture holds the
//! flange poses too, so one folder serves `calib stereo` and then `calib handeye`.
//!
//! Exit codes: 0 done, 1 done but a residual is over its limit, 2 refused.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use hp_calib::{
    board_view, calibrate_hand_eye, calibrate_stereo, hand_eye_views, pivot_calibration, pixels,
    tip_in_camera, tip_views, BoardSpec, Capture, HandEyeConfig, PoseObservation, ViewCheck,
    METHODS,
};
use hp_stereo::{CalibrationFile, MeasureConfig, StereoMeasurer, StereoSection};

use crate::calib_live::{record_board_views, record_tip_frames, LiveArgs};
use crate::calib_pictures::{eye_in_file, frame_file, write_or_warn, PictureArgs, Views};
use serde_json::json;

/// `hpctl calib …`
#[derive(Debug, Subcommand)]
pub enum CalibCommand {
    /// Stereo intrinsics and extrinsics from checkerboard pairs.
    Stereo(StereoArgs),
    /// The camera's pose on the flange from flange poses and board views.
    Handeye(HandEyeArgs),
    /// The needle tip: in the camera frame (stereo over the frames) and, from flange poses
    /// about a fixed point, in the flange frame (pivot calibration).
    Tip(TipArgs),
    /// The stereo section from a ZED's factory file `SN<serial>.conf` for one camera mode
    /// (the hand-eye and tip sections kept).
    ImportZed(crate::calib_zed::ImportZedArgs),
}

/// Where the data and the result live.
#[derive(Debug, Args)]
pub struct Common {
    /// Folder with capture.json and the frames (with --live: where they are recorded).
    #[arg(long)]
    dir: Option<PathBuf>,
    /// Calibration file to update (created if missing).
    #[arg(long, default_value = "calibration.json")]
    calib: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    pictures: PictureArgs,
}

impl Common {
    fn dir(&self) -> Result<&PathBuf> {
        self.dir.as_ref().context(
            "--dir is required: the folder to read, or with --live the new folder to record into",
        )
    }

    fn capture(&self) -> Result<Capture> {
        let dir = self.dir()?;
        Capture::load(dir).with_context(|| format!("reading the capture in {}", dir.display()))
    }

    fn load(&self) -> Result<CalibrationFile> {
        CalibrationFile::load_or_default(&self.calib)
            .with_context(|| format!("reading {}", self.calib.display()))
    }

    /// Writes `file` over `--calib` when its residuals are within their limits (`ok`);
    /// otherwise beside it as `NAME.rejected.json`, keeping the calibration hpd uses.
    /// Returns where it went.
    fn save(&self, file: &CalibrationFile, ok: bool) -> Result<PathBuf> {
        let path = if ok {
            self.calib.clone()
        } else {
            rejected_path(&self.calib)
        };
        file.save(&path)
            .with_context(|| format!("writing {}", path.display()))?;
        if !ok {
            eprintln!(
                "hpctl: {} is kept as it was; the rejected calibration is in {} (to use it \
                 anyway: mv {} {})",
                self.calib.display(),
                path.display(),
                path.display(),
                self.calib.display()
            );
        }
        Ok(path)
    }
}

/// Views of a board: which board (when the capture does not say, or to override it), and
/// whether to record them live first.
#[derive(Debug, Args)]
pub struct BoardViews {
    /// Inner corners of the board as COLSxROWS (default: the capture's, else 9x6).
    #[arg(long)]
    board: Option<String>,
    /// Square size in millimetres (default: the capture's, else 8).
    #[arg(long)]
    square_mm: Option<f64>,
    #[command(flatten)]
    live: LiveArgs,
}

impl BoardViews {
    /// The board of `capture`, with the options applied.
    fn spec(&self, capture: &Capture) -> Result<BoardSpec> {
        board_spec(capture, &self.board, self.square_mm)
    }

    /// Records the views through hpd when `--live` is given.
    fn record_if_live(&self, common: &Common) -> Result<()> {
        if !self.live.live {
            return Ok(());
        }
        let dir = common.dir()?;
        let spec = self.spec(&Capture::new(dir, None))?;
        let file = common.load()?;
        let n = record_board_views(&self.live, dir, &spec, &file)?;
        eprintln!("hpctl: recorded {n} views in {}", dir.display());
        Ok(())
    }
}

/// Arguments of `hpctl calib stereo`.
#[derive(Debug, Args)]
pub struct StereoArgs {
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    views: BoardViews,
    /// Largest acceptable RMS reprojection error (px); above it the exit code is 1.
    #[arg(long, default_value_t = hp_daemon::doctor::MAX_STEREO_RMS_PX)]
    max_rms_px: f64,
}

fn board_spec(
    capture: &Capture,
    board: &Option<String>,
    square_mm: Option<f64>,
) -> Result<BoardSpec> {
    let mut spec = capture.board.unwrap_or_default();
    if let Some(text) = board {
        let (c, r) = text
            .split_once(['x', 'X'])
            .context("--board must look like 9x6 (inner corners)")?;
        spec.inner_cols = c.trim().parse().context("--board columns")?;
        spec.inner_rows = r.trim().parse().context("--board rows")?;
    }
    if let Some(mm) = square_mm {
        if !mm.is_finite() || mm <= 0.0 || mm > 500.0 {
            bail!("--square-mm {mm} must be between 0 and 500");
        }
        spec.square_m = mm * 1e-3;
    }
    if spec.inner_cols < 3 || spec.inner_rows < 3 {
        bail!("the board needs at least 3x3 inner corners");
    }
    Ok(spec)
}

fn stereo(args: StereoArgs) -> Result<ExitCode> {
    args.views.record_if_live(&args.common)?;
    let capture = args.common.capture()?;
    let spec = args.views.spec(&capture)?;
    // The frames with images, and their indices in the capture.
    let (indices, frames): (Vec<usize>, Vec<_>) = capture
        .entries()?
        .into_iter()
        .enumerate()
        .filter_map(|(i, (f, _))| f.map(|f| (i, f)))
        .unzip();
    let cal = calibrate_stereo(&frames, &spec).context("stereo calibration")?;
    let index = |k: usize| indices.get(k).copied().unwrap_or(k);
    let skipped: Vec<(usize, &str, String)> = cal
        .skipped
        .iter()
        .map(|&(k, eyes)| (index(k), eyes, eye_in_file(&capture, index(k), eyes)))
        .collect();
    let checks: Vec<ViewCheck> = cal
        .views
        .iter()
        .map(|c| ViewCheck {
            frame: index(c.frame),
            ..c.clone()
        })
        .collect();
    let mut file = args.common.load()?;
    file.stereo = Some(StereoSection {
        rig: cal.rig,
        rms_px: cal.rms_px,
        views: cal.views_used,
        source: "stereoCalibrate".into(),
    });
    let ok = cal.rms_px <= args.max_rms_px;
    let written = args.common.save(&file, ok)?;
    let pictures = write_or_warn(
        args.common.pictures.dir(&written),
        &Views {
            kind: "stereo",
            capture: &capture,
            checks: &checks,
            board: Some(&spec),
            limit: Some((args.max_rms_px, format!("--max-rms-px {}", args.max_rms_px))),
            measure: "RMS reprojection error",
        },
    );
    if args.common.json {
        println!(
            "{}",
            json!({
                "rms_px": cal.rms_px, "left_rms_px": cal.left_rms_px, "right_rms_px": cal.right_rms_px,
                "views_used": cal.views_used, "views_offered": cal.views_offered,
                "skipped": skipped.iter().map(|(i, eyes, _)| json!({"frame": i, "board_not_found_in": eyes, "file": frame_file(&capture, *i, eyes).display().to_string()})).collect::<Vec<_>>(),
                "views": view_json(&capture, &checks),
                "pictures": pictures.as_ref().map(|d| d.display().to_string()),
                "baseline_mm": cal.rig.baseline_m() * 1e3,
                "left": cal.rig.left, "right": cal.rig.right, "ok": ok,
                "file": written.display().to_string(),
            })
        );
    } else {
        println!(
            "stereo: {} of {} pairs, RMS {:.4} px (left {:.4}, right {:.4}), baseline {:.4} mm",
            cal.views_used,
            cal.views_offered,
            cal.rms_px,
            cal.left_rms_px,
            cal.right_rms_px,
            cal.rig.baseline_m() * 1e3
        );
        for (i, eyes, file) in &skipped {
            let eyes = match *eyes {
                "both" => "either eye".to_string(),
                eye => format!("the {eye} eye"),
            };
            println!("  frame {i} skipped: the board is not found in {eyes} of {file}");
        }
        for (name, k) in [("left", cal.rig.left), ("right", cal.rig.right)] {
            println!(
                "  {name}: fx {:.3} fy {:.3} cx {:.3} cy {:.3} px, dist {:?}",
                k.fx, k.fy, k.cx, k.cy, k.dist
            );
        }
        println!("written to {}", written.display());
        print_pictures(pictures.as_deref());
        if !ok {
            eprintln!(
                "hpctl: RMS {:.4} px is above --max-rms-px {}",
                cal.rms_px, args.max_rms_px
            );
        }
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// Hand-eye methods by name.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Method {
    /// Park–Martin (default: the one that works on OpenCV 4.6 in every case).
    Park,
    /// Tsai–Lenz.
    Tsai,
    /// Horaud–Dornaika.
    Horaud,
    /// Andreff.
    Andreff,
    /// Daniilidis (dual quaternions).
    Daniilidis,
}

/// Arguments of `hpctl calib handeye`.
#[derive(Debug, Args)]
pub struct HandEyeArgs {
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    views: BoardViews,
    /// The method whose result is kept; all five are run and compared.
    #[arg(long, value_enum, default_value = "park")]
    method: Method,
    /// Poses closer than this in rotation to a kept pose are dropped (deg).
    #[arg(long, default_value_t = 5.0)]
    min_rotation_deg: f64,
    /// Disagreement limit between methods (mm).
    #[arg(long, default_value_t = 1.0)]
    max_disagreement_mm: f64,
    /// Disagreement limit between methods (deg).
    #[arg(long, default_value_t = 0.1)]
    max_disagreement_deg: f64,
}

fn handeye(args: HandEyeArgs) -> Result<ExitCode> {
    for (name, v) in [
        ("--min-rotation-deg", args.min_rotation_deg),
        ("--max-disagreement-mm", args.max_disagreement_mm),
        ("--max-disagreement-deg", args.max_disagreement_deg),
    ] {
        if !v.is_finite() || v < 0.0 {
            bail!("{name} {v} must be a non-negative number");
        }
    }
    args.views.record_if_live(&args.common)?;
    let capture = args.common.capture()?;
    let spec = args.views.spec(&capture)?;
    let mut file = args.common.load()?;
    let rig =
        file.stereo.as_ref().map(|s| s.rig).context(
            "the calibration file has no stereo section: run `hpctl calib stereo` first",
        )?;
    let (mut obs, mut corners, mut used) = (Vec::new(), Vec::new(), Vec::new());
    for (i, (frame, pose)) in capture.entries()?.into_iter().enumerate() {
        let (Some(frame), Some(pose)) = (frame, pose) else {
            continue;
        };
        match board_view(&frame, &rig, &spec).with_context(|| format!("frame {i}"))? {
            Some((b, found)) => {
                obs.push(PoseObservation {
                    base_from_flange: pose,
                    camera_from_board: b,
                });
                corners.push(pixels(&found));
                used.push(i);
            }
            None => eprintln!(
                "hpctl: frame {i} skipped: the board is not found in the left eye of {}",
                eye_in_file(&capture, i, "left")
            ),
        }
    }
    let method = match args.method {
        Method::Park => "park",
        Method::Tsai => "tsai",
        Method::Horaud => "horaud",
        Method::Andreff => "andreff",
        Method::Daniilidis => "daniilidis",
    };
    let cfg = HandEyeConfig {
        min_rotation_deg: args.min_rotation_deg,
        max_disagreement_mm: args.max_disagreement_mm,
        max_disagreement_deg: args.max_disagreement_deg,
        method: METHODS.iter().position(|m| m.0 == method).unwrap_or(0),
    };
    let mut res = calibrate_hand_eye(&obs, &cfg).context("hand-eye calibration")?;
    res.kinematics_checksum = capture.kinematics_checksum;
    warn_without_checksum(&capture, "hand-eye");
    let x = res.flange_from_camera.to_isometry();
    file.hand_eye = Some(res.clone());
    let written = args.common.save(&file, !res.disagreement)?;
    let checks = hand_eye_views(&rig, &spec, &obs, &corners, &used, &x);
    let pictures = write_or_warn(
        args.common.pictures.dir(&written),
        &Views {
            kind: "handeye",
            capture: &capture,
            checks: &checks,
            board: Some(&spec),
            limit: None,
            measure: "RMS, corners to the hand-eye's board",
        },
    );
    if args.common.json {
        println!("{}", serde_json::to_string(&res)?);
    } else {
        let t = x.translation.vector * 1e3;
        let rv = x.rotation.scaled_axis();
        println!(
            "hand-eye ({}): camera in flange t = [{:.3}, {:.3}, {:.3}] mm, rotvec = [{:.5}, {:.5}, {:.5}] rad",
            res.method, t.x, t.y, t.z, rv.x, rv.y, rv.z
        );
        println!(
            "  {} of {} poses used; board-in-base spread {:.4} mm, {:.4} deg",
            res.poses_used,
            res.poses_offered,
            res.residual_translation_mm,
            res.residual_rotation_deg
        );
        for m in &res.methods {
            match (&m.error, m.translation_diff_mm, m.rotation_diff_deg) {
                (Some(e), _, _) => println!("  {:<10} failed: {e}", m.method),
                (None, Some(dt), Some(dr)) => {
                    println!(
                        "  {:<10} {:.4} mm {:.4} deg from {}",
                        m.method, dt, dr, res.method
                    )
                }
                _ => {}
            }
        }
        if res.disagreement {
            eprintln!("hpctl: the methods disagree beyond the limits; check the poses");
        }
        println!("written to {}", written.display());
        print_pictures(pictures.as_deref());
    }
    Ok(if res.disagreement {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Says that a capture without the controller's KINEMATICS_INFO checksums (recorded offline,
/// or by an older hpctl) leaves `hpctl doctor` unable to tell when the robot's kinematics
/// change under the `what` calibration.
fn warn_without_checksum(capture: &Capture, what: &str) {
    if capture.kinematics_checksum.is_none() {
        eprintln!(
            "hpctl: {} does not record the controller's KINEMATICS_INFO checksums (it was not \
             recorded live through hpd), so `hpctl doctor` cannot tell whether the robot's \
             kinematics changed since this {what} calibration; record it with --live to \
             have them",
            capture.dir.join(hp_calib::INDEX_FILE).display()
        );
    }
}

/// Arguments of `hpctl calib tip`.
#[derive(Debug, Args)]
pub struct TipArgs {
    #[command(flatten)]
    common: Common,
    /// With --live: still frames of the needle at the current pose (the arm does not
    /// move); the pivot calibration is offline only, from poses about a divot.
    #[command(flatten)]
    live: LiveArgs,
    /// Largest acceptable residual (mm); above it the exit code is 1.
    #[arg(long, default_value_t = hp_daemon::doctor::MAX_TIP_RESIDUAL_MM)]
    max_residual_mm: f64,
}

fn tip(args: TipArgs) -> Result<ExitCode> {
    if args.live.live {
        let dir = args.common.dir()?;
        let n = record_tip_frames(&args.live, dir)?;
        eprintln!("hpctl: recorded {n} still frames in {}", dir.display());
    }
    let capture = args.common.capture()?;
    let mut file = args.common.load()?;
    let entries = capture.entries()?;
    let indices: Vec<usize> = (0..entries.len())
        .filter(|&i| entries[i].0.is_some())
        .collect();
    let frames: Vec<_> = entries.iter().filter_map(|e| e.0.clone()).collect();
    let mut checks = Vec::new();
    let poses: Vec<_> = entries.iter().filter_map(|e| e.1).collect();
    let mut section = file.tip.clone().unwrap_or_default();
    let mut worst: f64 = 0.0;
    let mut out = serde_json::Map::new();
    if !frames.is_empty() {
        let measurer = StereoMeasurer::from_calibration(&file, MeasureConfig::default())
            .context("the stereo section is needed to triangulate the tip")?;
        let t = tip_in_camera(&measurer, &frames).context("tip in the camera frame")?;
        if let Some(s) = &file.stereo {
            checks = tip_views(&s.rig, &t)
                .into_iter()
                .map(|c| ViewCheck {
                    frame: indices.get(c.frame).copied().unwrap_or(c.frame),
                    ..c
                })
                .collect();
        }
        section.in_camera_m = Some(t.position_m.into());
        section.camera_residual_m = Some(t.residual_m);
        section.camera_frames = Some(t.frames);
        worst = worst.max(t.residual_m);
        out.insert(
            "tip_in_camera_mm".into(),
            json!((t.position_m * 1e3).as_slice()),
        );
        out.insert("camera_residual_mm".into(), json!(t.residual_m * 1e3));
        if !args.common.json {
            let p = t.position_m * 1e3;
            println!(
                "tip in camera: [{:.4}, {:.4}, {:.4}] mm over {} frames, residual {:.4} mm",
                p.x,
                p.y,
                p.z,
                t.frames,
                t.residual_m * 1e3
            );
        }
        if let Some(x) = file.flange_from_camera() {
            let f = x.transform_point(&t.position_m.into()).coords * 1e3;
            out.insert("tip_in_flange_by_camera_mm".into(), json!(f.as_slice()));
            if !args.common.json {
                println!(
                    "  in the flange frame through the hand-eye: [{:.4}, {:.4}, {:.4}] mm",
                    f.x, f.y, f.z
                );
            }
        }
    }
    // Pivot calibration when the capture is poses about one point (no images).
    if frames.is_empty() && !poses.is_empty() {
        let p = pivot_calibration(&poses).context("pivot calibration")?;
        section.in_flange_m = Some(p.tip_in_flange_m.into());
        section.pivot_in_base_m = Some(p.pivot_in_base_m.into());
        section.pivot_residual_m = Some(p.residual_m);
        section.pivot_poses = Some(p.poses);
        section.kinematics_checksum = capture.kinematics_checksum;
        warn_without_checksum(&capture, "pivot");
        worst = worst.max(p.residual_m);
        out.insert(
            "tip_in_flange_mm".into(),
            json!((p.tip_in_flange_m * 1e3).as_slice()),
        );
        out.insert("pivot_residual_mm".into(), json!(p.residual_m * 1e3));
        if !args.common.json {
            let t = p.tip_in_flange_m * 1e3;
            println!(
                "pivot: tip in flange [{:.4}, {:.4}, {:.4}] mm over {} poses, residual {:.4} mm",
                t.x,
                t.y,
                t.z,
                p.poses,
                p.residual_m * 1e3
            );
        }
    }
    if frames.is_empty() && poses.is_empty() {
        bail!("the capture has neither frames nor poses");
    }
    file.tip = Some(section);
    let ok = worst * 1e3 <= args.max_residual_mm;
    let written = args.common.save(&file, ok)?;
    let pictures = if checks.is_empty() {
        None
    } else {
        write_or_warn(
            args.common.pictures.dir(&written),
            &Views {
                kind: "tip",
                capture: &capture,
                checks: &checks,
                board: None,
                limit: None,
                measure: "the frame's tip to the mean tip",
            },
        )
    };
    out.insert("ok".into(), json!(ok));
    out.insert("file".into(), json!(written.display().to_string()));
    if !checks.is_empty() {
        out.insert("views".into(), view_json(&capture, &checks));
        out.insert(
            "pictures".into(),
            json!(pictures.as_ref().map(|d| d.display().to_string())),
        );
    }
    if args.common.json {
        println!("{}", serde_json::Value::Object(out));
    } else {
        println!("written to {}", written.display());
        print_pictures(pictures.as_deref());
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// Each view's frame, file and RMS per eye, for --json.
fn view_json(capture: &Capture, checks: &[ViewCheck]) -> serde_json::Value {
    checks
        .iter()
        .map(|c| {
            json!({
                "frame": c.frame,
                "file": frame_file(capture, c.frame, "left").display().to_string(),
                "rms_px": c.rms_px(),
                "left_rms_px": c.left.as_ref().map(|e| e.rms_px),
                "right_rms_px": c.right.as_ref().map(|e| e.rms_px),
            })
        })
        .collect()
}

fn print_pictures(dir: Option<&Path>) {
    if let Some(dir) = dir {
        println!("pictures of each view in {}", dir.display());
    }
}

/// Where a calibration over its limits goes: `calibration.json` → `calibration.rejected.json`.
fn rejected_path(calib: &Path) -> PathBuf {
    let stem = calib.file_stem().map_or_else(
        || "calibration".into(),
        |s| s.to_string_lossy().into_owned(),
    );
    calib.with_file_name(format!("{stem}.rejected.json"))
}

/// Runs `hpctl calib …`.
pub fn run(cmd: CalibCommand) -> Result<ExitCode> {
    match cmd {
        CalibCommand::Stereo(a) => stereo(a),
        CalibCommand::Handeye(a) => handeye(a),
        CalibCommand::Tip(a) => tip(a),
        CalibCommand::ImportZed(a) => crate::calib_zed::run(a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hp_mock_robot::recording::RecordKind;

    fn offline() -> LiveArgs {
        LiveArgs {
            live: false,
            views: 12,
            max_tilt_deg: 25.0,
            seed: 1,
            socket: PathBuf::from("/nonexistent/hpd.sock"),
        }
    }

    fn offline_views() -> BoardViews {
        BoardViews {
            board: None,
            square_mm: None,
            live: offline(),
        }
    }

    #[test]
    fn board_option_is_parsed_and_checked() {
        let c = Capture::new(std::path::Path::new("."), None);
        let b = board_spec(&c, &Some("7x5".into()), Some(10.0)).unwrap();
        assert_eq!((b.inner_cols, b.inner_rows), (7, 5));
        assert!((b.square_m - 0.01).abs() < 1e-12);
        assert!(board_spec(&c, &Some("7-5".into()), None).is_err());
        assert!(board_spec(&c, &Some("2x5".into()), None).is_err());
        assert!(board_spec(&c, &None, Some(f64::NAN)).is_err());
    }

    #[test]
    fn offline_stereo_and_pivot_from_recorded_folders() {
        let dir = tempfile::tempdir().unwrap();
        let calib = dir.path().join("calibration.json");
        let common = |sub: &str| Common {
            dir: Some(dir.path().join(sub)),
            calib: calib.clone(),
            json: true,
            pictures: PictureArgs {
                pictures: None,
                no_pictures: false,
            },
        };
        // The folders `hpreach-sim calib record-mock` writes.
        let record = |kind, sub: &str, views| {
            let entries = hp_mock_robot::recording::record(kind, views, 3);
            Capture::write(&dir.path().join(sub), Some(BoardSpec::default()), entries).unwrap();
        };
        record(RecordKind::Stereo, "st", 6);
        let code = stereo(StereoArgs {
            common: common("st"),
            views: offline_views(),
            max_rms_px: 0.1,
        })
        .unwrap();
        assert_eq!(code, ExitCode::SUCCESS);
        let file = CalibrationFile::load(&calib).unwrap();
        let s = file.stereo.unwrap();
        assert!(s.rms_px < 0.1 && (s.rig.baseline_m() - 0.063).abs() < 1e-4);
        // One overlay per pair used and the chart, next to the result.
        let views = dir.path().join("calibration.views");
        let pictures = |prefix: &str| {
            let mut names: Vec<String> = std::fs::read_dir(&views)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix))
                .collect();
            names.sort();
            names
        };
        let stereo_pictures = pictures("stereo-");
        assert_eq!(stereo_pictures.len(), s.views + 1, "{stereo_pictures:?}");
        assert!(stereo_pictures.contains(&"stereo-views.png".to_string()));
        for name in &stereo_pictures {
            let file = std::fs::File::open(views.join(name)).unwrap();
            let info = png::Decoder::new(file).read_info().unwrap().info().clone();
            assert!(info.width >= 1000 && info.height >= 500, "{name}");
        }
        record(RecordKind::Pivot, "pv", 8);
        tip(TipArgs {
            common: common("pv"),
            live: offline(),
            max_residual_mm: 0.2,
        })
        .unwrap();
        let t = CalibrationFile::load(&calib).unwrap().tip.unwrap();
        let p = t.in_flange_m.unwrap();
        assert!(
            (p[2] - hp_arm::DEFAULT_NEEDLE_LENGTH_M).abs() < 1e-4,
            "{p:?}"
        );
        assert!(t.pivot_residual_m.unwrap() > 0.0);
        // No folder: refused, and the file is untouched.
        let before = std::fs::read(&calib).unwrap();
        let mut c = common("st");
        c.dir = None;
        assert!(handeye(HandEyeArgs {
            common: c,
            views: offline_views(),
            method: Method::Park,
            min_rotation_deg: 5.0,
            max_disagreement_mm: 1.0,
            max_disagreement_deg: 0.1,
        })
        .is_err());
        assert_eq!(std::fs::read(&calib).unwrap(), before);
        // Over its limit: exit 1, the calibration in use kept, the rejected one beside it.
        let code = stereo(StereoArgs {
            common: common("st"),
            views: offline_views(),
            max_rms_px: 1e-6,
        })
        .unwrap();
        assert_eq!(code, ExitCode::from(1));
        assert_eq!(std::fs::read(&calib).unwrap(), before);
        let rejected = dir.path().join("calibration.rejected.json");
        assert!(dir
            .path()
            .join("calibration.rejected.views/stereo-views.png")
            .exists());
        // --no-pictures writes none.
        let mut quiet = common("st");
        quiet.pictures.no_pictures = true;
        quiet.calib = dir.path().join("quiet.json");
        stereo(StereoArgs {
            common: quiet,
            views: offline_views(),
            max_rms_px: 0.1,
        })
        .unwrap();
        assert!(dir.path().join("quiet.json").exists());
        assert!(!dir.path().join("quiet.views").exists());
        assert_eq!(rejected_path(&calib), rejected);
        assert!(
            CalibrationFile::load(&rejected)
                .unwrap()
                .stereo
                .unwrap()
                .rms_px
                > 1e-6
        );
    }
}
