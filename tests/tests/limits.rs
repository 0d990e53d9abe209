//! Where the tip may go, on real processes: hpd configured with the mock world's blocks as
//! keep-out boxes (and the table), refusing targets and paths that cross them before
//! anything moves, coming down onto a block's face along the needle, and planning without
//! moving (`--dry-run`). What moved is read from the mock's truth, not from hpd.

#[allow(dead_code)] // each test binary uses part of the cell's helpers
mod util;

use hp_arm::{joints_from_deg, Arm};
use hp_mock_robot::world::World;
use serde_json::Value;
use util::{json, q_of, tip_of, Cell};

/// Block b1 of the mock's default world (its true position, mm).
const B1: [f64; 3] = [188.3, -347.2, 177.1];

/// `[limits]` with the default world's blocks as keep-out boxes, as the demo's cells have.
fn blocks_config() -> String {
    let boxes: Vec<String> = World::default_world()
        .blocks
        .iter()
        .map(|b| {
            let [x, y, top] = b.top_center_mm;
            let [sx, sy, h] = b.size_mm;
            format!(
                "{{ name = \"{}\", center_mm = [{x}, {y}, {}], size_mm = [{sx}, {sy}, {h}], yaw_deg = {} }}",
                b.id,
                top - h / 2.0,
                b.yaw_deg
            )
        })
        .collect();
    format!("[limits]\nkeep_out = [{}]\n", boxes.join(", "))
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn targets_below_the_table_are_refused_at_several_places_and_nothing_moves() {
    let cell = Cell::start_with_hpd_config(1.0, &blocks_config());
    let (q0, tip0) = (q_of(&cell.truth()), tip_of(&cell.truth()));
    for (x, y) in [
        ("250", "-380"),
        ("150", "-300"),
        ("320", "-150"),
        ("60", "-450"),
    ] {
        for z in ["-50", "-150"] {
            for dry in [false, true] {
                let mut args = vec!["reach", x, y, z, "--blind"];
                if dry {
                    args.push("--dry-run");
                }
                let out = cell.hpctl(&args);
                let err = stderr(&out);
                assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
                // The rule, the part, the point and the limit are named (or, far below, no
                // configuration reaches it at all).
                assert!(
                    (err.contains("safety-plane") && err.contains("table") && err.contains(" mm"))
                        || err.contains("no configuration"),
                    "{args:?}: {err}"
                );
            }
        }
    }
    let truth = cell.truth();
    assert_eq!(q_of(&truth), q0, "nothing moved");
    assert_eq!(tip_of(&truth), tip0, "nothing moved");
}

/// The issue's own commands, on the defaults hpd ships with (no `[limits]` in the file).
#[test]
fn the_default_limits_keep_the_tip_above_the_table() {
    let cell = Cell::start(1.0);
    let q0 = q_of(&cell.truth());
    for z in ["-50", "-150"] {
        let out = cell.hpctl(&["reach", "250", "-380", z, "--blind"]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "z {z}: {err}");
        assert!(err.contains("rule safety-plane"), "{err}");
        assert!(err.contains("the tip at ("), "{err}");
        assert!(err.contains("beyond safety plane 'table'"), "{err}");
    }
    assert_eq!(q_of(&cell.truth()), q0, "nothing moved");
}

#[test]
fn onto_a_blocks_face_the_reach_comes_down_along_the_needle_and_arrives() {
    let cell = Cell::start_with_hpd_config(1.0, &blocks_config());
    let q0 = q_of(&cell.truth());
    let b1: Vec<String> = B1.iter().map(|v| v.to_string()).collect();
    let args = ["reach", &b1[0], &b1[1], &b1[2], "--blind", "--dry-run"];
    // The plan, for people: a table of the waypoints and the checks; nothing moves.
    let out = cell.hpctl(&args);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("dry run: nothing moved"), "{text}");
    assert!(text.contains("above-then-down"), "{text}");
    assert!(text.contains("keep-out 'block-b'"), "{text}");
    assert!(text.contains("safety-plane 'table'"), "{text}");
    // ... and as JSON: it stops above the mark and ends on it.
    let mut json_args = args.to_vec();
    json_args.push("--json");
    let plan = json(&cell.hpctl(&json_args));
    assert_eq!(plan["approach"], "above-then-down", "{plan}");
    assert_eq!(plan["face_of"], "block-b", "{plan}");
    let waypoints = plan["waypoints"].as_array().expect("waypoints");
    assert!(waypoints.len() >= 3, "{plan}");
    let tip = |w: &Value| -> Vec<f64> {
        (0..3)
            .map(|i| w["tip_mm"][i].as_f64().expect("tip_mm"))
            .collect()
    };
    let end = tip(waypoints.last().expect("a goal"));
    // On the 1° grid, within its minimum displacement.
    assert!(util_dist(&end, &B1) < 2.91, "the goal's tip {end:?}");
    let n = waypoints.len();
    let above = waypoints[1..n - 1]
        .iter()
        .rev()
        .find(|w| w["blend_mm"] == 0.0)
        .expect("a stop above the mark");
    let a = tip(above);
    assert!(a[2] > B1[2] + 20.0, "{a:?}");
    let checks: Vec<&str> = plan["checks"]
        .as_array()
        .expect("checks")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for rule in [
        "working-range",
        "step-limit",
        "on-grid",
        "safety-plane",
        "keep-out",
    ] {
        assert!(checks.contains(&rule), "{rule} in {checks:?}");
    }
    assert_eq!(q_of(&cell.truth()), q0, "a dry run moves nothing");
    // Without the blocks, the same target is approached directly.
    let plain = Cell::start(1.0);
    let plan = json(&plain.hpctl(&json_args));
    assert_eq!(plan["approach"], "direct", "{plan}");
    drop(plain);
    // The reach itself arrives on the face.
    let out = cell.hpctl(&["reach", &b1[0], &b1[1], &b1[2], "--blind", "--json"]);
    let code = out.status.code();
    assert!(code == Some(0) || code == Some(1), "{}", stderr(&out));
    let end = tip_of(&cell.truth());
    assert!(util_dist(&end, &B1) < 6.0, "true tip {end:?}");
}

