//! The primary interface sends every robot message to every client: a refusal of one
//! connection's program reaches the others too. A client that waits for its own program
//! must not take such a message, left over from before it sent, for its answer.

use std::time::{Duration, Instant};

use hp_arm::{joints_from_deg, RobotModel};
use hp_mock_robot::sim::modes::SafetyMode;
use hp_mock_robot::{MockConfig, MockUr3};
use hp_rtde::client::{PrimaryClient, WaitFor};
use hp_rtde::script::{MoveJ, Program, ScriptText};
use hp_rtde::Error;

const DEADLINE: Duration = Duration::from_secs(10);

fn movej_program(name: &str, q_deg: &[f64; 6]) -> ScriptText {
    let mut p = Program::def(name).unwrap();
    p.movej(
        MoveJ::new(joints_from_deg(q_deg))
            .and_then(|m| m.a(3.0))
            .and_then(|m| m.v(1.5))
            .unwrap(),
    );
    ScriptText::from(&p)
}

fn stop_program(name: &str) -> ScriptText {
    let mut p = Program::def(name).unwrap();
    p.stopj(3.0).unwrap();
    ScriptText::from(&p)
}

async fn wait_for_safety(mock: &MockUr3, mode: SafetyMode) {
    let start = Instant::now();
    while mock.snapshot().safety_mode != mode {
        assert!(
            start.elapsed() < DEADLINE,
            "safety mode never became {mode}"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

#[tokio::test]
async fn the_first_program_after_an_unlocked_protective_stop_runs() {
    let mock = MockUr3::start(MockConfig::for_tests(RobotModel::Ur3e))
        .await
        .unwrap();
    let port = mock.ports().primary;
    let mut motion = PrimaryClient::connect("127.0.0.1", port, DEADLINE)
        .await
        .unwrap();
    let mut stopper = PrimaryClient::connect("127.0.0.1", port, DEADLINE)
        .await
        .unwrap();
    mock.with_controller(|c| c.protective_stop("a collision"));
    wait_for_safety(&mock, SafetyMode::ProtectiveStop).await;
    // A stop sent during the protective stop is refused, and the refusal goes to both
    // connections.
    let refused = stopper
        .run_program(&stop_program("hp_stop_1"), WaitFor::Started, DEADLINE)
        .await
        .unwrap_err();
    assert!(
        matches!(refused.kind(), Error::ControllerError { code: 211, text, .. } if text.contains("hp_stop_1")),
        "{refused}"
    );
    mock.with_controller(|c| c.unlock_protective_stop())
        .unwrap();
    wait_for_safety(&mock, SafetyMode::Normal).await;
    // The motion connection still holds the refusal of hp_stop_1; its next program runs.
    let goal = [-40.0, -135.0, -45.0, -90.0, 90.0, 135.0];
    let report = motion
        .run_program(&movej_program("hp_move_2", &goal), WaitFor::Ended, DEADLINE)
        .await
        .unwrap_or_else(|e| panic!("the first program after the unlock: {e}"));
    assert!(report.started && report.ended, "{report:?}");
    let res = mock.with_controller(|c| c.resolution());
    assert_eq!(
        mock.snapshot().actual_q,
        res.quantize(&joints_from_deg(&goal))
    );
    // A refusal of this program itself is still its answer.
    mock.with_controller(|c| c.protective_stop("a second collision"));
    let err = motion
        .run_program(&movej_program("hp_move_3", &goal), WaitFor::Ended, DEADLINE)
        .await
        .unwrap_err();
    assert!(
        matches!(err.kind(), Error::ControllerError { code: 211, text, .. } if text.contains("hp_move_3")),
        "{err}"
    );
    mock.shutdown().await;
}
