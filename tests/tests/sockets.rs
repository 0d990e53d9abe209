//! hpd against clients of its control socket that misbehave, on a real cell: a line with no
//! end, connections held until hpd refuses more, a socket path that is not a socket, a
//! resolution the cell does not run.

#[allow(dead_code)] // the helpers of other test binaries
mod util;

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::{json, Value};
use util::{bin, json, nominal_tip, q_of, wait_until, Cell};

/// hpd's resident memory (bytes), from /proc/PID/status.
fn vm_rss_bytes(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("proc status");
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmRSS in kB");
    kb * 1024
}

fn s(v: f64) -> String {
    v.to_string()
}

#[test]
fn a_line_without_an_end_leaves_hpd_memory_bounded_and_is_closed() {
    /// What the client tries to stream, and the most hpd's memory may grow meanwhile.
    const STREAM_BYTES: usize = 200 << 20;
    const BOUND_BYTES: u64 = 20 << 20;
    let cell = Cell::start(1.0);
    let pid = cell.hpd_pid();
    let before = vm_rss_bytes(pid);
    let stream = UnixStream::connect(&cell.socket).expect("connect");
    let mut writer = stream.try_clone().expect("clone");
    let streamer = std::thread::spawn(move || {
        let chunk = vec![b'x'; 1 << 20];
        let mut sent = 0usize;
        while sent < STREAM_BYTES {
            match writer.write(&chunk) {
                Ok(n) => sent += n,
                Err(e) => return (sent, Some(e)),
            }
        }
        (sent, None)
    });
    let mut line = String::new();
    BufReader::new(&stream)
        .read_line(&mut line)
        .expect("hpd answers");
    let (sent, err) = streamer.join().expect("streamer");
    let after = vm_rss_bytes(pid);
    eprintln!(
        "hpd VmRSS {:.1} MB before, {:.1} MB after {:.1} MB sent without a newline",
        before as f64 / 1e6,
        after as f64 / 1e6,
        sent as f64 / 1e6
    );
    let reply: Value = serde_json::from_str(&line).expect("JSON reply");
    assert_eq!(reply["code"], "bad_request", "{reply}");
    assert!(
        reply["message"]
            .as_str()
            .is_some_and(|m| m.contains("longer than 16384 bytes")),
        "{reply}"
    );
    assert!(
        err.is_some() && sent < STREAM_BYTES,
        "hpd closed the connection: {sent} bytes sent, {err:?}"
    );
    assert!(
        after.saturating_sub(before) < BOUND_BYTES,
        "hpd grew by {} bytes",
        after.saturating_sub(before)
    );
    // hpd serves on.
    assert!(cell.hpctl(&["status"]).status.success());
}

#[test]
fn stop_stops_a_running_reach_while_the_control_socket_refuses_more_connections() {
    // A slow arm, so that the reach is still moving when the stop comes.
    let cell = Cell::start_with_hpd_config(1.0, "speed_deg_s = 5\n");
    let start = q_of(&cell.truth());
    let target = nominal_tip(&[-20.0, -110.0, -70.0, -80.0, 100.0, 150.0]);
    let reach = cell.hpctl_spawn(&[
        "reach",
        &s(target[0]),
        &s(target[1]),
        &s(target[2]),
        "--blind",
        "--json",
    ]);
    wait_until(Duration::from_secs(30), "the arm moving", || {
        q_of(&cell.truth()) != start
    });
    // Connections, each served a status, until hpd refuses one.
    let mut held = Vec::new();
    let refusal = loop {
        assert!(held.len() < 1000, "hpd never refused a connection");
        let c = UnixStream::connect(&cell.socket).expect("connect");
        let mut r = BufReader::new(c);
        let _ = writeln!(r.get_mut(), "{}", json!({"cmd": "status"}));
        let mut line = String::new();
        r.read_line(&mut line).expect("a reply");
        let v: Value = serde_json::from_str(&line).expect("JSON reply");
        if v["event"] == "error" {
            break v;
        }
        assert_eq!(v["event"], "status", "{v}");
        held.push(r);
    };
    eprintln!("hpd refused connection {}: {refusal}", held.len() + 2);
    assert_eq!(refusal["code"], "busy", "{refusal}");
    let out = cell.hpctl(&["status"]);
    assert_eq!(out.status.code(), Some(2), "the control socket is full");
    assert!(String::from_utf8_lossy(&out.stderr).contains("connections"));
    // The stop socket is not.
    let out = cell.hpctl(&["stop", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = reach.wait_with_output().expect("the reach ends");
    let r: Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(r["code"], "stopped", "{r}");
    assert_eq!(out.status.code(), Some(1));
    // The mock's truth: the arm stands still, short of the reach.
    let a = q_of(&cell.truth());
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(q_of(&cell.truth()), a, "the arm keeps moving after stop");
    let tip = cell.truth()["tip_mm"].clone();
    let off: f64 = (0..3)
        .map(|i| (tip[i].as_f64().expect("tip") - target[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(off > 10.0, "stopped {off:.1} mm from the target, not at it");
    // Connections given back are served again.
    drop(held);
    wait_until(Duration::from_secs(10), "hpd serving again", || {
        cell.hpctl(&["status"]).status.success()
    });
}

#[test]
fn hpd_refuses_a_regular_file_at_its_socket_path_and_leaves_it_intact() {
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("hpd.sock");
    std::fs::write(&file, "someone's notes\n").expect("write");
    let config = dir.path().join("hpd.toml");
    std::fs::write(&config, "").expect("write config");
    let out = Command::new(bin("hpd"))
        .arg("--config")
        .arg(&config)
        .arg("--socket")
        .arg(&file)
        .arg("--journal")
        .arg(dir.path().join("journal.jsonl"))
        .args([
            "--ipc-prefix",
            &format!("sockets{}", std::process::id()),
            "--ipc-root",
        ])
        .arg(dir.path().join("iox"))
        .stdout(Stdio::null())
        .output()
        .expect("run hpd");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&file.display().to_string()) && stderr.contains("is a regular file"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read_to_string(&file).expect("the file is still there"),
        "someone's notes\n"
    );
}

#[test]
fn a_resolution_the_cell_does_not_run_is_refused_with_exit_2_naming_both() {
    let cell = Cell::start(1.0);
    let q0 = q_of(&cell.truth());
    let target = nominal_tip(&[-40.0, -120.0, -60.0, -85.0, 95.0, 130.0]);
    let out = cell.hpctl(&[
        "reach",
        &s(target[0]),
        &s(target[1]),
        &s(target[2]),
        "--resolution",
        "0.3",
        "--blind",
        "--json",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("resolution_deg 0.3 ") && stderr.contains("motion.resolution_deg 1"),
        "{stderr}"
    );
    assert_eq!(json(&out)["refused"], true);
    assert_eq!(q_of(&cell.truth()), q0, "nothing moved");
}
