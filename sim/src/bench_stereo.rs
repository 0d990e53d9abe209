//! `hpreach-sim bench stereo`: the stereo pipeline on frames of the simulated ZED Mini with
//! known truth. Each scene puts one target block `--range-mm` from the needle tip (in a
//! random direction that keeps it in both views); each measurement averages `--frames`
//! still frames. Reported: RMS and max error of the target − tip vector, and the
//! processing time per frame pair (detection in both eyes, rectification of the points,
//! triangulation; rendering excluded), single-threaded; the share of frames in which the
//! target (and the tip) were found; and whether each measurement's covariance holds its
//! true error: the share inside its 1-, 2- and 3-σ ellipsoids ([`hp_stereo::coverage`]),
//! for the vector and for the target and the tip alone. `--camera realistic` renders with
//! the mock's photometric effects (light, shadow, a shiny needle, sensor noise, print
//! faults); `--camera-set KEY=VALUE` sets one effect as the world file's `[camera]` key does.
//!
//! `--contact` puts the needle where a reach ends: its tip just in front of the mark
//! (within `--offset-mm` of the cross centre, over the lines or beside them), the face
//! slanted up to `--slant-deg` from facing the needle, and the tip from a tip calibration
//! made on the bench first (needle alone, `--frames` views, as `hpctl calib tip` does),
//! standing in wherever the live tip is over the mark.
//!
//! `--target tag` measures an AprilTag 36h11 (a random id per scene, `--tag-size-mm` on a
//! face 1.5 × as wide) instead of the cross, and reports the tag's false detections (a
//! tag of another id in view, or the measurement naming another) and the error of the
//! face's measured normal. `--face-slant-deg` turns the face that far from facing the
//! camera (about a random axis in its plane); `--false-tags` counts tags reported in
//! the cross's frames too.
//! False detections: a frame whose target lies more than [`WRONG_MARK_MM`] from the true
//! one (the wrong mark, or something else taken for it), and with `--no-target` (the block
//! removed from every scene) any target at all. `--sweep noise|light|angle|blur` steps one
//! effect from off to past its realistic value ([`sweep`]) and prints how each figure
//! degrades, with `--plot` as a chart.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use hp_mock_robot::camera::{
    default_hand_eye, reach_scene, slant_faces, Renderer, Scene, TagMark, TargetBlock,
};
use hp_mock_robot::world::CameraSpec;
use hp_stereo::coverage::Coverage;
use hp_stereo::tag::{detect_tags, TagDetectorConfig};
use hp_stereo::{
    CalibratedTip, Feature, MeasureConfig, StereoMeasurer, StereoRig, TagFamily, TagTarget,
    TargetKind, TipSource,
};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

/// `hpreach-sim bench …`
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Accuracy and speed of the stereo measurement on mock renders.
    Stereo(BenchStereoArgs),
}

