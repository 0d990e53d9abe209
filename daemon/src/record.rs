//! Reach recordings: one MCAP file per reach, for Foxglove (`hpctl reach --record`, or
//! `record.enabled` for every reach).
//!
//! # What a recording holds
//! | topic | schema | what |
//! | --- | --- | --- |
//! | `/joint_states` | `hpreach.JointState` (JSON) | every RTDE sample as hpd read it back |
//! | `/commanded` | `hpreach.CommandedMove` (JSON) | every gated move sent to the arm |
//! | `/tf` | `foxglove.FrameTransforms` | base → flange → camera, flange → needle tip |
//! | `/scene` | `foxglove.SceneUpdate` | the target, the measured mark, the planned coarse path |
//! | `/camera/{left,right}/image` | `foxglove.RawImage` (mono8) | one frame pair per measurement |
//! | `/camera/{left,right}/annotations` | `foxglove.ImageAnnotations` | the mark centre and the tip measured |
//! | `/measurement` | `hpreach.Measurement` (JSON) | Δp, its σ, the camera's error if any |
//! | `/learner/request`, `/learner/answer` | `hpreach.StepRequest`, `hpreach.StepAnswer` (JSON) | each iteration's step |
//! | `/log` | `foxglove.Log` | the reach's journal lines |
//! | `/truth/tip`, `/truth/target` | `foxglove.Point3InFrame` | the mock's truth (`record.truth`, simulated cells only) |
//!
//! # Off the control path
//! The reach and the RTDE reader only hand plain values to a bounded queue
//! ([`Recording`]'s `try_send`); one writer thread encodes them (protobuf, lz4) and logs
//! them. When the queue is full the value is dropped and counted, never waited for: a
//! slow disk costs the recording samples, not the reach time. The joint states come from
//! the RTDE client's tap, every package decoded (the control path's watch keeps only the
//! newest). The file is written under a temporary name (`<reach id>.mcap.part`) and
//! renamed when the reach ends, however it ends: a reach that fails leaves its file, which
//! is when it matters most. Its metadata record `hpreach.recording` counts the joint
//! states and what the queues dropped.
//!
//! # The writer and the live view
//! The Foxglove SDK (crate `foxglove`, without its default features: no TLS, no zstd; lz4
//! chunks and the WebSocket server) rather than the bare `mcap` crate: the SDK carries
//! Foxglove's well-known schemas as typed structs with their protobuf descriptors, which
//! Foxglove's 3D, image and log panels read as they are. Its channels log to every sink of
//! their context: the writer thread's context has the MCAP writer of the reach being
//! recorded (from its start to its end) and, with `record.live`, a WebSocket server, so
//! the live view gets the same messages from the same encoding. The server runs on the
//! SDK's own runtime and gives each viewer a bounded outbox that drops its oldest
//! messages when the viewer falls behind: logging never waits for a viewer.

mod truth;
mod writer;

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, OnceLock};

use hp_arm::{Arm, Isometry3, Joints, Vector3};
use hp_ipc::{RobotState, StepRequest, StepResponse};

use crate::config::RecordConfig;
use crate::journal::{ReachId, Record};
use crate::robot::Measurement;
use crate::safety::ApprovedMove;
use crate::DaemonError;

/// Values the queue holds at most: seconds of joint states at 500 Hz, so that only a
/// writer stalled for that long loses any.
const QUEUE: usize = 4096;

/// What the camera saw in one measurement, for the recording: one frame pair and where
/// the detector found the mark and the tip in it (raw pixels, projected from the points it
/// triangulated).
#[derive(Debug, Clone, Default)]
pub struct CameraEvidence {
    /// Width of one eye (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Left luma, row-major.
    pub left: Vec<u8>,
    /// Right luma, row-major.
    pub right: Vec<u8>,
    /// The frame's capture time (ns, the source's clock).
    pub timestamp_ns: u64,
    /// The mark centre in the left and right raw images (px), when measured.
    pub target_px: Option<[[f64; 2]; 2]>,
    /// The needle tip in the left and right raw images (px), when measured.
    pub tip_px: Option<[[f64; 2]; 2]>,
    /// Why the measurement failed, when it did.
    pub error: Option<String>,
}

