//! Stereo mode: the camera closes the loop.
//!
//! Each measurement grabs a few still frames (after discarding the stale ones the camera
//! queued during the motion), finds the target cross mark near where the requested target
//! should appear and the needle tip, and triangulates target − tip in the left camera frame.
//! The vector is rotated into the base frame through the flange pose and the hand-eye
//! transform of the calibration file.
//!
//! The flange pose is the forward kinematics of `actual_q` (the joint positions the reach
//! loop measured at the same still stand) with the model kinematics, not RTDE's
//! `actual_TCP_pose`: only its rotation enters a difference vector, the rotation error of the
//! model is a fraction of a degree whose effect shrinks with |Δp| as the loop converges, and
//! `actual_TCP_pose` would carry whatever TCP offset (rotation included) the pendant sets.

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use hp_arm::{Arm, Isometry3, Joints, Vector3};
use hp_stereo::{
    CalibrationFile, FrameSource, ImageSize, MeasureConfig, MockCameraSource, StereoError,
    StereoFrame, StereoMeasurer, UvcStereoSource, ZedResolution,
};

use crate::config::{CameraConfig, CameraSource};
use crate::robot::{BoxFut, Measure, Measurement, Mode};
use crate::DaemonError;

/// The camera link: connected at first use and again after a transport error, one grab at a
/// time. It serves the stereo measurement and, without any calibration, the frames
/// `hpctl calib` records.
pub struct Camera {
    link: Mutex<Link>,
    config: CameraConfig,
}

struct Link {
    source: Option<Box<dyn FrameSource>>,
    size: (u32, u32),
}

impl std::fmt::Debug for Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Camera")
            .field("source", &self.config.source)
            .finish_non_exhaustive()
    }
}

/// The eye size assumed before a calibration says otherwise (HD720, the ZED Mini's mode
/// for calibration and reaching).
pub const DEFAULT_EYE_SIZE: (u32, u32) = (1280, 720);

/// Widest and tallest eye a V4L2 camera is opened at (px): beyond any UVC stereo camera, so
/// that a corrupt calibration cannot ask a driver for a gigapixel frame.
pub const MAX_EYE_PX: u32 = 8192;

/// How a side-by-side V4L2 camera is opened: two eyes of `eye` and a frame rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UvcMode {
    /// One eye's size (px); the frame is twice as wide.
    pub eye: ImageSize,
    /// The frame rate asked for (Hz); `None`: the device's default.
    pub fps: Option<f64>,
    /// The ZED mode of that size, if it is one (its frame rates are known).
    pub zed: Option<ZedResolution>,
}

/// The V4L2 mode for eyes of `eye_size` (from the calibration) and the configured frame
/// rate: a ZED mode's size takes that mode's rates (its default when none is configured),
/// any other size is a side-by-side camera of its own, at the configured rate or the
/// device's default.
pub fn uvc_mode(eye_size: (u32, u32), fps: Option<f64>) -> Result<UvcMode, CameraError> {
    let (width, height) = eye_size;
    if width == 0 || height == 0 || width > MAX_EYE_PX || height > MAX_EYE_PX {
        return Err(CameraError::EyeSize { width, height });
    }
    let eye = ImageSize { width, height };
    let zed = ZedResolution::from_side_by_side(2 * width, height);
    let fps = match (zed, fps) {
        (Some(mode), Some(f)) if !mode.frame_rates().contains(&f) => {
            return Err(CameraError::FrameRate {
                mode: mode.name(),
                fps: f,
                rates: mode.frame_rates().to_vec(),
            })
        }
        (Some(mode), None) => mode.frame_rates().first().copied(),
        (_, f) => f,
    };
    Ok(UvcMode { eye, fps, zed })
}

impl Camera {
    /// A link to the configured source; `eye_size` picks the V4L2 mode (the mock's frames
    /// carry their own size).
    pub fn new(config: &CameraConfig, eye_size: (u32, u32)) -> Self {
        Camera {
            link: Mutex::new(Link {
                source: None,
                size: eye_size,
            }),
            config: config.clone(),
        }
    }

