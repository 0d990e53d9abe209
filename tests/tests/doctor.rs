//! `hpctl doctor` on real processes: a healthy mock cell passes every check that applies to
//! it, faults injected at the mock (a protective stop, an emergency stop, the arm powered
//! off, the speed slider down, the learner gone) fail or warn the check they belong to with
//! what to do, a stereo cell's camera and calibration are checked through hpd, and a robot
//! address nobody answers on fails once, naming the host, the port and the timeout.

#[allow(dead_code)] // each test binary uses part of the cell's helpers
mod util;

use std::process::{Command, Output};

use serde_json::{json, Value};
use util::{bin, json, Cell};

/// A keep-out box round a block of the mock's table, so the gate knows more than the table.
const LIMITS: &str = "[limits]\nkeep_out = [{ name = \"block-b\", center_mm = [188.3, -347.2, 88.55], size_mm = [40.0, 40.0, 177.1], yaw_deg = 15.0 }]\n";

/// The robot flags of `cell`'s mock and its hpd configuration.
fn robot_args(cell: &Cell) -> Vec<String> {
    let port = |k: &str| cell.ports[k].as_u64().expect("port").to_string();
    vec![
        "--config".into(),
        cell.dir.path().join("hpd.toml").display().to_string(),
        "--host".into(),
        "127.0.0.1".into(),
        "--rtde-port".into(),
        port("rtde"),
        "--primary-port".into(),
        port("primary"),
        "--dashboard-port".into(),
        port("dashboard"),
    ]
}

fn doctor(cell: &Cell, json_out: bool) -> Output {
    let mut args = vec!["doctor".to_string()];
    args.extend(robot_args(cell));
    if json_out {
        args.push("--json".into());
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    cell.hpctl(&args)
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// The check `name` of a `--json` report.
fn check<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["checks"]
        .as_array()
        .expect("checks")
        .iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("no check {name} in {report}"))
}

fn statuses(report: &Value) -> Vec<(String, String)> {
    report["checks"]
        .as_array()
        .expect("checks")
        .iter()
        .map(|c| {
            (
                c["name"].as_str().expect("name").to_string(),
                c["status"].as_str().expect("status").to_string(),
            )
        })
        .collect()
}

fn expect(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
    pairs
        .iter()
        .map(|(n, s)| (n.to_string(), s.to_string()))
        .collect()
}

#[test]
fn a_healthy_mock_cell_passes_every_check_that_applies_to_it() {
    let cell = Cell::start_with_hpd_config(1.0, LIMITS);
    let out = doctor(&cell, true);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let r = json(&out);
    assert_eq!(r["ok"], true);
    // A CB3 has no remote control mode; a blind cell has no camera and no calibration.
    assert_eq!(
        statuses(&r),
        expect(&[
            ("rtde", "ok"),
            ("primary", "ok"),
            ("dashboard", "ok"),
            ("remote-control", "skip"),
            ("modes", "ok"),
            ("kinematics", "skip"),
            ("speed-slider", "ok"),
            ("hpd", "ok"),
            ("camera", "skip"),
            ("calibration", "skip"),
            ("learner", "ok"),
            ("journal", "ok"),
            ("limits", "ok"),
        ]),
        "{r}"
    );
    for c in r["checks"].as_array().unwrap() {
        let fine = c["status"] == "ok" || c["status"] == "skip";
        assert!(fine && c["fix"].is_null(), "{c}");
    }
    let rtde = check(&r, "rtde")["detail"].as_str().unwrap().to_string();
    assert!(
        rtde.contains("protocol version 2 negotiated") && rtde.contains("URControl 3.15"),
        "{rtde}"
    );
    let primary = check(&r, "primary")["detail"].as_str().unwrap().to_string();
    assert!(primary.contains("VERSION URControl 3.15"), "{primary}");
    let dashboard = check(&r, "dashboard")["detail"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        dashboard.contains("Connected: Universal Robots Dashboard Server"),
        "{dashboard}"
    );
    let modes = check(&r, "modes")["detail"].as_str().unwrap().to_string();
    assert!(
        modes.contains("RUNNING") && modes.contains("NORMAL"),
        "{modes}"
    );
    assert!(check(&r, "limits")["detail"]
        .as_str()
        .unwrap()
        .contains("keep-out: block-b"));
    assert!(check(&r, "journal")["detail"]
        .as_str()
        .unwrap()
        .contains("journal.jsonl is writable by hpd"));

    // The same for people: one line per check, and the verdict.
    let out = doctor(&cell, false);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(stdout.lines().count(), 14, "{stdout}");
    assert!(
        stdout.lines().next().unwrap().starts_with("ok    rtde"),
        "{stdout}"
    );
    assert!(
        stdout.ends_with("the cell is ready: 9 ok, 0 warn, 4 skip, 0 FAIL\n"),
        "{stdout}"
    );
}