/// One value for the writer thread.
#[allow(clippy::large_enum_variant)]
enum Event {
    Joint(RobotState),
    Commanded {
        t_ns: u64,
        what: &'static str,
        mv: ApprovedMove,
    },
    Plan {
        t_ns: u64,
        target: Vector3<f64>,
        path: Vec<Joints>,
    },
    Measured {
        t_ns: u64,
        q: Joints,
        dp: Option<Vector3<f64>>,
        sigma_m: Option<f64>,
        error: Option<String>,
        camera: Option<CameraEvidence>,
    },
    Learner {
        t_ns: u64,
        request: StepRequest,
        answer: Option<StepResponse>,
        error: Option<String>,
    },
    Journal {
        t_ns: u64,
        record: Record,
    },
    Truth {
        t_ns: u64,
        tip: Vector3<f64>,
        target: Option<Vector3<f64>>,
    },
}

/// What the writer thread is asked: a value to log, or (never dropped) a change of sinks.
#[allow(clippy::large_enum_variant)]
enum Msg {
    Event(Event),
    /// A reach's file joins the sinks: from here on every value goes into it too.
    Open(writer::Open),
    /// The file leaves the sinks once every value before this has been written; the
    /// counters of the values that never reached it go into the file's metadata.
    Close {
        lost: writer::Lost,
        reply: std::sync::mpsc::SyncSender<Result<writer::Written, String>>,
    },
    /// The live view: a Foxglove WebSocket server on `bind` joins the sinks.
    Live {
        bind: std::net::SocketAddr,
        model: writer::Model,
        reply: std::sync::mpsc::SyncSender<Result<foxglove::WebSocketServerHandle, String>>,
    },
}

/// The time now (ns since the Unix epoch): every message's log time.
fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// What a recording's counters say when it ends.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordingSummary {
    /// The file.
    pub path: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// Joint states written.
    pub joint_states: u64,
    /// Values dropped because the queue was full (never waited for).
    pub dropped: u64,
    /// RTDE samples dropped before the recorder because its tap of the RTDE client was
    /// full (never waited for either).
    pub rtde_dropped: u64,
    /// RTDE samples missing from the recording (gaps in their counter): at most
    /// `dropped + rtde_dropped`.
    pub missed: u64,
}

/// What the recorder's counters say since hpd started (`hpctl status`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecorderCounters {
    /// Values the recorder's queue dropped because it was full.
    pub dropped: u64,
    /// RTDE samples the tap of the RTDE client dropped because it was full.
    pub rtde_dropped: u64,
    /// The live view's address, when it is served.
    pub live_addr: Option<String>,
    /// Viewers connected to it.
    pub live_clients: Option<usize>,
}

/// The queue into the writer thread, which the RTDE reader and the reach feed.
#[derive(Clone)]
struct Tap {
    tx: SyncSender<Msg>,
    dropped: Arc<AtomicU64>,
}

impl Tap {
    fn send(&self, e: Event) {
        match self.tx.try_send(Msg::Event(e)) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// A change of sinks, never dropped: waits for room on a blocking thread when the
    /// queue is full (only a writer stalled for seconds makes it wait at all).
    async fn control(&self, msg: Msg) -> Result<(), DaemonError> {
        let gone = || DaemonError::Internal("the recording thread has stopped".into());
        match self.tx.try_send(msg) {
            Ok(()) => Ok(()),
            Err(TrySendError::Disconnected(_)) => Err(gone()),
            Err(TrySendError::Full(msg)) => {
                let tx = self.tx.clone();
                let sent = tokio::task::spawn_blocking(move || tx.send(msg).is_ok())
                    .await
                    .map_err(|e| DaemonError::Internal(format!("recording task: {e}")))?;
                if sent {
                    Ok(())
                } else {
                    Err(gone())
                }
            }
        }
    }
}

/// hpd's recorder: one writer thread that logs what happens on Foxglove's channels, to
/// the file of the reach being recorded (one MCAP file per reach) and to the live view's
/// viewers when it is served ([`Recorder::start_live`]).
pub struct Recorder {
    config: RecordConfig,
    arm: Arm,
    flange_from_camera: Option<Isometry3<f64>>,
    /// The writer thread's queue, started at the first use.
    tap: OnceLock<Tap>,
    dropped: Arc<AtomicU64>,
    /// The RTDE tap's drop counter, once hpd's state task has one.
    rtde_dropped: OnceLock<Arc<AtomicU64>>,
    /// Whether joint states go to the writer: while a reach runs or a viewer may look.
    live: AtomicBool,
    /// Whether a reach's recording runs (its [`Recording`] clears it when it ends).
    running: Arc<AtomicBool>,
    server: OnceLock<(foxglove::WebSocketServerHandle, String)>,
    /// Serialises the start of the writer thread.
    starting: Mutex<()>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("dir", &self.config.dir)
            .finish_non_exhaustive()
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Some((server, _)) = self.server.take() {
            // Stops accepting and closes the viewers' connections; nothing waits for it.
            drop(server.stop());
        }
    }
}