    /// The configuration (frames per measurement, frames discarded).
    pub fn config(&self) -> &CameraConfig {
        &self.config
    }

    /// The eye size the camera is opened at (the calibration's, else [`DEFAULT_EYE_SIZE`]).
    pub fn eye_size(&self) -> Result<(u32, u32), DaemonError> {
        self.link
            .lock()
            .map(|l| l.size)
            .map_err(|_| DaemonError::Internal("the camera lock is poisoned".into()))
    }

    fn connect(&self, size: (u32, u32)) -> Result<Box<dyn FrameSource>, DaemonError> {
        let timeout = Duration::from_secs_f64(self.config.timeout_s);
        match &self.config.source {
            None => Err(CameraError::NotConfigured.into()),
            Some(CameraSource::Mock(addr)) => {
                let bad = |reason: String| CameraError::Address {
                    address: addr.clone(),
                    reason,
                };
                let addr = std::net::ToSocketAddrs::to_socket_addrs(addr.as_str())
                    .map_err(|e| bad(e.to_string()))?
                    .next()
                    .ok_or_else(|| bad("resolves to nothing".into()))?;
                Ok(Box::new(
                    MockCameraSource::connect(addr, timeout).map_err(camera_error)?,
                ))
            }
            Some(CameraSource::V4l2(device)) => {
                let mode = uvc_mode(size, self.config.fps)?;
                tracing::debug!(?mode, device, "opening the V4L2 camera");
                Ok(Box::new(
                    UvcStereoSource::open_side_by_side(*device, mode.eye, mode.fps)
                        .map_err(camera_error)?,
                ))
            }
        }
    }

    /// Drops `discard` frames (the ones queued during a motion), then returns `n`. Blocks:
    /// call it from a blocking task.
    pub fn grab(&self, discard: usize, n: usize) -> Result<Vec<StereoFrame>, DaemonError> {
        let mut link = self
            .link
            .lock()
            .map_err(|_| DaemonError::Internal("the camera lock is poisoned".into()))?;
        let grab_all = |source: &mut Box<dyn FrameSource>| -> Result<Vec<_>, StereoError> {
            (0..discard + n).map(|_| source.grab()).collect()
        };
        let kept = link.source.take();
        let reused = kept.is_some();
        let mut source = match kept {
            Some(s) => s,
            None => self.connect(link.size)?,
        };
        let mut grabbed = grab_all(&mut source);
        if let (Err(e), true) = (&grabbed, reused) {
            // A link kept from an earlier grab may have gone stale meanwhile (a frame
            // server closes idle connections): one fresh connection before failing.
            tracing::debug!("camera link went stale ({e}); reconnecting once");
            source = self.connect(link.size)?;
            grabbed = grab_all(&mut source);
        }
        // A broken link is dropped here and reconnected at the next grab.
        let mut frames = grabbed.map_err(camera_error)?;
        link.source = Some(source);
        Ok(frames.split_off(discard.min(frames.len())))
    }
}

/// The stereo measurement of hpd: a camera, its calibration and the model kinematics.
pub struct StereoMeasure {
    camera: Arc<Camera>,
    measurer: Arc<Mutex<StereoMeasurer>>,
    flange_from_camera: Isometry3<f64>,
    arm: Arm,
    hint_radius_m: f64,
    /// What the camera saw in the last measurement, until a recording takes it.
    evidence: Arc<Mutex<Option<crate::record::CameraEvidence>>>,
}

impl std::fmt::Debug for StereoMeasure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StereoMeasure").finish_non_exhaustive()
    }
}

fn camera_error(e: StereoError) -> DaemonError {
    DaemonError::Camera(CameraError::Stereo(Arc::new(e)))
}

