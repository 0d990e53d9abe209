//! The writer thread: takes the values off the recorder's queue and logs them on
//! Foxglove's channels, once; the channels' sinks are the file of the reach being recorded
//! (an MCAP writer, from `Open` to `Close`) and the live view (a WebSocket server), so both
//! get the same messages from the same encoding. A channel nobody listens to costs nothing:
//! the SDK encodes only for subscribed sinks, and the JSON channels check first.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::mpsc::Receiver;
use std::sync::Arc;

use foxglove::messages::{
    Color, FrameTransform, FrameTransforms, ImageAnnotations, LinePrimitive, Log, Point2, Point3,
    Point3InFrame, PointsAnnotation, Pose, Quaternion, RawImage, SceneEntity, SceneUpdate,
    SpherePrimitive, TextAnnotation, Timestamp,
};
use foxglove::{
    Channel, Context, McapCompression, McapWriteOptions, McapWriterHandle, RawChannel, Schema,
    WebSocketServer,
};
use hp_arm::{Arm, Isometry3, Joints, Vector3};
use serde_json::json;

use super::{CameraEvidence, Event, Msg};
use crate::journal::{ReachId, Record};

/// The base frame's name in the recording (Foxglove's 3D panel follows it).
const BASE: &str = "base";
/// The flange frame.
const FLANGE: &str = "flange";
/// The left camera's frame.
const CAMERA: &str = "camera";
/// The needle tip's frame.
const TIP: &str = "tip";

/// The least time between two `/tf` messages (ns): the joint states come at the RTDE rate,
/// the poses need not (Foxglove interpolates).
const TF_PERIOD_NS: u64 = 20_000_000;

/// How often the frames that never move are logged again while the live view is served
/// (ns): a viewer that connects later needs them too.
const STATIC_PERIOD_NS: u64 = 1_000_000_000;

/// What the writer needs to turn joints into poses.
#[derive(Clone, Copy)]
pub(super) struct Model {
    pub arm: Arm,
    pub flange_from_camera: Option<Isometry3<f64>>,
    /// The reach recorded (none for the live view between reaches).
    pub reach_id: Option<ReachId>,
    /// When the recording started (ns since the Unix epoch): the static frames' time, and
    /// the earliest pose time (a sample stamped before it may still come through).
    pub start_ns: u64,
}

/// A reach's file to add to the sinks.
pub(super) struct Open {
    pub file: File,
    /// Its temporary name, where it is written.
    pub part: PathBuf,
    /// Its name once finished.
    pub path: PathBuf,
    pub model: Model,
}

/// Values that never reached the writer during a recording (counted where they were
/// dropped).
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct Lost {
    /// By the recorder's queue.
    pub dropped: u64,
    /// By the RTDE client's tap.
    pub rtde_dropped: u64,
}

/// What was written.
pub(super) struct Written {
    pub messages: u64,
    pub joint_states: u64,
    pub missed: u64,
}

/// The file being written and its counters.
struct FileSink {
    handle: McapWriterHandle<BufWriter<File>>,
    part: PathBuf,
    path: PathBuf,
    messages: u64,
    joint_states: u64,
    last_seq: Option<u64>,
    gaps: u64,
}

/// A JSON channel with a JSON schema of its own.
fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    name: &str,
    schema: serde_json::Value,
) -> Result<Arc<RawChannel>, String> {
    let bytes = serde_json::to_vec(&schema).map_err(|e| e.to_string())?;
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(name, "jsonschema", bytes))
        .build_raw()
        .map_err(|e| format!("channel {topic}: {e}"))
}

/// A JSON schema of an object whose properties are numbers, arrays of numbers or text.
fn object_schema(props: &[(&str, &str)]) -> serde_json::Value {
    let mut p = serde_json::Map::new();
    for (k, t) in props {
        let v = match *t {
            "vec" => json!({"type": "array", "items": {"type": "number"}}),
            "path" => {
                json!({"type": "array", "items": {"type": "array", "items": {"type": "number"}}})
            }
            other => json!({ "type": other }),
        };
        p.insert((*k).to_string(), v);
    }
    json!({"type": "object", "properties": p})
}

