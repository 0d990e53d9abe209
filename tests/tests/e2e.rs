//! hpreach as users meet it: mock-ur3, hp-learner serve and hpd as real processes (real
//! RTDE, primary interface and dashboard sockets, iceoryx2 between processes), driven by
//! hpctl. Every test has its own cell (temp dir, ports, iceoryx2 prefix and root).

mod util;

use std::time::Duration;

use serde_json::{json, Value};
use util::{json, nominal_tip, numbers, q_of, tip_of, wait_until, Cell};

/// Block b1 of the mock's default world (its true position, mm).
const B1: [f64; 3] = [188.3, -347.2, 177.1];

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn s(v: f64) -> String {
    v.to_string()
}

#[test]
fn blind_reach_moves_the_arm_to_the_target_and_journals_every_iteration() {
    let cell = Cell::start(1.0);
    let before = tip_of(&cell.truth());
    let out = cell.hpctl(&[
        "reach",
        &s(B1[0]),
        &s(B1[1]),
        &s(B1[2]),
        "--blind",
        "--json",
    ]);
    let r = json(&out);
    let code = out.status.code();
    assert!(code == Some(0) || code == Some(1), "{r}");
    assert_eq!(r["mode"], "blind");
    assert_eq!(r["ok"].as_bool() == Some(true), code == Some(0));
    for k in [
        "iterations",
        "measured_residual_mm",
        "threshold_mm",
        "elapsed_s",
    ] {
        assert!(r[k].is_number(), "{k} in {r}");
    }
    let after = tip_of(&cell.truth());
    let true_error = dist(&after, &B1);
    eprintln!(
        "blind 1°: measured {} mm, true {true_error:.3} mm",
        r["measured_residual_mm"]
    );
    assert!(
        dist(&before, &B1) > 20.0,
        "the test starts away from the target"
    );
    // Blind mode keeps the calibration error (about 1 mm mean at the flange) in the result.
    assert!(true_error < 6.0, "true error {true_error} mm");
    let journal = std::fs::read_to_string(&cell.journal).expect("journal");
    let lines: Vec<serde_json::Value> = journal
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect();
    assert_eq!(
        lines.first().map(|l| l["type"].clone()),
        Some(json!("reach"))
    );
    assert_eq!(
        lines.last().map(|l| l["type"].clone()),
        Some(json!("reach_end"))
    );
    let iterations = lines.iter().filter(|l| l["type"] == "iteration").count();
    assert_eq!(
        iterations,
        r["per_iteration"].as_array().expect("per_iteration").len()
    );
}

