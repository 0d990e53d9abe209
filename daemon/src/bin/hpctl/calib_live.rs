//! Live calibration captures: hpctl drives the arm through hpd around the board (or holds it
//! still for the needle) and records a capture folder, which the offline calibrations of
//! `calib.rs` then read. Every move is an ordinary `move_joints` request, so each one passes
//! hpd's safety gate; closing hpctl (Ctrl-C) closes the connection and hpd stops the arm.
//!
//! # The views
//! The camera orbits the board's centre as seen from the start pose: tilted up to
//! `--max-tilt-deg` in every direction, turned about its optical axis, nearer and farther,
//! and aimed a little beside the centre so that the board also lands off the image centre
//! (distortion is seen there). A view is kept only if, by the nominal kinematics and the
//! hand-eye known so far, every board corner is inside both images, no part of the needle
//! lies over the board, the needle tip stays clear of the board, and the joints are inside
//! the working ranges. Views go round the board in order, so consecutive moves are short.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use hp_arm::{joints_from_deg, joints_to_deg, Arm, Isometry3, JointLimits, Joints, Resolution};
use hp_calib::{board_pose, BoardSpec, Capture};
use hp_daemon::protocol::{FrameHeader, Reply, Request, StatusReport};
use hp_stereo::{CalibrationFile, StereoFrame, StereoRig};
use nalgebra::{Point2, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

use hp_daemon::client::Connection;

/// Options of a live capture (`--live`), shared by `calib stereo|handeye|tip`.
#[derive(Debug, Clone, Args)]
pub struct LiveArgs {
    /// Record through hpd first: the arm moves around the board (stereo, handeye) or holds
    /// still (tip), and the frames go into --dir, which must be new or empty.
    #[arg(long)]
    pub live: bool,
    /// Views (stereo, handeye) or still frames (tip) to record live.
    #[arg(long, default_value_t = 12)]
    pub views: usize,
    /// Largest tilt of a view away from the start view (degrees).
    #[arg(long, default_value_t = 25.0)]
    pub max_tilt_deg: f64,
    /// Seed of the view plan.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// hpd's control socket.
    #[arg(long, env = "HPREACH_SOCKET", default_value = hp_daemon::DEFAULT_SOCKET)]
    pub socket: PathBuf,
}

impl LiveArgs {
    fn check(&self) -> Result<()> {
        if self.views == 0 || self.views > 200 {
            bail!("--views {} must be between 1 and 200", self.views);
        }
        if !self.max_tilt_deg.is_finite() || !(5.0..=45.0).contains(&self.max_tilt_deg) {
            bail!(
                "--max-tilt-deg {} must be between 5 and 45",
                self.max_tilt_deg
            );
        }
        Ok(())
    }
}

/// A folder that a live capture may fill: new, or empty.
fn fresh_dir(dir: &Path) -> Result<()> {
    if dir.exists() {
        let mut entries =
            std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?;
        if entries.next().is_some() {
            bail!(
                "{} is not empty: a live capture needs a new or empty folder",
                dir.display()
            );
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}

fn status(conn: &mut Connection) -> Result<StatusReport> {
    match conn.call(&Request::Status)? {
        Reply::Status(s) => Ok(s),
        other => bail!("unexpected reply to status: {other:?}"),
    }
}

/// The arm's joints when hpd is idle and connected; refuses otherwise.
fn idle_joints(conn: &mut Connection) -> Result<(Joints, StatusReport)> {
    let s = status(conn)?;
    if s.activity != "idle" {
        bail!(
            "hpd is busy ({}); run the calibration when it is idle",
            s.activity
        );
    }
    let q = s
        .q_deg
        .context("hpd has no robot state (is the robot connected?)")?;
    Ok((joints_from_deg(&q), s))
}

/// One frame and the flange pose it was taken at.
pub(crate) fn capture(conn: &mut Connection) -> Result<(StereoFrame, Isometry3<f64>, FrameHeader)> {
    match conn.call(&Request::Capture)? {
        Reply::Frame(mut h) => {
            let eye = h.width as usize * h.height as usize;
            let right = h.payload.split_off(eye);
            let left = std::mem::take(&mut h.payload);
            let frame = StereoFrame {
                width: h.width,
                height: h.height,
                left,
                right,
                sequence: h.sequence,
                timestamp_ns: h.timestamp_ns,
            };
            Ok((frame, h.base_from_flange.to_isometry(), h))
        }
        other => bail!("unexpected reply to capture: {other:?}"),
    }
}

fn move_to(conn: &mut Connection, q: &Joints) -> Result<()> {
    match conn.call(&Request::MoveJoints {
        q_deg: joints_to_deg(q).to_vec(),
    })? {
        Reply::Done { .. } => Ok(()),
        other => bail!("unexpected reply to move-joints: {other:?}"),
    }
}

/// Where the camera and the needle are, as far as the calibration file knows yet.
pub struct Mount {
    /// Left camera in the flange frame.
    pub flange_from_camera: Isometry3<f64>,
    /// Needle tip in the flange frame (m).
    pub tip_in_flange_m: Vector3<f64>,
}

impl Mount {
    /// The file's hand-eye and tip when it has them, else the default ZED Mini mount beside
    /// an 84.8 mm needle (good enough to plan views; the calibration measures the truth).
    pub fn from_file(file: &CalibrationFile) -> (Mount, bool) {
        let tip = file
            .tip
            .as_ref()
            .and_then(|t| t.in_flange_m)
            .map(Vector3::from)
            .unwrap_or(Vector3::new(0.0, 0.0, hp_arm::DEFAULT_NEEDLE_LENGTH_M));
        match file.flange_from_camera() {
            Some(x) => (
                Mount {
                    flange_from_camera: x,
                    tip_in_flange_m: tip,
                },
                true,
            ),
            None => (
                Mount {
                    flange_from_camera: hp_stereo::default_hand_eye(),
                    tip_in_flange_m: tip,
                },
                false,
            ),
        }
    }
}

/// Whether `p` lies inside the convex quadrilateral `quad` (either winding), grown by
/// `margin_px`.
fn inside_quad(p: &Point2<f64>, quad: &[Point2<f64>; 4], margin_px: f64) -> bool {
    let centre = quad.iter().fold(Vector3::zeros(), |a, q| {
        a + Vector3::new(q.x, q.y, 0.0) / 4.0
    });
    let grown: Vec<Point2<f64>> = quad
        .iter()
        .map(|q| {
            let d = Vector3::new(q.x - centre.x, q.y - centre.y, 0.0);
            let n = d.norm().max(1e-9);
            Point2::new(q.x + d.x / n * margin_px, q.y + d.y / n * margin_px)
        })
        .collect();
    let mut sign = 0.0;
    for i in 0..4 {
        let (a, b) = (grown[i], grown[(i + 1) % 4]);
        let cross = (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x);
        if sign == 0.0 {
            sign = cross.signum();
        } else if cross.signum() != sign {
            return false;
        }
    }
    true
}

/// Why candidate views were dropped (for the messages when fewer are left than asked).
#[derive(Debug, Default)]
pub struct Rejections {
    out_of_image: usize,
    needle_over_board: usize,
    too_close: usize,
    unreachable: usize,
}

/// Checks a camera pose (camera-0 from camera-k) against the board and the needle.
fn view_is_clear(
    rig: &StereoRig,
    camera0_from_board: &Isometry3<f64>,
    spec: &BoardSpec,
    camera0_from_camera: &Isometry3<f64>,
    mount: &Mount,
    why: &mut Rejections,
) -> bool {
    let cam_from_board = camera0_from_camera.inverse() * camera0_from_board;
    let (w, h) = (rig.size.width as f64, rig.size.height as f64);
    let margin = 30.0;
    let rotation = nalgebra::Matrix3::from_fn(|r, c| rig.rotation[r][c]);
    let translation = Vector3::from(rig.translation_m);
    let project = |p_left: &Vector3<f64>| -> Option<[Point2<f64>; 2]> {
        let l = rig.left.project(p_left)?;
        let r = rig.right.project(&(rotation * p_left + translation))?;
        Some([l, r])
    };
    let in_image =
        |p: &Point2<f64>| p.x > margin && p.x < w - margin && p.y > margin && p.y < h - margin;
    // The pattern's outer corners, one square beyond the inner ones.
    let s = spec.square_m;
    let (cols, rows) = (spec.inner_cols as f64, spec.inner_rows as f64);
    let outer = [
        Vector3::new(-s, -s, 0.0),
        Vector3::new(cols * s, -s, 0.0),
        Vector3::new(cols * s, rows * s, 0.0),
        Vector3::new(-s, rows * s, 0.0),
    ];
    let mut quads = [[Point2::origin(); 4]; 2];
    for (i, corner) in outer.iter().enumerate() {
        let p = cam_from_board
            .transform_point(&Point3::from(*corner))
            .coords;
        match project(&p) {
            Some(eyes) if p.z > 0.05 && eyes.iter().all(in_image) => {
                quads[0][i] = eyes[0];
                quads[1][i] = eyes[1];
            }
            _ => {
                why.out_of_image += 1;
                return false;
            }
        }
    }
    // The needle, from its tip back to the flange, must not cover the board in either eye.
    let camera_from_flange = mount.flange_from_camera.inverse();
    let tip = camera_from_flange
        .transform_point(&Point3::from(mount.tip_in_flange_m))
        .coords;
    let flange = camera_from_flange.translation.vector;
    for k in 0..=40 {
        let p = tip + (flange - tip) * (k as f64 / 40.0);
        if p.z <= 0.01 {
            continue;
        }
        if let Some(eyes) = project(&p) {
            if inside_quad(&eyes[0], &quads[0], 15.0) || inside_quad(&eyes[1], &quads[1], 15.0) {
                why.needle_over_board += 1;
                return false;
            }
        }
    }
    // The tip stays 30 mm clear of the board plane, on the camera's side.
    let tip_in_board = cam_from_board.inverse_transform_point(&Point3::from(tip));
    let cam_in_board = cam_from_board.inverse_transform_point(&Point3::origin());
    if tip_in_board.z * cam_in_board.z <= 0.0 || tip_in_board.z.abs() < 0.03 {
        why.too_close += 1;
        return false;
    }
    true
}

/// The joints of up to `n` views around the board, from `q0` (where the camera sees the
/// board as `camera0_from_board`), on the `resolution` grid inside the working ranges.
#[allow(clippy::too_many_arguments)]
pub fn plan_views(
    arm: &Arm,
    q0: &Joints,
    mount: &Mount,
    rig: &StereoRig,
    camera0_from_board: &Isometry3<f64>,
    spec: &BoardSpec,
    n: usize,
    max_tilt_rad: f64,
    seed: u64,
    resolution: &Resolution,
) -> Result<Vec<Joints>> {
    let limits = JointLimits::working_range();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let centre_board = Vector3::new(
        0.5 * (spec.inner_cols as f64 - 1.0) * spec.square_m,
        0.5 * (spec.inner_rows as f64 - 1.0) * spec.square_m,
        0.0,
    );
    let centre = camera0_from_board
        .transform_point(&Point3::from(centre_board))
        .coords;
    let view_dir = Unit::new_normalize(centre);
    let e1 = Unit::new_normalize(view_dir.cross(&Vector3::y()));
    let e2 = Unit::new_normalize(view_dir.cross(&e1));
    let x = mount.flange_from_camera;
    let nominal0 = arm.flange_pose(q0);
    let mut why = Rejections::default();
    let mut views = Vec::with_capacity(n);
    let mut seed_q = *q0;
    for k in 0..n {
        // Up to 40 tries per slot round the board; the azimuth advances with k.
        for _ in 0..40 {
            let azimuth = std::f64::consts::TAU * (k as f64 + rng.gen_range(-0.3..0.3)) / n as f64;
            let tilt = max_tilt_rad * rng.gen_range(0.35f64..1.0).sqrt();
            let axis = Unit::new_normalize(
                e1.into_inner() * azimuth.cos() + e2.into_inner() * azimuth.sin(),
            );
            let spin = rng.gen_range(-15f64..15.0).to_radians();
            let rotation = UnitQuaternion::from_axis_angle(&axis, tilt)
                * UnitQuaternion::from_axis_angle(&view_dir, spin);
            let aim = centre
                + e1.into_inner() * rng.gen_range(-0.02..0.02)
                + e2.into_inner() * rng.gen_range(-0.015..0.015);
            let scale = rng.gen_range(0.85..1.2);
            let origin = aim - UnitQuaternion::from_axis_angle(&axis, tilt) * aim * scale;
            let camera0_from_camera = Isometry3::from_parts(Translation3::from(origin), rotation);
            if !view_is_clear(
                rig,
                camera0_from_board,
                spec,
                &camera0_from_camera,
                mount,
                &mut why,
            ) {
                continue;
            }
            let target = nominal0 * x * camera0_from_camera * x.inverse();
            let Ok(q) = arm.inverse_flange_pose(&target, &seed_q, &limits) else {
                why.unreachable += 1;
                continue;
            };
            let q = resolution.quantize_within(&q, &limits);
            if !limits.contains(&q) {
                why.unreachable += 1;
                continue;
            }
            views.push(q);
            seed_q = q;
            break;
        }
    }
    if views.len() < n.div_ceil(2) {
        bail!(
            "only {} of {} views around the board are clear and reachable from here ({why}); \
             start from a pose where the camera sees the whole board 15–25 cm away",
            views.len(),
            n,
        );
    }
    if views.len() < n {
        eprintln!("hpctl: {} of {} views planned ({why})", views.len(), n);
    }
    Ok(views)
}

impl std::fmt::Display for Rejections {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "candidates dropped: {} with the board leaving an image, {} with the needle over \
             the board, {} with the tip too near the board, {} out of the working ranges",
            self.out_of_image, self.needle_over_board, self.too_close, self.unreachable
        )
    }
}

/// Records board views for `calib stereo` and `calib handeye` into `dir`; returns how many
/// frames it holds. The arm ends where it started.
pub fn record_board_views(
    args: &LiveArgs,
    dir: &Path,
    spec: &BoardSpec,
    file: &CalibrationFile,
) -> Result<usize> {
    args.check()?;
    fresh_dir(dir)?;
    let mut conn = Connection::open(&args.socket)?;
    let (q0, status) = idle_joints(&mut conn)?;
    let resolution = Resolution::from_deg(status.resolution_deg)
        .context("hpd reported an invalid resolution")?;
    let (frame0, pose0, header0) = capture(&mut conn)?;
    let rig = file.stereo.as_ref().map(|s| s.rig).unwrap_or_else(|| {
        let mut rig = StereoRig::zed_mini_hd720();
        rig.size.width = frame0.width;
        rig.size.height = frame0.height;
        rig
    });
    if (rig.size.width, rig.size.height) != (frame0.width, frame0.height) {
        bail!(
            "the camera sends {}x{} per eye but the calibration file is for {}x{}",
            frame0.width,
            frame0.height,
            rig.size.width,
            rig.size.height
        );
    }
    let board = board_pose(&frame0, &rig, spec)
        .context("looking for the board in the start frame")?
        .with_context(|| {
            format!(
                "the {}x{} board is not in view at the start pose: move the arm so that the \
                 camera sees the whole board 15–25 cm away, then run this again",
                spec.inner_cols, spec.inner_rows
            )
        })?;
    let (mount, known) = Mount::from_file(file);
    if !known {
        eprintln!("hpctl: no hand-eye in the calibration file yet: planning with the default ZED Mini mount");
    }
    let arm = Arm::default();
    let plan = plan_views(
        &arm,
        &q0,
        &mount,
        &rig,
        &board,
        spec,
        args.views.saturating_sub(1).max(1),
        args.max_tilt_deg.to_radians(),
        args.seed,
        &resolution,
    )?;
    let mut capture_dir = Capture::new(dir, Some(*spec));
    capture_dir.kinematics_checksum = header0.kinematics_checksum;
    if header0.kinematics_checksum.is_none() {
        eprintln!(
            "hpctl: hpd did not report the controller's KINEMATICS_INFO checksums: the \
             capture is recorded without them, and `hpctl doctor` will warn that it cannot \
             compare"
        );
    }
    capture_dir.push_frame(Some(&frame0), Some(&pose0))?;
    eprintln!(
        "hpctl: view 1/{}: start pose (flange pose from the {})",
        plan.len() + 1,
        header0.pose_source
    );
    let result = (|| -> Result<()> {
        for (k, q) in plan.iter().enumerate() {
            move_to(&mut conn, q).with_context(|| format!("moving to view {}", k + 2))?;
            let (frame, pose, header) = capture(&mut conn)?;
            if header.kinematics_checksum != capture_dir.kinematics_checksum {
                bail!(
                    "the controller's kinematics changed during the capture (KINEMATICS_INFO \
                     checksums {:?} at the start, {:?} at view {}): was the robot \
                     recalibrated? Record the views again",
                    capture_dir.kinematics_checksum,
                    header.kinematics_checksum,
                    k + 2
                );
            }
            capture_dir.push_frame(Some(&frame), Some(&pose))?;
            eprintln!("hpctl: view {}/{} recorded", k + 2, plan.len() + 1);
        }
        Ok(())
    })();
    // What was recorded is kept, whatever happened.
    capture_dir.save()?;
    result.with_context(|| {
        format!(
            "{} of {} views recorded in {}; the arm stays where it stopped",
            capture_dir.frames.len(),
            plan.len() + 1,
            dir.display()
        )
    })?;
    move_to(&mut conn, &resolution.quantize(&q0)).context("returning to the start pose")?;
    Ok(capture_dir.frames.len())
}

/// Records `args.views` still frames of the needle (`calib tip`) into `dir`, no motion.
pub fn record_tip_frames(args: &LiveArgs, dir: &Path) -> Result<usize> {
    args.check()?;
    fresh_dir(dir)?;
    let mut conn = Connection::open(&args.socket)?;
    idle_joints(&mut conn)?;
    let mut capture_dir = Capture::new(dir, None);
    for _ in 0..args.views {
        let (frame, _, _) = capture(&mut conn)?;
        capture_dir.push_frame(Some(&frame), None)?;
    }
    capture_dir.save()?;
    Ok(capture_dir.frames.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_in_a_quad_is_inside_and_one_beside_it_is_not() {
        let quad = [
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 0.0),
            Point2::new(10.0, 10.0),
            Point2::new(0.0, 10.0),
        ];
        assert!(inside_quad(&Point2::new(5.0, 5.0), &quad, 0.0));
        assert!(!inside_quad(&Point2::new(12.0, 5.0), &quad, 0.0));
        assert!(inside_quad(&Point2::new(12.0, 5.0), &quad, 5.0));
        let reversed = [quad[3], quad[2], quad[1], quad[0]];
        assert!(inside_quad(&Point2::new(5.0, 5.0), &reversed, 0.0));
    }

    /// The mock's default world: the camera at the start pose sees the board, and the plan
    /// keeps every view's board inside both images with the needle off it (checked on the
    /// true scene the mock would render, not the planner's own model).
    #[test]
    fn views_of_the_default_world_keep_the_board_in_both_images() {
        let world = hp_mock_robot::world::World::default_world();
        let arm = Arm::default();
        let q0 = joints_from_deg(&[-45.0, -135.0, -45.0, -90.0, 90.0, 135.0]);
        let scene = |q: &Joints| hp_mock_robot::world_scene(&world, &arm.flange_pose(q), 1);
        let s0 = scene(&q0);
        let board = s0.board.expect("the default world has a board");
        let spec = BoardSpec {
            inner_cols: board.squares_x - 1,
            inner_rows: board.squares_y - 1,
            square_m: board.square_m,
        };
        // The pattern's first inner corner, in camera 0.
        let camera0_from_board = s0.base_from_camera.inverse()
            * board.base_from_board
            * Isometry3::translation(board.square_m, board.square_m, 0.0);
        let (mount, _) = Mount::from_file(&CalibrationFile::default());
        let rig = StereoRig::zed_mini_hd720();
        let resolution = Resolution::from_deg(1.0).unwrap();
        let mut why = Rejections::default();
        assert!(
            view_is_clear(
                &rig,
                &camera0_from_board,
                &spec,
                &Isometry3::identity(),
                &mount,
                &mut why
            ),
            "the start view: {why:?}"
        );
        let views = plan_views(
            &arm,
            &q0,
            &mount,
            &rig,
            &camera0_from_board,
            &spec,
            10,
            25f64.to_radians(),
            1,
            &resolution,
        )
        .unwrap();
        assert!(views.len() >= 8, "{} views", views.len());
        let mut tilts = Vec::new();
        for q in &views {
            assert!(resolution.is_on_grid(q, 1e-9));
            let s = scene(q);
            let cam_from_board = s.base_from_camera.inverse()
                * board.base_from_board
                * Isometry3::translation(board.square_m, board.square_m, 0.0);
            let rel = camera0_from_board * cam_from_board.inverse();
            let mut why = Rejections::default();
            assert!(
                view_is_clear(&rig, &camera0_from_board, &spec, &rel, &mount, &mut why),
                "{why:?}"
            );
            tilts.push(rel.rotation.angle().to_degrees());
        }
        // Views differ: some tilt well away from the start.
        assert!(tilts.iter().any(|t| *t > 15.0), "{tilts:?}");
    }
}