/// Arguments of `hpreach-sim bench stereo`.
#[derive(Debug, Clone, Args)]
pub struct BenchStereoArgs {
    /// Distance from the needle tip to the target (mm).
    #[arg(long, default_value_t = 100.0)]
    range_mm: f64,
    /// Still frames averaged per measurement.
    #[arg(long, default_value_t = 10)]
    frames: usize,
    /// Scenes (target placements), one measurement each.
    #[arg(long, default_value_t = 20)]
    scenes: usize,
    /// Seed of the placements and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Measure with this calibration file's stereo section instead of the mock's true
    /// rig (e.g. one made by `hpctl calib stereo` from `hpreach-sim calib record-mock stereo`).
    #[arg(long)]
    calib: Option<std::path::PathBuf>,
    /// Scenes where a reach ends: the tip just in front of the mark (`--range-mm` unused).
    #[arg(long)]
    contact: bool,
    /// With --contact: largest distance of the tip from the cross centre across the
    /// needle (mm).
    #[arg(long, default_value_t = 1.5)]
    offset_mm: f64,
    /// With --contact: largest slant of the face from facing the needle (degrees, default
    /// 40); else the face turned this far from facing the camera, about a random axis in
    /// its plane (default 0).
    #[arg(long)]
    slant_deg: Option<f64>,
    /// With --contact: draw no needle (the calibrated tip stands in), to tell the needle's
    /// effect on the mark from the view's.
    #[arg(long)]
    no_needle: bool,
    /// The detector's bias per eye and axis (px) the covariance assumes, instead of
    /// hpd's default (to see what the coverage asks for).
    #[arg(long)]
    bias_px: Option<f64>,
    /// The mark's bias near the needle (px) the covariance assumes, instead of hpd's
    /// default.
    #[arg(long)]
    needle_bias_px: Option<f64>,
    /// The tag point's bias per eye and axis (px) the covariance assumes, instead of
    /// hpd's default.
    #[arg(long)]
    tag_bias_px: Option<f64>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Photometric effects of the mock camera: "off" (the ideal renderer) or "realistic"
    /// (a ZED Mini in an indoor cell, every effect on).
    #[arg(long, default_value = "off")]
    camera: String,
    /// One photometric setting, KEY=VALUE with the keys and TOML values of the world
    /// file's `[camera]` section (e.g. `read_noise_e=3`, `shadows=false`); repeatable.
    #[arg(long = "camera-set", value_name = "KEY=VALUE")]
    camera_set: Vec<String>,
    /// Seed of the photometric effects (default: --seed).
    #[arg(long)]
    camera_seed: Option<u64>,
    /// The camera still moving while a frame is exposed, at this speed (mm/s) in a random
    /// direction per scene: a frame taken before the arm settles (blurred when motion blur
    /// is on).
    #[arg(long, default_value_t = 0.0)]
    residual_speed_mm_s: f64,
    /// The target: "cross" (the paper's mark) or "tag" (an AprilTag 36h11).
    #[arg(long, default_value = "cross")]
    target: String,
    /// With --target tag: the black square's edge (mm).
    #[arg(long, default_value_t = 20.0)]
    tag_size_mm: f64,
    /// Without --contact: the face turned this far from facing the camera (degrees).
    #[arg(long, default_value_t = 0.0)]
    face_slant_deg: f64,
    /// Count tags reported in the frames of a cross target too (false detections).
    #[arg(long)]
    false_tags: bool,
    /// The mock lens's blur in focus (Gaussian σ, px) instead of its 0.5 px.
    #[arg(long)]
    blur_px: Option<f64>,
    /// No target block in any scene: every target reported is a false detection.
    #[arg(long)]
    no_target: bool,
    /// Step one effect from off to past its realistic value, the others as `--camera`
    /// and `--camera-set` say: sensor noise (the gain), light (vignetting's fall-off
    /// toward the corners), angle (the face's slant) or blur (the lens's).
    #[arg(long, value_enum)]
    sweep: Option<sweep::Effect>,
    /// With --sweep: also draw it to this file (.png or .svg).
    #[arg(long, requires = "sweep")]
    plot: Option<PathBuf>,
    /// Print nothing (the sweep's steps).
    #[arg(skip)]
    quiet: bool,
}

#[path = "bench_sweep.rs"]
mod sweep;

/// A target found farther than this from the true one is the wrong mark (mm): a
/// single frame's error at 100 mm is some 0.05 mm.
pub const WRONG_MARK_MM: f64 = 1.0;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Runs `hpreach-sim bench …`.
pub fn run(cmd: BenchCommand) -> Result<ExitCode> {
    match cmd {
        BenchCommand::Stereo(a) if a.sweep.is_some() => sweep::run(a),
        BenchCommand::Stereo(a) => Ok(stereo(a)?.0),
    }
}