/// Why the camera gave no measurement or frame.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// No camera in hpd.toml.
    #[error("no camera is configured (camera.address or camera.device)")]
    NotConfigured,
    /// The camera address does not resolve.
    #[error("camera address {address}: {reason}")]
    Address {
        /// As configured.
        address: String,
        /// What the resolver said.
        reason: String,
    },
    /// The calibration's image size cannot be a camera's.
    #[error(
        "the calibration is for {width}x{height} per eye, which no camera gives (each side \
         1 to 8192 px): check camera.calibration, or calibrate again with `hpctl calib stereo`"
    )]
    EyeSize {
        /// Width of one eye (px).
        width: u32,
        /// Height (px).
        height: u32,
    },
    /// A frame rate the ZED does not offer in the calibration's mode.
    #[error(
        "camera.fps = {fps}: a ZED at {mode} runs at {rates:?} Hz; set one of them, or \
         leave camera.fps out for the mode's default"
    )]
    FrameRate {
        /// The ZED mode of the calibration's size.
        mode: &'static str,
        /// As configured (Hz).
        fps: f64,
        /// The mode's rates (Hz).
        rates: Vec<f64>,
    },
    /// The frame source or the measurement failed (mark not seen, ambiguous, link down …).
    #[error("{0}")]
    Stereo(#[source] Arc<StereoError>),
    /// The source returned no frame.
    #[error("the camera returned no frame")]
    NoFrame,
    /// A frame whose pixel count does not match its size.
    #[error("frame {sequence} has {left} + {right} bytes for two {width}x{height} eyes")]
    BadFrame {
        /// The source's frame counter.
        sequence: u64,
        /// Bytes of the left eye.
        left: usize,
        /// Bytes of the right eye.
        right: usize,
        /// Width of one eye (px).
        width: u32,
        /// Height (px).
        height: u32,
    },
}

/// Reads the calibration file of `camera.calibration`; a file that cannot be read is a
/// config error naming the key.
pub fn load_calibration(calibration: &Path) -> Result<CalibrationFile, DaemonError> {
    CalibrationFile::load(calibration).map_err(|e| DaemonError::Config {
        key: "camera.calibration".into(),
        value: calibration.display().to_string(),
        reason: e.to_string(),
    })
}

/// The eye size of a calibration's stereo section, if it has one (for [`Camera::new`]).
pub fn calibrated_eye_size(file: &CalibrationFile) -> Option<(u32, u32)> {
    file.stereo
        .as_ref()
        .map(|s| (s.rig.size.width, s.rig.size.height))
}

/// The needle tip in the flange frame by a calibration: the pivot calibration when it has
/// one, else the tip triangulated in the camera frame carried through the hand-eye.
/// hpd's model kinematics carry this tool, not a nominal needle.
pub fn calibrated_tip_in_flange(file: &CalibrationFile) -> Option<Vector3<f64>> {
    let tip = file.tip.as_ref()?;
    if let Some(p) = tip.in_flange_m {
        return Some(Vector3::from(p));
    }
    let in_camera = Vector3::from(tip.in_camera_m?);
    let x = file.flange_from_camera()?;
    Some(x.transform_point(&in_camera.into()).coords)
}

/// The measurer hpd uses with the calibration read from `calibration`: its stereo section
/// and its calibrated tip, the default settings. One place, so that a snapshot detects as
/// a reach does.
pub fn stereo_measurer(
    file: &CalibrationFile,
    calibration: &Path,
) -> Result<StereoMeasurer, DaemonError> {
    let bad = |reason: String| DaemonError::Config {
        key: "camera.calibration".into(),
        value: calibration.display().to_string(),
        reason,
    };
    if file.stereo.is_none() {
        return Err(bad(
            "has no stereo section: run `hpctl calib stereo` on it first".into(),
        ));
    }
    StereoMeasurer::from_calibration(file, MeasureConfig::default()).map_err(|e| bad(e.to_string()))
}

impl StereoMeasure {
    /// Loads the calibration (it needs a stereo and a hand-eye section) for frames of
    /// `camera`.
    pub fn new(camera: Arc<Camera>, calibration: &Path, arm: Arm) -> Result<Self, DaemonError> {
        let file = load_calibration(calibration)?;
        StereoMeasure::from_file(camera, &file, calibration, arm)
    }