fn ts(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn transform(t_ns: u64, parent: &str, child: &str, iso: &Isometry3<f64>) -> FrameTransform {
    let p = iso.translation.vector;
    let q = iso.rotation;
    FrameTransform {
        timestamp: Some(ts(t_ns)),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(foxglove::messages::Vector3 {
            x: p.x,
            y: p.y,
            z: p.z,
        }),
        rotation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    }
}

fn point3(v: &Vector3<f64>) -> Point3 {
    Point3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn color(r: f64, g: f64, b: f64) -> Color {
    Color { r, g, b, a: 1.0 }
}

fn sphere(t_ns: u64, id: &str, at: &Vector3<f64>, diameter_m: f64, c: Color) -> SceneEntity {
    SceneEntity {
        timestamp: Some(ts(t_ns)),
        frame_id: BASE.into(),
        id: id.into(),
        spheres: vec![SpherePrimitive {
            pose: Some(Pose {
                position: Some(foxglove::messages::Vector3 {
                    x: at.x,
                    y: at.y,
                    z: at.z,
                }),
                orientation: Some(Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                }),
            }),
            size: Some(foxglove::messages::Vector3 {
                x: diameter_m,
                y: diameter_m,
                z: diameter_m,
            }),
            color: Some(c),
        }],
        ..Default::default()
    }
}

/// The channels of one recording.
struct Channels {
    joints: Arc<RawChannel>,
    commanded: Arc<RawChannel>,
    measurement: Arc<RawChannel>,
    request: Arc<RawChannel>,
    answer: Arc<RawChannel>,
    tf: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    images: [Channel<RawImage>; 2],
    annotations: [Channel<ImageAnnotations>; 2],
    log: Channel<Log>,
    truth_tip: Channel<Point3InFrame>,
    truth_target: Channel<Point3InFrame>,
}

impl Channels {
    fn new(ctx: &Arc<Context>) -> Result<Self, String> {
        Ok(Channels {
            joints: json_channel(
                ctx,
                "/joint_states",
                "hpreach.JointState",
                object_schema(&[
                    ("seq", "integer"),
                    ("controller_time_s", "number"),
                    ("q_rad", "vec"),
                    ("qd_rad_s", "vec"),
                    ("target_q_rad", "vec"),
                    ("robot_mode", "integer"),
                    ("safety_mode", "integer"),
                ]),
            )?,
            commanded: json_channel(
                ctx,
                "/commanded",
                "hpreach.CommandedMove",
                object_schema(&[
                    ("what", "string"),
                    ("from_rad", "vec"),
                    ("via_rad", "path"),
                    ("blend_radii_m", "vec"),
                    ("target_rad", "vec"),
                    ("speed_rad_s", "number"),
                    ("acceleration_rad_s2", "number"),
                ]),
            )?,
            measurement: json_channel(
                ctx,
                "/measurement",
                "hpreach.Measurement",
                object_schema(&[
                    ("q_rad", "vec"),
                    ("dp_m", "vec"),
                    ("residual_m", "number"),
                    ("sigma_m", "number"),
                    ("error", "string"),
                ]),
            )?,
            request: json_channel(
                ctx,
                "/learner/request",
                "hpreach.StepRequest",
                object_schema(&[
                    ("iteration", "integer"),
                    ("strategy", "integer"),
                    ("q_rad", "vec"),
                    ("dp_m", "vec"),
                    ("resolution_rad", "number"),
                    ("threshold_m", "number"),
                    ("time_budget_s", "number"),
                    ("max_step_rad", "number"),
                ]),
            )?,
            answer: json_channel(
                ctx,
                "/learner/answer",
                "hpreach.StepAnswer",
                object_schema(&[
                    ("iteration", "integer"),
                    ("status", "integer"),
                    ("dq_rad", "vec"),
                    ("predicted_residual_m", "number"),
                    ("strategy_used", "integer"),
                    ("compute_s", "number"),
                    ("error", "string"),
                ]),
            )?,
            tf: ctx.channel_builder("/tf").build(),
            scene: ctx.channel_builder("/scene").build(),
            images: [
                ctx.channel_builder("/camera/left/image").build(),
                ctx.channel_builder("/camera/right/image").build(),
            ],
            annotations: [
                ctx.channel_builder("/camera/left/annotations").build(),
                ctx.channel_builder("/camera/right/annotations").build(),
            ],
            log: ctx.channel_builder("/log").build(),
            truth_tip: ctx.channel_builder("/truth/tip").build(),
            truth_target: ctx.channel_builder("/truth/target").build(),
        })
    }
}

/// Logs every value of `rx` until the queue closes (the recorder is gone), then finishes
/// the file still open, if any.
pub(super) fn run(rx: Receiver<Msg>) {
    let ctx = Context::new();
    let ch = match Channels::new(&ctx) {
        Ok(ch) => ch,
        Err(e) => {
            tracing::error!("the recorder's channels: {e}");
            for msg in rx {
                refuse(msg, &e);
            }
            return;
        }
    };
    let mut w = Writer {
        ctx,
        ch,
        model: Model {
            arm: Arm::default(),
            flange_from_camera: None,
            reach_id: None,
            start_ns: 0,
        },
        file: None,
        server: false,
        last_tf_ns: 0,
        last_static_ns: 0,
    };
    for msg in rx {
        match msg {
            Msg::Event(e) => w.write(e),
            Msg::Open(open) => w.open(open),
            Msg::Close { lost, reply } => {
                let _ = reply.send(w.close(lost));
            }
            Msg::Live { bind, model, reply } => {
                w.model = model;
                let server = WebSocketServer::new()
                    .context(&w.ctx)
                    .name("hpd")
                    .bind(bind.ip().to_string(), bind.port())
                    .start_blocking()
                    .map_err(|e| e.to_string());
                w.server = server.is_ok();
                let _ = reply.send(server);
            }
        }
    }
    if w.file.is_some() {
        if let Err(e) = w.close(Lost::default()) {
            tracing::error!("the last recording: {e}");
        }
    }
}

/// Answers a change of sinks that cannot be made.
fn refuse(msg: Msg, why: &str) {
    match msg {
        Msg::Close { reply, .. } => {
            let _ = reply.send(Err(why.to_string()));
        }
        Msg::Live { reply, .. } => {
            let _ = reply.send(Err(why.to_string()));
        }
        Msg::Event(_) | Msg::Open(_) => {}
    }
}

struct Writer {
    ctx: Arc<Context>,
    ch: Channels,
    model: Model,
    file: Option<FileSink>,
    /// Whether the live view is served.
    server: bool,
    last_tf_ns: u64,
    last_static_ns: u64,
}

impl Writer {
    /// One more message in the file, when one is open (every channel logs into it then).
    fn count(&mut self) {
        if let Some(f) = &mut self.file {
            f.messages += 1;
        }
    }

    fn json(&mut self, ch: &Arc<RawChannel>, t_ns: u64, v: &serde_json::Value) {
        if !ch.has_sinks() {
            return;
        }
        if let Ok(bytes) = serde_json::to_vec(v) {
            ch.log_with_meta(&bytes, foxglove::PartialMetadata::with_log_time(t_ns));
            self.count();
        }
    }

    /// Adds a reach's file to the sinks and logs the frames that never move into it.
    fn open(&mut self, open: Open) {
        if self.file.is_some() {
            tracing::warn!("a recording was still open when the next began: finished first");
            if let Err(e) = self.close(Lost::default()) {
                tracing::error!("the earlier recording: {e}");
            }
        }
        let options = McapWriteOptions::new().compression(Some(McapCompression::Lz4));
        match self
            .ctx
            .mcap_writer_with_options(options)
            .create(BufWriter::new(open.file))
        {
            Ok(handle) => {
                self.file = Some(FileSink {
                    handle,
                    part: open.part,
                    path: open.path,
                    messages: 0,
                    joint_states: 0,
                    last_seq: None,
                    gaps: 0,
                });
                self.model = open.model;
                self.static_frames(self.model.start_ns);
                self.last_tf_ns = self.model.start_ns;
            }
            Err(e) => {
                tracing::error!(recording = %open.part.display(), "cannot start the MCAP file: {e}");
            }
        }
    }

    /// Finishes the open file: the counters of what it lacks into its metadata, then the
    /// summary, a sync and the rename to its name.
    fn close(&mut self, lost: Lost) -> Result<Written, String> {
        let f = self
            .file
            .take()
            .ok_or_else(|| "the MCAP file could not be started (see hpd's log)".to_string())?;
        let counters = BTreeMap::from([
            ("joint_states".to_string(), f.joint_states.to_string()),
            ("missed".to_string(), f.gaps.to_string()),
            ("dropped".to_string(), lost.dropped.to_string()),
            ("rtde_dropped".to_string(), lost.rtde_dropped.to_string()),
        ]);
        f.handle
            .write_metadata("hpreach.recording", counters)
            .map_err(|e| format!("write the MCAP metadata: {e}"))?;
        let out = f
            .handle
            .close()
            .map_err(|e| format!("finish the MCAP file: {e}"))?;
        let file = out
            .into_inner()
            .map_err(|e| format!("flush the MCAP file: {}", e.error()))?;
        file.sync_all()
            .map_err(|e| format!("sync the MCAP file: {e}"))?;
        std::fs::rename(&f.part, &f.path)
            .map_err(|e| format!("rename to {}: {e}", f.path.display()))?;
        Ok(Written {
            messages: f.messages,
            joint_states: f.joint_states,
            missed: f.gaps,
        })
    }

    /// The frames that never move (flange → camera, flange → tip): at the start of a file,
    /// and every second while the live view is served.
    fn static_frames(&mut self, t_ns: u64) {
        self.last_static_ns = t_ns;
        if !self.ch.tf.has_sinks() {
            return;
        }
        let mut transforms = vec![transform(
            t_ns,
            FLANGE,
            TIP,
            &self.model.arm.tool().flange_to_tip,
        )];
        if let Some(c) = &self.model.flange_from_camera {
            transforms.push(transform(t_ns, FLANGE, CAMERA, c));
        }
        self.ch.tf.log_with_meta(
            &FrameTransforms { transforms },
            foxglove::PartialMetadata::with_log_time(t_ns),
        );
        self.count();
    }

    fn write(&mut self, event: Event) {
        match event {
            Event::Joint(s) => self.joint(&s),
            Event::Commanded { t_ns, what, mv } => {
                let via: Vec<Vec<f64>> = mv.via().iter().map(|q| q.to_vec()).collect();
                let v = json!({
                    "what": what,
                    "from_rad": mv.from(),
                    "via_rad": via,
                    "blend_radii_m": mv.blend_radii_m(),
                    "target_rad": mv.target(),
                    "speed_rad_s": mv.speed_rad_s(),
                    "acceleration_rad_s2": mv.acceleration_rad_s2(),
                });
                let ch = Arc::clone(&self.ch.commanded);
                self.json(&ch, t_ns, &v);
            }
            Event::Plan { t_ns, target, path } => self.plan(t_ns, &target, &path),
            Event::Measured {
                t_ns,
                q,
                dp,
                sigma_m,
                error,
                camera,
            } => {
                let v = json!({
                    "q_rad": q,
                    "dp_m": dp.map(|d| [d.x, d.y, d.z]),
                    "residual_m": dp.map(|d| d.norm()),
                    "sigma_m": sigma_m,
                    "error": error,
                });
                let ch = Arc::clone(&self.ch.measurement);
                self.json(&ch, t_ns, &v);
                if let Some(dp) = dp {
                    // The mark where the measurement puts it: the model's tip plus Δp.
                    let mark = self.model.arm.tip_position(&q) + dp;
                    let update = SceneUpdate {
                        entities: vec![sphere(
                            t_ns,
                            "measured mark",
                            &mark,
                            0.002,
                            color(1.0, 0.5, 0.0),
                        )],
                        ..Default::default()
                    };
                    if self.ch.scene.has_sinks() {
                        self.ch
                            .scene
                            .log_with_meta(&update, foxglove::PartialMetadata::with_log_time(t_ns));
                        self.count();
                    }
                }
                if let Some(c) = camera {
                    self.camera(t_ns, c);
                }
            }
            Event::Learner {
                t_ns,
                request: r,
                answer,
                error,
            } => {
                let req = json!({
                    "iteration": r.iteration,
                    "strategy": r.strategy,
                    "q_rad": r.q,
                    "dp_m": r.dp,
                    "resolution_rad": r.resolution_rad,
                    "threshold_m": r.threshold_m,
                    "time_budget_s": r.time_budget_s,
                    "max_step_rad": r.max_step_rad,
                });
                let ch = Arc::clone(&self.ch.request);
                self.json(&ch, t_ns, &req);
                let ans = match answer {
                    Some(a) => json!({
                        "iteration": a.iteration,
                        "status": a.status,
                        "dq_rad": a.dq,
                        "predicted_residual_m": a.predicted_residual_m,
                        "strategy_used": a.strategy_used,
                        "compute_s": a.compute_s,
                    }),
                    None => json!({ "iteration": r.iteration, "error": error }),
                };
                let ch = Arc::clone(&self.ch.answer);
                self.json(&ch, t_ns, &ans);
            }
            Event::Journal { t_ns, record } => self.journal(t_ns, &record),
            Event::Truth { t_ns, tip, target } => {
                let point = |p: &Vector3<f64>| Point3InFrame {
                    timestamp: Some(ts(t_ns)),
                    frame_id: BASE.into(),
                    point: Some(point3(p)),
                };
                let meta = foxglove::PartialMetadata::with_log_time(t_ns);
                if self.ch.truth_tip.has_sinks() {
                    self.ch.truth_tip.log_with_meta(&point(&tip), meta);
                    self.count();
                }
                if let Some(t) = target {
                    if self.ch.truth_target.has_sinks() {
                        self.ch.truth_target.log_with_meta(&point(&t), meta);
                        self.count();
                    }
                }
            }
        }
    }

    fn joint(&mut self, s: &hp_ipc::RobotState) {
        if let Some(f) = &mut self.file {
            if let Some(last) = f.last_seq {
                f.gaps += s.seq.saturating_sub(last + 1);
            }
            f.last_seq = Some(s.seq);
            f.joint_states += 1;
        }
        if self.server && s.stamp_ns >= self.last_static_ns + STATIC_PERIOD_NS {
            // Never before the last pose: each channel's log times go forward.
            let t_ns = s.stamp_ns.max(self.last_tf_ns);
            self.last_tf_ns = t_ns;
            self.static_frames(t_ns);
        }
        let first = self.file.as_ref().is_some_and(|f| f.joint_states == 1);
        let v = json!({
            "seq": s.seq,
            "controller_time_s": s.controller_time_s,
            "q_rad": s.q,
            "qd_rad_s": s.qd,
            "target_q_rad": s.target_q,
            "robot_mode": s.robot_mode,
            "safety_mode": s.safety_mode,
        });
        let ch = Arc::clone(&self.ch.joints);
        self.json(&ch, s.stamp_ns, &v);
        // A file's first sample's pose at once (after the static frames), then one per
        // period.
        if (first || s.stamp_ns >= self.last_tf_ns + TF_PERIOD_NS) && self.ch.tf.has_sinks() {
            let t_ns = s.stamp_ns.max(self.last_tf_ns);
            self.last_tf_ns = t_ns;
            let flange = self.model.arm.flange_pose(&s.q);
            self.ch.tf.log_with_meta(
                &FrameTransforms {
                    transforms: vec![transform(t_ns, BASE, FLANGE, &flange)],
                },
                foxglove::PartialMetadata::with_log_time(t_ns),
            );
            self.count();
        }
    }

    fn plan(&mut self, t_ns: u64, target: &Vector3<f64>, path: &[Joints]) {
        let arm = &self.model.arm;
        let line = SceneEntity {
            timestamp: Some(ts(t_ns)),
            frame_id: BASE.into(),
            id: "coarse path".into(),
            lines: vec![LinePrimitive {
                r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                thickness: 0.002,
                points: path.iter().map(|q| point3(&arm.tip_position(q))).collect(),
                color: Some(color(0.2, 0.6, 1.0)),
                ..Default::default()
            }],
            ..Default::default()
        };
        let update = SceneUpdate {
            entities: vec![
                sphere(t_ns, "target", target, 0.003, color(0.1, 0.9, 0.1)),
                line,
            ],
            ..Default::default()
        };
        if self.ch.scene.has_sinks() {
            self.ch
                .scene
                .log_with_meta(&update, foxglove::PartialMetadata::with_log_time(t_ns));
            self.count();
        }
    }

    fn camera(&mut self, t_ns: u64, c: CameraEvidence) {
        let meta = foxglove::PartialMetadata::with_log_time(t_ns);
        let CameraEvidence {
            width,
            height,
            left,
            right,
            target_px,
            tip_px,
            error,
            ..
        } = c;
        for (eye, data) in [left, right].into_iter().enumerate() {
            // The left eye is the camera frame of `/tf` (the hand-eye's); the right eye has
            // no transform there (the recording does not carry the rig).
            let frame_id = if eye == 0 { CAMERA } else { "camera_right" };
            let image = RawImage {
                timestamp: Some(ts(t_ns)),
                frame_id: frame_id.into(),
                width,
                height,
                encoding: "mono8".into(),
                step: width,
                data: data.into(),
            };
            if self.ch.images[eye].has_sinks() {
                self.ch.images[eye].log_with_meta(&image, meta);
                self.count();
            }
            let mut points = Vec::new();
            let mut texts = Vec::new();
            for (what, px, c) in [
                ("mark", target_px, color(1.0, 0.5, 0.0)),
                ("tip", tip_px, color(0.0, 0.8, 1.0)),
            ] {
                if let Some(px) = px {
                    let [u, v] = px[eye];
                    points.push(PointsAnnotation {
                        timestamp: Some(ts(t_ns)),
                        r#type: foxglove::messages::points_annotation::Type::Points as i32,
                        points: vec![Point2 { x: u, y: v }],
                        outline_color: Some(c),
                        fill_color: Some(c),
                        thickness: 8.0,
                        ..Default::default()
                    });
                    texts.push(TextAnnotation {
                        timestamp: Some(ts(t_ns)),
                        position: Some(Point2 {
                            x: u + 8.0,
                            y: v - 8.0,
                        }),
                        text: what.into(),
                        font_size: 14.0,
                        text_color: Some(c),
                        ..Default::default()
                    });
                }
            }
            if let Some(e) = &error {
                texts.push(TextAnnotation {
                    timestamp: Some(ts(t_ns)),
                    position: Some(Point2 { x: 10.0, y: 20.0 }),
                    text: e.clone(),
                    font_size: 14.0,
                    text_color: Some(color(1.0, 0.2, 0.2)),
                    ..Default::default()
                });
            }
            let annotations = ImageAnnotations {
                timestamp: Some(ts(t_ns)),
                points,
                texts,
                ..Default::default()
            };
            if self.ch.annotations[eye].has_sinks() {
                self.ch.annotations[eye].log_with_meta(&annotations, meta);
                self.count();
            }
        }
    }

    fn journal(&mut self, t_ns: u64, record: &Record) {
        let (name, level) = match record {
            Record::Reach(_) => ("reach", 2),
            Record::Iteration(_) => ("iteration", 2),
            Record::BackOff(_) => ("back_off", 3),
            Record::ReachEnd(e) if e.ok => ("reach_end", 2),
            Record::ReachEnd(_) => ("reach_end", 4),
        };
        let message = serde_json::to_string(record).unwrap_or_default();
        let log = Log {
            timestamp: Some(ts(t_ns)),
            level,
            message,
            name: match self.model.reach_id {
                Some(id) => format!("{name} {id}"),
                None => name.to_string(),
            },
            file: String::new(),
            line: 0,
        };
        if self.ch.log.has_sinks() {
            self.ch
                .log
                .log_with_meta(&log, foxglove::PartialMetadata::with_log_time(t_ns));
            self.count();
        }
    }
}
