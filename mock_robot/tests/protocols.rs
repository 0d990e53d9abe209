//! Protocol tests over real sockets: each test starts its own mock on free loopback ports and
//! talks to it with raw sockets and the rtde crate's codec. Every wait has a deadline.

use std::time::Duration;

use hp_arm::{joints_from_deg, RobotModel};
use hp_mock_robot::{MockConfig, MockUr3};
use hp_rtde::primary::{self, ParseMode, PrimaryPackage, RobotMessageBody};
use hp_rtde::rtde::{
    self, ClientPackage, ControllerPackage, FieldStatus, GetUrControlVersion, Pause,
    ProtocolVersion, Recipe, RequestProtocolVersion, SetupInputs, SetupOutputs, Start, Value,
};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tokio::time::timeout;

const DEADLINE: Duration = Duration::from_secs(10);

async fn start(model: RobotModel) -> MockUr3 {
    MockUr3::start(MockConfig::for_tests(model)).await.unwrap()
}

async fn connect(port: u16) -> TcpStream {
    let s = timeout(DEADLINE, TcpStream::connect(("127.0.0.1", port)))
        .await
        .unwrap()
        .unwrap();
    s.set_nodelay(true).unwrap();
    s
}

/// A raw RTDE client on the codec.
struct Rtde {
    s: TcpStream,
    buf: Vec<u8>,
    version: ProtocolVersion,
}

impl Rtde {
    async fn connect(port: u16) -> Rtde {
        Rtde {
            s: connect(port).await,
            buf: Vec::new(),
            version: ProtocolVersion::V2,
        }
    }

    async fn send(&mut self, p: ClientPackage) {
        let mut out = Vec::new();
        p.encode(self.version, &mut out).unwrap();
        self.s.write_all(&out).await.unwrap();
    }

    /// The next package, or None when the mock closed the connection.
    async fn read(&mut self) -> Option<ControllerPackage> {
        let mut chunk = [0u8; 8192];
        loop {
            match rtde::parse(&self.buf) {
                Ok((frame, used)) => {
                    let p = ControllerPackage::decode(frame, self.version).unwrap();
                    self.buf.drain(..used);
                    return Some(p);
                }
                Err(hp_rtde::Error::Incomplete) => {}
                Err(e) => panic!("bad package from the mock: {e}"),
            }
            let n = timeout(DEADLINE, self.s.read(&mut chunk))
                .await
                .expect("no package within the deadline")
                .unwrap_or(0);
            if n == 0 {
                return None;
            }
            self.buf.extend_from_slice(&chunk[..n]);
        }
    }

    async fn request(&mut self, p: ClientPackage) -> ControllerPackage {
        self.send(p).await;
        self.read()
            .await
            .expect("connection closed before the reply")
    }

    async fn negotiate(&mut self) {
        let r = self
            .request(ClientPackage::RequestProtocolVersion(
                RequestProtocolVersion {
                    version: self.version.as_u16(),
                },
            ))
            .await;
        assert!(
            matches!(r, ControllerPackage::ProtocolVersionReply(ref x) if x.accepted),
            "{r:?}"
        );
    }

    async fn outputs(&mut self, frequency: f64, names: &[&str]) -> Vec<FieldStatus> {
        let frequency = (self.version == ProtocolVersion::V2).then_some(frequency);
        let names = names.iter().map(|s| s.to_string()).collect();
        match self
            .request(ClientPackage::SetupOutputs(SetupOutputs {
                frequency,
                names,
            }))
            .await
        {
            ControllerPackage::SetupOutputsReply(r) => r.types,
            other => panic!("not a setup reply: {other:?}"),
        }
    }

    async fn inputs(&mut self, names: &[&str]) -> (u8, Vec<FieldStatus>) {
        let names = names.iter().map(|s| s.to_string()).collect();
        match self
            .request(ClientPackage::SetupInputs(SetupInputs { names }))
            .await
        {
            ControllerPackage::SetupInputsReply(r) => (r.recipe_id, r.types),
            other => panic!("not an input reply: {other:?}"),
        }
    }

    async fn start(&mut self) -> bool {
        matches!(self.request(ClientPackage::Start(Start)).await, ControllerPackage::StartReply(r) if r.accepted)
    }

