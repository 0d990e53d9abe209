//! Small test servers built from the crate's own codec: an RTDE controller, a primary
//! interface and a dashboard server, each on 127.0.0.1:0 with knobs for the failure cases.
#![allow(dead_code)]

use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use hp_rtde::connection::PackageReader;
use hp_rtde::rtde::{
    self, ClientPackage, ControllerPackage, FieldStatus, MessageLevel, PauseReply, ProtocolVersion,
    Recipe, RequestProtocolVersionReply, SetupInputsReply, SetupOutputsReply, StartReply,
    TextMessage, UrControlVersion, Value,
};
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Notify;

/// Behaviour of the fake RTDE controller.
#[derive(Debug, Clone)]
pub struct FakeRtdeConfig {
    pub version: UrControlVersion,
    pub accept_v2: bool,
    pub not_found: HashSet<String>,
    pub in_use: HashSet<String>,
    pub text_mid_handshake: bool,
    /// First connection only: close after this many data packages.
    pub drop_after: Option<u64>,
    /// Every connection: stop sending (but keep the socket open) after this many packages.
    pub silent_after: Option<u64>,
    /// Data packages written at once each tick (1: one per period; more: the client finds
    /// newer ones buffered behind the first).
    pub burst: u64,
}

impl Default for FakeRtdeConfig {
    fn default() -> Self {
        Self {
            version: UrControlVersion {
                major: 5,
                minor: 11,
                bugfix: 1,
                build: 108318,
            },
            accept_v2: true,
            not_found: HashSet::new(),
            in_use: HashSet::new(),
            text_mid_handshake: false,
            drop_after: None,
            silent_after: None,
            burst: 1,
        }
    }
}

/// What the fake saw.
#[derive(Debug, Default)]
pub struct Log {
    pub connections: u32,
    pub requests: Vec<String>,
    pub frequencies: Vec<f64>,
    pub inputs: Vec<(u8, Vec<u8>)>,
}

