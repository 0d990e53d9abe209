//! hpreach's own clients (the rtde crate) against the mock: the whole RTDE handshake and
//! streaming, a movej over the primary interface ending at the quantized target, a program
//! error reported with its line, reconnect after an injected drop, the calibration, the
//! dashboard.

use std::time::Duration;

use hp_arm::{joints_from_deg, RobotModel};
use hp_mock_robot::{MockConfig, MockUr3};
use hp_rtde::client::{DashboardClient, PrimaryClient, RtdeClient, RtdeConfig, WaitFor};
use hp_rtde::modes::RobotMode;
use hp_rtde::rtde::Value;
use hp_rtde::script::{MoveJ, Program, ScriptText};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::time::timeout;

const DEADLINE: Duration = Duration::from_secs(10);
const HOST: &str = "127.0.0.1";

async fn start(model: RobotModel) -> MockUr3 {
    MockUr3::start(MockConfig::for_tests(model)).await.unwrap()
}

fn rtde_config(mock: &MockUr3) -> RtdeConfig {
    let mut c = RtdeConfig::new(HOST, &["timestamp", "actual_q", "target_q", "robot_mode"]);
    c.port = mock.ports().rtde;
    c
}

fn q_of(v: &[Value]) -> [f64; 6] {
    v[1].as_vector6d().unwrap()
}

#[tokio::test]
async fn streaming_and_a_movej_ending_on_the_quantized_target() {
    let mock = start(RobotModel::Ur3e).await;
    let mut rtde = RtdeClient::connect(rtde_config(&mock)).await.unwrap();
    let first = timeout(DEADLINE, rtde.recv()).await.unwrap().unwrap();
    assert!(first.values[0].as_f64().unwrap() > 40.0);
    assert_eq!(first.values[3], Value::Int32(RobotMode::Running.value()));

    let mut primary = PrimaryClient::connect(HOST, mock.ports().primary, DEADLINE)
        .await
        .unwrap();
    assert_eq!(primary.version().unwrap().major, 5);
    let goal = joints_from_deg(&[-30.0049, -125.5151, -55.333, -88.0, 91.2345, 120.0]);
    let mut program = Program::def("hp_reach_step").unwrap();
    program.movej(MoveJ::new(goal).unwrap().a(2.0).unwrap().v(1.0).unwrap());
    let script = ScriptText::parse(&program.to_script()).unwrap();
    let report = primary
        .run_program(&script, WaitFor::Ended, DEADLINE)
        .await
        .unwrap();
    assert!(report.started && report.ended);
    let expect = mock.with_controller(|c| c.resolution()).quantize(&goal);
    // The stream shows the arm at rest on the quantized target.
    let sample = timeout(DEADLINE, async {
        loop {
            let s = rtde.recv().await.unwrap();
            if q_of(&s.values) == expect {
                return s;
            }
        }
    })
    .await
    .expect("actual_q never reached the quantized target");
    assert_eq!(sample.values[2].as_vector6d().unwrap(), expect);
    assert_eq!(mock.snapshot().actual_q, expect);
    mock.shutdown().await;
}

#[tokio::test]
async fn program_errors_come_back_with_line_and_column() {
    let mock = start(RobotModel::Ur3).await;
    let mut primary = PrimaryClient::connect(HOST, mock.ports().primary, DEADLINE)
        .await
        .unwrap();
    let script =
        ScriptText::parse("def bad():\n  sync()\n  x = [1, 2]\n  y = x[5]\nend\n").unwrap();
    let err = primary
        .run_program(&script, WaitFor::Ended, DEADLINE)
        .await
        .unwrap_err();
    match err.kind() {
        hp_rtde::Error::RuntimeException { line, column, .. } => {
            assert_eq!((*line, *column), (4, 9));
        }
        other => panic!("{other:?}"),
    }
    // The calibration the primary interface reports is the mock's true kinematics.
    let dh = primary.kinematics(DEADLINE).await.unwrap();
    assert_eq!(dh, mock.with_controller(|c| c.true_dh()));
    mock.shutdown().await;
}

async fn control(port: u16, request: &str) -> serde_json::Value {
    let s = tokio::net::TcpStream::connect((HOST, port)).await.unwrap();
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
async fn the_client_reconnects_after_an_injected_drop() {
    let mock = start(RobotModel::Ur3e).await;
    let mut rtde = RtdeClient::connect(rtde_config(&mock)).await.unwrap();
    let s = timeout(DEADLINE, rtde.recv()).await.unwrap().unwrap();
    assert_eq!(s.generation, 1);
    assert_eq!(
        control(mock.ports().control, r#"{"cmd":"drop_rtde"}"#).await["ok"],
        true
    );
    let s = timeout(DEADLINE, async {
        loop {
            let s = rtde.recv().await.unwrap();
            if s.generation >= 2 {
                return s;
            }
        }
    })
    .await
    .expect("no sample from a second connection");
    assert!(s.values[0].as_f64().unwrap() > 40.0);
    mock.shutdown().await;
}

#[tokio::test]
async fn the_dashboard_client_drives_the_state_machine() {
    let mut config = MockConfig::for_tests(RobotModel::Ur3e);
    config.sim.start_running = false;
    let mock = MockUr3::start(config).await.unwrap();
    let mut d = DashboardClient::connect(HOST, mock.ports().dashboard, DEADLINE)
        .await
        .unwrap();
    assert_eq!(d.robot_mode().await.unwrap(), RobotMode::PowerOff);
    d.power_on().await.unwrap();
    assert_eq!(d.robot_mode().await.unwrap(), RobotMode::Idle);
    d.brake_release().await.unwrap();
    assert_eq!(d.robot_mode().await.unwrap(), RobotMode::Running);
    assert!(d.is_in_remote_control().await.unwrap());
    assert_eq!(d.polyscope_version().await.unwrap().major, 5);
    assert!(!d.serial_number().await.unwrap().is_empty());
    mock.shutdown().await;
}