impl Recorder {
    /// A recorder of `config` whose poses come from the model `arm`.
    pub fn new(config: RecordConfig, arm: Arm) -> Self {
        Recorder {
            config,
            arm,
            flange_from_camera: None,
            tap: OnceLock::new(),
            dropped: Arc::new(AtomicU64::new(0)),
            rtde_dropped: OnceLock::new(),
            live: AtomicBool::new(false),
            running: Arc::new(AtomicBool::new(false)),
            server: OnceLock::new(),
            starting: Mutex::new(()),
        }
    }

    /// The same recorder with another model of the arm.
    pub fn with_arm(mut self, arm: Arm) -> Self {
        self.arm = arm;
        self
    }

    /// The same recorder with the camera's hand-eye: the camera frame joins the poses.
    pub fn with_camera(mut self, flange_from_camera: Isometry3<f64>) -> Self {
        self.flange_from_camera = Some(flange_from_camera);
        self
    }

    /// Whether a reach records into a file: asked for by its request, or every reach by
    /// the config.
    pub fn wanted(&self, requested: bool) -> bool {
        requested || self.config.enabled
    }

    /// Whether the live view is served.
    pub fn live(&self) -> bool {
        self.live.load(Ordering::Relaxed)
    }

    /// The file a reach's recording ends in.
    pub fn path_of(&self, id: ReachId) -> PathBuf {
        self.config.dir.join(format!("{id}.mcap"))
    }

    fn model(&self, reach_id: Option<ReachId>) -> writer::Model {
        writer::Model {
            arm: self.arm,
            flange_from_camera: self.flange_from_camera,
            reach_id,
            start_ns: now_ns(),
        }
    }

    /// The writer thread's queue, starting the thread the first time.
    fn tap(&self) -> Result<&Tap, DaemonError> {
        if let Some(t) = self.tap.get() {
            return Ok(t);
        }
        let _one = self.starting.lock();
        if let Some(t) = self.tap.get() {
            return Ok(t);
        }
        let (tx, rx) = sync_channel(QUEUE);
        std::thread::Builder::new()
            .name("hp-record".into())
            .spawn(move || writer::run(rx))
            .map_err(|e| DaemonError::io("start the recording thread", e))?;
        Ok(self.tap.get_or_init(|| Tap {
            tx,
            dropped: Arc::clone(&self.dropped),
        }))
    }

    /// Counts the RTDE samples that the tap feeding [`Recorder::joint_state`] dropped
    /// (the RTDE client's counter), so that a recording can say what it misses and why.
    pub fn count_rtde_drops(&self, counter: Arc<AtomicU64>) {
        let _ = self.rtde_dropped.set(counter);
    }

    fn rtde_dropped(&self) -> u64 {
        self.rtde_dropped
            .get()
            .map_or(0, |c| c.load(Ordering::Relaxed))
    }

    /// Serves the live view on `record.live_bind`: the same channels as the recordings,
    /// over Foxglove's WebSocket protocol, joint states at all times and each reach's
    /// events as they happen. Returns the address bound (an ephemeral port when the
    /// config gives 0). Blocks until the server listens: call it from a blocking context.
    ///
    /// The server runs on its own runtime (the SDK's), and each viewer has a bounded
    /// outbox (1024 messages) that drops its oldest messages when the viewer does not
    /// keep up: the writer thread never waits for a viewer, and the reach never waits for
    /// the writer thread.
    pub fn start_live(&self) -> Result<String, DaemonError> {
        let bind = self.config.live_bind;
        let failed = |reason: String| DaemonError::Config {
            key: "record.live_bind".into(),
            value: bind.to_string(),
            reason,
        };
        if !bind.ip().is_loopback() {
            tracing::warn!(
                live_bind = %bind,
                "the live view is served beyond this machine: anyone who reaches {bind} sees the cell"
            );
        }
        let (reply, rx) = sync_channel(1);
        let msg = Msg::Live {
            bind,
            model: self.model(None),
            reply,
        };
        self.tap()?
            .tx
            .send(msg)
            .map_err(|_| DaemonError::Internal("the recording thread has stopped".into()))?;
        let server = rx
            .recv()
            .map_err(|_| DaemonError::Internal("the recording thread has stopped".into()))?
            .map_err(|e| {
                failed(format!(
                    "cannot serve the live view there ({e}); free the port or choose another (0 = any free port)"
                ))
            })?;
        let addr = std::net::SocketAddr::new(bind.ip(), server.port()).to_string();
        let _ = self.server.set((server, addr.clone()));
        self.live.store(true, Ordering::Relaxed);
        tracing::info!(live = %format!("ws://{addr}"), "live view served (Foxglove: Open connection, Foxglove WebSocket)");
        Ok(addr)
    }