    /// [`StereoMeasure::new`] on a calibration already read from `calibration`.
    pub fn from_file(
        camera: Arc<Camera>,
        file: &CalibrationFile,
        calibration: &Path,
        arm: Arm,
    ) -> Result<Self, DaemonError> {
        let bad = |reason: &str| DaemonError::Config {
            key: "camera.calibration".into(),
            value: calibration.display().to_string(),
            reason: reason.into(),
        };
        let flange_from_camera = file
            .flange_from_camera()
            .ok_or_else(|| bad("has no hand-eye section: run `hpctl calib handeye` on it first"))?;
        if file.stereo.is_none() {
            return Err(bad(
                "has no stereo section: run `hpctl calib stereo` on it first",
            ));
        }
        let measurer = stereo_measurer(file, calibration)?;
        let hint_radius_m = camera.config.search_radius_m;
        Ok(StereoMeasure {
            camera,
            measurer: Arc::new(Mutex::new(measurer)),
            flange_from_camera,
            arm,
            hint_radius_m,
            evidence: Arc::new(Mutex::new(None)),
        })
    }

    /// The hand-eye transform of the calibration: the camera's place on the flange.
    pub fn flange_from_camera(&self) -> Isometry3<f64> {
        self.flange_from_camera
    }

    /// Where the requested target should appear in the left camera frame with the arm at
    /// `q` (model kinematics and hand-eye): the centre of the detector's search.
    pub fn expected_in_camera(&self, target: &Vector3<f64>, q: &Joints) -> Vector3<f64> {
        let base_from_camera = self.arm.flange_pose(q) * self.flange_from_camera;
        base_from_camera
            .inverse_transform_point(&(*target).into())
            .coords
    }
}

impl Measure for StereoMeasure {
    fn mode(&self) -> Mode {
        Mode::Stereo
    }

    fn take_evidence(&self) -> Option<crate::record::CameraEvidence> {
        self.evidence.lock().ok().and_then(|mut e| e.take())
    }

    fn relative(
        &self,
        target_estimate: &Vector3<f64>,
        q: &Joints,
    ) -> BoxFut<'_, Result<Measurement, DaemonError>> {
        let hint = (
            self.expected_in_camera(target_estimate, q),
            self.hint_radius_m,
        );
        let base_from_flange = self.arm.flange_pose(q);
        let camera = Arc::clone(&self.camera);
        let measurer = Arc::clone(&self.measurer);
        let flange_from_camera = self.flange_from_camera;
        let evidence = Arc::clone(&self.evidence);
        Box::pin(async move {
            let m = tokio::task::spawn_blocking(move || {
                let config = camera.config();
                let frames = camera.grab(config.discard, config.frames)?;
                let measurer = measurer
                    .lock()
                    .map_err(|_| DaemonError::Internal("the measurer lock is poisoned".into()))?;
                let measured = measurer.measure_near(&frames, hint);
                keep_evidence(&evidence, frames, &measurer, &measured);
                let m = measured.map_err(camera_error)?;
                let sigma = measurer.config().hand_eye_sigma_rad;
                Ok::<_, DaemonError>(m.in_base(&base_from_flange, &flange_from_camera, sigma))
            })
            .await
            .map_err(|e| DaemonError::Internal(format!("camera task: {e}")))??;
            tracing::debug!(
                dp_mm = ?(m.delta_m * 1e3).as_slice(),
                sigma_mm = m.sigma_m() * 1e3,
                "stereo measurement"
            );
            Ok(Measurement {
                dp: m.delta_m,
                cov_m2: Some(m.cov_m2),
            })
        })
    }
}