fn util_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// A box in the air where the tip passes halfway along a move: both ends are clear, the
/// path is not, and the gate says so before the arm moves.
#[test]
fn a_move_whose_path_crosses_a_keep_out_box_is_refused_though_its_ends_are_clear() {
    let start = World::default_world().start.q_deg;
    let mut end = start;
    end[0] += 8.0;
    let mut mid = start;
    mid[0] += 4.0;
    let p = Arm::default().tip_position(&joints_from_deg(&mid)) * 1e3;
    let config = format!(
        "[limits]\nkeep_out = [{{ name = \"post\", center_mm = [{}, {}, {}], size_mm = [16.0, 16.0, 16.0] }}]\n",
        p.x, p.y, p.z
    );
    let cell = Cell::start_with_hpd_config(1.0, &config);
    let q0 = q_of(&cell.truth());
    let end_s: Vec<String> = end.iter().map(|v| v.to_string()).collect();
    let mut args = vec!["move-joints"];
    args.extend(end_s.iter().map(String::as_str));
    let out = cell.hpctl(&args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("rule keep-out"), "{err}");
    assert!(err.contains("'post'"), "{err}");
    assert!(err.contains("the leg to"), "{err}");
    assert_eq!(q_of(&cell.truth()), q0, "nothing moved");
    // Half the move, short of the box, is allowed.
    let mut short = start;
    short[0] -= 4.0;
    let short_s: Vec<String> = short.iter().map(|v| v.to_string()).collect();
    let mut args = vec!["move-joints"];
    args.extend(short_s.iter().map(String::as_str));
    let out = cell.hpctl(&args);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
}
