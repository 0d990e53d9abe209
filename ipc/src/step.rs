//! `reach/step` request-response with event wake-ups: [`StepClient`] (hpd) and
//! [`StepServer`] (hp-learner).
//!
//! iceoryx2 has no blocking receive, so each direction pairs the request-response service
//! with an event service: the client notifies `reach/step/request` after sending, the server
//! notifies `reach/step/response` after answering. Both sides wait with timeouts in short
//! slices; the peer's liveness is looked at while waiting, never before a request goes out
//! (hpd checks the learner before a reach moves the arm).
//!
//! Abandoning a request is dropping it: when hpd gives up on a step (stop, timeout, a reach
//! ended) its `PendingResponse` goes out of scope, the server's `ActiveRequest` reports
//! `!is_connected()`, and the server cancels the computation and answers nothing.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex, Weak};
use std::time::{Duration, Instant};

use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::domain::names;
use crate::telemetry::TelemetryPublisher;
use crate::{
    now_ns, Domain, IpcError, PeerState, PeerWatch, Role, StepRequest, StepResponse, StepStatus,
    Svc, Telemetry,
};

type StepClientPort = Client<Svc, StepRequest, (), StepResponse, ()>;
type StepServerPort = Server<Svc, StepRequest, (), StepResponse, ()>;

/// How often a waiting side looks at cancellation.
pub const POLL_SLICE: Duration = Duration::from_millis(5);

/// How often a waiting side looks at the peer's liveness. Listing the nodes costs about
/// 0.2 ms (`PeerWatch::state`, p50 174 µs here), more than a whole round trip, so it stays
/// off the path of a request: at most once in this slice, while waiting.
pub const LIVENESS_SLICE: Duration = Duration::from_millis(50);

/// How a side waits for the other. Either side may use either; they interoperate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wait {
    /// Sleep until the peer's event wakes the thread: no CPU while idle, but a wake-up on a
    /// virtual machine's idle CPU can take hundreds of microseconds (the round-trip bench
    /// measures the floor).
    #[default]
    Events,
    /// Poll without sleeping: a round trip in tens of microseconds, for one CPU kept busy
    /// on each side that polls, all the time (the learner) or while a step is out (hpd).
    BusyPoll,
}

struct Endpoints {
    node: Node<Svc>,
    request_notifier: Notifier<Svc>,
    request_listener: Listener<Svc>,
    response_notifier: Notifier<Svc>,
    response_listener: Listener<Svc>,
}

fn open_events(domain: &Domain, role: Role) -> Result<Endpoints, IpcError> {
    let node = domain.create_node(role)?;
    let open = |suffix: &str| {
        node.service_builder(&domain.service_name(suffix)?)
            .event()
            .open_or_create()
            .map_err(|e| IpcError::iox(format!("open event service {suffix}"), e))
    };
    let req = open(names::REACH_STEP_REQUEST_EVENT)?;
    let resp = open(names::REACH_STEP_RESPONSE_EVENT)?;
    let notifier = |f: &iceoryx2::service::port_factory::event::PortFactory<Svc>, what: &str| {
        f.notifier_builder()
            .create()
            .map_err(|e| IpcError::iox(format!("create notifier {what}"), e))
    };
    let listener = |f: &iceoryx2::service::port_factory::event::PortFactory<Svc>, what: &str| {
        f.listener_builder()
            .create()
            .map_err(|e| IpcError::iox(format!("create listener {what}"), e))
    };
    Ok(Endpoints {
        request_notifier: notifier(&req, "request")?,
        request_listener: listener(&req, "request")?,
        response_notifier: notifier(&resp, "response")?,
        response_listener: listener(&resp, "response")?,
        node,
    })
}

fn open_step_service(
    node: &Node<Svc>,
    domain: &Domain,
) -> Result<
    iceoryx2::service::port_factory::request_response::PortFactory<
        Svc,
        StepRequest,
        (),
        StepResponse,
        (),
    >,
    IpcError,