/// Keeps the first frame pair of a measurement and where the mark and the tip measured lie
/// in its raw images (the triangulated points projected back), for a recording to take.
/// The pixels are moved, not copied: the measurement is done with them.
fn keep_evidence(
    slot: &Mutex<Option<crate::record::CameraEvidence>>,
    frames: Vec<StereoFrame>,
    measurer: &StereoMeasurer,
    measured: &Result<hp_stereo::Measurement, StereoError>,
) {
    let Some(frame) = frames.into_iter().next() else {
        return;
    };
    let rig = measurer.rectifier().rig();
    let px = |p: &Vector3<f64>| rig.project_both(p).map(|(l, r)| [[l.x, l.y], [r.x, r.y]]);
    let (target_px, tip_px, error) = match measured {
        Ok(m) => (px(&m.target.position_m), px(&m.tip.position_m), None),
        Err(e) => (None, None, Some(e.to_string())),
    };
    let evidence = crate::record::CameraEvidence {
        width: frame.width,
        height: frame.height,
        left: frame.left,
        right: frame.right,
        timestamp_ns: frame.timestamp_ns,
        target_px,
        tip_px,
        error,
    };
    if let Ok(mut s) = slot.lock() {
        *s = Some(evidence);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hp_mock_robot::camera::{default_hand_eye, Scene, TargetBlock};
    use hp_stereo::{HandEyeSection, RigidTransform, StereoRig, StereoSection};

    /// Needle down (q2 + q3 + q4 = −270°, q5 = 90°): the camera looks at the block tops.
    const Q_DEG: [f64; 6] = [-35.0, -125.0, -55.0, -90.0, 90.0, 135.0];

    /// A calibration file with the mock camera's true rig and hand-eye.
    fn calibration(dir: &Path) -> std::path::PathBuf {
        let he = default_hand_eye();
        let file = CalibrationFile {
            stereo: Some(StereoSection {
                rig: StereoRig::zed_mini_hd720(),
                rms_px: 0.0,
                views: 0,
                source: "true rig of the mock".into(),
            }),
            hand_eye: Some(HandEyeSection {
                flange_from_camera: RigidTransform::from_isometry(&he),
                method: "true".into(),
                poses_used: 0,
                poses_offered: 0,
                residual_rotation_deg: 0.0,
                residual_translation_mm: 0.0,
                disagreement: false,
                methods: Vec::new(),
                kinematics_checksum: None,
            }),
            ..CalibrationFile::default()
        };
        let path = dir.join("calibration.json");
        file.save(&path).unwrap();
        path
    }

    /// Serves the mock camera's renders of a cross mark at `target` (base frame) with the
    /// flange at the nominal pose of `q`; returns the camera config pointing at it.
    async fn camera(
        q: &Joints,
        target: Vector3<f64>,
    ) -> (CameraConfig, tokio::sync::oneshot::Sender<()>) {
        let flange = Arm::default().flange_pose(q);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let scene = move || {
            let mut s = Scene::from_flange(
                StereoRig::zed_mini_hd720(),
                &flange,
                &default_hand_eye(),
                hp_arm::DEFAULT_NEEDLE_LENGTH_M,
            );
            s.blocks.push(TargetBlock::at(target));
            s
        };
        tokio::spawn(hp_mock_robot::camera::serve(listener, scene, rx));
        let config = CameraConfig {
            source: Some(CameraSource::Mock(addr.to_string())),
            calibration: None,
            frames: 2,
            discard: 0,
            search_radius_m: 0.025,
            timeout_s: 5.0,
            fps: None,
        };
        (config, tx)
    }

    #[tokio::test]
    async fn the_measured_vector_is_target_minus_tip_in_the_base_frame() {
        let dir = tempfile::tempdir().unwrap();
        let arm = Arm::default();
        let q = hp_arm::joints_from_deg(&Q_DEG);
        let tip = arm.tip_position(&q);
        let target = tip + Vector3::new(0.03, -0.03, -0.03);
        let (config, _stop) = camera(&q, target).await;
        let m = StereoMeasure::new(
            Arc::new(Camera::new(&config, DEFAULT_EYE_SIZE)),
            &calibration(dir.path()),
            arm,
        )
        .unwrap();
        // The search starts where the target really is (same model, same hand-eye).
        let expected = m.expected_in_camera(&target, &q);
        let truth_cam = (arm.flange_pose(&q) * default_hand_eye())
            .inverse_transform_point(&target.into())
            .coords;
        assert!((expected - truth_cam).norm() < 1e-12);
        // A coarse estimate 5 mm off still finds it; the result is the true vector.
        let estimate = target + Vector3::new(0.003, 0.004, 0.0);
        let measured = m.relative(&estimate, &q).await.unwrap();
        let dp = measured.dp;
        // It says how sure it is: hundredths of a millimetre over 2 frames at 50 mm.
        let sigma = measured.sigma_m().expect("a camera measurement has a σ");
        assert!(sigma > 0.0 && sigma < 0.2e-3, "σ {sigma}");
        let err = (dp - (target - tip)).norm();
        assert!(
            err < 0.1e-3,
            "Δp {dp:?} is {:.4} mm from the truth",
            err * 1e3
        );
        assert_eq!(m.mode(), Mode::Stereo);
    }

    #[tokio::test]
    async fn a_target_outside_the_search_radius_is_a_camera_error() {
        let dir = tempfile::tempdir().unwrap();
        let arm = Arm::default();
        let q = hp_arm::joints_from_deg(&Q_DEG);
        let target = arm.tip_position(&q) + Vector3::new(0.03, -0.03, -0.03);
        let (config, _stop) = camera(&q, target).await;
        let m = StereoMeasure::new(
            Arc::new(Camera::new(&config, DEFAULT_EYE_SIZE)),
            &calibration(dir.path()),
            arm,
        )
        .unwrap();
        let far = target + Vector3::new(0.06, 0.0, 0.0);
        match m.relative(&far, &q).await {
            Err(DaemonError::Camera(e)) => {
                let msg = e.to_string();
                assert!(msg.contains("not seen"), "{msg}")
            }
            other => panic!("expected a camera error, got {other:?}"),
        }
    }

    /// A frame server that closes idle connections (as the mock does after its idle
    /// timeout) costs the next grab one reconnection, not a failed measurement.
    #[tokio::test]
    async fn a_link_the_frame_server_closed_while_idle_is_reconnected_once() {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (_stop, rx) = tokio::sync::oneshot::channel::<()>();
        // Longer than a render takes even in a debug build on a loaded machine, so only the
        // wait between grabs is idle.
        let policy = hp_mock_robot::AcceptPolicy {
            idle_timeout: Duration::from_secs(6),
            ..Default::default()
        };
        tokio::spawn(hp_mock_robot::camera::serve_with(
            listener,
            Scene::camera_only,
            rx,
            policy,
        ));
        let mut config = crate::Config::default().camera;
        config.source = Some(CameraSource::Mock(addr.to_string()));
        let camera = Arc::new(Camera::new(&config, DEFAULT_EYE_SIZE));
        for _ in 0..2 {
            let c = Arc::clone(&camera);
            let frames = tokio::task::spawn_blocking(move || c.grab(0, 1))
                .await
                .unwrap()
                .unwrap();
            assert_eq!(frames.len(), 1);
            // Long enough for the server to close the link it keeps.
            tokio::time::sleep(Duration::from_secs(8)).await;
        }
    }

    #[test]
    fn the_calibrated_tip_comes_from_the_pivot_else_through_the_hand_eye() {
        let dir = tempfile::tempdir().unwrap();
        let path = calibration(dir.path());
        // Neither: no calibrated tip.
        assert_eq!(
            calibrated_tip_in_flange(&load_calibration(&path).unwrap()),
            None
        );
        let mut file = CalibrationFile::load(&path).unwrap();
        // Triangulated in the camera only: carried through the hand-eye.
        let he = default_hand_eye();
        let tip_flange = Vector3::new(0.0, 0.0, 0.0848);
        let tip_camera = he.inverse_transform_point(&tip_flange.into()).coords;
        file.tip = Some(hp_stereo::TipSection {
            in_camera_m: Some(tip_camera.into()),
            ..Default::default()
        });
        file.save(&path).unwrap();
        let t = calibrated_tip_in_flange(&load_calibration(&path).unwrap()).unwrap();
        assert!((t - tip_flange).norm() < 1e-12, "{t:?}");
        // A pivot calibration wins.
        file.tip.as_mut().unwrap().in_flange_m = Some([0.001, 0.0, 0.06]);
        file.save(&path).unwrap();
        assert_eq!(
            calibrated_tip_in_flange(&load_calibration(&path).unwrap()),
            Some(Vector3::new(0.001, 0.0, 0.06))
        );
        // A file that is not there is an error naming the key.
        match load_calibration(&dir.path().join("none.json")) {
            Err(DaemonError::Config { key, .. }) => assert_eq!(key, "camera.calibration"),
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    #[test]
    fn a_calibration_without_hand_eye_names_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.json");
        CalibrationFile::default().save(&path).unwrap();
        let config = default_camera();
        match StereoMeasure::new(
            Arc::new(Camera::new(&config, DEFAULT_EYE_SIZE)),
            &path,
            Arm::default(),
        ) {
            Err(DaemonError::Config { key, reason, .. }) => {
                assert_eq!(key, "camera.calibration");
                assert!(reason.contains("hand-eye"), "{reason}");
            }
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    fn default_camera() -> CameraConfig {
        crate::Config::default().camera
    }

    #[test]
    fn zed_sizes_take_their_mode_and_any_other_size_its_own() {
        // A ZED mode: its default rate, or a configured one it offers.
        let m = uvc_mode((1280, 720), None).unwrap();
        assert_eq!(m.zed, Some(ZedResolution::Hd720));
        assert_eq!((m.eye.width, m.eye.height, m.fps), (1280, 720, Some(30.0)));
        assert_eq!(uvc_mode((1280, 720), Some(60.0)).unwrap().fps, Some(60.0));
        assert_eq!(uvc_mode((2208, 1242), None).unwrap().fps, Some(15.0));
        let err = uvc_mode((2208, 1242), Some(30.0)).unwrap_err().to_string();
        assert!(
            err.contains("camera.fps = 30") && err.contains("HD2K"),
            "{err}"
        );
        // Another side-by-side camera (a 2×640×480 UVC board camera, an odd eye width):
        // the calibration's size, the configured rate or the device's default.
        let m = uvc_mode((640, 480), None).unwrap();
        assert_eq!((m.zed, m.fps), (None, None));
        assert_eq!((m.eye.width, m.eye.height), (640, 480));
        assert_eq!(uvc_mode((641, 400), Some(25.0)).unwrap().fps, Some(25.0));
        // Sizes no camera gives.
        for size in [(0, 480), (640, 0), (MAX_EYE_PX + 1, 480)] {
            let err = uvc_mode(size, None).unwrap_err().to_string();
            assert!(err.contains("per eye"), "{size:?}: {err}");
        }
    }

    /// hpd's camera on a V4L2 device that is not there: a camera error naming the device,
    /// whatever the calibration's size (no ZED refusal first).
    #[test]
    fn a_v4l2_camera_of_any_size_is_opened_through_opencv() {
        let mut config = default_camera();
        config.source = Some(CameraSource::V4l2(63));
        let camera = Camera::new(&config, (640, 480));
        match camera.grab(0, 1) {
            Err(DaemonError::Camera(e)) => {
                let msg = e.to_string();
                assert!(msg.contains("/dev/video63"), "{msg}")
            }
            other => panic!("expected a camera error, got {other:?}"),
        }
        config.fps = Some(30.0);
        let camera = Camera::new(&config, (2208, 1242));
        match camera.grab(0, 1) {
            Err(DaemonError::Camera(e)) => {
                assert!(e.to_string().contains("HD2K"), "{e}")
            }
            other => panic!("expected a frame-rate error, got {other:?}"),
        }
    }
}