#[test]
fn bad_input_is_refused_with_a_reason_and_nothing_moves() {
    let cell = Cell::start(1.0);
    let q0 = q_of(&cell.truth());
    let cases: &[&[&str]] = &[
        &["reach", "NaN", "0", "0"],
        &["reach", "1e308", "0", "0"],
        &["reach", "inf", "0", "100"],
        &["reach", "300", "300", "400", "--blind"],
        &[
            "reach",
            "100",
            "-300",
            "200",
            "--resolution",
            "0",
            "--blind",
        ],
        &["reach", &s(B1[0]), &s(B1[1]), &s(B1[2])],
        &["move-joints", "10", "-130", "-50", "-85", "95", "130"],
        &["move-joints", "-40", "-130", "-50", "-85", "95", "130.5"],
        &["move-joints", "-40", "-130", "-50", "-85", "95", "1e308"],
        &["reach", "-inf", "0", "200"],
    ];
    for args in cases {
        let out = cell.hpctl(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.starts_with("hpctl: ") && stderr.lines().count() == 1,
            "{args:?}: {stderr:?}"
        );
    }
    // A malformed command line: clap's whole message, naming what is missing or wrong, its
    // tip and the usage.
    let malformed: &[(&[&str], &str)] = &[
        (
            &["move-joints", "-40", "-130", "-50", "-85", "95"],
            "6 values",
        ),
        (&["reach", "250", "-380"], "<Z_MM>"),
        (
            &["reach", "250", "-380", "100", "--resolutoin", "1"],
            "--resolution",
        ),
    ];
    for (args, names) in malformed {
        let out = cell.hpctl(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.starts_with("hpctl: ") && stderr.contains(names) && stderr.contains("Usage:"),
            "{args:?}: {stderr:?}"
        );
    }
    // The gate names the rule.
    let out = cell.hpctl(&["move-joints", "10", "-130", "-50", "-85", "95", "130"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("working-range"));
    // Garbage on the socket itself: an error line, the connection stays usable.
    use std::io::{BufRead, BufReader, Write};
    let mut sock = std::os::unix::net::UnixStream::connect(&cell.socket).expect("connect");
    let mut reader = BufReader::new(sock.try_clone().expect("clone"));
    for garbage in [
        "garbage",
        "{\"cmd\":\"reach\",\"target_mm\":[NaN,0,0]}",
        "{\"cmd\":\"move_joints\",\"q_deg\":[1e999,0,0,0,0,0]}",
        "{\"cmd\":\"status\"}",
    ] {
        writeln!(sock, "{garbage}").expect("send");
        let mut line = String::new();
        reader.read_line(&mut line).expect("reply");
        let v: serde_json::Value = serde_json::from_str(&line).expect("JSON reply");
        if garbage.contains("status") {
            assert_eq!(v["event"], "status");
        } else {
            assert_eq!(
                (v["event"].as_str(), v["refused"].as_bool()),
                (Some("error"), Some(true)),
                "{line}"
            );
        }
    }
    assert_eq!(q_of(&cell.truth()), q0, "nothing moved");
}

#[test]
fn a_second_client_during_a_reach_is_busy_and_stop_ends_the_reach() {
    let cell = Cell::start(1.0);
    let mut reach = reach_in_background(&cell);
    let q_during = q_of(&cell.truth());
    let out = cell.hpctl(&["home"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("busy"), "{stderr}");
    let out = cell.hpctl(&["stop", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let status = reach.wait().expect("reach exits");
    // Either the stop ended it, or it had just finished.
    let mut stdout = String::new();
    use std::io::Read;
    reach
        .stdout
        .take()
        .expect("stdout")
        .read_to_string(&mut stdout)
        .expect("read");
    let r: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON object");
    if r["code"] == "stopped" {
        assert_eq!(status.code(), Some(1));
        let journal = std::fs::read_to_string(&cell.journal).expect("journal");
        let last: serde_json::Value =
            serde_json::from_str(journal.lines().last().expect("a line")).expect("JSON");
        assert_eq!(
            (last["type"].as_str(), last["arm_stopped"].as_bool()),
            (Some("reach_end"), Some(true)),
            "{last}"
        );
    }
    // The arm stands still after the stop.
    let a = q_of(&cell.truth());
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        q_of(&cell.truth()),
        a,
        "the arm keeps moving after stop (was {q_during:?})"
    );
}

#[test]
fn a_killed_learner_means_no_motion() {
    let mut cell = Cell::start(1.0);
    let q0 = q_of(&cell.truth());
    cell.kill_learner();
    let out = cell.hpctl(&["reach", &s(B1[0]), &s(B1[1]), &s(B1[2]), "--blind"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("learner"), "{stderr}");
    let v = json(&cell.hpctl(&["status", "--json"]));
    assert_ne!(v["learner"], "alive");
    assert_eq!(q_of(&cell.truth()), q0);
    // A restarted learner is found again.
    cell.start_learner();
    let out = cell.hpctl(&["move-joints", "-40", "-130", "-50", "-85", "95", "130"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&cell.hpctl(&["status", "--json"]));
    assert_eq!(v["learner"], "alive");
}

#[test]
fn sigterm_stops_hpd_cleanly() {
    let mut cell = Cell::start(1.0);
    let status = cell.terminate_hpd();
    assert!(status.success(), "{status:?}");
    assert!(!cell.socket.exists(), "the control socket is removed");
}

fn last_journal_line(cell: &Cell) -> serde_json::Value {
    let journal = std::fs::read_to_string(&cell.journal).expect("journal");
    serde_json::from_str(journal.lines().last().expect("a line")).expect("JSON")
}

#[test]
fn a_protective_stop_during_a_reach_ends_it_and_the_gate_refuses_the_next_move() {
    let cell = Cell::start(1.0);
    let mut reach = reach_in_background(&cell);
    cell.mock(json!({"cmd": "protective_stop"}));
    let status = reach.wait().expect("reach exits");
    assert_eq!(status.code(), Some(1), "the reach fails after it moved");
    let last = last_journal_line(&cell);
    assert_eq!(
        (last["type"].as_str(), last["ok"].as_bool()),
        (Some("reach_end"), Some(false)),
        "{last}"
    );
    let out = cell.hpctl(&["move-joints", "-40", "-130", "-50", "-85", "95", "130"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("safety-mode-normal"), "{stderr}");
}

#[test]
fn a_dropped_rtde_connection_ends_the_reach_and_hpd_reconnects() {
    let cell = Cell::start(1.0);
    let mut reach = reach_in_background(&cell);
    cell.mock(json!({"cmd": "drop_rtde"}));
    let status = reach.wait().expect("reach exits");
    let last = last_journal_line(&cell);
    assert_eq!(last["type"], "reach_end", "{last}");
    if status.code() != Some(0) {
        assert_eq!(last["arm_stopped"], true, "{last}");
    }
    wait_until(Duration::from_secs(20), "hpd to reconnect RTDE", || {
        json(&cell.hpctl(&["status", "--json"]))["robot_connected"] == true
    });
    let out = cell.hpctl(&["move-joints", "-40", "-130", "-50", "-85", "95", "130"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// One stereo reach to a target placed through the mock's control port, from a coarse
/// estimate a few millimetres off. Returns (true error, reply).
fn stereo_reach(cell: &Cell, truth_mm: [f64; 3], resolution_deg: f64) -> (f64, serde_json::Value) {
    let placed = cell.mock(json!({"cmd": "place_target", "id": "a1", "position_mm": truth_mm}));
    assert_eq!(placed["ok"], true, "{placed}");
    // The requested target is 8.8 mm from the real one (a rough estimate, as a user gives):
    // the camera has to correct it, not the coarse approach.
    let estimate = [truth_mm[0] + 6.0, truth_mm[1] - 5.0, truth_mm[2] + 4.0];
    let out = cell.hpctl(&[
        "reach",
        &s(estimate[0]),
        &s(estimate[1]),
        &s(estimate[2]),
        "--resolution",
        &s(resolution_deg),
        "--json",
    ]);
    let r = json(&out);
    assert_eq!(r["mode"], "stereo", "{r}");
    let true_error = dist(&tip_of(&cell.truth()), &truth_mm);
    eprintln!(
        "stereo {resolution_deg}°: measured {} mm in {} iterations, true {true_error:.3} mm",
        r["measured_residual_mm"], r["iterations"]
    );
    (true_error, r)
}

#[test]
fn stereo_reach_calibrated_on_the_mock_ends_below_the_minimum_displacement_at_1_deg() {
    let cell = Cell::start_stereo(1.0);
    // A target at the model tip of a configuration inside the working ranges with the
    // needle pointing down (q2 + q3 + q4 = −270°, q5 = 90°), so the camera sees its face.
    let truth_mm = nominal_tip(&[-35.0, -125.0, -55.0, -90.0, 90.0, 135.0]);
    let (true_error, r) = stereo_reach(&cell, truth_mm, 1.0);
    assert_eq!(r["ok"], true, "{r}");
    assert!(r["iterations"].as_u64() >= Some(1), "{r}");
    // The camera measures the true target − tip: the calibration error of the model is gone.
    assert!(true_error < 2.91, "true error {true_error} mm at 1°");
    let journal = std::fs::read_to_string(&cell.journal).expect("journal");
    assert!(journal.contains("\"mode\":\"stereo\""), "{journal}");
    // Every camera measurement carries its uncertainty, and its covariance in the base frame.
    assert!(journal.contains("\"sigma_mm\""), "{journal}");
    assert!(journal.contains("\"dp_cov_mm2\""), "{journal}");
}

#[test]
fn stereo_reach_calibrated_on_the_mock_ends_below_the_minimum_displacement_at_0_1_deg() {
    let cell = Cell::start_stereo(0.1);
    let truth_mm = nominal_tip(&[-35.0, -125.0, -55.0, -90.0, 90.0, 135.0]);
    let (true_error, r) = stereo_reach(&cell, truth_mm, 0.1);
    assert_eq!(r["ok"], true, "{r}");
    assert!(true_error < 0.291, "true error {true_error} mm at 0.1°");
}

#[test]
fn stereo_reach_to_a_target_the_camera_cannot_see_ends_with_a_camera_error_and_no_more_motion() {
    let cell = Cell::start_stereo(1.0);
    // The real target is 85 mm from the requested one: nothing inside the search radius.
    let truth_mm = nominal_tip(&[-35.0, -125.0, -55.0, -90.0, 90.0, 135.0]);
    let placed = cell.mock(json!({"cmd": "place_target", "id": "a1", "position_mm": truth_mm}));
    assert_eq!(placed["ok"], true, "{placed}");
    let out = cell.hpctl(&[
        "reach",
        &s(truth_mm[0] - 60.0),
        &s(truth_mm[1] - 60.0),
        &s(truth_mm[2]),
        "--json",
    ]);
    let r = json(&out);
    assert_eq!(out.status.code(), Some(1), "{r}");
    assert_eq!(r["code"], "camera", "{r}");
    // The reach ended at its first measurement: no step was asked for or moved, the arm
    // was stopped and the journal says why.
    let journal = std::fs::read_to_string(&cell.journal).expect("journal");
    let lines: Vec<serde_json::Value> = journal
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect();
    assert!(lines.iter().all(|l| l["type"] != "iteration"), "{journal}");
    let end = lines.last().expect("a journal line");
    assert_eq!(end["type"], "reach_end", "{journal}");
    assert_eq!(end["code"], "camera", "{journal}");
    assert_eq!(end["arm_stopped"], true, "{journal}");
}

/// Starts a blind reach to B1 in the background and waits until hpd reports it running.
fn reach_in_background(cell: &Cell) -> std::process::Child {
    let reach = cell.hpctl_spawn(&[
        "reach",
        &s(B1[0]),
        &s(B1[1]),
        &s(B1[2]),
        "--blind",
        "--json",
    ]);
    wait_until(Duration::from_secs(20), "the reach to start", || {
        let v = json(&cell.hpctl(&["status", "--json"]));
        v["activity"]
            .as_str()
            .is_some_and(|a| a.starts_with("reach"))
    });
    reach
}

/// Angle between two row-major rotation matrices (°).
fn rotation_diff_deg(a: &Value, b: &[[f64; 3]; 3]) -> f64 {
    let m = |r: usize, c: usize| a[r][c].as_f64().expect("rotation entry");
    // trace(Aᵀ B) = 1 + 2 cos θ
    let tr: f64 = b
        .iter()
        .enumerate()
        .flat_map(|(r, row)| row.iter().enumerate().map(move |(c, v)| m(r, c) * v))
        .sum();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn live_calibration_through_hpd_recovers_the_mock_camera_and_its_mount() {
    // The stereo cell calibrates through an uncalibrated hpd: the arm moves round the
    // board for `calib stereo --live`, `calib handeye` reads the same folder, and
    // `calib tip --live` takes still frames.
    let cell = Cell::start_stereo(1.0);
    let text =
        std::fs::read_to_string(cell.dir.path().join("calibration.json")).expect("calibration");
    let file: Value = serde_json::from_str(&text).expect("calibration JSON");
    let stereo = &file["stereo"];
    let rms = stereo["rms_px"].as_f64().expect("rms_px");
    assert!(rms < 0.1, "stereo RMS {rms} px\n{text}");
    let t = &stereo["rig"]["translation_m"];
    let baseline_mm = (0..3)
        .map(|i| t[i].as_f64().expect("t").powi(2))
        .sum::<f64>()
        .sqrt()
        * 1e3;
    assert!(
        (baseline_mm - 63.0).abs() < 0.2,
        "baseline {baseline_mm} mm"
    );
    // The mock's camera sits where the default mount puts it.
    let truth = hp_mock_robot::camera::default_hand_eye();
    let he = &file["hand_eye"]["flange_from_camera"];
    let dt_mm = (0..3)
        .map(|i| {
            (he["translation_m"][i].as_f64().expect("t") - truth.translation.vector[i]).powi(2)
        })
        .sum::<f64>()
        .sqrt()
        * 1e3;
    let rows: [[f64; 3]; 3] = std::array::from_fn(|r| {
        std::array::from_fn(|c| truth.rotation.to_rotation_matrix().matrix()[(r, c)])
    });
    let dr_deg = rotation_diff_deg(&he["rotation"], &rows);
    eprintln!("live calibration: RMS {rms:.4} px, baseline {baseline_mm:.4} mm, hand-eye {dt_mm:.3} mm {dr_deg:.4}°");
    assert!(dt_mm < 0.5, "hand-eye translation {dt_mm} mm off\n{text}");
    assert!(dr_deg < 0.1, "hand-eye rotation {dr_deg}° off\n{text}");
    // The needle tip in the camera frame, as the renderer draws it.
    let tip = &file["tip"]["in_camera_m"];
    let tip_err_mm = [0.0315, 0.025, 0.090]
        .iter()
        .enumerate()
        .map(|(i, v)| (tip[i].as_f64().expect("tip") - v).powi(2))
        .sum::<f64>()
        .sqrt()
        * 1e3;
    assert!(tip_err_mm < 0.2, "tip {tip_err_mm} mm off\n{text}");
    // The arm is where the tip frames were taken, and hpd (restarted with the file) is up.
    let out = cell.hpctl(&["status", "--json"]);
    assert_eq!(json(&out)["robot_connected"], true);
    let q = q_of(&cell.truth());
    let tip_pose = [-10.0, -135.0, -45.0, -90.0, 90.0, 135.0];
    assert!(dist(&q, &tip_pose) < 0.01, "the arm ended at {q:?}");
}

#[test]
fn hpd_powers_on_a_powered_off_robot_releases_its_brakes_and_then_moves_it() {
    let cell = Cell::start_powered_off(1.0);
    // The start-up sequence runs beside the RTDE connection; RUNNING is 7.
    wait_until(
        Duration::from_secs(30),
        "robot mode RUNNING after the start-up sequence",
        || json(&cell.hpctl(&["status", "--json"]))["robot_mode"] == 7,
    );
    let out = cell.hpctl(&[
        "move-joints",
        "-40",
        "-135",
        "-45",
        "-90",
        "90",
        "135",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let q = q_of(&cell.truth());
    assert!(
        dist(&q, &[-40.0, -135.0, -45.0, -90.0, 90.0, 135.0]) < 0.01,
        "{q:?}"
    );
}

#[test]
fn an_uncalibrated_camera_refuses_stereo_reaches_with_the_way_out_and_nothing_moves() {
    let cell = Cell::start_uncalibrated(1.0);
    let before = q_of(&cell.truth());
    let out = cell.hpctl(&["reach", "250", "-410", "160", "--json"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("no calibration yet") && stderr.contains("hpctl calib"),
        "{stderr}"
    );
    // A live capture into a folder that holds something else is refused before any motion.
    let busy = cell.dir.path().join("busy");
    std::fs::create_dir_all(&busy).expect("dir");
    std::fs::write(busy.join("keep.txt"), "x").expect("file");
    let out = cell.hpctl(&[
        "calib",
        "stereo",
        "--live",
        "--dir",
        busy.to_str().expect("UTF-8"),
        "--calib",
        cell.dir.path().join("c.json").to_str().expect("UTF-8"),
    ]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("not empty"),
        "{out:?}"
    );
    assert_eq!(q_of(&cell.truth()), before, "nothing moved");
}

#[test]
fn stop_during_a_live_calibration_keeps_the_views_recorded_and_the_arm_stopped() {
    let cell = Cell::start_uncalibrated(1.0);
    let views = cell.dir.path().join("views");
    let calib = cell.dir.path().join("c.json");
    let run = cell.hpctl_spawn(&[
        "calib",
        "stereo",
        "--live",
        "--views",
        "12",
        "--dir",
        views.to_str().expect("UTF-8"),
        "--calib",
        calib.to_str().expect("UTF-8"),
    ]);
    // Stop once the arm is on its way to the second view.
    wait_until(
        Duration::from_secs(60),
        "the calibration moving the arm",
        || {
            json(&cell.hpctl(&["status", "--json"]))["activity"]
                .as_str()
                .is_some_and(|a| a.starts_with("moving"))
        },
    );
    let out = cell.hpctl(&["stop", "--json"]);
    assert!(out.status.success(), "{out:?}");
    let out = run.wait_with_output().expect("hpctl calib exits");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("views recorded") && stderr.contains("the arm stays where it stopped"),
        "{stderr}"
    );
    // What was recorded is on disk; no calibration was written from it.
    let index: Value = serde_json::from_str(
        &std::fs::read_to_string(views.join("capture.json")).expect("capture.json"),
    )
    .expect("capture JSON");
    assert!(!index["frames"].as_array().expect("frames").is_empty());
    assert!(!calib.exists(), "no calibration from a stopped capture");
    let a = q_of(&cell.truth());
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(q_of(&cell.truth()), a, "the arm keeps moving after stop");
}

/// A user hpd's socket refuses is told the group and the way in, not "is hpd running?".
#[test]
fn a_user_outside_the_operators_group_is_told_which_group_and_how_to_join() {
    use std::os::unix::fs::PermissionsExt;
    // Only root can run hpctl as another user here.
    if unsafe { libc::geteuid() } != 0 || which("setpriv").is_none() {
        eprintln!("skipped: needs root and setpriv");
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let socket = dir.path().join("hpd.sock");
    let _listener = std::os::unix::net::UnixListener::bind(&socket).expect("bind");
    std::fs::set_permissions(&socket, std::fs::Permissions::from_mode(0o660)).expect("chmod");
    let out = std::process::Command::new("setpriv")
        .args(["--reuid=nobody", "--regid=nogroup", "--clear-groups"])
        .arg(util::bin("hpctl"))
        .args(["status", "--socket"])
        .arg(&socket)
        .env("USER", "nobody")
        .output()
        .expect("run hpctl as nobody");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("only members of group root may use hpd")
            && stderr.contains("usermod -aG root")
            && !stderr.contains("is hpd running"),
        "{stderr}"
    );
}

fn which(name: &str) -> Option<std::path::PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|p| p.join(name))
            .find(|p| p.is_file())
    })
}

/// `hpctl where` puts the tip where the mock's truth has it, to within the mock's
/// calibration error (hpd's model is the nominal UR3), and the joints exactly.
#[test]
fn where_reports_the_tip_and_joints_the_mock_has() {
    let cell = Cell::start(1.0);
    let out = cell.hpctl(&["where", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let w = json(&out);
    let truth = cell.truth();
    let q = numbers(&w["q_deg"]);
    assert!(dist(&q, &q_of(&truth)) < 0.01, "{q:?}");
    let off = dist(&numbers(&w["tip_mm"]), &tip_of(&truth));
    assert!(off < 10.0, "the tip is {off} mm from the truth");
    assert_eq!(w["safety_mode"], "normal: no stop is active");
    let text = cell.hpctl(&["where"]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("tip: [") && text.contains("flange: [") && text.contains("robot: "));
}
