//! Every port admits clients under one accept policy: a client that floods or holds
//! connections from its address keeps clients at other addresses served, as a controller
//! serves several hosts; and a connection that carries nothing for the idle timeout is
//! closed. Real sockets; the flooding client binds another loopback address (127.0.0.2).

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::time::Duration;

use hp_arm::RobotModel;
use hp_mock_robot::{AcceptPolicy, MockConfig, MockUr3, Ports};
use hp_rtde::rtde::RequestProtocolVersion;
use hp_rtde::rtde::{self, ClientPackage, ControllerPackage, ProtocolVersion};
use hp_stereo::wire::{FrameReply, GrabRequest};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpSocket, TcpStream};
use tokio::time::timeout;

const DEADLINE: Duration = Duration::from_secs(10);

async fn start(policy: AcceptPolicy) -> MockUr3 {
    let mut config = MockConfig::for_tests(RobotModel::Ur3e);
    config.accept = policy;
    MockUr3::start(config).await.unwrap()
}

/// A connection to `port` on 127.0.0.1 from the loopback address `from`.
async fn connect_from(from: Ipv4Addr, port: u16) -> TcpStream {
    let s = TcpSocket::new_v4().unwrap();
    s.bind(SocketAddr::new(IpAddr::V4(from), 0)).unwrap();
    timeout(
        DEADLINE,
        s.connect(SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), port)),
    )
    .await
    .unwrap()
    .unwrap()
}

/// Whether the mock closes `s` without a further byte within the deadline (the close of
/// a refused connection); bytes the port sends on connect are skipped.
async fn closed(s: &mut TcpStream) -> bool {
    let mut chunk = [0u8; 4096];
    let close = async {
        loop {
            match s.read(&mut chunk).await {
                Ok(0) | Err(_) => return,
                Ok(_) => continue,
            }
        }
    };
    timeout(DEADLINE, close).await.is_ok()
}