#[test]
fn faults_at_the_mock_fail_or_warn_their_check_with_what_to_do() {
    let mut cell = Cell::start(1.0);
    // The speed slider down: a warning, not a failure.
    assert_eq!(
        cell.mock(json!({"cmd": "speed_slider", "fraction": 0.5}))["ok"],
        true
    );
    let out = doctor(&cell, true);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let r = json(&out);
    let speed = check(&r, "speed-slider");
    assert_eq!(speed["status"], "warn", "{speed}");
    assert!(speed["detail"]
        .as_str()
        .unwrap()
        .starts_with("the speed slider is at 50 %"));
    assert!(speed["fix"].as_str().unwrap().contains("100 %"));
    // The default limits only: the gate knows nothing of the cell but the table.
    assert_eq!(check(&r, "limits")["status"], "warn");
    assert_eq!(
        cell.mock(json!({"cmd": "speed_slider", "fraction": 1.0}))["ok"],
        true
    );

    // A protective stop.
    assert_eq!(cell.mock(json!({"cmd": "protective_stop"}))["ok"], true);
    let out = doctor(&cell, true);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let r = json(&out);
    assert_eq!(r["ok"], false);
    let modes = check(&r, "modes");
    assert_eq!(modes["status"], "fail", "{modes}");
    assert!(modes["detail"]
        .as_str()
        .unwrap()
        .contains("PROTECTIVE_STOP"));
    assert!(modes["fix"]
        .as_str()
        .unwrap()
        .contains("`hpctl recover --unlock`"));
    assert_eq!(check(&r, "speed-slider")["status"], "ok");
    // In words, for people.
    let out = doctor(&cell, false);
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(stdout.contains("FAIL  modes"), "{stdout}");
    assert!(stdout.contains("the cell is NOT ready"), "{stdout}");
    let unlocked = cell.hpctl(&["recover", "--unlock"]);
    assert_eq!(unlocked.status.code(), Some(0), "{}", text(&unlocked));

    // An emergency stop, then released: the arm is off until someone powers it on.
    assert_eq!(cell.mock(json!({"cmd": "emergency_stop"}))["ok"], true);
    let r = json(&doctor(&cell, true));
    let modes = check(&r, "modes");
    assert_eq!(modes["status"], "fail", "{modes}");
    assert!(modes["fix"]
        .as_str()
        .unwrap()
        .contains("release the emergency stop"));
    assert_eq!(
        cell.mock(json!({"cmd": "release_emergency_stop"}))["ok"],
        true
    );
    let r = json(&doctor(&cell, true));
    let modes = check(&r, "modes");
    assert_eq!(modes["status"], "fail", "{modes}");
    assert!(
        modes["detail"].as_str().unwrap().contains("POWER_OFF"),
        "{modes}"
    );
    assert!(modes["fix"]
        .as_str()
        .unwrap()
        .contains("`hpctl recover --power-on`"));

    // The learner gone: hpd's view says so.
    cell.kill_learner();
    let out = doctor(&cell, true);
    assert_eq!(out.status.code(), Some(1));
    let learner = check(&json(&out), "learner").clone();
    assert_eq!(learner["status"], "fail", "{learner}");
    assert!(learner["fix"]
        .as_str()
        .unwrap()
        .contains("systemctl status hp-learner"));
}

#[test]
fn a_stereo_cell_has_its_camera_and_calibration_checked_through_hpd() {
    let cell = Cell::start_stereo(1.0);
    let out = doctor(&cell, true);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let r = json(&out);
    let camera = check(&r, "camera");
    assert_eq!(camera["status"], "ok", "{camera}");
    assert!(
        camera["detail"]
            .as_str()
            .unwrap()
            .contains("streams 1280x720 per eye"),
        "{camera}"
    );
    let calibration = check(&r, "calibration");
    assert_eq!(calibration["status"], "ok", "{calibration}");
    assert!(
        calibration["detail"]
            .as_str()
            .unwrap()
            .contains("calibration.json: stereo RMS"),
        "{calibration}"
    );
    // `calib handeye --live` recorded the controller's checksums with the poses.
    let kinematics = check(&r, "kinematics");
    assert_eq!(kinematics["status"], "ok", "{kinematics}");
    assert!(
        kinematics["detail"]
            .as_str()
            .unwrap()
            .contains("the checksums the hand-eye calibration"),
        "{kinematics}"
    );

    // The same hpd and calibration against a controller calibrated otherwise (another
    // seed of the mock's kinematics error): as after a recalibration at UR.
    let (mut other, ports) = mock_alone(&["--seed", "6"]);
    let port = |k: &str| ports[k].as_u64().expect("port").to_string();
    let config = cell.dir.path().join("hpd.toml").display().to_string();
    let out = cell.hpctl(&[
        "doctor",
        "--json",
        "--config",
        &config,
        "--host",
        "127.0.0.1",
        "--rtde-port",
        &port("rtde"),
        "--primary-port",
        &port("primary"),
        "--dashboard-port",
        &port("dashboard"),
    ]);
    let _ = other.kill();
    let _ = other.wait();
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let r = json(&out);
    let kinematics = check(&r, "kinematics");
    assert_eq!(kinematics["status"], "fail", "{kinematics}");
    assert!(
        kinematics["detail"]
            .as_str()
            .unwrap()
            .contains("the hand-eye calibration was made with"),
        "{kinematics}"
    );
    assert!(
        kinematics["fix"]
            .as_str()
            .unwrap()
            .contains("hpctl calib handeye --live"),
        "{kinematics}"
    );
}

