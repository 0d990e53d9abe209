//! The RTDE session and client against the fake controller of `support`, built from the
//! crate's own codec: handshake steps, v1 fallback, frequency caps, text messages in the
//! middle of the handshake, NOT_FOUND, IN_USE, inputs, pause, reconnect and read timeout.

mod support;

use std::time::Duration;

use hp_rtde::client::{
    ClientState, LinkState, NotFoundPolicy, RtdeClient, RtdeConfig, RtdeSession,
};
use hp_rtde::rtde::{ProtocolVersion, UrControlVersion, Value};
use hp_rtde::Error;
use support::{FakeRtde, FakeRtdeConfig};

const T: Duration = Duration::from_secs(2);
const CB3: UrControlVersion = UrControlVersion {
    major: 3,
    minor: 15,
    bugfix: 7,
    build: 106331,
};

fn config(port: u16, outputs: &[&str]) -> RtdeConfig {
    let mut c = RtdeConfig::new("127.0.0.1", outputs);
    c.port = port;
    c.read_timeout = Duration::from_millis(400);
    c.connect_timeout = T;
    c.max_backoff = Duration::from_millis(100);
    c
}

#[tokio::test]
async fn handshake_steps_and_stream_at_e_series_rate() {
    let fake = FakeRtde::start(FakeRtdeConfig::default()).await;
    let mut s = RtdeSession::connect("127.0.0.1", fake.port, T)
        .await
        .unwrap();
    assert_eq!(s.state(), ClientState::Connected);
    assert_eq!(
        s.negotiate_protocol_version().await.unwrap(),
        ProtocolVersion::V2
    );
    assert_eq!(s.get_controller_version().await.unwrap().major, 5);
    let out = s
        .setup_outputs(&["timestamp", "actual_q"], None, NotFoundPolicy::Fail)
        .await
        .unwrap();
    assert_eq!(out.frequency, 500.0);
    assert_eq!(out.id, Some(1));
    let input = s.setup_inputs(&["input_int_register_24"]).await.unwrap();
    assert_eq!(input.id, 1);
    assert_eq!(s.state(), ClientState::Configured);
    s.start().await.unwrap();
    assert_eq!(s.state(), ClientState::Running);
    let mut v = out.recipe.zero_values();
    s.next_data(&out, &mut v, T).await.unwrap();
    let Value::Double(ts) = v[0] else {
        panic!("{v:?}")
    };
    assert!(ts >= 40.0);
    assert_eq!(v[1], Value::Vector6d([ts - 40.0; 6]));
    s.send_inputs(&input, &[Value::Int32(7)]).await.unwrap();
    s.pause().await.unwrap();
    assert_eq!(s.state(), ClientState::Paused);
    fake.wait_for("input package", |l| !l.inputs.is_empty())
        .await;
    let log = fake.log.lock().unwrap();
    assert_eq!(log.inputs[0], (1, 7i32.to_be_bytes().to_vec()));
    assert_eq!(log.frequencies, vec![500.0]);
}

#[tokio::test]
async fn falls_back_to_v1_when_v2_is_refused() {
    let fake = FakeRtde::start(FakeRtdeConfig {
        accept_v2: false,
        version: CB3,
        ..Default::default()
    })
    .await;
    let mut c = RtdeClient::connect(config(fake.port, &["timestamp"]))
        .await
        .unwrap();
    let info = c.info();
    assert_eq!(info.protocol, ProtocolVersion::V1);
    assert_eq!(info.outputs.id, None);
    let s = c.recv().await.unwrap();
    assert!(matches!(s.values[0], Value::Double(t) if t >= 40.0));
    let log = fake.log.lock().unwrap();
    assert_eq!(
        &log.requests[..2],
        ["REQUEST_PROTOCOL_VERSION", "REQUEST_PROTOCOL_VERSION"]
    );
}

#[tokio::test]
async fn frequency_is_capped_by_controller_version() {
    let fake = FakeRtde::start(FakeRtdeConfig {
        version: CB3,
        ..Default::default()
    })
    .await;
    let c = RtdeClient::connect(config(fake.port, &["timestamp"]))
        .await
        .unwrap();
    assert_eq!(c.info().outputs.frequency, 125.0);
    drop(c);
    for bad in [500.0, 0.0, -1.0, f64::NAN] {
        let mut cfg = config(fake.port, &["timestamp"]);
        cfg.frequency = Some(bad);
        let err = RtdeClient::connect(cfg).await.unwrap_err();
        assert!(
            matches!(err.kind(), Error::InvalidFrequency { max_hz, .. } if *max_hz == 125.0),
            "{err}"
        );
        let msg = err.to_string();
        assert!(
            msg.contains(&format!("127.0.0.1:{}", fake.port)) && msg.contains("setup outputs"),
            "{msg}"
        );
    }
}