/// Every port, by name.
fn every_port(p: &Ports) -> [(&'static str, u16); 6] {
    [
        ("rtde", p.rtde),
        ("primary", p.primary),
        ("secondary", p.secondary),
        ("dashboard", p.dashboard),
        ("control", p.control),
        ("camera", p.camera),
    ]
}

/// One request and its answer on `port`'s own protocol, from 127.0.0.1: the client is
/// served.
async fn served(name: &str, port: u16) {
    let mut s = connect_from(Ipv4Addr::LOCALHOST, port).await;
    match name {
        "rtde" => {
            let mut out = Vec::new();
            ClientPackage::RequestProtocolVersion(RequestProtocolVersion { version: 2 })
                .encode(ProtocolVersion::V2, &mut out)
                .unwrap();
            s.write_all(&out).await.unwrap();
            let mut buf = Vec::new();
            let mut chunk = [0u8; 1024];
            let reply = loop {
                if let Ok((frame, _)) = rtde::parse(&buf) {
                    break ControllerPackage::decode(frame, ProtocolVersion::V2).unwrap();
                }
                let n = timeout(DEADLINE, s.read(&mut chunk))
                    .await
                    .unwrap()
                    .unwrap();
                assert!(n > 0, "rtde: closed");
                buf.extend_from_slice(&chunk[..n]);
            };
            assert!(
                matches!(reply, ControllerPackage::ProtocolVersionReply(ref r) if r.accepted),
                "{reply:?}"
            );
        }
        "primary" | "secondary" => {
            // Both interfaces greet with a version message.
            let mut chunk = [0u8; 64];
            let n = timeout(DEADLINE, s.read(&mut chunk))
                .await
                .unwrap()
                .unwrap();
            assert!(n > 0, "{name}: closed");
        }
        "dashboard" => {
            let mut r = BufReader::new(s);
            let mut line = String::new();
            timeout(DEADLINE, r.read_line(&mut line))
                .await
                .unwrap()
                .unwrap();
            assert!(line.starts_with("Connected"), "{line:?}");
            r.get_mut().write_all(b"robotmode\n").await.unwrap();
            line.clear();
            timeout(DEADLINE, r.read_line(&mut line))
                .await
                .unwrap()
                .unwrap();
            assert!(line.starts_with("Robotmode: "), "{line:?}");
        }
        "control" => {
            let mut r = BufReader::new(s);
            r.get_mut()
                .write_all(b"{\"cmd\":\"truth\"}\n")
                .await
                .unwrap();
            let mut line = String::new();
            timeout(DEADLINE, r.read_line(&mut line))
                .await
                .unwrap()
                .unwrap();
            let v: serde_json::Value = serde_json::from_str(&line).unwrap();
            assert_eq!(v["ok"], true, "{line}");
        }
        "camera" => {
            let req = GrabRequest {
                sequence: 3,
                format: None,
            };
            s.write_all(&req.encode()).await.unwrap();
            let mut buf = Vec::new();
            let mut chunk = vec![0u8; 1 << 16];
            let reply = loop {
                if let Some((reply, _)) = FrameReply::decode(&buf).unwrap() {
                    break reply;
                }
                let n = timeout(Duration::from_secs(60), s.read(&mut chunk))
                    .await
                    .unwrap()
                    .unwrap();
                assert!(n > 0, "camera: closed");
                buf.extend_from_slice(&chunk[..n]);
            };
            assert!(
                matches!(reply, FrameReply::Frame(ref f) if f.sequence == 3),
                "{reply:?}"
            );
        }
        other => panic!("{other}"),
    }
}

#[tokio::test]
async fn a_client_that_holds_its_most_connections_keeps_other_clients_served_on_every_port() {
    let policy = AcceptPolicy {
        max_connections: 16,
        max_per_peer: 4,
        idle_timeout: Duration::from_secs(600),
    };
    let mock = start(policy).await;
    let flooder = Ipv4Addr::new(127, 0, 0, 2);
    let mut held = Vec::new();
    for (name, port) in every_port(&mock.ports()) {
        let mut conns = Vec::new();
        for _ in 0..10 {
            conns.push(connect_from(flooder, port).await);
        }
        // Accepted in order: the first four are kept, the other six closed at once.
        for (i, c) in conns.iter_mut().enumerate().skip(policy.max_per_peer) {
            assert!(
                closed(c).await,
                "{name}: connection {i} past the cap is closed"
            );
        }
        held.extend(conns.drain(..policy.max_per_peer));
        // While the flooder holds its four, another address is served.
        served(name, port).await;
    }
    drop(held);
    mock.shutdown().await;
}

#[tokio::test]
async fn a_port_full_of_peers_refuses_more_and_serves_again_when_one_leaves() {
    let policy = AcceptPolicy {
        max_connections: 4,
        max_per_peer: 2,
        idle_timeout: Duration::from_secs(600),
    };
    let mock = start(policy).await;
    let port = mock.ports().control;
    let mut held = Vec::new();
    for last in [2, 3] {
        for _ in 0..2 {
            held.push(connect_from(Ipv4Addr::new(127, 0, 0, last), port).await);
        }
    }
    // Four held by two peers: the port is full for a third.
    let mut third = connect_from(Ipv4Addr::LOCALHOST, port).await;
    assert!(closed(&mut third).await, "a fifth connection is closed");
    // The held ones are still served.
    let mut r = BufReader::new(held.pop().unwrap());
    r.get_mut()
        .write_all(b"{\"cmd\":\"truth\"}\n")
        .await
        .unwrap();
    let mut line = String::new();
    timeout(DEADLINE, r.read_line(&mut line))
        .await
        .unwrap()
        .unwrap();
    assert!(line.contains("\"ok\":true"), "{line}");
    drop(r);
    // One left: the next client is served (its place is freed once the mock sees the close).
    let mut ok = false;
    for _ in 0..100 {
        let mut s = BufReader::new(connect_from(Ipv4Addr::LOCALHOST, port).await);
        let _ = s.get_mut().write_all(b"{\"cmd\":\"truth\"}\n").await;
        let mut line = String::new();
        if timeout(DEADLINE, s.read_line(&mut line))
            .await
            .is_ok_and(|r| r.is_ok_and(|n| n > 0))
        {
            ok = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(ok, "a freed place is served again");
    mock.shutdown().await;
}

#[tokio::test]
async fn a_silent_connection_is_closed_after_the_idle_timeout_and_a_streaming_one_is_not() {
    let policy = AcceptPolicy {
        idle_timeout: Duration::from_millis(300),
        ..AcceptPolicy::default()
    };
    let mock = start(policy).await;
    let ports = mock.ports();
    // The secondary interface streams state at 10 Hz: never idle.
    let mut streaming = connect_from(Ipv4Addr::LOCALHOST, ports.secondary).await;
    for (name, port) in [
        ("dashboard", ports.dashboard),
        ("control", ports.control),
        ("camera", ports.camera),
        ("rtde", ports.rtde),
    ] {
        let mut s = connect_from(Ipv4Addr::LOCALHOST, port).await;
        assert!(
            closed(&mut s).await,
            "{name}: a silent connection is closed"
        );
    }
    // Well past the timeout the stream still flows.
    let mut chunk = [0u8; 4096];
    let n = timeout(DEADLINE, streaming.read(&mut chunk))
        .await
        .unwrap()
        .unwrap();
    assert!(n > 0, "the streaming connection is open");
    mock.shutdown().await;
}
