//! The RTDE client hpreach runs: one handshake, then a background task that streams into a
//! `watch` channel (newest package wins), sends inputs, and reconnects with a full
//! re-initialisation (recipes again) when the controller drops or goes silent.
//!
//! The watch is for the control path, which wants the newest state only. A subscriber that
//! wants every sample (a recording) takes a [`SampleTap`]: a bounded queue that the task
//! fills with every decoded package, including those the watch skips, and that never waits
//! (a full queue drops the sample and counts it).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, oneshot, watch};

use super::rtde_session::{
    EachSample, InputRecipe, NotFoundPolicy, OutputRecipe, RtdeSession, DEFAULT_READ_TIMEOUT,
};
use crate::error::{Error, Result};
use crate::rtde::{ProtocolVersion, UrControlVersion, Value, RTDE_PORT};

/// Settings of an [`RtdeClient`]; `RtdeConfig::new(host, outputs)` gives the defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct RtdeConfig {
    /// Controller host.
    pub host: String,
    /// RTDE port (30004).
    pub port: u16,
    /// Output field names.
    pub outputs: Vec<String>,
    /// Output frequency (Hz); `None` = the controller's maximum.
    pub frequency: Option<f64>,
    /// Input recipes (field names each), set up in order.
    pub inputs: Vec<Vec<String>>,
    /// What to do with output fields the controller does not know.
    pub not_found: NotFoundPolicy,
    /// No data for this long is an error (ur_rtde: 2.5 s).
    pub read_timeout: Duration,
    /// Bound of the TCP connect and of each handshake reply.
    pub connect_timeout: Duration,
    /// Reconnect after a drop or a timeout.
    pub reconnect: bool,
    /// Longest wait between reconnect attempts (doubling from 50 ms).
    pub max_backoff: Duration,
}

impl RtdeConfig {
    /// Defaults: port 30004, controller-maximum frequency, fail on NOT_FOUND, 2.5 s read
    /// timeout, 2.5 s connect timeout, reconnect with backoff up to 5 s.
    pub fn new<S: AsRef<str>>(host: &str, outputs: &[S]) -> Self {
        Self {
            host: host.to_string(),
            port: RTDE_PORT,
            outputs: outputs.iter().map(|s| s.as_ref().to_string()).collect(),
            frequency: None,
            inputs: Vec::new(),
            not_found: NotFoundPolicy::Fail,
            read_timeout: DEFAULT_READ_TIMEOUT,
            connect_timeout: DEFAULT_READ_TIMEOUT,
            reconnect: true,
            max_backoff: Duration::from_secs(5),
        }
    }
}

/// The newest output sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Data packages received since the client started (including skipped ones); 0 = none.
    pub seq: u64,
    /// Connection number (1 = first connection; each reconnect adds one).
    pub generation: u32,
    /// When the package was decoded.
    pub received_at: Instant,
    /// One value per output field, in recipe order.
    pub values: Vec<Value>,
}

/// What the background task is doing.
#[derive(Debug, Clone)]
pub enum LinkState {
    /// Streaming on connection `generation`.
    Streaming {
        /// Connection number.
        generation: u32,
    },
    /// Paused on request.
    Paused,
    /// Lost the connection; trying again.
    Reconnecting {
        /// Attempt number.
        attempt: u32,
        /// Why.
        error: Arc<Error>,
    },
    /// Gave up (reconnect disabled) or closed by the user (`None`).
    Stopped(Option<Arc<Error>>),
}

/// What the handshake agreed on the current connection.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionInfo {
    /// Protocol version.
    pub protocol: ProtocolVersion,
    /// Controller version.
    pub controller: UrControlVersion,
    /// The output recipe.
    pub outputs: OutputRecipe,
    /// The input recipes, in config order.
    pub inputs: Vec<InputRecipe>,
}

/// Every decoded sample, for one subscriber ([`RtdeClient::tap`]).
#[derive(Debug)]
pub struct SampleTap {
    rx: mpsc::Receiver<Sample>,
    dropped: Arc<AtomicU64>,
}

impl SampleTap {
    /// The next sample, oldest first; `None` once the client is gone.
    pub async fn recv(&mut self) -> Option<Sample> {
        self.rx.recv().await
    }

    /// Samples dropped because this tap's queue was full (the subscriber fell behind).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The drop counter itself, for a reader elsewhere.
    pub fn dropped_counter(&self) -> Arc<AtomicU64> {
        Arc::clone(&self.dropped)
    }
}