#[tokio::test]
async fn text_messages_in_the_middle_of_the_handshake_are_accepted() {
    let fake = FakeRtde::start(FakeRtdeConfig {
        text_mid_handshake: true,
        ..Default::default()
    })
    .await;
    let mut s = RtdeSession::connect("127.0.0.1", fake.port, T)
        .await
        .unwrap();
    s.negotiate_protocol_version().await.unwrap();
    s.get_controller_version().await.unwrap();
    s.setup_outputs(&["timestamp"], Some(125.0), NotFoundPolicy::Fail)
        .await
        .unwrap();
    let texts: Vec<_> = s.messages().map(|m| m.message.clone()).collect();
    assert_eq!(texts, ["SafetySetup has not been confirmed yet"; 2]);
}

#[tokio::test]
async fn not_found_fails_naming_the_fields_or_drops_them() {
    let fake = FakeRtde::start(FakeRtdeConfig {
        not_found: [
            "payload_inertia".to_string(),
            "tool_temperature".to_string(),
        ]
        .into(),
        ..Default::default()
    })
    .await;
    let names = [
        "timestamp",
        "payload_inertia",
        "actual_q",
        "tool_temperature",
    ];
    let err = RtdeClient::connect(config(fake.port, &names))
        .await
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.ends_with("during setup outputs: controller does not know the field(s) payload_inertia, tool_temperature"),
        "{msg}"
    );
    let mut cfg = config(fake.port, &names);
    cfg.not_found = NotFoundPolicy::Drop;
    let mut c = RtdeClient::connect(cfg).await.unwrap();
    let info = c.info();
    assert_eq!(
        info.outputs.dropped,
        ["payload_inertia", "tool_temperature"]
    );
    assert_eq!(
        info.outputs.recipe.names().collect::<Vec<_>>(),
        ["timestamp", "actual_q"]
    );
    assert_eq!(c.recv().await.unwrap().values.len(), 2);
}

#[tokio::test]
async fn in_use_inputs_fail_naming_the_fields() {
    let fake = FakeRtde::start(FakeRtdeConfig {
        in_use: ["input_int_register_24".to_string()].into(),
        ..Default::default()
    })
    .await;
    let mut cfg = config(fake.port, &["timestamp"]);
    cfg.inputs = vec![vec![
        "input_double_register_24".into(),
        "input_int_register_24".into(),
    ]];
    let err = RtdeClient::connect(cfg).await.unwrap_err();
    assert!(matches!(err.kind(), Error::InUse { fields } if fields == &["input_int_register_24"]));
    assert!(err.to_string().contains("during setup inputs"), "{err}");
}

#[tokio::test]
async fn reconnects_with_full_reinitialisation_after_a_drop() {
    let fake = FakeRtde::start(FakeRtdeConfig {
        drop_after: Some(5),
        ..Default::default()
    })
    .await;
    let mut cfg = config(fake.port, &["timestamp", "actual_q"]);
    cfg.inputs = vec![vec!["input_int_register_30".into()]];
    let mut c = RtdeClient::connect(cfg).await.unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    loop {
        let s = c.recv().await.unwrap_or_else(|e| panic!("{e}"));
        if s.generation == 2 {
            break;
        }
        assert!(tokio::time::Instant::now() < deadline, "no reconnect");
    }
    c.send_inputs(0, vec![Value::Int32(1)]).await.unwrap();
    fake.wait_for("input after reconnect", |l| !l.inputs.is_empty())
        .await;
    let log = fake.log.lock().unwrap();
    assert_eq!(log.connections, 2);
    let setups = |n: &str| log.requests.iter().filter(|r| *r == n).count();
    assert_eq!(setups("CONTROL_PACKAGE_SETUP_OUTPUTS"), 2);
    assert_eq!(setups("CONTROL_PACKAGE_SETUP_INPUTS"), 2);
    assert_eq!(setups("CONTROL_PACKAGE_START"), 2);
}