/// A scene where a reach ends, for the default cell: the mark's centre within `offset_m`
/// of the needle's axis across it, the tip 0.1–0.6 mm in front of the face (and clear of
/// it where the slanted face comes nearer), the face turned from facing up the needle by
/// up to `slant_rad`, spun at random. Returns the scene, the true target and the true tip
/// (left camera frame).
pub fn contact_scene(
    rig: &StereoRig,
    offset_m: f64,
    slant_rad: f64,
    rng: &mut impl Rng,
) -> (Scene, Vector3<f64>, Vector3<f64>) {
    let he = default_hand_eye();
    let mut scene = Scene::from_flange(*rig, &he.inverse(), &he, 0.0848);
    let Some(needle) = scene.needle else {
        return (scene, Vector3::zeros(), Vector3::zeros());
    };
    let tip = needle.tip_camera_m;
    let axis = needle.axis_camera.normalize();
    // Two directions across the needle.
    let a = axis.cross(&Vector3::x()).normalize();
    let b = axis.cross(&a);
    let r = offset_m * rng.gen_range(0.0..=1.0f64).sqrt();
    let phi = rng.gen_range(0.0..std::f64::consts::TAU);
    let across = (a * phi.cos() + b * phi.sin()) * r;
    // The face's normal: up the needle (toward the flange), tilted about a random axis
    // across it.
    let slant = rng.gen_range(0.0..=slant_rad.max(0.0));
    let tilt_axis = nalgebra::Unit::new_normalize(a * phi.sin() - b * phi.cos());
    let normal = UnitQuaternion::from_axis_angle(&tilt_axis, slant) * axis;
    // The tip in front of the face by the gap, measured along the normal at the tip.
    let gap = rng.gen_range(0.1e-3..0.6e-3);
    let centre_plane = tip - across;
    // Slide the centre along the needle so the tip is `gap` above the plane.
    let height = (tip - centre_plane).dot(&normal);
    let target = centre_plane - axis * ((gap - height) / axis.dot(&normal));
    let to_base = |p: &Vector3<f64>| scene.to_base(p);
    let centre_base = to_base(&target);
    let normal_base = scene.base_from_camera.rotation * normal;
    let look = UnitQuaternion::rotation_between(&Vector3::z(), &normal_base)
        .unwrap_or_else(UnitQuaternion::identity);
    let spin = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.gen_range(0.0..1.5));
    let mut block = TargetBlock::at(centre_base);
    block.base_from_face =
        nalgebra::Isometry3::from_parts(nalgebra::Translation3::from(centre_base), look * spin);
    // The reach bench's mark: a 40 mm face, 8 mm arms, 1 mm lines.
    block.size_m = 0.040;
    block.cross_half_length_m = 0.008;
    block.line_width_m = 0.001;
    scene.blocks.push(block);
    (scene, target, tip)
}

