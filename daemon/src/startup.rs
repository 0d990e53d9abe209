//! The dashboard start-up sequence (`robot.startup_sequence = true`): power on, release the
//! brakes, and wait for each step the way the pendant does. A real controller takes
//! seconds from POWER_OFF through BOOTING to IDLE, and `brake release` sent before IDLE is
//! lost; so every step waits for the robot mode it leads to. A robot that is not in a state
//! to be started (local control, a protective or emergency stop) is left alone, with the
//! reason: starting it is for the operator at the pendant.

use std::time::{Duration, Instant};

use hp_rtde::client::DashboardClient;
use hp_rtde::modes::{RobotMode, SafetyMode};

use crate::robot::RobotError;
use crate::DaemonError;

/// How often the robot mode is polled while waiting.
const POLL: Duration = Duration::from_millis(200);

fn dashboard_error(what: &'static str, e: hp_rtde::Error) -> RobotError {
    RobotError::protocol(what, e)
}

async fn wait_for_mode(
    d: &mut DashboardClient,
    wanted: &[RobotMode],
    timeout: Duration,
) -> Result<RobotMode, DaemonError> {
    let deadline = Instant::now() + timeout;
    loop {
        let mode = d
            .robot_mode()
            .await
            .map_err(|e| dashboard_error("dashboard robotmode", e))?;
        if wanted.contains(&mode) {
            return Ok(mode);
        }
        if Instant::now() >= deadline {
            return Err(RobotError::ModeTimeout {
                mode,
                after_s: timeout.as_secs_f64(),
                wanted: wanted.to_vec(),
            }
            .into());
        }
        tokio::time::sleep(POLL).await;
    }
}

/// Powers the robot on and releases its brakes through the dashboard at `host:port`;
/// returns once the robot is RUNNING (at once if it already is). `step_timeout` bounds each
/// wait.
pub async fn startup_sequence(
    host: &str,
    port: u16,
    step_timeout: Duration,
) -> Result<(), DaemonError> {
    let mut d = DashboardClient::connect(host, port, Duration::from_secs(3))
        .await
        .map_err(|e| dashboard_error("dashboard connect", e))?;
    // e-Series only: a CB3 does not know the command, which is no reason to stop.
    if let Ok(false) = d.is_in_remote_control().await {
        return Err(RobotError::LocalControl.into());
    }
    let safety = d
        .safety_mode()
        .await
        .map_err(|e| dashboard_error("dashboard safetymode", e))?;
    if safety != SafetyMode::Normal {
        return Err(RobotError::NotNormal { mode: safety }.into());
    }
    let mode = d
        .robot_mode()
        .await
        .map_err(|e| dashboard_error("dashboard robotmode", e))?;
    if mode == RobotMode::Running {
        return Ok(());
    }
    if mode != RobotMode::Idle {
        d.power_on()
            .await
            .map_err(|e| dashboard_error("dashboard power on", e))?;
        tracing::info!("dashboard: powering on");
        wait_for_mode(&mut d, &[RobotMode::Idle, RobotMode::Running], step_timeout).await?;
    }
    d.brake_release()
        .await
        .map_err(|e| dashboard_error("dashboard brake release", e))?;
    tracing::info!("dashboard: releasing the brakes");
    wait_for_mode(&mut d, &[RobotMode::Running], step_timeout).await?;
    tracing::info!("dashboard: powered on, brakes released");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use hp_mock_robot::{MockConfig, MockUr3};

    async fn mock(power_off: bool, remote: bool) -> MockUr3 {
        let mut config = MockConfig::for_tests(hp_arm::RobotModel::Ur3e);
        config.sim.start_running = !power_off;
        config.sim.remote_control = remote;
        MockUr3::start(config).await.unwrap()
    }

    async fn mode(port: u16) -> RobotMode {
        let mut d = DashboardClient::connect("127.0.0.1", port, Duration::from_secs(3))
            .await
            .unwrap();
        d.robot_mode().await.unwrap()
    }

    #[tokio::test]
    async fn a_powered_off_robot_ends_running() {
        let m = mock(true, true).await;
        let port = m.ports().dashboard;
        assert_eq!(mode(port).await, RobotMode::PowerOff);
        startup_sequence("127.0.0.1", port, Duration::from_secs(5))
            .await
            .unwrap();
        assert_eq!(mode(port).await, RobotMode::Running);
        // Running already: nothing to do, no error.
        startup_sequence("127.0.0.1", port, Duration::from_secs(5))
            .await
            .unwrap();
        m.shutdown().await;
    }

    #[tokio::test]
    async fn a_robot_in_local_control_is_left_alone_with_the_reason() {
        let m = mock(true, false).await;
        let port = m.ports().dashboard;
        let err = startup_sequence("127.0.0.1", port, Duration::from_secs(5))
            .await
            .unwrap_err();
        assert!(err.to_string().contains("local control"), "{err}");
        assert_eq!(mode(port).await, RobotMode::PowerOff, "not powered on");
        m.shutdown().await;
    }

    #[tokio::test]
    async fn no_dashboard_is_a_robot_error_naming_it() {
        // A port nobody listens on.
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let err = startup_sequence("127.0.0.1", port, Duration::from_secs(1))
            .await
            .unwrap_err();
        assert!(err.to_string().contains("dashboard connect"), "{err}");
    }
}
