//! reach/step between two processes: this test binary re-runs itself as the peer
//! (`HP_IPC_CHILD=server|client`), in an isolated domain, and kills it with SIGKILL to show
//! that each side notices the other's death at once.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use hp_ipc::{
    CancelFlag, Domain, IpcError, PeerState, PeerWatch, Role, StepClient, StepRequest,
    StepResponse, StepServer, StepStatus, Strategy,
};

fn request(reach_id: u64) -> StepRequest {
    StepRequest {
        reach_id,
        iteration: 1,
        strategy: Strategy::Parallel.code(),
        q: [0.0; 6],
        dp: [0.01, 0.0, 0.0],
        resolution_rad: 1f64.to_radians(),
        threshold_m: 0.003,
        time_budget_s: 30.0,
        max_step_rad: 10f64.to_radians(),
    }
}

/// The peer process: not a test of its own (ignored unless the parent set the variables).
#[test]
#[ignore = "run by the other tests as their peer process"]
fn child_peer() {
    let (Ok(role), Ok(prefix), Ok(root)) = (
        std::env::var("HP_IPC_CHILD"),
        std::env::var("HP_IPC_PREFIX"),
        std::env::var("HP_IPC_ROOT"),
    ) else {
        return;
    };
    let domain = Domain::isolated(&prefix, std::path::Path::new(&root)).unwrap();
    match role.as_str() {
        "server" => {
            let server = StepServer::new(&domain).unwrap();
            let stop = AtomicBool::new(false);
            server
                .run(
                    |r: &StepRequest, _: &CancelFlag| {
                        if r.reach_id == 2 {
                            // Stuck until killed.
                            println!("computing");
                            loop {
                                std::thread::sleep(Duration::from_secs(1));
                            }
                        }
                        StepResponse {
                            dq: [r.dp[0]; 6],
                            ..StepResponse::no_motion(r, StepStatus::Converged)
                        }
                    },
                    &stop,
                )
                .unwrap();
        }
        "client" => {
            let mut client = StepClient::new(&domain).unwrap();
            // Blocks: the parent's handler never answers reach 3; the parent kills us.
            let _ = client.step(&request(3), Duration::from_secs(60), || false);
        }
        other => panic!("unknown child role {other}"),
    }
}

/// A child peer that is killed when the test ends, passed or failed, so no stuck peer
/// outlives its test.
struct PeerProcess(Child);

impl std::ops::Deref for PeerProcess {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for PeerProcess {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for PeerProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn_child(role: &str, t: &common::TestDomain) -> PeerProcess {
    let child = Command::new(std::env::current_exe().unwrap())
        .args([
            "child_peer",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("HP_IPC_CHILD", role)
        .env("HP_IPC_PREFIX", &t.prefix)
        .env("HP_IPC_ROOT", t.dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    PeerProcess(child)
}

/// Waits (with a deadline) until `watch` reports `want`.
fn wait_for(watch: &PeerWatch, want: PeerState, deadline: Duration) {
    let start = Instant::now();
    while watch.state().unwrap() != want {
        assert!(start.elapsed() < deadline, "peer never became {want:?}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Sends each line of the child's stdout on a channel.
fn lines(child: &mut Child) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    let out = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    rx
}

#[test]
fn hpd_notices_a_killed_learner_during_a_step() {
    let t = common::isolated("proc-srv");
    let mut child = spawn_child("server", &t);
    let out = lines(&mut child);
    let mut client = StepClient::new(&t.domain).unwrap();
    wait_for(client.learner(), PeerState::Alive, Duration::from_secs(20));
    let resp = client
        .step(&request(1), Duration::from_secs(10), || false)
        .unwrap();
    assert_eq!((resp.reach_id, resp.dq), (1, [0.01; 6]));

    let pid = child.id();
    let killer = std::thread::spawn(move || {
        // The harness prints its own lines first.
        while !out
            .recv_timeout(Duration::from_secs(20))
            .unwrap()
            .contains("computing")
        {}
        let killed_at = Instant::now();
        // SAFETY: kill(2) on our own child's pid.
        assert_eq!(unsafe { libc::kill(pid as i32, libc::SIGKILL) }, 0);
        killed_at
    });
    let err = client
        .step(&request(2), Duration::from_secs(20), || false)
        .unwrap_err();
    let noticed = Instant::now();
    let killed_at = killer.join().unwrap();
    let _ = child.wait();
    assert!(
        matches!(err, IpcError::PeerDied { reach_id: 2, .. }),
        "{err}"
    );
    assert!(
        noticed - killed_at < Duration::from_secs(1),
        "noticed after {:?}",
        noticed - killed_at
    );
    // The dead learner is gone for good: the next request is refused at once.
    let err = client
        .step(&request(3), Duration::from_secs(5), || false)
        .unwrap_err();
    assert!(matches!(err, IpcError::PeerMissing { .. }), "{err}");
}

#[test]
fn the_learner_drops_the_request_of_a_killed_hpd() {
    let t = common::isolated("proc-cli");
    let server = StepServer::new(&t.domain).unwrap();
    let (started_tx, started_rx) = mpsc::channel();
    let cancelled = Arc::new(AtomicBool::new(false));
    let saw = Arc::clone(&cancelled);
    let stop = Arc::new(AtomicBool::new(false));
    let stop_flag = Arc::clone(&stop);
    let serving = std::thread::spawn(move || {
        server.run(
            move |r: &StepRequest, c: &CancelFlag| {
                let _ = started_tx.send(r.reach_id);
                let deadline = Instant::now() + Duration::from_secs(20);
                while !c.is_cancelled() && Instant::now() < deadline {
                    std::thread::sleep(Duration::from_millis(1));
                }
                saw.store(c.is_cancelled(), Ordering::Release);
                StepResponse::no_motion(r, StepStatus::BestEffort)
            },
            &stop_flag,
        )
    });
    let mut child = spawn_child("client", &t);
    assert_eq!(started_rx.recv_timeout(Duration::from_secs(20)).unwrap(), 3);
    let daemon = PeerWatch::new(&t.domain, Role::Daemon);
    assert_eq!(daemon.state().unwrap(), PeerState::Alive);
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGKILL) }, 0);
    let _ = child.wait();
    stop.store(true, Ordering::Release);
    let stats = serving.join().unwrap().unwrap();
    assert!(
        cancelled.load(Ordering::Acquire),
        "the computation was cancelled"
    );
    assert_eq!((stats.served, stats.dropped), (0, 1));
}