/// The tip calibration of the bench's needle: the needle alone in `frames` views.
fn calibrate_tip(
    measurer: &StereoMeasurer,
    renderer: &Renderer,
    rig: &StereoRig,
    frames: usize,
    seed: u64,
) -> Result<CalibratedTip> {
    let he = default_hand_eye();
    let mut scene = Scene::from_flange(*rig, &he.inverse(), &he, 0.0848);
    let frames: Vec<_> = (0..frames.max(2))
        .map(|k| {
            scene.noise_seed = seed.wrapping_mul(7_919) + k as u64;
            renderer.render(&scene)
        })
        .collect();
    let (mean, per) = measurer
        .measure_tip(&frames)
        .context("the bench's tip calibration")?;
    let n = per.len() as f64;
    let residual = (per
        .iter()
        .map(|p| (p - mean.position_m).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    Ok(measurer.calibrated_tip_from(mean.position_m, Some(residual), Some(per.len())))
}

/// The bench: its exit code (1 when a scene failed) and its JSON report (printed with
/// `--json`, else as text).
fn stereo(args: BenchStereoArgs) -> Result<(ExitCode, serde_json::Value)> {
    if !args.contact && (!args.range_mm.is_finite() || !(20.0..=250.0).contains(&args.range_mm)) {
        bail!("--range-mm {} must be between 20 and 250", args.range_mm);
    }
    let slant_deg = args
        .slant_deg
        .unwrap_or(if args.contact { 40.0 } else { 0.0 });
    if !(slant_deg.is_finite() && (0.0..=70.0).contains(&slant_deg)) {
        bail!("--slant-deg {slant_deg} must be 0..=70");
    }
    if args.contact && !(args.offset_mm.is_finite() && (0.0..=10.0).contains(&args.offset_mm)) {
        bail!("--offset-mm must be 0..=10");
    }
    if let Some(b) = args.blur_px {
        if !(b.is_finite() && (0.0..=10.0).contains(&b)) {
            bail!("--blur-px {b} must be between 0 and 10");
        }
    }
    if args.frames == 0 || args.frames > 1000 || args.scenes == 0 || args.scenes > 10_000 {
        bail!("--frames must be 1..=1000 and --scenes 1..=10000");
    }
    if !args.residual_speed_mm_s.is_finite() || !(0.0..=1000.0).contains(&args.residual_speed_mm_s)
    {
        bail!(
            "--residual-speed-mm-s {} must be between 0 and 1000",
            args.residual_speed_mm_s
        );
    }
    let tag = match args.target.as_str() {
        "cross" => false,
        "tag" => true,
        other => bail!("--target {other:?} must be \"cross\" or \"tag\""),
    };
    if tag && !(args.tag_size_mm.is_finite() && (4.0..=40.0).contains(&args.tag_size_mm)) {
        bail!(
            "--tag-size-mm {} must be between 4 and 40",
            args.tag_size_mm
        );
    }
    if !(args.face_slant_deg.is_finite() && (0.0..=85.0).contains(&args.face_slant_deg)) {
        bail!(
            "--face-slant-deg {} must be between 0 and 85",
            args.face_slant_deg
        );
    }
    if tag && args.contact {
        bail!("--contact is for the cross target only");
    }
    let spec = CameraSpec::from_settings(Some(&args.camera), &args.camera_set)
        .map_err(|e| anyhow::anyhow!("--camera/--camera-set: {e}"))?;
    let mut photometry = spec
        .photometry()
        .map_err(|e| anyhow::anyhow!("--camera/--camera-set: {e}"))?;
    photometry.seed = spec.seed.or(args.camera_seed).unwrap_or(args.seed);
    let rig = StereoRig::zed_mini_hd720();
    let renderer = Renderer::new(&rig);
    let mut config = MeasureConfig::default();
    let family = TagFamily::AprilTag36h11;
    if tag {
        // The one tag in view, whichever id: the bench checks the id it reports.
        config.target = TargetKind::Tag(TagTarget::centre(family, None, args.tag_size_mm * 1e-3));
    }
    if let Some(b) = args.bias_px {
        if !(b.is_finite() && (0.0..=5.0).contains(&b)) {
            bail!("--bias-px {b} must be between 0 and 5");
        }
        config.detector_bias_px = b;
    }
    if let Some(b) = args.needle_bias_px {
        if !(b.is_finite() && (0.0..=5.0).contains(&b)) {
            bail!("--needle-bias-px {b} must be between 0 and 5");
        }
        config.needle_bias_px = b;
    }
    if let Some(b) = args.tag_bias_px {
        if !(b.is_finite() && (0.0..=5.0).contains(&b)) {
            bail!("--tag-bias-px {b} must be between 0 and 5");
        }
        config.tag_bias_px = b;
    }
    let (measurer, calibration) = match &args.calib {
        None => (
            StereoMeasurer::new(&rig, config).context("rectifying the mock rig")?,
            "true mock rig".to_string(),
        ),
        Some(path) => {
            let file = hp_stereo::CalibrationFile::load(path)
                .with_context(|| format!("reading {}", path.display()))?;
            (
                StereoMeasurer::from_calibration(&file, config)
                    .with_context(|| format!("using {}", path.display()))?,
                path.display().to_string(),
            )
        }
    };
    let measurer = if args.contact && measurer.calibrated_tip().is_none() {
        // As the reach bench's calibration: 8 views of the needle.
        let tip = calibrate_tip(&measurer, &renderer, &rig, 8, args.seed)?;
        measurer
            .with_calibrated_tip(tip)
            .context("the bench's calibrated tip")?
    } else {
        measurer
    };
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut errors = Vec::new();
    let (mut cov_delta, mut cov_target, mut cov_tip) = (
        Coverage::default(),
        Coverage::default(),
        Coverage::default(),
    );
    let (mut cov_live, mut cov_calibrated) = (Coverage::default(), Coverage::default());
    let mut worst: Vec<(f64, String)> = Vec::new();
    let (mut target_sq_mm2, mut tip_sq_mm2) = (0.0, 0.0);
    let mut times = Vec::new();
    let mut render_times = Vec::new();
    let mut failures = Vec::new();
    let (mut attempted, mut found_target, mut found_tip) = (0usize, 0usize, 0usize);
    let (mut false_tags, mut wrong_ids, mut normal_errors_deg) = (0usize, 0usize, Vec::new());
    // Frames whose tag the detector decoded in both eyes (whatever became of the tip).
    let mut tag_seen = 0usize;
    let tag_cfg = TagDetectorConfig::default();
    let mut false_detections = Vec::new();
    for k in 0..args.scenes {
        let (mut scene, true_target, true_tip) = if args.contact {
            contact_scene(
                &rig,
                args.offset_mm * 1e-3,
                slant_deg.to_radians(),
                &mut rng,
            )
        } else {
            let (mut scene, truth) = reach_scene(&rig, args.range_mm * 1e-3, &mut rng);
            if slant_deg > 0.0 {
                slant_faces(&mut scene, slant_deg.to_radians(), &mut rng);
            }
            let tip = scene.needle.map_or(Vector3::zeros(), |n| n.tip_camera_m);
            (scene, tip + truth, tip)
        };
        if args.no_needle {
            scene.needle = None;
        }
        let mut true_id = None;
        if let Some(block) = scene.blocks.first_mut() {
            if !args.contact && args.face_slant_deg > 0.0 {
                let phi = rng.gen_range(0.0..std::f64::consts::TAU);
                let axis = nalgebra::Unit::new_normalize(Vector3::new(phi.cos(), phi.sin(), 0.0));
                let r = block.base_from_face.rotation
                    * UnitQuaternion::from_axis_angle(&axis, args.face_slant_deg.to_radians());
                block.base_from_face.rotation = r;
            }
            if tag {
                let id = rng.gen_range(0..family.codes());
                block.size_m = 1.5 * args.tag_size_mm * 1e-3;
                block.tag = Some(
                    TagMark::new(family, id, args.tag_size_mm * 1e-3).context("the bench's tag")?,
                );
                true_id = Some(id);
            }
        }
        let true_normal = scene.blocks.first().map(|b| {
            scene.base_from_camera.inverse().rotation * (b.base_from_face.rotation * Vector3::z())
        });
        if args.no_target {
            scene.blocks.clear();
        }
        if let Some(b) = args.blur_px {
            scene.optics.min_blur_px = b;
        }
        let truth = true_target - true_tip;
        scene.photometry = photometry.clone();
        if let (Some(blur), true) = (&photometry.motion, args.residual_speed_mm_s > 0.0) {
            // The camera drifts along a random direction over the exposure ending now.
            let dir = nalgebra::Vector3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            )
            .try_normalize(1e-9)
            .unwrap_or_else(nalgebra::Vector3::x);
            let v = dir * args.residual_speed_mm_s * 1e-3;
            let n = blur.subframes.max(1);
            scene.exposure_path = (0..n)
                .map(|j| {
                    let tau = blur.exposure_s * ((n - j) as f64 - 0.5) / n as f64;
                    nalgebra::Isometry3::translation(-v.x * tau, -v.y * tau, -v.z * tau)
                        * scene.base_from_camera
                })
                .collect();
        }
        let mut dets = Vec::with_capacity(args.frames);
        let mut failed = None;
        for f in 0..args.frames {
            scene.noise_seed = args.seed.wrapping_mul(1_000_003) + (k * 1000 + f) as u64;
            let t = Instant::now();
            let frame = renderer.render(&scene);
            render_times.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let det = measurer.detect(&frame).and_then(|d| {
                let target = measurer.triangulate(Feature::Target, &d.target)?;
                if let Some(tip) = &d.tip {
                    measurer.triangulate(Feature::Tip, tip)?;
                }
                Ok((d, target.position_m))
            });
            times.push(t.elapsed().as_secs_f64() * 1e3);
            attempted += 1;
            if tag || args.false_tags {
                let mut seen_eyes = 0;
                // Every tag the detector reports in either eye that is not the one in view.
                for eye in [&frame.left, &frame.right] {
                    let view = hp_stereo::image::GrayView::new(
                        frame.width as usize,
                        frame.height as usize,
                        eye,
                    )
                    .context("a rendered frame")?;
                    let found = detect_tags(&view, family, &tag_cfg)?;
                    false_tags += found.iter().filter(|d| Some(d.id) != true_id).count();
                    seen_eyes += usize::from(
                        true_id.is_some() && found.iter().any(|d| Some(d.id) == true_id),
                    );
                }
                tag_seen += usize::from(seen_eyes == 2);
            }
            match det {
                Ok((_, seen)) if args.no_target => {
                    false_detections.push(format!(
                        "scene {k} frame {f}: a target at {:.1} mm with none in view",
                        seen.norm() * 1e3
                    ));
                }
                Ok((_, seen)) if (seen - true_target).norm() * 1e3 > WRONG_MARK_MM => {
                    false_detections.push(format!(
                        "scene {k} frame {f}: the target {:.2} mm from the true one",
                        (seen - true_target).norm() * 1e3
                    ));
                    failed.get_or_insert("the wrong mark".to_string());
                }
                // Nothing to see, nothing seen: what a frame without a target should give.
                Err(_) if args.no_target => {}
                Ok((d, _)) => {
                    found_target += 1;
                    found_tip += usize::from(d.tip.is_some());
                    dets.push(d);
                }
                Err(e) => {
                    // Every frame still counts toward the detection rate.
                    failed.get_or_insert(e.to_string());
                }
            }
        }
        if let Some(e) = failed {
            failures.push(format!("scene {k}: {e}"));
            continue;
        }
        if args.no_target {
            continue;
        }
        match measurer.measure_detections(&dets) {
            Ok(m) => {
                if tag && m.tag_id != true_id {
                    wrong_ids += 1;
                }
                if let (Some(n), Some(t)) = (m.target_normal, true_normal) {
                    normal_errors_deg.push(n.dot(&t).clamp(-1.0, 1.0).acos().to_degrees());
                }
                let e = m.delta_camera_m - truth;
                target_sq_mm2 += (m.target.position_m - true_target).norm_squared() * 1e6;
                tip_sq_mm2 += (m.tip.position_m - true_tip).norm_squared() * 1e6;
                errors.push(e.norm() * 1e3);
                let d2 = cov_delta.add(&e, &m.delta_cov_camera_m2);
                cov_target.add(&(m.target.position_m - true_target), &m.target.cov_m2);
                cov_tip.add(&(m.tip.position_m - true_tip), &m.tip.cov_m2);
                match m.tip_source {
                    TipSource::Live => cov_live.add(&e, &m.delta_cov_camera_m2),
                    TipSource::Calibrated => cov_calibrated.add(&e, &m.delta_cov_camera_m2),
                };
                let d2 = d2.unwrap_or(f64::INFINITY);
                if d2 >= 14.16 {
                    worst.push((
                        d2,
                        format!(
                            "scene {k}: d² {d2:.1}, error {:.4} mm, σ {:.4} mm, tip {}, \
                             target off {:.4} mm (σ {:.4}), tip off {:.4} mm (σ {:.4})",
                            e.norm() * 1e3,
                            m.sigma_m() * 1e3,
                            m.tip_source,
                            (m.target.position_m - true_target).norm() * 1e3,
                            m.target.cov_m2.trace().sqrt() * 1e3,
                            (m.tip.position_m - true_tip).norm() * 1e3,
                            m.tip.cov_m2.trace().sqrt() * 1e3,
                        ),
                    ));
                }
            }
            Err(e) => failures.push(format!("scene {k}: {e}")),
        }
    }
    times.sort_by(f64::total_cmp);
    // No measurement has no error figure (NaN prints as "NaN" and is null in JSON), not 0.
    let (rms, max) = if errors.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        (
            (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt(),
            errors.iter().copied().fold(0.0, f64::max),
        )
    };
    let (p50, p99) = (percentile(&times, 0.5), percentile(&times, 0.99));
    render_times.sort_by(f64::total_cmp);
    let render_p50 = percentile(&render_times, 0.5);
    let rate = |n: usize| n as f64 / attempted.max(1) as f64;
    let (target_rate, tip_rate) = (rate(found_target), rate(found_tip));
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    let outside: Vec<&String> = worst.iter().map(|w| &w.1).take(10).collect();
    let coverage = json!({
        "delta": cov_delta.report(), "target": cov_target.report(), "tip": cov_tip.report(),
        "live_tip": cov_live.report(), "calibrated_tip": cov_calibrated.report(),
    });
    let normal_rms_deg = (normal_errors_deg.iter().map(|e| e * e).sum::<f64>()
        / normal_errors_deg.len().max(1) as f64)
        .sqrt();
    let normal_max_deg = normal_errors_deg.iter().copied().fold(f64::NAN, f64::max);
    let report = json!({
        "target": args.target, "face_slant_deg": args.face_slant_deg,
        "tag_size_mm": if tag { Some(args.tag_size_mm) } else { None },
        "false_tag_detections": if tag || args.false_tags { Some(false_tags) } else { None },
        "wrong_tag_ids": if tag { Some(wrong_ids) } else { None },
        "tag_detection_rate": if tag { Some(rate(tag_seen)) } else { None },
        "normal_rms_error_deg": if tag { Some(normal_rms_deg) } else { None },
        "normal_max_error_deg": if tag { Some(normal_max_deg) } else { None },
        "rms_error_mm": rms, "max_error_mm": max,
        "p50_frame_ms": p50, "p99_frame_ms": p99, "p50_render_ms": render_p50,
        "range_mm": args.range_mm, "frames": args.frames, "scenes": args.scenes,
        "measured": errors.len(), "failures": failures,
        "resolution": "HD720", "calibration": calibration,
        "contact": args.contact, "coverage": coverage,
        "target_rms_error_mm": (target_sq_mm2 / errors.len().max(1) as f64).sqrt(),
        "tip_rms_error_mm": (tip_sq_mm2 / errors.len().max(1) as f64).sqrt(),
        "outside_3_sigma": outside,
        "camera": args.camera, "camera_set": args.camera_set,
        "residual_speed_mm_s": args.residual_speed_mm_s,
        "frames_attempted": attempted,
        "target_detection_rate": target_rate, "tip_detection_rate": tip_rate,
        "slant_deg": slant_deg, "blur_px": args.blur_px, "no_target": args.no_target,
        "false_detections": false_detections.len(),
        "false_detection_examples": false_detections.iter().take(10).collect::<Vec<_>>(),
    });
    if args.quiet {
    } else if args.json {
        println!("{report}");
    } else {
        println!(
            "stereo bench, HD720, range {} mm, {} scenes x {} frames, calibration: {calibration}, camera: {}{}",
            args.range_mm,
            args.scenes,
            args.frames,
            args.camera,
            if args.camera_set.is_empty() {
                String::new()
            } else {
                format!(" + {}", args.camera_set.join(", "))
            }
        );
        println!(
            "  target: {}, face slant {} deg",
            args.target, args.face_slant_deg
        );
        if tag || args.false_tags {
            println!(
                "  false tag detections: {false_tags} in {attempted} frame pairs; measurements naming a wrong id: {wrong_ids}"
            );
        }
        if tag {
            println!(
                "  tag decoded in both eyes in {:.1} % of {attempted} frames",
                rate(tag_seen) * 100.0
            );
            println!(
                "  face normal error: RMS {normal_rms_deg:.3} deg, max {normal_max_deg:.3} deg over {} measurements",
                normal_errors_deg.len()
            );
        }
        println!(
            "  detected: target in {:.1} % and tip in {:.1} % of {attempted} frames",
            target_rate * 100.0,
            tip_rate * 100.0
        );
        println!(
            "  target-tip error: RMS {rms:.4} mm, max {max:.4} mm over {} measurements",
            errors.len()
        );
        let c = cov_delta.report();
        println!(
            "  within 1/2/3 σ (goal 68.27/95.45/99.73 %): {:.2} / {:.2} / {:.2} %, worst d² {:.1}",
            c.within_1_sigma * 100.0,
            c.within_2_sigma * 100.0,
            c.within_3_sigma * 100.0,
            c.worst_d2
        );
        for (name, c) in [("target", &cov_target), ("tip", &cov_tip)] {
            let c = c.report();
            println!(
                "    {name} alone: {:.2} / {:.2} / {:.2} %",
                c.within_1_sigma * 100.0,
                c.within_2_sigma * 100.0,
                c.within_3_sigma * 100.0
            );
        }
        for o in &outside {
            println!("  outside 3 σ: {o}");
        }
        println!("  processing per frame pair: p50 {p50:.2} ms, p99 {p99:.2} ms");
        println!("  mock rendering per frame pair: p50 {render_p50:.2} ms");
        println!(
            "  false detections: {} of {attempted} frames{}",
            false_detections.len(),
            if args.no_target {
                " (no target in view)"
            } else {
                ""
            }
        );
        for f in false_detections.iter().take(10) {
            println!("  false: {f}");
        }
        for f in &failures {
            println!("  failed: {f}");
        }
    }
    let code = if failures.is_empty() && false_detections.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    };
    Ok((code, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bench as its flags default, one tiny scene, JSON out.
    fn defaults() -> BenchStereoArgs {
        BenchStereoArgs {
            range_mm: 100.0,
            frames: 2,
            scenes: 1,
            seed: 2,
            calib: None,
            contact: false,
            offset_mm: 1.5,
            slant_deg: None,
            bias_px: None,
            needle_bias_px: None,
            tag_bias_px: None,
            no_needle: false,
            json: true,
            camera: "off".into(),
            camera_set: Vec::new(),
            camera_seed: None,
            residual_speed_mm_s: 0.0,
            target: "cross".into(),
            tag_size_mm: 20.0,
            face_slant_deg: 0.0,
            false_tags: false,
            blur_px: None,
            no_target: false,
            sweep: None,
            plot: None,
            quiet: true,
        }
    }

    #[test]
    fn bench_refuses_bad_ranges_and_runs_a_tiny_case() {
        let args = |range_mm| BenchStereoArgs {
            range_mm,
            ..defaults()
        };
        assert!(stereo(args(f64::NAN)).is_err());
        assert!(stereo(args(5.0)).is_err());
        assert_eq!(stereo(args(100.0)).unwrap().0, ExitCode::SUCCESS);
    }

    fn coverage_args(contact: bool) -> BenchStereoArgs {
        BenchStereoArgs {
            range_mm: 100.0,
            frames: 3,
            scenes: 24,
            seed: 5,
            calib: None,
            contact,
            offset_mm: 1.5,
            bias_px: None,
            needle_bias_px: None,
            no_needle: false,
            ..defaults()
        }
    }

    fn within_3_sigma(report: &serde_json::Value, what: &str) -> f64 {
        report["coverage"][what]["within_3_sigma"]
            .as_f64()
            .unwrap_or(f64::NAN)
    }

    /// The covariance holds the true error at 100 mm (the live tip) and at contact (the
    /// mark beside the needle): without the detector's bias the live tip was inside its
    /// 3 σ in 58 % of scenes, and without the needle's the mark near contact in 11 %.
    #[test]
    fn the_covariance_holds_the_true_error_far_and_at_contact() {
        let (_, far) = stereo(coverage_args(false)).unwrap();
        assert!(far["measured"].as_u64().unwrap() >= 20, "{far}");
        assert!(within_3_sigma(&far, "delta") >= 0.95, "{far}");
        assert!(within_3_sigma(&far, "tip") >= 0.95, "{far}");
        let (_, contact) = stereo(coverage_args(true)).unwrap();
        assert!(contact["measured"].as_u64().unwrap() >= 20, "{contact}");
        assert!(within_3_sigma(&contact, "delta") >= 0.95, "{contact}");
        assert!(within_3_sigma(&contact, "target") >= 0.95, "{contact}");
        // And the bias terms are what does it: without them the mark near the needle is
        // far outside its own ellipsoid.
        let mut bare = coverage_args(true);
        bare.bias_px = Some(0.0);
        bare.needle_bias_px = Some(0.0);
        let (_, bare) = stereo(bare).unwrap();
        assert!(within_3_sigma(&bare, "target") < 0.5, "{bare}");
    }

    /// A tag target at 100 mm, slanted 30°: found in every frame, the right id, no other
    /// tag, the error inside its σ, the normal within a degree.
    #[test]
    fn the_tag_bench_finds_the_right_tag_and_holds_its_error_in_its_sigma() {
        let (code, r) = stereo(BenchStereoArgs {
            frames: 3,
            scenes: 6,
            seed: 3,
            target: "tag".into(),
            face_slant_deg: 30.0,
            ..defaults()
        })
        .unwrap();
        assert_eq!(code, ExitCode::SUCCESS, "{r}");
        assert_eq!(r["tag_detection_rate"].as_f64(), Some(1.0), "{r}");
        assert_eq!(r["false_tag_detections"].as_u64(), Some(0), "{r}");
        assert_eq!(r["wrong_tag_ids"].as_u64(), Some(0), "{r}");
        assert!(within_3_sigma(&r, "target") >= 0.99, "{r}");
        assert!(r["target_rms_error_mm"].as_f64().unwrap() < 0.02, "{r}");
        assert!(r["normal_max_error_deg"].as_f64().unwrap() < 1.0, "{r}");
        let e = stereo(BenchStereoArgs {
            target: "circle".into(),
            ..defaults()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("--target"), "{e}");
    }

    #[test]
    fn bench_refuses_bad_camera_settings_and_runs_a_realistic_case() {
        let args = |camera: &str, set: &[&str]| BenchStereoArgs {
            range_mm: 100.0,
            frames: 1,
            scenes: 1,
            seed: 2,
            calib: None,
            camera: camera.into(),
            camera_set: set.iter().map(|s| s.to_string()).collect(),
            residual_speed_mm_s: 20.0,
            ..defaults()
        };
        let e = stereo(args("glossy", &[])).unwrap_err().to_string();
        assert!(e.contains("camera.preset"), "{e}");
        let e = stereo(args("off", &["gain=0"])).unwrap_err().to_string();
        assert!(e.contains("camera.gain"), "{e}");
        // Runs to the end (a failed detection is a report, not an error).
        assert!(stereo(args("realistic", &["read_noise_e=3"])).is_ok());
    }
}
