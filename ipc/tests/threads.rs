//! reach/step, robot/state and the tokio bridge between threads of one process, each test
//! in its own iceoryx2 domain.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hp_ipc::{
    AsyncStepClient, CancelFlag, IpcError, RobotState, Role, StatePublisher, StateSubscriber,
    StepClient, StepRequest, StepResponse, StepServer, StepStatus, Strategy, TelemetrySubscriber,
    Wait,
};

fn request(reach_id: u64, iteration: u32) -> StepRequest {
    StepRequest {
        reach_id,
        iteration,
        strategy: Strategy::Parallel.code(),
        q: [0.1, -2.0, -1.0, -1.5, 1.5, 2.0],
        dp: [0.01, -0.02, 0.003],
        resolution_rad: 1f64.to_radians(),
        threshold_m: 0.00291,
        time_budget_s: 2.0,
        max_step_rad: 10f64.to_radians(),
    }
}

/// A handler that answers dq = dp padded with zeros, so the test can check the data path.
fn echo(r: &StepRequest, _: &CancelFlag) -> StepResponse {
    StepResponse {
        dq: [r.dp[0], r.dp[1], r.dp[2], 0.0, 0.0, r.q[5]],
        status: StepStatus::Converged.code(),
        strategy_used: Strategy::Strategy1.code(),
        predicted_residual_m: 1e-4,
        solver_iterations: 7,
        ..StepResponse::no_motion(r, StepStatus::Converged)
    }
}

struct Running {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<hp_ipc::ServerStats, IpcError>>>,
}

impl Running {
    fn start<H: hp_ipc::StepHandler>(domain: &hp_ipc::Domain, handler: H) -> Running {
        Running::start_waiting(domain, handler, Wait::Events)
    }

    fn start_waiting<H: hp_ipc::StepHandler>(
        domain: &hp_ipc::Domain,
        handler: H,
        wait: Wait,
    ) -> Running {
        let server = StepServer::new(domain).expect("server").with_wait(wait);
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::spawn(move || server.run(handler, &flag));
        Running {
            stop,
            thread: Some(thread),
        }
    }

    fn stop(mut self) -> hp_ipc::ServerStats {
        self.stop.store(true, Ordering::Release);
        self.thread
            .take()
            .expect("running")
            .join()
            .expect("server thread")
            .expect("server result")
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[test]
fn a_step_round_trips_with_its_data() {
    let t = common::isolated("echo");
    let server = Running::start(&t.domain, echo);
    let mut client = StepClient::new(&t.domain).unwrap();
    for i in 1..=20 {
        let r = request(3, i);
        let resp = client.step(&r, Duration::from_secs(5), || false).unwrap();
        assert_eq!((resp.reach_id, resp.iteration), (3, i));
        assert_eq!(resp.dq, [0.01, -0.02, 0.003, 0.0, 0.0, 2.0]);
        assert_eq!(resp.status(), Some(StepStatus::Converged));
        assert_eq!(resp.strategy_used(), Some(Strategy::Strategy1));
        assert_eq!(resp.solver_iterations, 7);
    }
    let stats = server.stop();
    assert_eq!(stats.served, 20);
    assert_eq!(stats.dropped, 0);
}

#[test]
fn no_learner_is_an_error_at_once() {
    let t = common::isolated("missing");
    let mut client = StepClient::new(&t.domain).unwrap();
    let start = Instant::now();
    let err = client
        .step(&request(1, 1), Duration::from_secs(5), || false)
        .unwrap_err();
    assert!(
        matches!(
            err,
            IpcError::PeerMissing {
                peer: "hp-learner",
                ..
            }
        ),
        "{err}"
    );
    assert!(start.elapsed() < Duration::from_secs(1));
}

#[test]
fn a_garbled_request_is_rejected_without_motion() {
    let t = common::isolated("reject");
    let called = Arc::new(AtomicBool::new(false));
    let seen = Arc::clone(&called);
    let server = Running::start(&t.domain, move |r: &StepRequest, c: &CancelFlag| {
        seen.store(true, Ordering::Release);
        echo(r, c)
    });
    let mut client = StepClient::new(&t.domain).unwrap();
    let mut bad = request(2, 1);
    bad.dp[0] = f64::NAN;
    let resp = client.step(&bad, Duration::from_secs(5), || false).unwrap();
    assert_eq!(resp.status(), Some(StepStatus::Rejected));
    assert_eq!(resp.dq, [0.0; 6]);
    let mut huge = request(2, 2);
    huge.time_budget_s = 1e308;
    let resp = client
        .step(&huge, Duration::from_secs(5), || false)
        .unwrap();
    assert_eq!(resp.status(), Some(StepStatus::Rejected));
    assert!(
        !called.load(Ordering::Acquire),
        "the handler must not see bad requests"
    );
    assert_eq!(server.stop().rejected, 2);
}

#[test]
fn an_abandoned_request_is_cancelled_and_dropped_then_the_next_is_served() {
    let t = common::isolated("abandon");
    let cancelled = Arc::new(AtomicBool::new(false));
    let saw = Arc::clone(&cancelled);
    let server = Running::start(&t.domain, move |r: &StepRequest, c: &CancelFlag| {
        if r.reach_id == 1 {
            // A computation that only ends when it is cancelled.
            let deadline = Instant::now() + Duration::from_secs(10);
            while !c.is_cancelled() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(1));
            }
            saw.store(c.is_cancelled(), Ordering::Release);
        }
        echo(r, c)
    });
    let telemetry = TelemetrySubscriber::new(&t.domain, Role::Daemon).unwrap();
    let mut client = StepClient::new(&t.domain).unwrap();
    let err = client
        .step(&request(1, 1), Duration::from_millis(100), || false)
        .unwrap_err();
    assert!(
        matches!(err, IpcError::Timeout { reach_id: 1, .. }),
        "{err}"
    );
    // The next reach is served once the worker has given up on the abandoned one.
    let resp = client
        .step(&request(2, 1), Duration::from_secs(10), || false)
        .unwrap();
    assert_eq!(resp.reach_id, 2);
    assert!(
        cancelled.load(Ordering::Acquire),
        "the handler saw the cancellation"
    );
    let stats = server.stop();
    assert_eq!((stats.served, stats.dropped), (1, 1));
    let records = telemetry.drain().unwrap();
    assert!(records
        .iter()
        .any(|r| r.reach_id == 1 && r.status == hp_ipc::Telemetry::DROPPED));
    assert!(records.iter().any(|r| r.reach_id == 2 && r.served == 1));
}

