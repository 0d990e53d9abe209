//! The reach journal as it is written by a real hpd and read by `hpctl journal`: ids unique
//! across restarts of hpd, the fields of every line, a damaged file still read.

#[allow(dead_code)] // each test binary uses part of the cell's helpers
mod util;

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;
use util::{bin, json, Cell};

/// Block b1 of the mock's default world (its true position, mm).
const B1: [f64; 3] = [188.3, -347.2, 177.1];
/// Another target in reach (the README's example).
const ELSEWHERE: [f64; 3] = [250.0, -410.0, 160.0];

/// A blind reach to `target`: hpctl's JSON result.
fn blind_reach(cell: &Cell, target: [f64; 3]) -> Value {
    let t: Vec<String> = target.iter().map(f64::to_string).collect();
    let out = cell.hpctl(&["reach", &t[0], &t[1], &t[2], "--blind", "--json"]);
    let r = json(&out);
    assert!(matches!(out.status.code(), Some(0 | 1)), "{r}");
    r
}

/// `hpctl journal ARGS` (no socket: it reads the file).
fn journal(args: &[&str]) -> Output {
    Command::new(bin("hpctl"))
        .arg("journal")
        .args(args)
        .output()
        .expect("run hpctl journal")
}

fn path_arg(p: &Path) -> &str {
    p.to_str().expect("UTF-8 temp path")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A number list of `n` entries.
fn numbers(v: &Value, n: usize) -> Vec<f64> {
    let a = util::numbers(v);
    assert_eq!(a.len(), n, "{v}");
    a
}

/// An RFC 3339 UTC time with milliseconds: `2026-12-18T13:45:00.123Z`.
fn is_utc_ms(v: &Value) -> bool {
    let Some(s) = v.as_str() else { return false };
    let b = s.as_bytes();
    b.len() == 24
        && s.ends_with('Z')
        && (b[4], b[7], b[10], b[13], b[16], b[19]) == (b'-', b'-', b'T', b':', b':', b'.')
        && s.bytes()
            .enumerate()
            .all(|(i, c)| [4, 7, 10, 13, 16, 19, 23].contains(&i) || c.is_ascii_digit())
}

#[test]
fn reach_ids_differ_across_two_hpd_starts_and_hpctl_journal_reads_both() {
    let mut cell = Cell::start(1.0);
    let first = blind_reach(&cell, B1);
    let status = cell.terminate_hpd();
    assert!(status.success(), "{status:?}");
    // The same journal file, a new hpd.
    cell.restart_hpd_blind(1.0);
    let second = blind_reach(&cell, ELSEWHERE);
    let (a, b) = (
        first["reach_id"]
            .as_str()
            .expect("an id string")
            .to_string(),
        second["reach_id"]
            .as_str()
            .expect("an id string")
            .to_string(),
    );
    assert_ne!(a, b);
    // Time-ordered: the later reach sorts after the earlier one.
    assert!(b > a, "{a} then {b}");

    // Both reaches, whole, from the file.
    let file = path_arg(&cell.journal).to_string();
    let out = journal(&["--file", &file, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v = json(&out);
    let reaches = v["reaches"].as_array().expect("reaches");
    let ids: Vec<&str> = reaches
        .iter()
        .map(|r| r["reach_id"].as_str().expect("id"))
        .collect();
    assert_eq!(ids, [a.as_str(), b.as_str()], "{v}");
    for ((r, result), target) in reaches.iter().zip([&first, &second]).zip([B1, ELSEWHERE]) {
        assert_eq!(r["start"]["target_mm"], serde_json::json!(target), "{r}");
        assert_eq!(r["end"]["ok"], result["ok"], "{r}");
        assert_eq!(
            r["iterations"].as_array().map(Vec::len),
            result["per_iteration"].as_array().map(Vec::len),
            "{r}"
        );
    }
    assert_eq!(v["bad_lines"], serde_json::json!([]));

    // The path from hpd's configuration, as a table.
    let config = cell.dir.path().join("hpctl-hpd.toml");
    std::fs::write(&config, format!("[journal]\npath = {:?}\n", file)).expect("write config");
    let out = journal(&["--config", path_arg(&config)]);
    let table = text(&out.stdout);
    eprintln!("{table}");
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(table.starts_with("REACH"), "{table}");
    let rows: Vec<&str> = table.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "{table}");
    assert!(
        rows[0].starts_with(&a) && rows[1].starts_with(&b),
        "{table}"
    );
    assert!(
        rows.iter()
            .all(|r| r.contains("blind") && r.contains("predicted")),
        "{table}"
    );

    // One reach, iteration by iteration, by its short name.
    let short = &a[a.len() - 4..];
    let out = journal(&["--file", &file, "--reach", short]);
    let detail = text(&out.stdout);
    eprintln!("{detail}");
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(detail.starts_with(&format!("reach {a}\n")), "{detail}");
    let header = detail
        .lines()
        .find(|l| l.trim_start().starts_with("IT"))
        .unwrap_or_else(|| panic!("an iteration table: {detail}"));
    assert!(header.contains("RESIDUAL (mm)"), "{detail}");
    assert!(detail.contains("predicted"), "{detail}");
    assert!(
        !detail.contains("measured"),
        "a blind reach is never measured: {detail}"
    );
    let out = journal(&["--file", &file, "--reach", &b, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(json(&out)["reach"]["reach_id"], b.as_str());

    // A reach that is not there: exit 2 and the way to look.
    let out = journal(&["--file", &file, "--reach", "zzzz"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("hpctl journal"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn a_real_reachs_lines_carry_joints_vectors_and_times_and_a_damaged_journal_is_still_read() {
    // At 0.1° the fine loop steps: lines with a next command and a prediction.
    let cell = Cell::start(0.1);
    let q0 = util::q_of(&cell.truth());
    let r = blind_reach(&cell, B1);
    let truth = cell.truth();
    let raw = std::fs::read_to_string(&cell.journal).expect("journal");
    let lines: Vec<Value> = raw
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    assert!(lines.iter().all(|l| is_utc_ms(&l["time"])), "{raw}");
    assert!(
        lines.iter().all(|l| l["reach_id"] == r["reach_id"]),
        "{raw}"
    );
    // Blind: predicted, never measured.
    assert!(!raw.contains("measured"), "{raw}");

    let start = &lines[0];
    assert_eq!(start["type"], "reach");
    let q_start = numbers(&start["q_start_deg"], 6);
    assert!(
        q_start.iter().zip(&q0).all(|(a, b)| (a - b).abs() < 1e-3),
        "{q_start:?} {q0:?}"
    );
    numbers(&start["tip_model_mm"], 3);

    let iterations: Vec<&Value> = lines.iter().filter(|l| l["type"] == "iteration").collect();
    assert!(!iterations.is_empty(), "{raw}");
    for it in &iterations {
        assert_eq!(it["residual"], "predicted", "{it}");
        let commanded = numbers(&it["q_commanded_deg"], 6);
        let read = numbers(&it["q_read_deg"], 6);
        // Read back within the arrival tolerance of the command.
        assert!(
            commanded
                .iter()
                .zip(&read)
                .all(|(c, q)| (c - q).abs() < 0.05),
            "{it}"
        );
        let dp = numbers(&it["dp_mm"], 3);
        let norm = dp.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(
            (norm - it["residual_mm"].as_f64().expect("residual")).abs() < 1e-6,
            "{it}"
        );
    }
    let mut steps = 0;
    for pair in iterations.windows(2) {
        let (it, after) = (pair[0], pair[1]);
        if it["q_next_deg"].is_null() {
            continue;
        }
        steps += 1;
        // The next line's arm is where this one's step commanded it.
        assert_eq!(after["q_commanded_deg"], it["q_next_deg"], "{it}\n{after}");
        // Blind, the model that predicts Δp after the step computes it there: they agree
        // but for the read-back's hair off the grid.
        let predicted = numbers(&it["predicted_dp_mm"], 3);
        let found = numbers(&after["dp_mm"], 3);
        let diff = (0..3)
            .map(|j| (predicted[j] - found[j]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(diff < 0.1, "predicted {predicted:?}, then {found:?}");
    }
    assert!(steps >= 1, "the fine loop made a step: {raw}");

    let end = lines.last().expect("a line");
    assert_eq!(end["type"], "reach_end");
    assert_eq!(end["residual"], "predicted");
    // The final joints are where the mock's arm is; the tip is the model's, off the true
    // one by the calibration error (millimetres, not centimetres).
    let q_end = numbers(&end["q_end_deg"], 6);
    let q_true = util::q_of(&truth);
    assert!(
        q_end.iter().zip(&q_true).all(|(a, b)| (a - b).abs() < 0.01),
        "{q_end:?} {q_true:?}"
    );
    let tip = numbers(&end["tip_model_mm"], 3);
    let tip_true = numbers(&truth["tip_mm"], 3);
    let off = tip
        .iter()
        .zip(&tip_true)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(off < 10.0, "model tip {tip:?}, true {tip_true:?}");

    // The same journal with a garbled line inside and its last line cut short (a crash
    // during the write): the bad lines are named by number, the rest is shown.
    let mut damaged: Vec<String> = raw.lines().map(str::to_string).collect();
    damaged.insert(2, "{\"type\":\"iteration\",\"reach_id\":".into());
    let last = damaged.pop().expect("a line");
    let mut bytes = damaged.join("\n").into_bytes();
    bytes.push(b'\n');
    bytes.extend_from_slice(&last.as_bytes()[..last.len() / 2]);
    let file = cell.dir.path().join("damaged.jsonl");
    std::fs::write(&file, bytes).expect("write");
    let n = damaged.len() + 1;
    let out = journal(&[
        "--file",
        path_arg(&file),
        "--reach",
        r["reach_id"].as_str().unwrap(),
    ]);
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    eprintln!("{stderr}{stdout}");
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("line 3: not a journal record"), "{stderr}");
    assert!(stderr.contains(&format!("line {n}: cut short")), "{stderr}");
    assert!(stdout.contains("no reach_end line"), "{stdout}");
    let shown = stdout
        .lines()
        .skip_while(|l| !l.trim_start().starts_with("IT"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .count();
    assert_eq!(shown, iterations.len(), "{stdout}");
    let out = journal(&["--file", path_arg(&file), "--json"]);
    let v = json(&out);
    let bad: Vec<u64> = v["bad_lines"]
        .as_array()
        .expect("bad_lines")
        .iter()
        .map(|b| b["line"].as_u64().expect("a number"))
        .collect();
    assert_eq!(bad, [3, n as u64], "{v}");
    assert_eq!(v["reaches"].as_array().map(Vec::len), Some(1), "{v}");
}