#[tokio::test]
async fn silence_is_a_timeout_error_naming_host_port_and_step() {
    let fake = FakeRtde::start(FakeRtdeConfig {
        silent_after: Some(3),
        ..Default::default()
    })
    .await;
    let mut cfg = config(fake.port, &["timestamp"]);
    cfg.reconnect = false;
    let mut c = RtdeClient::connect(cfg).await.unwrap();
    let mut link = c.link_state();
    let deadline = Duration::from_secs(5);
    tokio::time::timeout(
        deadline,
        link.wait_for(|l| matches!(l, LinkState::Stopped(_))),
    )
    .await
    .expect("link stops")
    .unwrap();
    let err = loop {
        match c.recv().await {
            Ok(_) => continue,
            Err(e) => break e,
        }
    };
    assert!(
        matches!(err.kind(), Error::Timeout { after } if *after == Duration::from_millis(400)),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains(&format!(
            "127.0.0.1:{} during stream: no data for 0.4 s",
            fake.port
        )),
        "{msg}"
    );
}

#[tokio::test]
async fn newest_sample_wins_and_pause_resume() {
    let fake = FakeRtde::start(FakeRtdeConfig::default()).await;
    let mut c = RtdeClient::connect(config(fake.port, &["timestamp"]))
        .await
        .unwrap();
    let first = c.recv().await.unwrap();
    // Not reading for a while: the next recv returns the newest sample, not a backlog.
    let mut rx = c.subscribe();
    rx.borrow_and_update();
    for _ in 0..5 {
        rx.changed().await.unwrap();
    }
    let newest = c.recv().await.unwrap();
    let q = c.recv_with(|s| s.seq).await.unwrap();
    assert!(q > newest.seq);
    assert!(
        newest.seq >= first.seq + 5,
        "{} vs {}",
        newest.seq,
        first.seq
    );
    c.pause().await.unwrap();
    assert!(matches!(*c.link_state().borrow(), LinkState::Paused));
    c.resume().await.unwrap();
    c.recv().await.unwrap();
    fake.wait_for("pause and start", |l| {
        l.requests
            .iter()
            .filter(|r| *r == "CONTROL_PACKAGE_START")
            .count()
            == 2
    })
    .await;
}

#[tokio::test]
async fn the_tap_gets_every_package_the_watch_skips() {
    // Four packages at once each period: the watch keeps the newest, the tap gets all.
    let fake = FakeRtde::start(FakeRtdeConfig {
        burst: 4,
        ..FakeRtdeConfig::default()
    })
    .await;
    let c = RtdeClient::connect(config(fake.port, &["timestamp", "actual_q"]))
        .await
        .unwrap();
    let mut tap = c.tap(1024);
    let mut samples = Vec::new();
    while samples.len() < 80 {
        let s = tokio::time::timeout(T, tap.recv()).await.unwrap().unwrap();
        samples.push(s);
    }
    let stamps: Vec<f64> = samples
        .iter()
        .map(|s| match s.values[0] {
            Value::Double(t) => t,
            ref v => panic!("{v:?}"),
        })
        .collect();
    // Consecutive packages of the controller, numbered consecutively as the watch counts.
    for (w, s) in stamps.windows(2).zip(samples.windows(2)) {
        assert_eq!(w[1], w[0] + 1.0, "{stamps:?}");
        assert_eq!(s[1].seq, s[0].seq + 1);
    }
    assert_eq!(samples[1].values[1], Value::Vector6d([stamps[1] - 40.0; 6]));
    assert!(
        c.skipped() > 0,
        "the watch skipped none: the test shows nothing"
    );
    assert_eq!(tap.dropped(), 0);
    // The watch's newest sample carries the same counter as the tap's.
    assert!(c.latest().seq >= samples[79].seq);
}

#[tokio::test]
async fn a_full_tap_drops_and_counts_never_blocking_the_watch() {
    let fake = FakeRtde::start(FakeRtdeConfig::default()).await;
    let mut c = RtdeClient::connect(config(fake.port, &["timestamp"]))
        .await
        .unwrap();
    let tap = c.tap(2);
    // Nobody reads the tap: the watch goes on streaming, the tap counts what it drops.
    let first = c.recv().await.unwrap().seq;
    let mut last = first;
    while last < first + 20 {
        last = c.recv().await.unwrap().seq;
    }
    assert!(tap.dropped() >= 10, "{}", tap.dropped());
}

#[tokio::test]
async fn connect_refused_names_host_port_and_step() {
    let (l, port) = support::listener().await;
    drop(l);
    let err = RtdeClient::connect(config(port, &["timestamp"]))
        .await
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with(&format!("127.0.0.1:{port} during connect: ")),
        "{msg}"
    );
}
