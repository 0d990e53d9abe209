//! Round trip of one `reach/step` request excluding compute: StepClient → StepServer (two
//! event wake-ups) → a handler that answers at once → StepClient.
//!
//! `cargo bench -p hp-ipc --bench step_round_trip` runs criterion's estimate, then prints
//! JSON lines of percentiles: 20 000 step round trips back to back, 5 000 each after a 2 ms
//! pause (the p99 goal is 100 µs), the same two with both sides busy polling
//! ([`Wait::BusyPoll`]), the same two for a bare iceoryx2 event ping-pong between
//! two threads (the floor under any round trip woken by iceoryx2 events), and for a std
//! channel ping-pong (a futex: the floor under any round trip that sleeps between wake-ups).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{criterion_group, Criterion};
use hp_ipc::{
    CancelFlag, Domain, StepClient, StepRequest, StepResponse, StepServer, StepStatus, Wait,
};

struct Rig {
    client: StepClient,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    // Last: fields drop in order, and the ports need their files until they are gone.
    _dir: tempfile::TempDir,
}

impl Rig {
    fn new(wait: Wait) -> Rig {
        let dir = tempfile::tempdir().expect("temp dir");
        let prefix = format!("bench-{}", std::process::id());
        let domain = Domain::isolated(&prefix, dir.path()).expect("domain");
        let server = StepServer::new(&domain).expect("server").with_wait(wait);
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let _ = server.run(
                |r: &StepRequest, _: &CancelFlag| StepResponse::no_motion(r, StepStatus::Converged),
                &flag,
            );
        });
        let client = StepClient::new(&domain).expect("client").with_wait(wait);
        Rig {
            client,
            stop,
            thread: Some(thread),
            _dir: dir,
        }
    }

    fn round_trip(&mut self, iteration: u32) -> Duration {
        let request = StepRequest {
            reach_id: 1,
            iteration,
            strategy: 0,
            q: [0.0; 6],
            dp: [0.01, 0.0, 0.0],
            resolution_rad: 0.1f64.to_radians(),
            threshold_m: 0.0003,
            time_budget_s: 1.0,
            max_step_rad: 10f64.to_radians(),
        };
        let start = Instant::now();
        let response = self
            .client
            .step(&request, Duration::from_secs(5), || false)
            .expect("step");
        let took = start.elapsed();
        assert_eq!(response.iteration, iteration);
        took
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn criterion_round_trip(c: &mut Criterion) {
    let mut rig = Rig::new(Wait::Events);
    let mut i = 0u32;
    c.bench_function("step_round_trip", |b| {
        b.iter(|| {
            i = i.wrapping_add(1);
            rig.round_trip(i)
        })
    });
}

/// Percentiles of `n` runs of `op`, each after `pause`: back to back (`pause` zero) both
/// threads stay warm; after a pause both sleep, as at a real step, which comes after a move.
fn percentiles(name: &str, n: usize, pause: Duration, mut op: impl FnMut(u32) -> Duration) {
    for i in 0..2_000 {
        op(i);
    }
    let mut us: Vec<f64> = (0..n)
        .map(|i| {
            if !pause.is_zero() {
                std::thread::sleep(pause);
            }
            op(i as u32).as_secs_f64() * 1e6
        })
        .collect();
    us.sort_by(f64::total_cmp);
    let at = |p: f64| us[((us.len() as f64 - 1.0) * p).round() as usize];
    println!(
        "{{\"bench\":\"{name}\",\"samples\":{n},\"pause_ms\":{},\"p50_us\":{:.1},\"p90_us\":{:.1},\"p99_us\":{:.1},\"p999_us\":{:.1},\"max_us\":{:.1},\"mean_us\":{:.1}}}",
        pause.as_millis(),
        at(0.5),
        at(0.9),
        at(0.99),
        at(0.999),
        us[us.len() - 1],
        us.iter().sum::<f64>() / us.len() as f64
    );
}

/// Two event services between this thread and an echo thread: notify, wait for the echo.
struct EventPingPong {
    ping: iceoryx2::port::notifier::Notifier<hp_ipc::Svc>,
    pong: iceoryx2::port::listener::Listener<hp_ipc::Svc>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    _node: iceoryx2::node::Node<hp_ipc::Svc>,
    _dir: tempfile::TempDir,
}

impl EventPingPong {
    fn new() -> EventPingPong {
        let dir = tempfile::tempdir().expect("temp dir");
        let domain = Domain::isolated(&format!("bench-events-{}", std::process::id()), dir.path())
            .expect("domain");
        let node = domain.create_node(hp_ipc::Role::Daemon).expect("node");
        let event = |name: &str| {
            node.service_builder(&domain.service_name(name).expect("name"))
                .event()
                .open_or_create()
                .expect("event service")
        };
        let (ping, pong) = (event("ping"), event("pong"));
        let echo_listener = ping.listener_builder().create().expect("listener");
        let echo_notifier = pong.notifier_builder().create().expect("notifier");
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            while !flag.load(Ordering::Acquire) {
                let mut woken = false;
                let _ = echo_listener.timed_wait(|_| woken = true, Duration::from_millis(20));
                if woken {
                    let _ = echo_notifier.notify();
                }
            }
        });
        EventPingPong {
            ping: ping.notifier_builder().create().expect("notifier"),
            pong: pong.listener_builder().create().expect("listener"),
            stop,
            thread: Some(thread),
            _node: node,
            _dir: dir,
        }
    }

    fn round_trip(&mut self) -> Duration {
        let start = Instant::now();
        self.ping.notify().expect("notify");
        let mut woken = false;
        while !woken {
            self.pong
                .timed_wait(|_| woken = true, Duration::from_millis(20))
                .expect("wait");
        }
        start.elapsed()
    }
}