    /// Pauses and skips data packages already in flight until the pause reply.
    async fn pause(&mut self) -> bool {
        self.send(ClientPackage::Pause(Pause)).await;
        loop {
            match self.read().await.expect("closed") {
                ControllerPackage::Data(_) => continue,
                ControllerPackage::PauseReply(r) => return r.accepted,
                other => panic!("unexpected {other:?}"),
            }
        }
    }

    async fn data(&mut self, recipe: &Recipe) -> Vec<Value> {
        loop {
            if let ControllerPackage::Data(d) = self.read().await.expect("closed") {
                let mut v = recipe.zero_values();
                d.decode_values(recipe, &mut v).unwrap();
                return v;
            }
        }
    }
}

fn recipe(names: &[&str], types: &[FieldStatus]) -> Recipe {
    Recipe::from_reply(names, types).unwrap()
}

#[tokio::test]
async fn rtde_handshake_streaming_and_recipe_rules() {
    let mock = start(RobotModel::Ur3e).await;
    let port = mock.ports().rtde;
    let mut c = Rtde::connect(port).await;
    c.negotiate().await;
    let ControllerPackage::UrControlVersion(v) = c
        .request(ClientPackage::GetUrControlVersion(GetUrControlVersion))
        .await
    else {
        panic!("no version")
    };
    assert_eq!((v.major, v.minor), (5, 11));
    // S before any output recipe is refused.
    assert!(!c.start().await);
    // Unknown names give NOT_FOUND in place.
    let types = c.outputs(500.0, &["timestamp", "no_such_field"]).await;
    assert_eq!(types[1], FieldStatus::NotFound);
    // A trailing comma (an empty name), as ur_rtde sends it, is ignored.
    let names = [
        "timestamp",
        "actual_q",
        "target_q",
        "robot_mode",
        "safety_mode",
        "runtime_state",
        "actual_TCP_pose",
        "output_int_register_24",
    ];
    let mut raw = Vec::new();
    let mut payload = 500.0f64.to_be_bytes().to_vec();
    payload.extend_from_slice(format!("{},", names.join(",")).as_bytes());
    raw.extend_from_slice(&((payload.len() + 3) as u16).to_be_bytes());
    raw.push(b'O');
    raw.extend_from_slice(&payload);
    c.s.write_all(&raw).await.unwrap();
    let ControllerPackage::SetupOutputsReply(reply) = c.read().await.unwrap() else {
        panic!("no reply")
    };
    assert_eq!(reply.types.len(), names.len());
    let out = recipe(&names, &reply.types);
    // Input recipes: ids from 1, the same field reusable in this connection's recipes.
    let (id1, t1) = c
        .inputs(&["input_int_register_24", "input_double_register_24"])
        .await;
    let (id2, _) = c
        .inputs(&["input_int_register_24", "speed_slider_fraction", ""])
        .await;
    assert_eq!((id1, id2), (1, 2));
    assert!(t1.iter().all(|t| matches!(t, FieldStatus::Type(_))));
    // IN_USE across connections only.
    let mut other = Rtde::connect(port).await;
    other.negotiate().await;
    let (id, t) = other.inputs(&["input_int_register_24"]).await;
    assert_eq!(id, 0);
    assert_eq!(t, vec![FieldStatus::InUse]);
    let (id, _) = other.inputs(&["input_int_register_30"]).await;
    assert_eq!(id, 1, "numbering is per connection");

    assert!(c.start().await);
    let mut last: Option<f64> = None;
    for _ in 0..50 {
        let v = c.data(&out).await;
        let t = v[0].as_f64().unwrap();
        assert!(t > 40.0);
        if let Some(prev) = last {
            assert!(
                (t - prev - 0.002).abs() < 1e-9,
                "500 Hz, no package lost: {prev} → {t}"
            );
        }
        last = Some(t);
        assert_eq!(v[3], Value::Int32(7), "RUNNING");
        assert_eq!(v[4], Value::Int32(1), "NORMAL");
        assert_eq!(v[1], v[2], "at rest actual_q = target_q");
    }
    // Inputs while streaming reach the controller.
    let in_recipe =
        Recipe::from_names(&["input_int_register_24", "input_double_register_24"]).unwrap();
    let mut pkg = Vec::new();
    rtde::encode_data(
        Some(1),
        &in_recipe,
        &[Value::Int32(42), Value::Double(2.5)],
        &mut pkg,
    )
    .unwrap();
    c.s.write_all(&pkg).await.unwrap();
    // S → P → I → S.
    assert!(c.pause().await);
    let (id3, _) = c.inputs(&["input_bit_register_64"]).await;
    assert_eq!(id3, 3);
    assert!(c.start().await);
    c.data(&out).await;
    assert!(c.pause().await);
    let regs = mock.with_controller(|c| c.snapshot().registers);
    assert_eq!(regs.input_int[24], 42);
    assert_eq!(regs.input_double[24], 2.5);
    // Ownership ends with the connection.
    drop(c);
    let mut third = Rtde::connect(port).await;
    third.negotiate().await;
    let mut id = 0;
    for _ in 0..100 {
        id = third.inputs(&["input_int_register_24"]).await.0;
        if id != 0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(id, 1);
    mock.shutdown().await;
}

#[tokio::test]
async fn rtde_v1_and_frequency_cap_on_cb3() {
    let mock = start(RobotModel::Ur3).await;
    let mut c = Rtde::connect(mock.ports().rtde).await;
    c.version = ProtocolVersion::V1;
    c.negotiate().await;
    let names = ["timestamp", "actual_q"];
    let types = c.outputs(0.0, &names).await;
    let out = recipe(&names, &types);
    assert!(c.start().await);
    let a = c.data(&out).await[0].as_f64().unwrap();
    let b = c.data(&out).await[0].as_f64().unwrap();
    assert!(
        (b - a - 0.008).abs() < 1e-9,
        "CB3 streams at 125 Hz: {a} → {b}"
    );
    // v2 on CB3: 500 Hz requested is capped at 125 Hz; 25 Hz is honoured.
    let mut d = Rtde::connect(mock.ports().rtde).await;
    d.negotiate().await;
    let types = d.outputs(500.0, &names).await;
    let out = recipe(&names, &types);
    assert!(d.start().await);
    let a = d.data(&out).await[0].as_f64().unwrap();
    let b = d.data(&out).await[0].as_f64().unwrap();
    assert!((b - a - 0.008).abs() < 1e-9);
    assert!(d.pause().await);
    d.outputs(25.0, &names).await;
    assert!(d.start().await);
    let a = d.data(&out).await[0].as_f64().unwrap();
    let b = d.data(&out).await[0].as_f64().unwrap();
    assert!((b - a - 0.04).abs() < 1e-9, "25 Hz: {a} → {b}");
    mock.shutdown().await;
}

/// A raw primary-interface client.
struct Primary {
    s: TcpStream,
    buf: Vec<u8>,
}

impl Primary {
    async fn connect(port: u16) -> Primary {
        Primary {
            s: connect(port).await,
            buf: Vec::new(),
        }
    }

    async fn read(&mut self) -> Option<PrimaryPackage> {
        let mut chunk = [0u8; 8192];
        loop {
            match primary::parse_primary(&self.buf) {
                Ok((frame, used)) => {
                    let p = PrimaryPackage::decode(frame, ParseMode::Strict).unwrap();
                    self.buf.drain(..used);
                    return Some(p);
                }
                Err(hp_rtde::Error::Incomplete) => {}
                Err(e) => panic!("bad primary package: {e}"),
            }
            let n = timeout(DEADLINE, self.s.read(&mut chunk))
                .await
                .expect("no primary package within the deadline")
                .unwrap_or(0);
            if n == 0 {
                return None;
            }
            self.buf.extend_from_slice(&chunk[..n]);
        }
    }

    /// The next robot message (skipping ROBOT_STATE).
    async fn message(&mut self) -> RobotMessageBody {
        loop {
            if let PrimaryPackage::RobotMessage(m) = self.read().await.expect("closed") {
                return m.body;
            }
        }
    }
}

#[tokio::test]
async fn primary_version_state_and_kinematics_then_a_movej_on_the_grid() {
    let mock = start(RobotModel::Ur3e).await;
    let mut p = Primary::connect(mock.ports().primary).await;
    let RobotMessageBody::Version(v) = p.message().await else {
        panic!("VERSION first")
    };
    assert_eq!((v.project_name.as_str(), v.major), ("URControl", 5));
    // ROBOT_STATE carries the mock's true DH as its calibration.
    let state = loop {
        if let PrimaryPackage::RobotState(s) = p.read().await.unwrap() {
            break s;
        }
    };
    let dh = state.kinematics_info().unwrap().dh_params().unwrap();
    assert_eq!(dh, mock.with_controller(|c| c.true_dh()));
    assert_ne!(dh, hp_arm::DhParams::ur3e());
    // Its checksums are those of that calibration, one per joint, and another calibration
    // (another seed) has others: what `hpctl doctor` compares with the calibration file's.
    let checksum = state.kinematics_info().unwrap().checksum;
    assert_eq!(checksum, hp_mock_robot::kinematics_info(&dh).checksum);
    let other = hp_arm::DhParams::ur3().perturbed(99, 1e-3).unwrap();
    let other = hp_mock_robot::kinematics_info(&other).checksum;
    assert_ne!(other, checksum);

    let goal_deg = [-40.123, -128.4567, -50.0049, -92.3, 88.76, 140.0];
    let script = format!(
        "def hp_move():\n  movej([{}], a=3.0, v=1.5)\nend\n",
        joints_from_deg(&goal_deg).map(|v| v.to_string()).join(", ")
    );
    p.s.write_all(script.as_bytes()).await.unwrap();
    let mut started = false;
    loop {
        match p.message().await {
            RobotMessageBody::Key(k) if k.title == primary::PROGRAM_STARTED => {
                assert_eq!(k.text, "hp_move");
                started = true;
            }
            RobotMessageBody::Key(k) if k.title == primary::PROGRAM_STOPPED => break,
            other => panic!("unexpected {other:?}"),
        }
    }
    assert!(started);
    let q = mock.snapshot().actual_q;
    let res = mock.with_controller(|c| c.resolution());
    assert_eq!(q, res.quantize(&joints_from_deg(&goal_deg)));
    // The joint state in ROBOT_STATE agrees.
    let joints = loop {
        if let PrimaryPackage::RobotState(s) = p.read().await.unwrap() {
            if let Some(j) = s.joint_data() {
                break j.q_actual();
            }
        }
    };
    assert_eq!(joints, q);
    mock.shutdown().await;
}

#[tokio::test]
async fn a_program_error_is_reported_with_its_line_and_column() {
    let mock = start(RobotModel::Ur3e).await;
    let mut p = Primary::connect(mock.ports().primary).await;
    p.message().await; // VERSION
    p.s.write_all(b"def broken():\n  x = 1\n  textmsg(\"x is \", x)\n  y = x + \"one\"\nend\n")
        .await
        .unwrap();
    let mut seen = Vec::new();
    let exc = loop {
        match p.message().await {
            RobotMessageBody::RuntimeException(e) => break e,
            other => seen.push(other),
        }
    };
    assert_eq!((exc.line, exc.column), (4, 9));
    assert!(exc.text.starts_with("type_error"), "{}", exc.text);
    assert!(
        seen.contains(&RobotMessageBody::Text("x is 1".into())),
        "{seen:?}"
    );
    // An unknown function never starts.
    p.s.write_all(b"def unknown():\n  sync()\n  teleport_me()\nend\n")
        .await
        .unwrap();
    match p.message().await {
        RobotMessageBody::Key(k) if k.title == primary::PROGRAM_STOPPED => {
            match p.message().await {
                RobotMessageBody::RuntimeException(e) => assert_eq!(e.line, 3),
                other => panic!("{other:?}"),
            }
        }
        RobotMessageBody::RuntimeException(e) => {
            assert_eq!((e.line, e.column), (3, 3));
            assert_eq!(e.text, "compile_error_name_not_found:teleport_me:");
        }
        other => panic!("{other:?}"),
    }
    mock.shutdown().await;
}

/// A raw dashboard client.
struct Dashboard {
    rd: BufReader<tokio::net::tcp::OwnedReadHalf>,
    wr: tokio::net::tcp::OwnedWriteHalf,
}

impl Dashboard {
    async fn connect(port: u16) -> Dashboard {
        let (rd, wr) = connect(port).await.into_split();
        Dashboard {
            rd: BufReader::new(rd),
            wr,
        }
    }

    async fn line(&mut self) -> String {
        let mut line = String::new();
        timeout(DEADLINE, self.rd.read_line(&mut line))
            .await
            .unwrap()
            .unwrap();
        line.trim_end().to_string()
    }

    async fn ask(&mut self, cmd: &str) -> String {
        self.wr
            .write_all(format!("{cmd}\n").as_bytes())
            .await
            .unwrap();
        self.line().await
    }
}

async fn control(port: u16, request: &str) -> serde_json::Value {
    let s = connect(port).await;
    let (rd, mut wr) = s.into_split();
    wr.write_all(format!("{request}\n").as_bytes())
        .await
        .unwrap();
    let mut line = String::new();
    timeout(DEADLINE, BufReader::new(rd).read_line(&mut line))
        .await
        .unwrap()
        .unwrap();
    serde_json::from_str(&line).unwrap()
}

#[tokio::test]
async fn reconnect_after_an_injected_drop_and_a_stall() {
    let mock = start(RobotModel::Ur3e).await;
    let names = ["timestamp"];
    let mut c = Rtde::connect(mock.ports().rtde).await;
    c.negotiate().await;
    let out = recipe(&names, &c.outputs(500.0, &names).await);
    assert!(c.start().await);
    c.data(&out).await;
    let r = control(mock.ports().control, r#"{"cmd":"drop_rtde"}"#).await;
    assert_eq!(r["ok"], true);
    // The stream ends with a close.
    loop {
        match c.read().await {
            None => break,
            Some(ControllerPackage::Data(_)) => continue,
            Some(other) => panic!("{other:?}"),
        }
    }
    let mut c = Rtde::connect(mock.ports().rtde).await;
    c.negotiate().await;
    let out = recipe(&names, &c.outputs(500.0, &names).await);
    assert!(c.start().await);
    let before = c.data(&out).await[0].as_f64().unwrap();
    let r = control(mock.ports().control, r#"{"cmd":"stall_rtde","ms":300}"#).await;
    assert_eq!(r["ok"], true);
    // Packages skipped during the stall: a gap in the controller timestamps.
    let mut prev = before;
    let mut gap: f64 = 0.0;
    for _ in 0..400 {
        let t = c.data(&out).await[0].as_f64().unwrap();
        gap = gap.max(t - prev);
        prev = t;
        if gap > 0.2 {
            break;
        }
    }
    assert!(gap > 0.2, "largest gap {gap}");
    mock.shutdown().await;
}

#[tokio::test]
async fn control_port_truth_faults_and_dashboard() {
    let mock = start(RobotModel::Ur3).await;
    let ports = mock.ports();
    let t = control(ports.control, r#"{"cmd":"truth"}"#).await;
    assert_eq!(t["ok"], true);
    assert_eq!(t["q_deg"].as_array().unwrap().len(), 6);
    assert_eq!(t["tip_mm"].as_array().unwrap().len(), 3);
    assert!(t["targets"].as_array().unwrap().len() >= 3);
    assert!(t["nearest_target_distance_mm"].as_f64().unwrap() > 0.0);
    // Teleport onto a target's configuration: the true tip is within the calibration error.
    let r = control(
        ports.control,
        r#"{"cmd":"teleport","q_deg":[-20,-120,-60,-90,90,135]}"#,
    )
    .await;
    assert_eq!(r["ok"], true, "{r}");
    let t = control(ports.control, r#"{"cmd":"truth"}"#).await;
    assert_eq!(t["nearest_target"], "a1");
    let d = t["nearest_target_distance_mm"].as_f64().unwrap();
    assert!(d < 5.0, "{d}");
    let r = control(
        ports.control,
        r#"{"cmd":"place_target","id":"a1","position_mm":[300,-250,150]}"#,
    )
    .await;
    assert_eq!(r["ok"], true);
    let t = control(ports.control, r#"{"cmd":"truth"}"#).await;
    let a1 = t["targets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["id"] == "a1")
        .unwrap()
        .clone();
    assert_eq!(a1["position_mm"][0].as_f64().unwrap().round(), 300.0);
    // Bad requests are answered, never fatal.
    for bad in [
        "not json",
        r#"{"cmd":"fly"}"#,
        r#"{"cmd":"teleport","q_deg":[1,2]}"#,
        r#"{"cmd":"teleport","q_deg":[400,0,0,0,0,0]}"#,
        r#"{"cmd":"stall_rtde","ms":-1}"#,
    ] {
        let r = control(ports.control, bad).await;
        assert_eq!(r["ok"], false, "{bad}: {r}");
        assert!(r["error"].is_string());
    }
    // Dashboard: welcome, then the protective-stop dialogue.
    let mut d = Dashboard::connect(ports.dashboard).await;
    assert_eq!(d.line().await, hp_rtde::dashboard::DASHBOARD_WELCOME);
    assert_eq!(d.ask("robotmode").await, "Robotmode: RUNNING");
    assert_eq!(
        control(ports.control, r#"{"cmd":"protective_stop"}"#).await["ok"],
        true
    );
    assert_eq!(d.ask("safetymode").await, "Safetymode: PROTECTIVE_STOP");
    assert_eq!(
        d.ask("unlock protective stop").await,
        "Protective stop releasing"
    );
    assert_eq!(
        control(ports.control, r#"{"cmd":"emergency_stop"}"#).await["ok"],
        true
    );
    assert_eq!(d.ask("robotmode").await, "Robotmode: POWER_OFF");
    assert_eq!(d.ask("power on").await, "Failed to execute: power on");
    assert_eq!(
        control(ports.control, r#"{"cmd":"release_emergency_stop"}"#).await["ok"],
        true
    );
    assert_eq!(d.ask("power on").await, "Powering on");
    assert_eq!(d.ask("brake release").await, "Brake releasing");
    assert_eq!(
        d.ask("PolyscopeVersion").await,
        "URSoftware 3.15.7.106331 (Dec 12 2026)"
    );
    // Not in remote control: programs are refused with C210 on the primary interface.
    assert_eq!(
        control(ports.control, r#"{"cmd":"remote_control","on":false}"#).await["ok"],
        true
    );
    assert_eq!(d.ask("is in remote control").await, "false");
    let mut p = Primary::connect(ports.primary).await;
    p.message().await;
    p.s.write_all(b"movej([0,0,0,0,0,0])\n").await.unwrap();
    match p.message().await {
        RobotMessageBody::ErrorCode(e) => assert_eq!(e.code, 210, "{e:?}"),
        other => panic!("{other:?}"),
    }
    mock.shutdown().await;
}

#[tokio::test]
async fn the_secondary_interface_sends_state_and_version_only() {
    let mock = start(RobotModel::Ur3e).await;
    let mut s = Primary::connect(mock.ports().secondary).await;
    assert!(matches!(s.message().await, RobotMessageBody::Version(_)));
    s.s.write_all(b"def via_secondary():\n  write_output_integer_register(24, 9)\nend\n")
        .await
        .unwrap();
    // The script runs; no KEY message arrives here, only ROBOT_STATE.
    for _ in 0..5 {
        match s.read().await.unwrap() {
            PrimaryPackage::RobotState(_) => {}
            other => panic!("secondary sent {other:?}"),
        }
    }
    assert_eq!(
        mock.with_controller(|c| c.snapshot().registers.output_int[24]),
        9
    );
    mock.shutdown().await;
}

#[tokio::test]
async fn bad_input_on_every_port_leaves_the_mock_serving() {
    let mock = start(RobotModel::Ur3e).await;
    let ports = mock.ports();
    let all = [
        ports.rtde,
        ports.primary,
        ports.secondary,
        ports.dashboard,
        ports.control,
    ];
    // Garbage bytes, a huge size field, a half package, and control bytes on every port.
    let payloads: [&[u8]; 5] = [
        b"\x00\x01\x02garbage\xff\xfe\n\n",
        b"\xff\xff\xff\xffU\x00\x00",
        b"\x00\x40O\x40\x7f\x40\x00",
        &[0u8; 70_000],
        b"\x00\x02V",
    ];
    for port in all {
        for payload in payloads {
            let mut s = connect(port).await;
            let _ = s.write_all(payload).await;
            let _ = s.shutdown().await;
            drop(s);
        }
    }
    // A flood of connections that open and sit idle, from another host (another loopback
    // address): past its per-peer cap the mock closes them, and it serves the other hosts.
    let mut flood = Vec::new();
    for _ in 0..60 {
        for port in all {
            let socket = tokio::net::TcpSocket::new_v4().unwrap();
            socket.bind("127.0.0.2:0".parse().unwrap()).unwrap();
            let to = std::net::SocketAddr::from(([127, 0, 0, 1], port));
            if let Ok(Ok(s)) = timeout(Duration::from_secs(2), socket.connect(to)).await {
                flood.push(s);
            }
        }
    }
    // Other clients are still served, while the flood is open.
    let mut c = Rtde::connect(ports.rtde).await;
    c.negotiate().await;
    let names = ["timestamp", "actual_q"];
    let out = recipe(&names, &c.outputs(500.0, &names).await);
    assert!(c.start().await);
    c.data(&out).await;
    let t = control(ports.control, r#"{"cmd":"truth"}"#).await;
    assert_eq!(t["ok"], true);
    let mut p = Primary::connect(ports.primary).await;
    assert!(matches!(p.message().await, RobotMessageBody::Version(_)));
    let s = connect(ports.dashboard).await;
    let mut line = String::new();
    timeout(DEADLINE, BufReader::new(s).read_line(&mut line))
        .await
        .unwrap()
        .unwrap();
    assert!(line.starts_with("Connected"));
    drop(flood);
    // The garbage scripts did not move the arm.
    assert_eq!(
        mock.snapshot().actual_q,
        joints_from_deg(&[-45.0, -135.0, -45.0, -90.0, 90.0, 135.0])
    );
    mock.shutdown().await;
}

#[tokio::test]
async fn the_camera_port_serves_a_rendered_stereo_frame() {
    use hp_stereo::wire::{FrameReply, GrabRequest};
    let mock = start(RobotModel::Ur3e).await;
    let ports = mock.ports();
    assert!(mock.ready_json().contains("\"camera\""));
    let mut s = connect(ports.camera).await;
    let req = GrabRequest {
        sequence: 7,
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
            .expect("no frame within the deadline")
            .unwrap();
        assert!(n > 0, "camera server closed the connection");
        buf.extend_from_slice(&chunk[..n]);
    };
    match reply {
        FrameReply::Frame(f) => {
            assert_eq!((f.width, f.height, f.sequence), (2560, 720, 7));
            // Not a blank image: the scene's objects are drawn.
            let min = f.payload.iter().min().copied().unwrap_or(0);
            let max = f.payload.iter().max().copied().unwrap_or(0);
            assert!(max > min + 50, "flat frame {min}..{max}");
        }
        other => panic!("{other:?}"),
    }
    mock.shutdown().await;
}

#[tokio::test]
async fn malformed_requests_still_get_exactly_one_reply() {
    let mock = start(RobotModel::Ur3e).await;
    let mut c = Rtde::connect(mock.ports().rtde).await;
    // V with a 3-byte payload, v and S with stray payload bytes, an unknown type letter
    // (no reply), then a good V: the replies come in order, one each.
    let raw: &[u8] =
        b"\x00\x06V\x00\x02\x00\x00\x04v\x01\x00\x05Z\x01\x02\x00\x04S\x09\x00\x05V\x00\x02";
    c.s.write_all(raw).await.unwrap();
    assert!(
        matches!(c.read().await, Some(ControllerPackage::ProtocolVersionReply(r)) if !r.accepted)
    );
    assert!(matches!(c.read().await, Some(ControllerPackage::UrControlVersion(v)) if v.major == 5));
    assert!(matches!(c.read().await, Some(ControllerPackage::StartReply(r)) if !r.accepted));
    assert!(
        matches!(c.read().await, Some(ControllerPackage::ProtocolVersionReply(r)) if r.accepted)
    );
    // The connection still works.
    let names = ["timestamp"];
    let out = recipe(&names, &c.outputs(500.0, &names).await);
    assert!(c.start().await);
    c.data(&out).await;
    mock.shutdown().await;
}