    /// The counters since hpd started.
    pub fn counters(&self) -> RecorderCounters {
        RecorderCounters {
            dropped: self.dropped.load(Ordering::Relaxed),
            rtde_dropped: self.rtde_dropped(),
            live_addr: self.server.get().map(|(_, a)| a.clone()),
            live_clients: self.server.get().map(|(s, _)| s.client_count()),
        }
    }

    /// Starts the recording of reach `id` toward `target` (m): into its file when
    /// [`Recorder::wanted`] says so (the folder and the file are made here, so that a
    /// recording that cannot be written refuses the reach before anything moves), and to
    /// the live view when it is served. `None` when neither.
    pub async fn start(
        &self,
        id: ReachId,
        target: Vector3<f64>,
        requested: bool,
    ) -> Result<Option<Recording>, DaemonError> {
        let to_file = self.wanted(requested);
        if !to_file && !self.live() {
            return Ok(None);
        }
        let tap = self.tap()?.clone();
        let file = if to_file {
            let dir = &self.config.dir;
            std::fs::create_dir_all(dir).map_err(|e| {
                DaemonError::io(
                    format!(
                        "create the recordings folder {} (record.dir)",
                        dir.display()
                    ),
                    e,
                )
            })?;
            let path = self.path_of(id);
            let part = path.with_extension("mcap.part");
            let file = File::create_new(&part).map_err(|e| {
                DaemonError::io(format!("create the recording {}", part.display()), e)
            })?;
            tap.control(Msg::Open(writer::Open {
                file,
                part: part.clone(),
                path: path.clone(),
                model: self.model(Some(id)),
            }))
            .await?;
            tracing::info!(reach_id = %id, recording = %path.display(), "recording the reach");
            Some(path)
        } else {
            None
        };
        let truth = self
            .config
            .truth
            .as_ref()
            .map(|addr| truth::Poller::start(addr.clone(), target, tap.clone()));
        self.running.store(true, Ordering::Relaxed);
        Ok(Some(Recording {
            running: Arc::clone(&self.running),
            path: file,
            tap: Some(tap),
            truth,
            dropped_at_start: self.dropped.load(Ordering::Relaxed),
            rtde_dropped_at_start: self.rtde_dropped(),
        }))
    }

    /// One RTDE sample as read back, for the recording running and the live view (if
    /// either). Never blocks: a full queue drops it.
    pub fn joint_state(&self, state: &RobotState) {
        if !(self.running.load(Ordering::Relaxed) || self.live()) {
            return;
        }
        if let Some(tap) = self.tap.get() {
            tap.send(Event::Joint(*state));
        }
    }

    /// Ends `recording`: waits until its file has every value sent before this and is
    /// renamed to its name. `None` for a reach that was only watched live.
    pub async fn finish(
        &self,
        recording: Recording,
    ) -> Result<Option<RecordingSummary>, DaemonError> {
        let lost = writer::Lost {
            dropped: self
                .dropped
                .load(Ordering::Relaxed)
                .saturating_sub(recording.dropped_at_start),
            rtde_dropped: self
                .rtde_dropped()
                .saturating_sub(recording.rtde_dropped_at_start),
        };
        recording.finish(lost).await
    }

    /// Ends `recording` and deletes its file: the reach was refused before it started.
    pub async fn discard(&self, recording: Recording) {
        if let Ok(Some(summary)) = self.finish(recording).await {
            let _ = std::fs::remove_file(&summary.path);
        }
    }
}

/// One reach's recording in progress. The reach hands it what happens; nothing here waits.
pub struct Recording {
    running: Arc<AtomicBool>,
    /// The file, when the reach is recorded into one (else it is only watched live).
    path: Option<PathBuf>,
    tap: Option<Tap>,
    truth: Option<truth::Poller>,
    dropped_at_start: u64,
    rtde_dropped_at_start: u64,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl Recording {
    /// Where the file will be once the reach ends, when there is one.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    fn send(&self, e: Event) {
        if let Some(tap) = &self.tap {
            tap.send(e);
        }
    }

