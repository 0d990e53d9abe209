//! Recovery after a stop, as an operator meets it: a protective stop or an emergency stop
//! on the mock (its control port injects them), cleared, and then the first reach works;
//! `hpctl recover` says what is wrong in words and brings hpd back, or says what a person
//! must do; an arm that a raw script moved outside the working ranges comes back through
//! the gated recovery home.

#[allow(dead_code)]
mod util;

use std::process::{Command, Output};
use std::time::Duration;

use serde_json::{json, Value};
use util::{bin, json, q_of, tip_of, wait_until, Cell};

/// Block b1 of the mock's default world (its true position, mm).
const B1: [f64; 3] = [188.3, -347.2, 177.1];
/// hpd's default home (°).
const HOME: [f64; 6] = [-45.0, -135.0, -45.0, -90.0, 90.0, 135.0];

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn text(out: &Output) -> String {
    format!(
        "exit {:?}\nstdout: {}\nstderr: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

fn port(cell: &Cell, name: &str) -> String {
    cell.ports[name].as_u64().expect("port").to_string()
}

/// hpctl without hpd's socket (the dashboard and rtde commands talk to the controller).
fn hpctl_direct(args: &[&str]) -> Output {
    Command::new(bin("hpctl"))
        .args(args)
        .output()
        .expect("run hpctl")
}

fn status(cell: &Cell) -> Value {
    json(&cell.hpctl(&["status", "--json"]))
}

/// A blind reach to b1 that must work: a reach result (met the threshold or not), and the
/// needle near the target.
fn reach_works(cell: &Cell, what: &str) {
    let out = cell.hpctl(&[
        "reach",
        &B1[0].to_string(),
        &B1[1].to_string(),
        &B1[2].to_string(),
        "--blind",
        "--json",
    ]);
    let code = out.status.code();
    assert!(code == Some(0) || code == Some(1), "{what}: {}", text(&out));
    let r = json(&out);
    assert_eq!(r["mode"], "blind", "{what}: {r}");
    let tip = tip_of(&cell.truth());
    // Blind mode keeps the mock's calibration error (about 1 mm) in the result.
    assert!(dist(&tip, &B1) < 6.0, "{what}: the tip ended at {tip:?}");
}

/// A protective stop while hpd moves the arm: the reach ends, hpd's stop is refused by the
/// controller, and that refusal goes to every primary-interface connection.
fn protective_stop_during_a_reach(cell: &Cell) {
    let mut reach = cell.hpctl_spawn(&["reach", "250", "-410", "160", "--blind", "--json"]);
    wait_until(Duration::from_secs(30), "the reach to move the arm", || {
        cell.truth()["program_state"] == "PLAYING"
    });
    assert_eq!(cell.mock(json!({"cmd": "protective_stop"}))["ok"], true);
    let status = reach.wait().expect("reach exits");
    assert_eq!(status.code(), Some(1), "the reach fails after it moved");
    assert_eq!(cell.truth()["safety_mode"], "PROTECTIVE_STOP");
}

#[test]
fn the_first_reach_after_a_protective_stop_cleared_on_the_dashboard_works() {
    let cell = Cell::start(1.0);
    protective_stop_during_a_reach(&cell);
    let out = hpctl_direct(&[
        "dashboard",
        "--host",
        "127.0.0.1",
        "--port",
        &port(&cell, "dashboard"),
        "unlock",
        "protective",
        "stop",
    ]);
    assert!(out.status.success(), "{}", text(&out));
    // As an operator would: look until hpd sees NORMAL again.
    wait_until(Duration::from_secs(10), "safety mode NORMAL", || {
        status(&cell)["safety_mode"] == 1
    });
    reach_works(&cell, "the first reach after the unlock");
}

#[test]
fn recover_says_what_stopped_the_arm_unlocks_when_asked_and_brings_hpd_back() {
    let cell = Cell::start(1.0);
    protective_stop_during_a_reach(&cell);
    // Asked to look only: the state in words, what to do, and nothing unlocked.
    let out = cell.hpctl(&["recover"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stdout.contains("safety mode PROTECTIVE_STOP (3): protective stop: the arm stopped itself"),
        "{stdout}"
    );
    assert!(stderr.contains("hpctl recover --unlock"), "{stderr}");
    assert!(!stdout.contains("changed to 3"), "{stdout}");
    assert_eq!(cell.truth()["safety_mode"], "PROTECTIVE_STOP");
    // Every refusal meanwhile names the way back.
    let out = cell.hpctl(&["home"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("hpctl recover"),
        "{}",
        text(&out)
    );
    // Asked to unlock: unlocked, released, a program ran, ready.
    let out = cell.hpctl(&["recover", "--unlock", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let r = json(&out);
    assert_eq!(r["ready"], true, "{r}");
    assert_eq!(r["before"]["safety_mode_word"], "PROTECTIVE_STOP", "{r}");
    assert_eq!(
        (
            r["after"]["safety_mode"].as_i64(),
            r["after"]["robot_mode"].as_i64()
        ),
        (Some(1), Some(7)),
        "{r}"
    );
    let actions = r["actions"].to_string();
    assert!(actions.contains("unlocked the protective stop"), "{r}");
    assert!(actions.contains("runs hpd's programs"), "{r}");
    assert!(r.get("to_do").is_none(), "{r}");
    reach_works(&cell, "the first reach after `hpctl recover --unlock`");
}

#[test]
fn with_the_emergency_stop_pressed_recover_says_what_a_person_must_do_and_after_it_hpd_moves() {
    let cell = Cell::start(1.0);
    assert_eq!(cell.mock(json!({"cmd": "emergency_stop"}))["ok"], true);
    wait_until(Duration::from_secs(10), "hpd to see the e-stop", || {
        status(&cell)["safety_mode"] == 7
    });
    // Whatever it is allowed, hpd cannot release an e-stop: it says who must, and how.
    let out = cell.hpctl(&["recover", "--unlock", "--power-on"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stdout
            .contains("robot emergency stop: the emergency stop button on the pendant is pressed"),
        "{stdout}"
    );
    assert!(stdout.contains("powered off"), "{stdout}");
    assert!(
        stderr.contains("release the emergency stop") && stderr.contains("--power-on"),
        "{stderr}"
    );
    assert!(!stdout.contains("did:"), "nothing was done: {stdout}");
    // The button released on the pendant: the arm stays off until asked.
    assert_eq!(
        cell.mock(json!({"cmd": "release_emergency_stop"}))["ok"],
        true
    );
    let out = cell.hpctl(&["recover", "--json"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let r = json(&out);
    assert_eq!(r["ready"], false, "{r}");
    assert!(
        r["to_do"].as_str().unwrap_or("").contains("--power-on"),
        "{r}"
    );
    assert_eq!(cell.truth()["robot_mode"], "POWER_OFF");
    let out = cell.hpctl(&["recover", "--power-on", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let r = json(&out);
    assert_eq!(r["ready"], true, "{r}");
    assert!(
        r["actions"].to_string().contains("powered the arm on"),
        "{r}"
    );
    assert_eq!(cell.truth()["robot_mode"], "RUNNING");
    reach_works(&cell, "the first reach after the e-stop");
}

/// The working ranges (°) of Table I.
const WORKING: [(f64, f64); 6] = [
    (-90.0, 0.0),
    (-180.0, -90.0),
    (-90.0, 0.0),
    (-135.0, -45.0),
    (45.0, 135.0),
    (90.0, 180.0),
];

/// How far each joint is outside its working range (°, 0 inside).
fn outside_deg(q_deg: &[f64]) -> Vec<f64> {
    q_deg
        .iter()
        .zip(WORKING)
        .map(|(v, (lo, hi))| (lo - v).max(v - hi).max(0.0))
        .collect()
}

/// The joint targets (°) and speeds (°/s) of the movej's in a script.
fn movejs(script: &str) -> Vec<([f64; 6], f64)> {
    script
        .lines()
        .filter_map(|l| {
            let rest = l.trim().strip_prefix("movej([")?;
            let (list, args) = rest.split_once(']')?;
            let q: Vec<f64> = list
                .split(',')
                .map(|v| v.trim().parse::<f64>().expect("a number").to_degrees())
                .collect();
            let v = args
                .split(',')
                .find_map(|a| a.trim().strip_prefix("v="))
                .and_then(|v| v.trim_end_matches(')').parse::<f64>().ok())
                .expect("v=")
                .to_degrees();
            Some((q.try_into().expect("six joints"), v))
        })
        .collect()
}

#[test]
fn an_arm_a_raw_script_moved_outside_the_working_ranges_comes_back_by_the_gated_home() {
    let cell = Cell::start(1.0);
    // Base 20° and wrist 3 15° beyond their working ranges, within the hardware limits.
    let out_deg = [-110.0, -135.0, -45.0, -90.0, 90.0, 195.0];
    let script = cell.dir.path().join("out.script");
    let list: Vec<String> = out_deg
        .iter()
        .map(|d| f64::to_radians(*d).to_string())
        .collect();
    std::fs::write(
        &script,
        format!(
            "def raw_out():\n  movej([{}], a=1.0, v=1.0)\nend\n",
            list.join(", ")
        ),
    )
    .expect("write the script");
    let out = hpctl_direct(&[
        "rtde",
        "send-script",
        "--host",
        "127.0.0.1",
        "--port",
        &port(&cell, "primary"),
        script.to_str().expect("UTF-8 path"),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let q = q_of(&cell.truth());
    assert!(dist(&q, &out_deg) < 0.01, "the script put the arm at {q:?}");
    // The plain gate refuses every way back, and names the gated one.
    for args in [
        &["home"][..],
        &["move-joints", "-45", "-135", "-45", "-90", "90", "135"],
    ] {
        let out = cell.hpctl(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("working-range") && stderr.contains("hpctl home --from-outside"),
            "{args:?}: {stderr}"
        );
    }
    assert!(dist(&q_of(&cell.truth()), &out_deg) < 0.01, "nothing moved");
    let scripts_before = cell.mock(json!({"cmd": "scripts"}))["scripts"]
        .as_array()
        .expect("scripts")
        .len();
    let out = cell.hpctl(&["home", "--from-outside", "--json"]);
    assert!(out.status.success(), "{}", text(&out));
    let r = json(&out);
    let q = q_of(&cell.truth());
    assert!(dist(&q, &HOME) < 0.01, "the arm ended at {q:?}");
    // Every step the controller was sent: a movej of its own, small, slow, inside the
    // hardware limits, never further out than the step before, ending at home.
    let scripts = cell.mock(json!({"cmd": "scripts"}))["scripts"]
        .as_array()
        .expect("scripts")
        .clone();
    let moves: Vec<([f64; 6], f64)> = scripts[scripts_before.min(scripts.len())..]
        .iter()
        .filter_map(Value::as_str)
        .filter(|s| s.starts_with("def hp_move_"))
        .flat_map(movejs)
        .collect();
    let steps = r["steps"].as_array().expect("steps");
    assert_eq!(moves.len(), steps.len(), "one movej per step: {r}");
    assert!(moves.len() >= 5, "{} steps", moves.len());
    let mut at = out_deg;
    let mut out_of_range = outside_deg(&out_deg);
    for (k, (target, speed_deg_s)) in moves.iter().enumerate() {
        assert!(
            *speed_deg_s <= 30.0 * 0.25 + 1e-9,
            "step {k}: {speed_deg_s}°/s"
        );
        for i in 0..6 {
            assert!(target[i].abs() <= 360.0, "step {k}: {target:?}");
            assert!(
                (target[i] - at[i]).abs() <= 5.0 + 0.01,
                "step {k} moves joint {i} from {} to {}",
                at[i],
                target[i]
            );
        }
        let now = outside_deg(target);
        for i in 0..6 {
            assert!(
                now[i] <= out_of_range[i] + 1e-6,
                "step {k} goes further out: {target:?}"
            );
        }
        out_of_range = now;
        at = *target;
    }
    assert!(
        dist(&at, &HOME) < 1e-6,
        "the last step ends at home: {at:?}"
    );
    // The report says where the arm came inside, and it stayed inside.
    let inside: Vec<bool> = steps
        .iter()
        .map(|s| s["inside_working_ranges"] == true)
        .collect();
    let first_inside = inside.iter().position(|b| *b).expect("inside at the end");
    assert!(inside[first_inside..].iter().all(|b| *b), "{inside:?}");
    assert!(first_inside > 0, "it started outside: {inside:?}");
    // And from home the plain gate moves it again.
    let out = cell.hpctl(&["move-joints", "-40", "-135", "-45", "-90", "90", "135"]);
    assert!(out.status.success(), "{}", text(&out));
}