/// `hpctl doctor` against `host`:`port` on every robot port, with no hpd.
fn doctor_without_cell(host: &str, port: u16, timeout_s: &str) -> Output {
    let dir = tempfile::tempdir().expect("temp dir");
    let config = dir.path().join("hpd.toml");
    std::fs::write(&config, "").expect("write config");
    let port = port.to_string();
    Command::new(bin("hpctl"))
        .args(["doctor", "--json", "--config"])
        .arg(&config)
        .args(["--host", host, "--timeout", timeout_s])
        .args(["--rtde-port", &port, "--primary-port", &port])
        .args(["--dashboard-port", &port, "--socket"])
        .arg(dir.path().join("hpd.sock"))
        .output()
        .expect("run hpctl doctor")
}

#[test]
fn a_robot_nobody_answers_for_fails_once_naming_host_port_and_timeout() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
        l.local_addr().expect("address").port()
    };
    let out = doctor_without_cell("127.0.0.1", port, "0.5");
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let r = json(&out);
    assert_eq!(r["ok"], false);
    let rtde = check(&r, "rtde");
    assert_eq!(rtde["status"], "fail");
    assert_eq!(
        rtde["detail"],
        format!(
            "127.0.0.1:{port} did not answer within 0.5 s (connection refused: nothing listens \
             on that port)"
        )
    );
    assert!(rtde["fix"].as_str().unwrap().contains("ping 127.0.0.1"));
    // The other robot checks are not tried; hpd is down and says what to do.
    for name in [
        "primary",
        "dashboard",
        "remote-control",
        "modes",
        "speed-slider",
    ] {
        assert_eq!(check(&r, name)["status"], "skip", "{name}: {r}");
    }
    let hpd = check(&r, "hpd");
    assert_eq!(hpd["status"], "fail");
    assert!(hpd["fix"]
        .as_str()
        .unwrap()
        .contains("systemctl status hpd"));
    let fails = statuses(&r).iter().filter(|(_, s)| s == "fail").count();
    assert_eq!(fails, 2, "{r}");
}

/// A mock UR3e started alone (`args` added), its ports, and the child to end.
fn mock_ur3e(args: &[&str]) -> (std::process::Child, Value) {
    let mut all = vec!["--model", "ur3e"];
    all.extend_from_slice(args);
    mock_alone(&all)
}

/// A mock started alone on free ports (`args` added), its ports, and the child to end.
fn mock_alone(args: &[&str]) -> (std::process::Child, Value) {
    use std::io::BufRead;
    let mut mock = Command::new(bin("mock-ur3"))
        .args(["--ports", "auto"])
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start mock-ur3");
    let mut line = String::new();
    std::io::BufReader::new(mock.stdout.take().expect("piped stdout"))
        .read_line(&mut line)
        .expect("mock-ur3 prints its ports");
    let ports = serde_json::from_str(&line).expect("mock-ur3 prints its ports as JSON");
    (mock, ports)
}

#[test]
fn an_e_series_in_local_control_fails_the_remote_control_check() {
    let (mut mock, ports) = mock_ur3e(&["--local-control"]);
    let port = |k: &str| ports[k].as_u64().expect("port").to_string();
    let dir = tempfile::tempdir().expect("temp dir");
    let config = dir.path().join("hpd.toml");
    std::fs::write(&config, "").expect("write config");
    let out = Command::new(bin("hpctl"))
        .args(["doctor", "--json", "--config"])
        .arg(&config)
        .args(["--host", "127.0.0.1", "--rtde-port", &port("rtde")])
        .args(["--primary-port", &port("primary")])
        .args(["--dashboard-port", &port("dashboard"), "--socket"])
        .arg(dir.path().join("hpd.sock"))
        .output()
        .expect("run hpctl doctor");
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(mock.id() as i32, libc::SIGTERM) };
    let _ = mock.wait();
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let r = json(&out);
    assert!(check(&r, "rtde")["detail"]
        .as_str()
        .unwrap()
        .contains("URControl 5.11"));
    let remote = check(&r, "remote-control");
    assert_eq!(remote["status"], "fail", "{remote}");
    assert_eq!(
        remote["detail"],
        "in LOCAL control: the controller refuses hpd's programs"
    );
    assert!(remote["fix"].as_str().unwrap().contains("Remote Control"));
    // The rest of the robot is fine: only remote control and the absent hpd fail.
    let fails: Vec<String> = statuses(&r)
        .into_iter()
        .filter(|(_, s)| s == "fail")
        .map(|(n, _)| n)
        .collect();
    assert_eq!(fails, ["remote-control", "hpd"], "{r}");
}