pub struct FakeRtde {
    pub port: u16,
    pub log: Arc<Mutex<Log>>,
    pub event: Arc<Notify>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for FakeRtde {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl FakeRtde {
    pub async fn start(config: FakeRtdeConfig) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = listener.local_addr().unwrap().port();
        let log = Arc::new(Mutex::new(Log::default()));
        let event = Arc::new(Notify::new());
        let (l, e) = (log.clone(), event.clone());
        let task = tokio::spawn(async move {
            loop {
                let Ok((s, _)) = listener.accept().await else {
                    return;
                };
                let n = {
                    let mut g = l.lock().unwrap();
                    g.connections += 1;
                    g.connections
                };
                e.notify_waiters();
                tokio::spawn(serve(s, config.clone(), n, l.clone(), e.clone()));
            }
        });
        Self {
            port,
            log,
            event,
            task,
        }
    }

    /// Waits (with a deadline) until `pred` holds for the log.
    pub async fn wait_for(&self, what: &str, pred: impl Fn(&Log) -> bool) {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
        loop {
            let notified = self.event.notified();
            if pred(&self.log.lock().unwrap()) {
                return;
            }
            if tokio::time::timeout_at(deadline, notified).await.is_err() {
                panic!(
                    "timed out waiting for {what}: {:?}",
                    self.log.lock().unwrap()
                );
            }
        }
    }
}

async fn serve(
    s: TcpStream,
    cfg: FakeRtdeConfig,
    conn: u32,
    log: Arc<Mutex<Log>>,
    ev: Arc<Notify>,
) {
    let (r, mut w) = s.into_split();
    let mut reader = PackageReader::new(r, rtde::check);
    let mut version = ProtocolVersion::V1;
    let mut outputs: Option<Recipe> = None;
    let mut hz = 125.0;
    let mut next_input_id = 1u8;
    let mut streaming = false;
    let mut sent = 0u64;
    let mut tick = tokio::time::interval(Duration::from_millis(8));
    let mut out = Vec::new();
    let text = TextMessage {
        message: "SafetySetup has not been confirmed yet".into(),
        source: "ctrl".into(),
        level: MessageLevel::Warning,
    };
    loop {
        tokio::select! {
            pkg = reader.read_package() => {
                let Ok(Some(pkg)) = pkg else { return };
                let (frame, _) = rtde::parse(&pkg).unwrap();
                let req = ClientPackage::decode(frame, version).unwrap();
                log.lock().unwrap().requests.push(req.name());
                let reply = match req {
                    ClientPackage::RequestProtocolVersion(v) => {
                        let ok = (v.version == 2 && cfg.accept_v2) || v.version == 1;
                        if ok { version = ProtocolVersion::from_u16(v.version).unwrap(); }
                        Some(ControllerPackage::ProtocolVersionReply(RequestProtocolVersionReply { accepted: ok }))
                    }
                    ClientPackage::GetUrControlVersion(_) => {
                        if cfg.text_mid_handshake {
                            ControllerPackage::TextMessage(text.clone()).encode(version, &mut out).unwrap();
                        }
                        Some(ControllerPackage::UrControlVersion(cfg.version))
                    }
                    ClientPackage::SetupOutputs(o) => {
                        if cfg.text_mid_handshake {
                            ControllerPackage::TextMessage(text.clone()).encode(version, &mut out).unwrap();
                        }
                        hz = o.frequency.unwrap_or(125.0);
                        log.lock().unwrap().frequencies.push(hz);
                        let types: Vec<FieldStatus> = o.names.iter().map(|n| {
                            match rtde::field_type(n) {
                                Some(t) if !cfg.not_found.contains(n) => FieldStatus::Type(t),
                                _ => FieldStatus::NotFound,
                            }
                        }).collect();
                        if types.iter().all(|t| matches!(t, FieldStatus::Type(_))) {
                            outputs = Some(Recipe::from_names(&o.names).unwrap());
                        }
                        Some(ControllerPackage::SetupOutputsReply(SetupOutputsReply {
                            recipe_id: (version == ProtocolVersion::V2).then_some(1),
                            types,
                        }))
                    }
                    ClientPackage::SetupInputs(i) => {
                        let types: Vec<FieldStatus> = i.names.iter().map(|n| {
                            if cfg.in_use.contains(n) { FieldStatus::InUse }
                            else { rtde::field_type(n).map(FieldStatus::Type).unwrap_or(FieldStatus::NotFound) }
                        }).collect();
                        let id = next_input_id;
                        next_input_id += 1;
                        Some(ControllerPackage::SetupInputsReply(SetupInputsReply { recipe_id: id, types }))
                    }
                    ClientPackage::Start(_) => {
                        streaming = outputs.is_some();
                        tick = tokio::time::interval(Duration::from_secs_f64(1.0 / hz.clamp(1.0, 1000.0)));
                        Some(ControllerPackage::StartReply(StartReply { accepted: streaming }))
                    }
                    ClientPackage::Pause(_) => {
                        streaming = false;
                        Some(ControllerPackage::PauseReply(PauseReply { accepted: true }))
                    }
                    ClientPackage::Data(d) => {
                        log.lock().unwrap().inputs.push((d.recipe_id.unwrap_or(0), d.values));
                        None
                    }
                    _ => None,
                };
                if let Some(r) = reply {
                    r.encode(version, &mut out).unwrap();
                }
                if !out.is_empty() {
                    if w.write_all(&out).await.is_err() { return; }
                    out.clear();
                }
                ev.notify_waiters();
            }
            _ = tick.tick(), if streaming => {
                if cfg.silent_after.is_some_and(|n| sent >= n) { continue; }
                if conn == 1 && cfg.drop_after.is_some_and(|n| sent >= n) { return; }
                let recipe = outputs.as_ref().unwrap();
                for _ in 0..cfg.burst.max(1) {
                    let values: Vec<Value> = recipe.fields().iter().map(|f| match f.ty {
                        rtde::RtdeType::Double => Value::Double(40.0 + sent as f64),
                        rtde::RtdeType::Vector6d => Value::Vector6d([sent as f64; 6]),
                        t => t.zero(),
                    }).collect();
                    rtde::encode_data((version == ProtocolVersion::V2).then_some(1), recipe, &values, &mut out).unwrap();
                    sent += 1;
                }
                if w.write_all(&out).await.is_err() { return; }
                out.clear();
            }
        }
    }
}

pub async fn listener() -> (TcpListener, u16) {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let p = l.local_addr().unwrap().port();
    (l, p)
}