> {
    node.service_builder(&domain.service_name(names::REACH_STEP)?)
        .request_response::<StepRequest, StepResponse>()
        .max_active_requests_per_client(4)
        .max_response_buffer_size(2)
        .max_servers(2)
        .max_clients(4)
        .open_or_create()
        .map_err(|e| IpcError::iox("open service reach/step", e))
}

/// hpd's side of `reach/step`: one request at a time, blocking, with liveness and cancel.
///
/// Blocking on purpose (iceoryx2 has no async API); [`crate::AsyncStepClient`] runs it on
/// its own thread for tokio.
pub struct StepClient {
    ends: Endpoints,
    client: StepClientPort,
    learner: PeerWatch,
    wait: Wait,
}

impl std::fmt::Debug for StepClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StepClient")
            .field("learner", &self.learner)
            .finish_non_exhaustive()
    }
}

impl StepClient {
    /// How long a request waits for a live learner's server to appear.
    pub const SERVER_STARTUP_WAIT: Duration = Duration::from_secs(2);

    /// Opens (or creates) the services of `domain` as hpd.
    pub fn new(domain: &Domain) -> Result<Self, IpcError> {
        let ends = open_events(domain, Role::Daemon)?;
        let service = open_step_service(&ends.node, domain)?;
        let client = service
            .client_builder()
            .create()
            .map_err(|e| IpcError::iox("create reach/step client", e))?;
        Ok(StepClient {
            ends,
            client,
            learner: PeerWatch::new(domain, Role::Learner),
            wait: Wait::Events,
        })
    }

    /// This client, waiting for responses the way `wait` says.
    pub fn with_wait(mut self, wait: Wait) -> Self {
        self.wait = wait;
        self
    }

    /// The learner's liveness watch.
    pub fn learner(&self) -> &PeerWatch {
        &self.learner
    }

    /// Sends `request` and waits for its response until `timeout`, returning early with an
    /// error when the learner is missing or dies (seen within [`LIVENESS_SLICE`]), drops the
    /// request, or `cancelled()` returns true (it is polled every [`POLL_SLICE`]; dropping
    /// the request tells the learner to stop).
    pub fn step(
        &mut self,
        request: &StepRequest,
        timeout: Duration,
        cancelled: impl Fn() -> bool,
    ) -> Result<StepResponse, IpcError> {
        let start = Instant::now();
        let (reach_id, iteration) = (request.reach_id, request.iteration);
        // Drop any stale wake-ups of earlier, abandoned requests.
        let _ = self.ends.response_listener.try_wait(|_| {});
        let mut pending = self
            .client
            .send_copy(*request)
            .map_err(|e| IpcError::iox("send step request", e))?;
        while pending.number_of_server_connections() == 0 {
            // The learner's node is alive but its server is not (yet) connected to us: it is
            // starting, or this client predates it. Connect and resend, for a short while.
            drop(pending);
            if start.elapsed() >= timeout.min(Self::SERVER_STARTUP_WAIT) {
                return Err(IpcError::PeerMissing {
                    peer: Role::Learner.process(),
                    node: self.learner.node_name(),
                });
            }
            std::thread::sleep(POLL_SLICE);
            self.learner.require_alive()?;
            self.client
                .update_connections()
                .map_err(|e| IpcError::iox("connect to the learner", e))?;
            pending = self
                .client
                .send_copy(*request)
                .map_err(|e| IpcError::iox("send step request", e))?;
        }
        self.ends
            .request_notifier
            .notify()
            .map_err(|e| IpcError::iox("notify step request", e))?;
        let mut last_check = Instant::now();
        loop {
            // Read the connection state before receiving: the server answers, then drops
            // its side, so a response sent before the disconnect is always seen.
            let connected = pending.is_connected();
            if let Some(response) = pending
                .receive()
                .map_err(|e| IpcError::iox("receive step response", e))?
            {
                let r = *response.payload();
                if r.reach_id != reach_id || r.iteration != iteration {
                    return Err(IpcError::Mismatch {
                        want_reach: reach_id,
                        want_iteration: iteration,
                        got_reach: r.reach_id,
                        got_iteration: r.iteration,
                    });
                }
                return Ok(r);
            }
            if !connected {
                return Err(match self.learner.state()? {
                    PeerState::Alive => IpcError::Dropped {
                        reach_id,
                        iteration,
                    },
                    _ => IpcError::PeerDied {
                        peer: Role::Learner.process(),
                        reach_id,
                        iteration,
                    },
                });
            }
            if cancelled() {
                return Err(IpcError::Cancelled {
                    reach_id,
                    iteration,
                });
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Err(IpcError::Timeout {
                    reach_id,
                    iteration,
                    waited,
                });
            }
            if last_check.elapsed() >= LIVENESS_SLICE {
                last_check = Instant::now();
                if self.learner.state()? != PeerState::Alive {
                    return Err(IpcError::PeerDied {
                        peer: Role::Learner.process(),
                        reach_id,
                        iteration,
                    });
                }
            }
            match self.wait {
                Wait::Events => {
                    let slice = POLL_SLICE.min(timeout - waited);
                    self.ends
                        .response_listener
                        .timed_wait(|_| {}, slice)
                        .map_err(|e| IpcError::iox("wait for step response", e))?;
                }
                Wait::BusyPoll => std::hint::spin_loop(),
            }
        }
    }
}