/// The task's end of a [`SampleTap`].
#[derive(Debug, Clone)]
struct TapTx {
    tx: mpsc::Sender<Sample>,
    dropped: Arc<AtomicU64>,
}

impl TapTx {
    /// Hands `sample` over, never waiting: a full queue drops it and counts it.
    fn send(&self, sample: Sample) {
        if let Err(mpsc::error::TrySendError::Full(_)) = self.tx.try_send(sample) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

type TapSlot = Arc<Mutex<Option<TapTx>>>;

enum Command {
    Send(usize, Vec<Value>, oneshot::Sender<Result<()>>),
    Pause(oneshot::Sender<Result<()>>),
    Start(oneshot::Sender<Result<()>>),
}

/// A connected, streaming RTDE client.
#[derive(Debug)]
pub struct RtdeClient {
    config: RtdeConfig,
    samples: watch::Receiver<Sample>,
    link: watch::Receiver<LinkState>,
    commands: mpsc::Sender<Command>,
    info: Arc<Mutex<SessionInfo>>,
    skipped: Arc<AtomicU64>,
    tap: TapSlot,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl std::fmt::Debug for Command {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Command::Send(..) => "Send",
            Command::Pause(_) => "Pause",
            Command::Start(_) => "Start",
        })
    }
}

async fn handshake(config: &RtdeConfig) -> Result<(RtdeSession, SessionInfo)> {
    let mut s = RtdeSession::connect(&config.host, config.port, config.connect_timeout).await?;
    let protocol = s.negotiate_protocol_version().await?;
    let controller = s.get_controller_version().await?;
    let outputs = s
        .setup_outputs(&config.outputs, config.frequency, config.not_found)
        .await?;
    let mut inputs = Vec::new();
    for names in &config.inputs {
        inputs.push(s.setup_inputs(names).await?);
    }
    s.start().await?;
    Ok((
        s,
        SessionInfo {
            protocol,
            controller,
            outputs,
            inputs,
        },
    ))
}

impl RtdeClient {
    /// Connects, runs the whole handshake and starts streaming. Handshake errors (refused
    /// version, NOT_FOUND, IN_USE, invalid frequency, timeout) are returned here, not retried.
    pub async fn connect(config: RtdeConfig) -> Result<Self> {
        let (session, info) = handshake(&config).await?;
        let zero = info.outputs.recipe.zero_values();
        let (sample_tx, samples) = watch::channel(Sample {
            seq: 0,
            generation: 1,
            received_at: Instant::now(),
            values: zero,
        });
        let (link_tx, link) = watch::channel(LinkState::Streaming { generation: 1 });
        let (commands, cmd_rx) = mpsc::channel(64);
        let info = Arc::new(Mutex::new(info));
        let skipped = Arc::new(AtomicU64::new(0));
        let tap = TapSlot::default();
        let task = tokio::spawn(run(
            config.clone(),
            session,
            info.clone(),
            sample_tx,
            link_tx,
            cmd_rx,
            skipped.clone(),
            tap.clone(),
        ));
        Ok(Self {
            config,
            samples,
            link,
            commands,
            info,
            skipped,
            tap,
            task: Some(task),
        })
    }

    /// A tap of every decoded sample from now on (across reconnects), through a queue of
    /// `capacity` samples. One tap at a time: a new one replaces the last.
    pub fn tap(&self, capacity: usize) -> SampleTap {
        let (tx, rx) = mpsc::channel(capacity.max(1));
        let dropped = Arc::new(AtomicU64::new(0));
        *lock(&self.tap) = Some(TapTx {
            tx,
            dropped: Arc::clone(&dropped),
        });
        SampleTap { rx, dropped }
    }

    /// A receiver of the newest sample (for other tasks).
    pub fn subscribe(&self) -> watch::Receiver<Sample> {
        self.samples.clone()
    }

    /// A receiver of the link state.
    pub fn link_state(&self) -> watch::Receiver<LinkState> {
        self.link.clone()
    }

    /// The newest sample (seq 0 = none yet).
    pub fn latest(&self) -> Sample {
        self.samples.borrow().clone()
    }

    /// Waits for a sample newer than the last one this handle returned, at most the read
    /// timeout. Fails when the task stopped for good.
    pub async fn recv(&mut self) -> Result<Sample> {
        self.recv_with(Sample::clone).await
    }