#[test]
fn cancelling_returns_promptly() {
    let t = common::isolated("cancel");
    let _server = Running::start(&t.domain, |r: &StepRequest, c: &CancelFlag| {
        while !c.is_cancelled() {
            std::thread::sleep(Duration::from_millis(1));
        }
        echo(r, c)
    });
    let mut client = StepClient::new(&t.domain).unwrap();
    let start = Instant::now();
    let err = client
        .step(&request(1, 1), Duration::from_secs(10), || {
            start.elapsed() > Duration::from_millis(30)
        })
        .unwrap_err();
    assert!(matches!(err, IpcError::Cancelled { .. }), "{err}");
    assert!(start.elapsed() < Duration::from_secs(2));
}

/// Busy polling on either side or both: the same answers, and an abandoned request is still
/// cancelled and dropped.
#[test]
fn busy_polling_sides_serve_and_drop_like_sleeping_ones() {
    for (server_wait, client_wait) in [
        (Wait::BusyPoll, Wait::BusyPoll),
        (Wait::BusyPoll, Wait::Events),
        (Wait::Events, Wait::BusyPoll),
    ] {
        let t = common::isolated("busy");
        let server = Running::start_waiting(
            &t.domain,
            |r: &StepRequest, c: &CancelFlag| {
                if r.reach_id == 1 {
                    while !c.is_cancelled() {
                        std::thread::sleep(Duration::from_millis(1));
                    }
                }
                echo(r, c)
            },
            server_wait,
        );
        let mut client = StepClient::new(&t.domain).unwrap().with_wait(client_wait);
        let err = client
            .step(&request(1, 1), Duration::from_millis(50), || false)
            .unwrap_err();
        assert!(
            matches!(err, IpcError::Timeout { reach_id: 1, .. }),
            "{err}"
        );
        for i in 1..=20 {
            let resp = client
                .step(&request(2, i), Duration::from_secs(5), || false)
                .unwrap();
            assert_eq!((resp.reach_id, resp.iteration), (2, i));
            assert_eq!(resp.dq, [0.01, -0.02, 0.003, 0.0, 0.0, 2.0]);
        }
        let stats = server.stop();
        assert_eq!(
            (stats.served, stats.dropped),
            (20, 1),
            "{server_wait:?} server, {client_wait:?} client"
        );
    }
}

#[test]
fn robot_state_readers_get_the_latest_sample() {
    let t = common::isolated("state");
    let publisher = StatePublisher::new(&t.domain).unwrap();
    let subscriber = StateSubscriber::new(&t.domain, Role::Learner).unwrap();
    assert_eq!(subscriber.latest().unwrap(), None);
    for seq in 1..=10u64 {
        publisher
            .publish(&RobotState {
                seq,
                q: [seq as f64; 6],
                safety_mode: 1,
                ..Default::default()
            })
            .unwrap();
    }
    let s = subscriber
        .wait_latest(Duration::from_secs(5))
        .unwrap()
        .unwrap();
    assert_eq!(s.seq, 10);
    assert_eq!(s.q, [10.0; 6]);
    assert_eq!(
        subscriber.wait_latest(Duration::from_millis(10)).unwrap(),
        None
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_tokio_bridge_steps_and_abandons_on_drop() {
    let t = common::isolated("async");
    let cancelled = Arc::new(AtomicBool::new(false));
    let saw = Arc::clone(&cancelled);
    let _server = Running::start(&t.domain, move |r: &StepRequest, c: &CancelFlag| {
        if r.reach_id == 9 {
            while !c.is_cancelled() {
                std::thread::sleep(Duration::from_millis(1));
            }
            saw.store(true, Ordering::Release);
        }
        echo(r, c)
    });
    let client = AsyncStepClient::spawn(&t.domain).unwrap();
    assert!(client.learner().require_alive().is_ok());
    let resp = client
        .step(request(4, 1), Duration::from_secs(5))
        .await
        .unwrap();
    assert_eq!(resp.reach_id, 4);
    // A request whose future is dropped (here by a tokio timeout) is abandoned.
    let abandoned = tokio::time::timeout(
        Duration::from_millis(50),
        client.step(request(9, 1), Duration::from_secs(30)),
    )
    .await;
    assert!(abandoned.is_err());
    let resp = client
        .step(request(5, 1), Duration::from_secs(10))
        .await
        .unwrap();
    assert_eq!(resp.reach_id, 5);
    assert!(cancelled.load(Ordering::Acquire));
}