/// Flag a handler polls to learn that its request was abandoned.
#[derive(Debug, Clone, Default)]
pub struct CancelFlag(Arc<AtomicBool>);

impl CancelFlag {
    /// A flag that is not set.
    pub fn new() -> Self {
        CancelFlag::default()
    }

    /// Whether the computation should stop now.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Acquire)
    }

    /// Asks the computation to stop.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Release)
    }

    /// The shared atomic, for APIs that take `&AtomicBool`.
    pub fn as_atomic(&self) -> &AtomicBool {
        &self.0
    }
}

/// Computes one step. Runs on the thread that serves; may spawn threads of its own.
/// Must return soon after `cancel` is set (the answer is then discarded).
pub trait StepHandler: Send + Sync + 'static {
    /// The response to a validated request.
    fn handle(&self, request: &StepRequest, cancel: &CancelFlag) -> StepResponse;
}

impl<F> StepHandler for F
where
    F: Fn(&StepRequest, &CancelFlag) -> StepResponse + Send + Sync + 'static,
{
    fn handle(&self, request: &StepRequest, cancel: &CancelFlag) -> StepResponse {
        self(request, cancel)
    }
}

/// Counters of a [`StepServer`] run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServerStats {
    /// Requests answered (any status).
    pub served: u64,
    /// Requests dropped because hpd had abandoned them (or died).
    pub dropped: u64,
    /// Requests answered with [`StepStatus::Rejected`].
    pub rejected: u64,
}

/// hp-learner's side of `reach/step`: validates, computes on the thread that serves, answers,
/// drops requests hpd abandoned, publishes [`Telemetry`].
pub struct StepServer {
    ends: Endpoints,
    server: StepServerPort,
    telemetry: TelemetryPublisher,
    daemon: PeerWatch,
    stats: ServerStats,
    wait: Wait,
}

impl std::fmt::Debug for StepServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StepServer")
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

type ActiveStep = iceoryx2::active_request::ActiveRequest<Svc, StepRequest, (), StepResponse, ()>;

/// One computation for the watcher: the request (behind a mutex: iceoryx2's active request
/// is `Send`, not `Sync`), its cancel flag, and whether the handler has returned. The
/// watcher holds the request weakly: the serving thread frees it as soon as it has
/// answered, because the server may borrow only a few requests at a time.
struct Watch {
    active: Weak<Mutex<ActiveStep>>,
    cancel: CancelFlag,
    finished: Arc<AtomicBool>,
    deadline: Instant,
}

/// How often the watcher looks at a running computation's request.
const WATCH_SLICE: Duration = Duration::from_millis(1);

/// How often an idle watcher sweeps up a dead hpd's node.
const SWEEP_INTERVAL: Duration = Duration::from_millis(200);