    /// A gated move as sent to the arm (`what`: coarse, step, travel).
    pub fn commanded(&self, what: &'static str, mv: &ApprovedMove) {
        self.send(Event::Commanded {
            t_ns: now_ns(),
            what,
            mv: mv.clone(),
        });
    }

    /// The target (m) and the planned coarse path (joints, from where it starts).
    pub fn plan(&self, target: Vector3<f64>, path: Vec<Joints>) {
        self.send(Event::Plan {
            t_ns: now_ns(),
            target,
            path,
        });
    }

    /// A measurement with the arm at `q`: Δp, or why there was none, and what the camera
    /// saw.
    pub fn measured(
        &self,
        q: Joints,
        m: Result<&Measurement, &DaemonError>,
        camera: Option<CameraEvidence>,
    ) {
        let (dp, sigma_m, error) = match m {
            Ok(m) => (Some(m.dp), m.sigma_m(), None),
            Err(e) => (None, None, Some(e.to_string())),
        };
        self.send(Event::Measured {
            t_ns: now_ns(),
            q,
            dp,
            sigma_m,
            error,
            camera,
        });
    }

    /// A step request and the learner's answer (or why there was none).
    pub fn learner(&self, request: &StepRequest, answer: Result<&StepResponse, String>) {
        let (answer, error) = match answer {
            Ok(a) => (Some(*a), None),
            Err(e) => (None, Some(e)),
        };
        self.send(Event::Learner {
            t_ns: now_ns(),
            request: *request,
            answer,
            error,
        });
    }

    /// A journal line of the reach.
    pub fn journal(&self, record: &Record) {
        self.send(Event::Journal {
            t_ns: now_ns(),
            record: record.clone(),
        });
    }

    /// Closes the file once the writer has every value sent before, and renames it to
    /// its name. Waits on a blocking thread, never on the runtime.
    async fn finish(mut self, lost: writer::Lost) -> Result<Option<RecordingSummary>, DaemonError> {
        self.running.store(false, Ordering::Relaxed);
        if let Some(t) = self.truth.take() {
            t.stop();
        }
        let (Some(path), Some(tap)) = (self.path.take(), self.tap.take()) else {
            return Ok(None);
        };
        let failed = |reason: String| {
            DaemonError::io(
                format!("write the recording {}", path.display()),
                std::io::Error::other(reason),
            )
        };
        let (reply, rx) = sync_channel(1);
        tap.control(Msg::Close { lost, reply }).await?;
        let written = tokio::task::spawn_blocking(move || rx.recv())
            .await
            .map_err(|e| DaemonError::Internal(format!("recording task: {e}")))?
            .map_err(|_| failed("the writer thread stopped".into()))?
            .map_err(failed)?;
        if lost.dropped + lost.rtde_dropped > 0 {
            tracing::warn!(recording = %path.display(), dropped = lost.dropped, rtde_dropped = lost.rtde_dropped, "the recording's queues were full: values dropped");
        }
        Ok(Some(RecordingSummary {
            path,
            messages: written.messages,
            joint_states: written.joint_states,
            dropped: lost.dropped,
            rtde_dropped: lost.rtde_dropped,
            missed: written.missed,
        }))
    }
}