    /// Like [`RtdeClient::recv`], but lends the sample to `f` instead of cloning it, so a
    /// 500 Hz reader can copy just what it needs without allocating.
    pub async fn recv_with<R>(&mut self, f: impl FnOnce(&Sample) -> R) -> Result<R> {
        let (host, port, t) = (
            self.config.host.clone(),
            self.config.port,
            self.config.read_timeout,
        );
        let res = tokio::time::timeout(t, self.samples.changed()).await;
        match res {
            Ok(Ok(())) => Ok(f(&self.samples.borrow_and_update())),
            Ok(Err(_)) => Err(self.stopped_error()),
            Err(_) => {
                if matches!(
                    &*self.link.borrow(),
                    LinkState::Stopped(Some(_)) | LinkState::Reconnecting { .. }
                ) {
                    return Err(self.stopped_error());
                }
                Err(Error::Timeout { after: t }.at(&host, port, "stream"))
            }
        }
    }

    fn stopped_error(&self) -> Error {
        match &*self.link.borrow() {
            LinkState::Stopped(Some(e)) | LinkState::Reconnecting { error: e, .. } => {
                Error::Shared(e.clone())
            }
            _ => Error::Closed { mid_package: false }.at(
                &self.config.host,
                self.config.port,
                "stream",
            ),
        }
    }

    /// Packages skipped because a newer one was already buffered.
    pub fn skipped(&self) -> u64 {
        self.skipped.load(Ordering::Relaxed)
    }