/// The watcher thread: for each computation, until the handler returns, cancels it when hpd
/// abandons the request or dies, when `stop` is set, or past its deadline.
///
/// Sleeping on the channel, the watcher is woken by every request; polling it (`wait` busy)
/// it is never woken, so that it takes no CPU from the polling threads at the moment a
/// request comes (a wake-up there cost 20 µs at p50 and 100 µs at p99).
fn watch(watches: mpsc::Receiver<Watch>, daemon: &PeerWatch, stop: &AtomicBool, wait: Wait) {
    let mut last_sweep = Instant::now();
    loop {
        let next = match wait {
            Wait::Events => watches.recv_timeout(SWEEP_INTERVAL),
            Wait::BusyPoll => match watches.try_recv() {
                Ok(w) => Ok(w),
                Err(mpsc::TryRecvError::Empty) => {
                    std::thread::sleep(WATCH_SLICE);
                    Err(mpsc::RecvTimeoutError::Timeout)
                }
                Err(mpsc::TryRecvError::Disconnected) => Err(mpsc::RecvTimeoutError::Disconnected),
            },
        };
        let w = match next {
            Ok(w) => w,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if last_sweep.elapsed() >= SWEEP_INTERVAL {
                    // Cleans up a dead hpd's node, which disconnects its requests; here,
                    // not on the serving thread, where it would hold up a request.
                    last_sweep = Instant::now();
                    let _ = daemon.state();
                }
                continue;
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        let mut last_check = Instant::now();
        while !w.finished.load(Ordering::Acquire) {
            let Some(active) = w.active.upgrade() else {
                break;
            };
            let connected = active.lock().map(|a| a.is_connected()).unwrap_or(false);
            drop(active);
            if !connected || stop.load(Ordering::Acquire) || Instant::now() > w.deadline {
                w.cancel.cancel();
                break;
            }
            if last_check.elapsed() > LIVENESS_SLICE {
                last_check = Instant::now();
                match daemon.state() {
                    Ok(PeerState::Alive) => {}
                    Ok(state) => {
                        tracing::info!(?state, "hpd is gone: cancelling its step");
                        w.cancel.cancel();
                        break;
                    }
                    Err(e) => {
                        tracing::warn!(
                            "cannot tell whether hpd is alive ({e}): cancelling its step"
                        );
                        w.cancel.cancel();
                        break;
                    }
                }
            }
            std::thread::sleep(WATCH_SLICE);
        }
    }
}

impl StepServer {
    /// How long past its time budget a computation may run before it is cancelled.
    pub const BUDGET_GRACE: Duration = Duration::from_millis(500);

    /// Opens (or creates) the services of `domain` as the learner.
    pub fn new(domain: &Domain) -> Result<Self, IpcError> {
        let ends = open_events(domain, Role::Learner)?;
        let service = open_step_service(&ends.node, domain)?;
        let server = service
            .server_builder()
            .create()
            .map_err(|e| IpcError::iox("create reach/step server", e))?;
        let telemetry = TelemetryPublisher::new(&ends.node, domain)?;
        Ok(StepServer {
            ends,
            server,
            telemetry,
            daemon: PeerWatch::new(domain, Role::Daemon),
            stats: ServerStats::default(),
            wait: Wait::Events,
        })
    }

    /// This server, waiting for requests the way `wait` says.
    pub fn with_wait(mut self, wait: Wait) -> Self {
        self.wait = wait;
        self
    }

    /// Serves until `stop` becomes true; returns the counters.
    ///
    /// The handler runs on this thread, so a request costs two wake-ups end to end (the
    /// learner's on the request, hpd's on the response); a watcher thread beside it cancels
    /// a computation whose request hpd abandoned, whose hpd died, or that overran its budget.
    pub fn run<H: StepHandler>(
        mut self,
        handler: H,
        stop: &AtomicBool,
    ) -> Result<ServerStats, IpcError> {
        let daemon = self.daemon.clone();
        let wait = self.wait;
        std::thread::scope(|scope| {
            let (watch_tx, watch_rx) = mpsc::channel::<Watch>();
            std::thread::Builder::new()
                .name("step-watch".into())
                .spawn_scoped(scope, move || watch(watch_rx, &daemon, stop, wait))
                .map_err(|e| IpcError::iox("spawn step watcher", e))?;
            let mut last_clear = Instant::now();
            loop {
                if stop.load(Ordering::Acquire) {
                    break Ok(self.stats);
                }
                let waited = match self.wait {
                    Wait::Events => self
                        .ends
                        .request_listener
                        .timed_wait(|_| {}, Duration::from_millis(20)),
                    Wait::BusyPoll if last_clear.elapsed() > Duration::from_millis(1) => {
                        // Clears the client's wake-ups, which nobody waits for here.
                        last_clear = Instant::now();
                        self.ends.request_listener.try_wait(|_| {})
                    }
                    Wait::BusyPoll => {
                        std::hint::spin_loop();
                        Ok(0)
                    }
                };
                if let Err(e) = waited {
                    break Err(IpcError::iox("wait for step requests", e));
                }
                if let Err(e) = self.drain(&handler, &watch_tx) {
                    break Err(e);
                }
            }
            // Dropping `watch_tx` here ends the watcher before the scope joins it.
        })
    }

    fn drain<H: StepHandler>(
        &mut self,
        handler: &H,
        watch_tx: &mpsc::Sender<Watch>,
    ) -> Result<(), IpcError> {
        while let Some(active) = self
            .server
            .receive()
            .map_err(|e| IpcError::iox("receive step request", e))?
        {
            let request = *active.payload();
            if !active.is_connected() {
                self.dropped(&request);
                continue;
            }
            if let Err(fault) = request.validate() {
                tracing::warn!(
                    reach = request.reach_id,
                    iteration = request.iteration,
                    "rejected step request: {fault}"
                );
                self.stats.rejected += 1;
                self.answer(
                    &active,
                    StepResponse::no_motion(&request, StepStatus::Rejected),
                )?;
                continue;
            }
            let active = Arc::new(Mutex::new(active));
            let cancel = CancelFlag::new();
            let finished = Arc::new(AtomicBool::new(false));
            watch_tx
                .send(Watch {
                    active: Arc::downgrade(&active),
                    cancel: cancel.clone(),
                    finished: Arc::clone(&finished),
                    deadline: Instant::now()
                        + Duration::from_secs_f64(request.time_budget_s)
                        + Self::BUDGET_GRACE,
                })
                .map_err(|_| IpcError::BridgeClosed)?;
            let mut response = handler.handle(&request, &cancel);
            finished.store(true, Ordering::Release);
            let active = active
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner());
            if cancel.is_cancelled() || !active.is_connected() {
                self.dropped(&request);
                continue;
            }
            response.reach_id = request.reach_id;
            response.iteration = request.iteration;
            self.answer(&active, response)?;
        }
        Ok(())
    }

    fn answer(
        &mut self,
        active: &iceoryx2::active_request::ActiveRequest<Svc, StepRequest, (), StepResponse, ()>,
        response: StepResponse,
    ) -> Result<(), IpcError> {
        active
            .send_copy(response)
            .map_err(|e| IpcError::iox("send step response", e))?;
        self.ends
            .response_notifier
            .notify()
            .map_err(|e| IpcError::iox("notify step response", e))?;
        self.stats.served += 1;
        self.telemetry.publish(&Telemetry {
            stamp_ns: now_ns(),
            reach_id: response.reach_id,
            iteration: response.iteration,
            status: response.status,
            strategy_used: response.strategy_used,
            solver_iterations: response.solver_iterations,
            predicted_residual_m: response.predicted_residual_m,
            compute_s: response.compute_s,
            served: self.stats.served,
            dropped: self.stats.dropped,
        });
        Ok(())
    }

    fn dropped(&mut self, request: &StepRequest) {
        self.stats.dropped += 1;
        tracing::info!(
            reach = request.reach_id,
            iteration = request.iteration,
            "dropped a step request hpd abandoned"
        );
        self.telemetry.publish(&Telemetry {
            stamp_ns: now_ns(),
            reach_id: request.reach_id,
            iteration: request.iteration,
            status: Telemetry::DROPPED,
            served: self.stats.served,
            dropped: self.stats.dropped,
            ..Default::default()
        });
    }
}