impl Drop for Recording {
    fn drop(&mut self) {
        // A recording dropped without `finish` (a panic, a cancelled request) still ends
        // its file: the close is queued without waiting for its answer.
        self.running.store(false, Ordering::Relaxed);
        if let Some(t) = self.truth.take() {
            t.stop();
        }
        if let (Some(_), Some(tap)) = (self.path.take(), self.tap.take()) {
            let (reply, _rx) = sync_channel(1);
            let msg = Msg::Close {
                lost: writer::Lost::default(),
                reply,
            };
            if let Err(TrySendError::Full(msg)) = tap.tx.try_send(msg) {
                std::thread::spawn(move || {
                    let _ = tap.tx.send(msg);
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::journal::{ReachEnd, ReachIds};
    use std::collections::BTreeMap;

    fn config(dir: &Path) -> RecordConfig {
        RecordConfig {
            dir: dir.to_path_buf(),
            ..RecordConfig::default()
        }
    }

    fn recorder(dir: &Path) -> Recorder {
        Recorder::new(config(dir), Arm::default())
    }

    /// The RTDE sample `seq` at 125 Hz, stamped after `t0_ns`.
    fn state(t0_ns: u64, seq: u64) -> RobotState {
        RobotState {
            seq,
            stamp_ns: t0_ns + seq * 8_000_000,
            controller_time_s: seq as f64 * 0.008,
            q: hp_arm::joints_from_deg(&[-45.0, -135.0, -45.0, -90.0, 90.0, 135.0]),
            ..RobotState::default()
        }
    }

    /// The metadata record `name` of the MCAP file `bytes`.
    fn metadata(bytes: &[u8], name: &str) -> BTreeMap<String, String> {
        let summary = mcap::Summary::read(bytes).unwrap().unwrap();
        for index in &summary.metadata_indexes {
            let m = mcap::read::metadata(bytes, index).unwrap();
            if m.name == name {
                return m.metadata;
            }
        }
        panic!("no metadata {name}");
    }

    #[tokio::test]
    async fn a_recording_ends_in_its_file_named_by_the_reach_id_with_every_sample() {
        let dir = tempfile::tempdir().unwrap();
        let rec = recorder(&dir.path().join("sub"));
        assert!(!rec.wanted(false) && rec.wanted(true));
        let id = ReachIds::after(None).next();
        let target = Vector3::new(0.2, -0.3, 0.1);
        assert!(
            rec.start(id, target, false).await.unwrap().is_none(),
            "neither a file nor a live view: nothing to record"
        );
        let r = rec.start(id, target, true).await.unwrap().unwrap();
        let part = dir.path().join("sub").join(format!("{id}.mcap.part"));
        assert!(part.exists(), "written under its temporary name first");
        // No sample before the recording, none after: only while it runs.
        let t0 = now_ns();
        for seq in 1..=300 {
            rec.joint_state(&state(t0, seq));
        }
        r.journal(&Record::ReachEnd(ReachEnd {
            reach_id: id,
            ..ReachEnd::default()
        }));
        let summary = rec.finish(r).await.unwrap().unwrap();
        rec.joint_state(&state(t0, 301));
        assert_eq!(summary.path, rec.path_of(id));
        assert_eq!(summary.joint_states, 300);
        assert_eq!((summary.dropped, summary.missed), (0, 0));
        // 300 joint states, their poses at most every 20 ms (every third sample, 8 ms
        // apart), the static frames and the journal line.
        assert_eq!(summary.messages, 300 + 100 + 1 + 1, "{summary:?}");
        assert!(!part.exists());
        let bytes = std::fs::read(&summary.path).unwrap();
        assert!(bytes.starts_with(b"\x89MCAP0\r\n") && bytes.ends_with(b"\x89MCAP0\r\n"));
        let counters = metadata(&bytes, "hpreach.recording");
        assert_eq!(counters["joint_states"], "300");
        assert_eq!(counters["missed"], "0");
        assert_eq!(counters["dropped"], "0");
    }

    #[tokio::test]
    async fn gaps_in_the_rtde_counter_are_counted_and_the_next_recording_starts_afresh() {
        let dir = tempfile::tempdir().unwrap();
        let rec = recorder(dir.path());
        let ids = ReachIds::after(None);
        let t0 = now_ns();
        let r = rec
            .start(ids.next(), Vector3::zeros(), true)
            .await
            .unwrap()
            .unwrap();
        for seq in (1..=100).filter(|s| s % 10 != 0) {
            rec.joint_state(&state(t0, seq));
        }
        let first = rec.finish(r).await.unwrap().unwrap();
        assert_eq!((first.joint_states, first.missed), (90, 9));
        // The same writer thread, a new file with its own counters.
        let r = rec
            .start(ids.next(), Vector3::zeros(), true)
            .await
            .unwrap()
            .unwrap();
        for seq in 200..210 {
            rec.joint_state(&state(t0, seq));
        }
        let second = rec.finish(r).await.unwrap().unwrap();
        assert_ne!(first.path, second.path);
        assert_eq!((second.joint_states, second.missed), (10, 0));
    }

    #[tokio::test]
    async fn a_discarded_recording_leaves_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let rec = recorder(dir.path());
        let id = ReachIds::after(None).next();
        let r = rec
            .start(id, Vector3::zeros(), true)
            .await
            .unwrap()
            .unwrap();
        rec.discard(r).await;
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[tokio::test]
    async fn a_folder_that_cannot_be_made_is_an_error_naming_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a-file");
        std::fs::write(&file, b"").unwrap();
        let rec = recorder(&file.join("recordings"));
        let err = rec
            .start(ReachIds::after(None).next(), Vector3::zeros(), true)
            .await
            .unwrap_err();
        assert!(err.to_string().contains("record.dir"), "{err}");
    }

    #[tokio::test]
    async fn a_live_port_taken_is_an_error_naming_the_key_and_what_to_do() {
        let dir = tempfile::tempdir().unwrap();
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let rec = Recorder::new(
            RecordConfig {
                live: true,
                live_bind: taken.local_addr().unwrap(),
                ..config(dir.path())
            },
            Arm::default(),
        );
        let err = tokio::task::spawn_blocking(move || rec.start_live())
            .await
            .unwrap()
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("record.live_bind") && err.contains("0 = any free port"),
            "{err}"
        );
    }

    /// A recorder serving the live view on an ephemeral loopback port, and its address.
    async fn live(dir: &Path) -> (Arc<Recorder>, String) {
        let rec = Arc::new(Recorder::new(
            RecordConfig {
                live: true,
                live_bind: "127.0.0.1:0".parse().unwrap(),
                ..config(dir)
            },
            Arm::default(),
        ));
        let r = Arc::clone(&rec);
        let addr = tokio::task::spawn_blocking(move || r.start_live())
            .await
            .unwrap()
            .unwrap();
        (rec, addr)
    }

    type Ws = tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >;

    /// A viewer: connects with Foxglove's subprotocol and subscribes to `topics` (ids
    /// 1, 2, … in their order) once they are advertised.
    async fn viewer(addr: &str, topics: &[&str]) -> Ws {
        use futures_util::{SinkExt, StreamExt};
        use tokio_tungstenite::tungstenite::client::IntoClientRequest;
        use tokio_tungstenite::tungstenite::Message;
        let mut req = format!("ws://{addr}").into_client_request().unwrap();
        req.headers_mut()
            .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
        let (mut ws, _) = tokio_tungstenite::connect_async(req).await.unwrap();
        let mut channels = std::collections::HashMap::new();
        while channels.len() < topics.len() {
            let Some(Ok(Message::Text(t))) = ws.next().await else {
                continue;
            };
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                for c in v["channels"].as_array().unwrap() {
                    let topic = c["topic"].as_str().unwrap().to_string();
                    if topics.contains(&topic.as_str()) {
                        channels.insert(topic, c["id"].as_u64().unwrap());
                    }
                }
            }
        }
        let subscriptions: Vec<_> = topics
            .iter()
            .enumerate()
            .map(|(i, t)| serde_json::json!({"id": i + 1, "channelId": channels[*t]}))
            .collect();
        let sub = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
        ws.send(Message::Text(sub.to_string().into()))
            .await
            .unwrap();
        ws
    }

    /// The next message data of subscription `id` (op 1: id, log time, payload).
    async fn next_of(ws: &mut Ws, id: u32) -> Vec<u8> {
        use futures_util::StreamExt;
        use tokio_tungstenite::tungstenite::Message;
        loop {
            let m = tokio::time::timeout(std::time::Duration::from_secs(10), ws.next())
                .await
                .expect("nothing from the live view within 10 s")
                .unwrap()
                .unwrap();
            if let Message::Binary(b) = m {
                if b[0] == 1 && u32::from_le_bytes(b[1..5].try_into().unwrap()) == id {
                    return b[13..].to_vec();
                }
            }
        }
    }

    #[tokio::test]
    async fn the_live_view_streams_joint_states_between_reaches_and_frames_in_one() {
        let dir = tempfile::tempdir().unwrap();
        let (rec, addr) = live(dir.path()).await;
        assert_eq!(rec.counters().live_addr.as_deref(), Some(addr.as_str()));
        let mut ws = viewer(&addr, &["/joint_states", "/camera/left/image"]).await;
        // No reach: joint states still stream (a viewer sees the arm).
        let t0 = now_ns();
        let mut seq = 1;
        let js = loop {
            rec.joint_state(&state(t0, seq));
            seq += 1;
            let got =
                tokio::time::timeout(std::time::Duration::from_millis(50), next_of(&mut ws, 1))
                    .await;
            if let Ok(js) = got {
                break js;
            }
        };
        let js: serde_json::Value = serde_json::from_slice(&js).unwrap();
        assert_eq!(js["q_rad"].as_array().unwrap().len(), 6);
        // A reach watched live only: no file, its frames at the measurement.
        let id = ReachIds::after(None).next();
        let r = rec
            .start(id, Vector3::zeros(), false)
            .await
            .unwrap()
            .unwrap();
        assert!(r.path().is_none());
        let evidence = CameraEvidence {
            width: 8,
            height: 4,
            left: vec![7; 32],
            right: vec![9; 32],
            ..CameraEvidence::default()
        };
        r.measured(
            state(t0, 1).q,
            Err(&DaemonError::Internal("no mark".into())),
            Some(evidence),
        );
        let image = next_of(&mut ws, 2).await;
        assert!(image.windows(32).any(|w| w == [7; 32]), "the left pixels");
        assert!(rec.finish(r).await.unwrap().is_none());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        assert_eq!(rec.counters().dropped, 0);
    }

    #[tokio::test]
    async fn a_viewer_that_never_reads_delays_nothing() {
        use std::io::{Read, Write};
        let dir = tempfile::tempdir().unwrap();
        let (rec, addr) = live(dir.path()).await;
        // A viewer that subscribes to everything and then never reads a byte, with a small
        // receive buffer: its outbox fills at once.
        let stuck = std::net::TcpStream::connect(&addr).unwrap();
        let mut s = &stuck;
        write!(
            s,
            "GET / HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
             Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
             Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
        )
        .unwrap();
        let mut head = Vec::new();
        while !head.ends_with(b"\r\n\r\n") {
            let mut b = [0u8; 1];
            s.read_exact(&mut b).unwrap();
            head.push(b[0]);
        }
        assert!(
            head.starts_with(b"HTTP/1.1 101"),
            "{}",
            String::from_utf8_lossy(&head)
        );
        // The server's frames (unmasked) up to its advertisement: every channel's id.
        let ids: Vec<u64> = loop {
            let mut h = [0u8; 2];
            s.read_exact(&mut h).unwrap();
            let len = match h[1] & 0x7f {
                126 => {
                    let mut l = [0u8; 2];
                    s.read_exact(&mut l).unwrap();
                    u16::from_be_bytes(l) as usize
                }
                127 => {
                    let mut l = [0u8; 8];
                    s.read_exact(&mut l).unwrap();
                    u64::from_be_bytes(l) as usize
                }
                n => n as usize,
            };
            let mut payload = vec![0u8; len];
            s.read_exact(&mut payload).unwrap();
            let v: serde_json::Value = serde_json::from_slice(&payload).unwrap_or_default();
            if v["op"] == "advertise" {
                break v["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|c| c["id"].as_u64().unwrap())
                    .collect();
            }
        };
        assert!(ids.len() >= 14, "{ids:?}");
        // Its subscriptions, masked as a client's frames are (a zero mask).
        let subscriptions: Vec<_> = ids
            .iter()
            .enumerate()
            .map(|(i, c)| serde_json::json!({"id": i + 1, "channelId": c}))
            .collect();
        let sub =
            serde_json::json!({"op": "subscribe", "subscriptions": subscriptions}).to_string();
        let mut frame = vec![0x81, 0xfe];
        frame.extend_from_slice(&(sub.len() as u16).to_be_bytes());
        frame.extend_from_slice(&[0, 0, 0, 0]);
        frame.extend_from_slice(sub.as_bytes());
        s.write_all(&frame).unwrap();
        let mut ws = viewer(&addr, &["/joint_states"]).await;
        let id = ReachIds::after(None).next();
        let r = rec
            .start(id, Vector3::zeros(), true)
            .await
            .unwrap()
            .unwrap();
        let t0 = now_ns();
        // Frame pairs of 2 × 0.3 MB (together far beyond what the socket buffers hold) and
        // joint states faster than the RTDE rate: the stuck viewer's outbox overflows.
        for seq in 1..=8000u64 {
            rec.joint_state(&state(t0, seq));
            if seq % 800 == 0 {
                let evidence = CameraEvidence {
                    width: 640,
                    height: 480,
                    left: vec![1; 640 * 480],
                    right: vec![2; 640 * 480],
                    ..CameraEvidence::default()
                };
                let q = state(t0, seq).q;
                r.measured(q, Err(&DaemonError::Internal("-".into())), Some(evidence));
            }
            if seq % 50 == 0 {
                tokio::time::sleep(std::time::Duration::from_millis(1)).await;
            }
        }
        let summary = rec.finish(r).await.unwrap().unwrap();
        // The writer kept up (its queue dropped nothing) and the file has every sample;
        // the viewer that reads still gets joint states.
        assert_eq!((summary.dropped, summary.missed), (0, 0), "{summary:?}");
        assert_eq!(summary.joint_states, 8000);
        rec.joint_state(&state(t0, 8001));
        next_of(&mut ws, 1).await;
        assert_eq!(rec.counters().dropped, 0);
        drop(stuck);
    }
}