    /// What the current connection's handshake agreed.
    pub fn info(&self) -> SessionInfo {
        match self.info.lock() {
            Ok(g) => g.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &RtdeConfig {
        &self.config
    }

    async fn command(
        &self,
        make: impl FnOnce(oneshot::Sender<Result<()>>) -> Command,
    ) -> Result<()> {
        let (tx, rx) = oneshot::channel();
        let closed = || {
            Error::Closed { mid_package: false }.at(&self.config.host, self.config.port, "command")
        };
        self.commands.send(make(tx)).await.map_err(|_| closed())?;
        rx.await.map_err(|_| closed())?
    }

    /// Sends values for input recipe `index` (position in [`RtdeConfig::inputs`]).
    pub async fn send_inputs(&self, index: usize, values: Vec<Value>) -> Result<()> {
        self.command(|tx| Command::Send(index, values, tx)).await
    }

    /// Pauses streaming.
    pub async fn pause(&self) -> Result<()> {
        self.command(Command::Pause).await
    }

    /// Resumes streaming after [`RtdeClient::pause`].
    pub async fn resume(&self) -> Result<()> {
        self.command(Command::Start).await
    }

    /// Stops the task and closes the connection.
    pub async fn close(mut self) {
        if let Some(task) = self.task.take() {
            task.abort();
            let _ = task.await;
        }
    }
}

impl Drop for RtdeClient {
    fn drop(&mut self) {
        if let Some(task) = &self.task {
            task.abort();
        }
    }
}

#[allow(clippy::too_many_arguments)]
async fn run(
    config: RtdeConfig,
    mut session: RtdeSession,
    info: Arc<Mutex<SessionInfo>>,
    samples: watch::Sender<Sample>,
    link: watch::Sender<LinkState>,
    mut commands: mpsc::Receiver<Command>,
    skipped: Arc<AtomicU64>,
    tap: TapSlot,
) {
    let mut generation = 1u32;
    let mut seq = 0u64;
    let mut outputs = lock(&info).outputs.clone();
    let mut inputs = lock(&info).inputs.clone();
    let mut scratch = outputs.recipe.zero_values();
    loop {
        let err = stream(
            &config,
            &mut session,
            &outputs,
            &inputs,
            &mut scratch,
            &samples,
            &link,
            &mut commands,
            &skipped,
            &tap,
            &mut seq,
            generation,
        )
        .await;
        let err = Arc::new(err);
        tracing::warn!(host = %config.host, port = config.port, error = %err, "RTDE stream lost");
        if !config.reconnect {
            let _ = link.send(LinkState::Stopped(Some(err)));
            return;
        }
        let mut backoff = Duration::from_millis(50);
        let mut attempt = 0;
        let mut last = err;
        loop {
            attempt += 1;
            let _ = link.send(LinkState::Reconnecting {
                attempt,
                error: last.clone(),
            });
            tokio::time::sleep(backoff).await;
            backoff = (backoff * 2).min(config.max_backoff);
            match handshake(&config).await {
                Ok((s, new_info)) => {
                    session = s;
                    generation += 1;
                    outputs = new_info.outputs.clone();
                    inputs = new_info.inputs.clone();
                    scratch = outputs.recipe.zero_values();
                    *lock(&info) = new_info;
                    let _ = link.send(LinkState::Streaming { generation });
                    tracing::info!(host = %config.host, port = config.port, generation, "RTDE reconnected");
                    break;
                }
                Err(e) => {
                    tracing::debug!(host = %config.host, attempt, error = %e, "RTDE reconnect failed");
                    last = Arc::new(e);
                }
            }
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    match m.lock() {
        Ok(g) => g,
        Err(p) => p.into_inner(),
    }
}

/// Streams until an error; returns it.
#[allow(clippy::too_many_arguments)]
async fn stream(
    config: &RtdeConfig,
    session: &mut RtdeSession,
    outputs: &OutputRecipe,
    inputs: &[InputRecipe],
    scratch: &mut [Value],
    samples: &watch::Sender<Sample>,
    link: &watch::Sender<LinkState>,
    commands: &mut mpsc::Receiver<Command>,
    skipped: &AtomicU64,
    tap: &TapSlot,
    seq: &mut u64,
    generation: u32,
) -> Error {
    let mut paused = false;
    loop {
        let tapped = lock(tap).clone();
        // The packages the watch skips go to the tap first, numbered as the watch counts them.
        let mut each = tapped.clone().map(|t| {
            let mut s = *seq;
            move |values: &[Value]| {
                s += 1;
                t.send(Sample {
                    seq: s,
                    generation,
                    received_at: Instant::now(),
                    values: values.to_vec(),
                });
            }
        });
        let each = each.as_mut().map(|f| f as EachSample<'_>);
        tokio::select! {
            cmd = commands.recv() => {
                let Some(cmd) = cmd else {
                    return Error::Closed { mid_package: false };
                };
                match cmd {
                    Command::Send(i, values, reply) => {
                        let r = match inputs.get(i) {
                            Some(input) => session.send_inputs(input, &values).await,
                            None => Err(Error::ValueCount { required: inputs.len(), actual: i + 1 }
                                .at(&config.host, config.port, "send inputs")),
                        };
                        let io_failed = matches!(r.as_ref().map_err(Error::kind), Err(Error::Io(_)));
                        let _ = reply.send(r);
                        if io_failed {
                            return Error::Closed { mid_package: false }.at(&config.host, config.port, "send inputs");
                        }
                    }
                    Command::Pause(reply) => {
                        let r = session.pause().await;
                        let failed = r.is_err();
                        if r.is_ok() {
                            paused = true;
                            let _ = link.send(LinkState::Paused);
                        }
                        let _ = reply.send(r);
                        if failed {
                            return Error::Refused { request: "pause" }.at(&config.host, config.port, "pause");
                        }
                    }
                    Command::Start(reply) => {
                        let r = session.start().await;
                        let failed = r.is_err();
                        if r.is_ok() {
                            paused = false;
                            let _ = link.send(LinkState::Streaming { generation });
                        }
                        let _ = reply.send(r);
                        if failed {
                            return Error::Refused { request: "start" }.at(&config.host, config.port, "start");
                        }
                    }
                }
            }
            r = read_step(session, paused, outputs, scratch, config.read_timeout, each) => {
                match r {
                    Ok(None) => {}
                    Ok(Some(n)) => {
                        skipped.fetch_add(n, Ordering::Relaxed);
                        *seq += n + 1;
                        let s = *seq;
                        samples.send_modify(|sample| {
                            sample.seq = s;
                            sample.generation = generation;
                            sample.received_at = Instant::now();
                            if sample.values.len() == scratch.len() {
                                sample.values.copy_from_slice(scratch);
                            } else {
                                sample.values = scratch.to_vec();
                            }
                        });
                        if let Some(t) = &tapped {
                            t.send(Sample {
                                seq: s,
                                generation,
                                received_at: Instant::now(),
                                values: scratch.to_vec(),
                            });
                        }
                    }
                    Err(e) => return e,
                }
            }
        }
    }
}

/// One read: while paused only notices a drop; while streaming decodes the next package.
async fn read_step(
    session: &mut RtdeSession,
    paused: bool,
    outputs: &OutputRecipe,
    scratch: &mut [Value],
    timeout: Duration,
    each: Option<EachSample<'_>>,
) -> Result<Option<u64>> {
    if paused {
        session.wait_readable().await.map(|_| None)
    } else {
        session
            .next_data_each(outputs, scratch, timeout, each)
            .await
            .map(Some)
    }
}