impl Drop for EventPingPong {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(Duration::from_secs(5));
    targets = criterion_round_trip
}

/// A std channel ping-pong with an echo thread: futex wake-ups, no iceoryx2.
struct ThreadPingPong {
    ping: std::sync::mpsc::Sender<u32>,
    pong: std::sync::mpsc::Receiver<u32>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ThreadPingPong {
    fn new() -> ThreadPingPong {
        let (ping, echo_rx) = std::sync::mpsc::channel::<u32>();
        let (echo_tx, pong) = std::sync::mpsc::channel::<u32>();
        let thread = std::thread::spawn(move || {
            while let Ok(v) = echo_rx.recv() {
                if echo_tx.send(v).is_err() {
                    break;
                }
            }
        });
        ThreadPingPong {
            ping,
            pong,
            thread: Some(thread),
        }
    }

    fn round_trip(&mut self, i: u32) -> Duration {
        let start = Instant::now();
        self.ping.send(i).expect("send");
        let back = self.pong.recv().expect("echo");
        let took = start.elapsed();
        assert_eq!(back, i);
        took
    }
}

impl Drop for ThreadPingPong {
    fn drop(&mut self) {
        // Closing the channel ends the echo thread.
        let (closed, _) = std::sync::mpsc::channel();
        self.ping = closed;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// [`percentiles`] back to back (20 000 runs), then each after a 2 ms pause (5 000 runs).
fn warm_and_after_pause(name: &str, mut op: impl FnMut(u32) -> Duration) {
    percentiles(name, 20_000, Duration::ZERO, &mut op);
    percentiles(
        &format!("{name}_after_pause"),
        5_000,
        Duration::from_millis(2),
        &mut op,
    );
}

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    let mut rig = Rig::new(Wait::Events);
    warm_and_after_pause("step_round_trip", |i| rig.round_trip(i));
    drop(rig);
    let mut rig = Rig::new(Wait::BusyPoll);
    warm_and_after_pause("step_round_trip_busy_poll", |i| rig.round_trip(i));
    drop(rig);
    let mut events = EventPingPong::new();
    warm_and_after_pause("event_round_trip", |_| events.round_trip());
    drop(events);
    let mut threads = ThreadPingPong::new();
    warm_and_after_pause("thread_round_trip", |i| threads.round_trip(i));
}
