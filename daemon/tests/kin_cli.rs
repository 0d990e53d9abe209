//! `hpctl kin` as a user runs it: the binary, its output and its exit codes.

use std::process::{Command, Output};

fn hpctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hpctl"))
        .args(args)
        .output()
        .expect("hpctl runs")
}

fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

fn assert_vec_mm(v: &serde_json::Value, expected: [f64; 3], tol: f64) {
    let got: Vec<f64> = v
        .as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    assert_eq!(got.len(), 3);
    for k in 0..3 {
        assert!(
            (got[k] - expected[k]).abs() < tol,
            "{got:?} vs {expected:?}"
        );
    }
}

#[test]
fn fk_json_zero_pose() {
    let v = json(&hpctl(&[
        "kin", "fk", "0", "0", "0", "0", "0", "0", "--json",
    ]));
    assert_vec_mm(&v["flange_mm"], [-456.90, -194.25, 66.55], 1e-6);
    assert_vec_mm(&v["tip_mm"], [-456.90, -279.05, 66.55], 1e-6);
}

#[test]
fn fk_json_known_pose_with_negative_angles() {
    let v = json(&hpctl(&[
        "kin", "fk", "-45", "-135", "-45", "-90", "90", "135", "--json",
    ]));
    assert_vec_mm(&v["tip_mm"], [253.524, -412.411, 157.487], 1e-3);
}

#[test]
fn fk_tool_and_model_change_the_tip() {
    let flange = json(&hpctl(&[
        "kin",
        "fk",
        "0",
        "0",
        "0",
        "0",
        "0",
        "0",
        "--tool-mm",
        "0",
        "--json",
    ]));
    assert_vec_mm(&flange["tip_mm"], [-456.90, -194.25, 66.55], 1e-6);
    let e = json(&hpctl(&[
        "kin", "fk", "0", "0", "0", "0", "0", "0", "--model", "ur3e", "--json",
    ]));
    assert_vec_mm(&e["flange_mm"], [-456.75, -223.15, 66.50], 1e-6);
}

#[test]
fn min_displacement_of_the_three_resolutions() {
    for (res, expected) in [("1", 2.909), ("0.1", 0.2909), ("0.01", 0.02909)] {
        let v = json(&hpctl(&[
            "kin",
            "min-displacement",
            "--resolution",
            res,
            "--json",
        ]));
        let d = v["min_displacement_mm"].as_f64().expect("number");
        assert!((d - expected).abs() < expected * 1e-3, "{res}: {d}");
    }
}

#[test]
fn table2_rows_grow_with_the_range() {
    let v = json(&hpctl(&["kin", "table2", "--samples", "5000", "--json"]));
    let rows = v["rows"].as_array().expect("rows");
    let ranges: Vec<f64> = rows
        .iter()
        .map(|r| r["range_deg"].as_f64().unwrap())
        .collect();
    assert_eq!(ranges, [1.0, 5.0, 10.0]);
    let d: Vec<f64> = rows
        .iter()
        .map(|r| r["max_relative_distance_mm"].as_f64().unwrap())
        .collect();
    assert!(
        d[0] > 10.0 && d[0] < d[1] && d[1] < d[2] && d[2] < 240.0,
        "{d:?}"
    );
}

#[test]
fn bad_input_is_refused_on_stderr_with_exit_2() {
    let cases: &[&[&str]] = &[
        &["kin", "fk", "0", "0", "0", "0", "0", "nan"],
        &["kin", "fk", "0", "0", "0", "0", "0", "inf"],
        &["kin", "fk", "0", "0", "0", "0", "0", "x"],
        &["kin", "fk", "0", "0", "0", "0", "0"],
        &["kin", "fk", "0", "0", "0", "0", "0", "0", "0"],
        &["kin", "fk", "0", "0", "0", "0", "0", "361"],
        &["kin", "fk", "0", "0", "0", "0", "0", "0", "--model", "ur5"],
        &[
            "kin",
            "fk",
            "0",
            "0",
            "0",
            "0",
            "0",
            "0",
            "--tool-mm",
            "nan",
        ],
        &["kin", "min-displacement", "--resolution", "0"],
        &["kin", "min-displacement", "--resolution", "-1"],
        &["kin", "min-displacement", "--resolution", "1e308"],
        &["kin", "table2", "--samples", "0"],
    ];
    for args in cases {
        let out = hpctl(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(out.stdout.is_empty(), "{args:?} printed to stdout");
        let stderr = String::from_utf8_lossy(&out.stderr);
        // hpctl's own checks are one line; clap's (a missing or malformed value) are its
        // whole message, ending in the way to the help.
        assert!(
            stderr.trim_end().lines().count() == 1 || stderr.contains("try '--help'"),
            "{args:?}: {stderr}"
        );
        assert!(stderr.starts_with("hpctl: "), "{args:?}: {stderr}");
    }
}

#[test]
fn a_failing_json_command_prints_a_json_object() {
    for (args, code) in [
        (
            &["status", "--json", "--socket", "/nonexistent/hpd.sock"][..],
            "refused",
        ),
        (&["status", "--json", "--bogus"][..], "usage"),
    ] {
        let out = hpctl(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout)
            .unwrap_or_else(|e| panic!("{args:?}: stdout is not JSON ({e})"));
        assert_eq!(v["ok"], false, "{args:?}");
        assert_eq!(v["code"], code, "{args:?}");
        assert!(
            v["error"].as_str().is_some_and(|e| !e.is_empty()),
            "{args:?}"
        );
    }
}

#[test]
fn help_exits_zero() {
    let out = hpctl(&["kin", "fk", "--help"]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("--tool-mm"));
}
