//! `hpctl reach | status | stop | home | move-joints | recover`: clients of hpd's control
//! socket.
//!
//! Numbers are checked here first (finite, right count), then hpd checks them again and
//! runs the safety gate. Closing hpctl during a motion (Ctrl-C) closes the connection,
//! and hpd stops the arm.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Args;
use hp_daemon::client::{ClientError, Connection};
use hp_daemon::protocol::{Controller, PlanReport, Reply, Request};
use hp_daemon::robot::Mode;

/// Where hpctl finds hpd.
#[derive(Debug, Clone, Args)]
pub struct SocketArgs {
    /// hpd's control socket.
    #[arg(long, env = "HPREACH_SOCKET", default_value = hp_daemon::DEFAULT_SOCKET)]
    pub socket: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `hpctl reach X Y Z` or `hpctl reach NAME`.
#[derive(Debug, Clone, Args)]
pub struct ReachArgs {
    /// Target x in the robot base frame (mm), or the NAME of a target taught with
    /// `hpctl target add` (then no Y and Z).
    // Hyphen values: `-inf` or `-1e3` reach the finite check with a clear error, not clap's
    // "unexpected argument '-i'".
    #[arg(allow_hyphen_values = true, value_name = "X_MM|NAME")]
    pub x_or_name: String,
    /// Target y (mm).
    #[arg(allow_hyphen_values = true, requires = "z_mm")]
    pub y_mm: Option<f64>,
    /// Target z (mm).
    #[arg(allow_hyphen_values = true)]
    pub z_mm: Option<f64>,
    /// Joint resolution (degrees); default: hpd's configured one.
    #[arg(long)]
    pub resolution: Option<f64>,
    /// Success threshold (mm); default: the minimum displacement of the resolution.
    #[arg(long)]
    pub threshold_mm: Option<f64>,
    /// Blind mode: close the loop with the model kinematics, not the camera.
    #[arg(long)]
    pub blind: bool,
    /// Fine-loop iteration budget; default: hpd's configured one.
    #[arg(long)]
    pub max_iterations: Option<u32>,
    /// Where the fine loop's steps come from: `learned` (hp-learner) or `pbvs`
    /// (position-based visual servoing with the model Jacobian, the classical peer).
    #[arg(long)]
    pub controller: Option<Controller>,
    /// Plan only: print the coarse path (joints and tip at every waypoint) and the gate's
    /// checks it passes; nothing moves.
    #[arg(long)]
    pub dry_run: bool,
    /// Record the reach in an MCAP file for Foxglove (in hpd's `record.dir`, named by the
    /// reach id; the reply names it). A reach that fails leaves its file too.
    #[arg(long)]
    pub record: bool,
    #[command(flatten)]
    pub socket: SocketArgs,
}

/// `hpctl home`.
#[derive(Debug, Clone, Args)]
pub struct HomeArgs {
    /// Start from outside the working ranges (after a raw script or the pendant moved the
    /// arm there): slowly, in steps of at most 5°, each through the safety gate with the
    /// working ranges widened only to where the arm is, so no step goes further out.
    #[arg(long)]
    pub from_outside: bool,
    #[command(flatten)]
    pub socket: SocketArgs,
}

/// `hpctl recover`.
#[derive(Debug, Clone, Args)]
pub struct RecoverArgs {
    /// Unlock a protective stop through the dashboard (inspect its cause first).
    #[arg(long)]
    pub unlock: bool,
    /// Power the arm on and release its brakes through the dashboard when it is off (after
    /// an emergency stop was released); the arm may jolt slightly as the brakes release.
    #[arg(long)]
    pub power_on: bool,
    #[command(flatten)]
    pub socket: SocketArgs,
}

/// `hpctl move-joints Q1..Q6`.
#[derive(Debug, Clone, Args)]
pub struct MoveJointsArgs {
    /// Six joint targets (degrees), base first.
    #[arg(num_args = 6, allow_negative_numbers = true, required = true)]
    pub q_deg: Vec<f64>,
    #[command(flatten)]
    pub socket: SocketArgs,
}

fn finite(what: &str, values: &[f64]) -> Result<()> {
    if let Some(v) = values.iter().find(|v| !v.is_finite()) {
        bail!("{what} must be finite numbers, got {v}");
    }
    Ok(())
}

/// An error reply: one line on stderr (and the object on stdout with --json); exit 2 when
/// nothing moved because of it, 1 otherwise.
pub(crate) fn report_error(code: &str, message: &str, refused: bool, json: bool) -> ExitCode {
    report_error_recorded(code, message, refused, json, None)
}

/// [`report_error`] of a reach that was recorded: the JSON names the recording too.
fn report_error_recorded(
    code: &str,
    message: &str,
    refused: bool,
    json: bool,
    recording: Option<&str>,
) -> ExitCode {
    if json {
        let mut v =
            serde_json::json!({"ok": false, "code": code, "error": message, "refused": refused});
        if let Some(r) = recording {
            v["recording"] = r.into();
        }
        println!("{v}");
    }
    eprintln!("hpctl: {message}");
    ExitCode::from(if refused {
        hp_daemon::cli::EXIT_REFUSED
    } else {
        1
    })
}

/// The connection to hpd broke while it ran a motion: the arm may have moved (hpd stops it
/// when a client goes away, but a hpd that died cannot), so this is exit 1, not a refusal.
fn lost_during_motion(err: ClientError, json: bool) -> ExitCode {
    report_error(
        "connection_lost",
        &format!(
            "{err} during a motion: the arm may have moved; look before the next command \
             (`hpctl status`, and `systemctl status hpd` if hpd is gone)"
        ),
        false,
        json,
    )
}

/// `hpctl reach`.
pub fn reach(args: ReachArgs) -> Result<ExitCode> {
    // X Y Z, or one NAME: a name starts with a letter, so "-inf" and "1e3" are numbers.
    let (target_mm, target) = match (args.x_or_name.parse::<f64>(), args.y_mm, args.z_mm) {
        (Ok(x), Some(y), Some(z)) => {
            finite("the target", &[x, y, z])?;
            (vec![x, y, z], None)
        }
        (Err(_), None, None) => {
            hp_daemon::targets::check_name(&args.x_or_name)?;
            (Vec::new(), Some(args.x_or_name.clone()))
        }
        (Ok(_), None, None) => bail!(
            "reach takes X Y Z (mm) or the NAME of a target; {} alone is a number, not a name",
            args.x_or_name
        ),
        (Err(_), _, _) if args.y_mm.is_some() => bail!(
            "reach takes X Y Z (mm) or one NAME; {:?} is not a number",
            args.x_or_name
        ),
        _ => bail!("reach takes X Y Z (mm), all three, or one NAME"),
    };
    if let Some(r) = args.resolution {
        finite("--resolution", &[r])?;
    }
    if let Some(t) = args.threshold_mm {
        finite("--threshold-mm", &[t])?;
    }
    let mut c = Connection::open(&args.socket.socket)?;
    // A refused connection (too many open) may be closed before the request is sent; the
    // reason is still there to read.
    let unsent = c
        .send(&Request::Reach {
            target_mm,
            target,
            resolution_deg: args.resolution,
            threshold_mm: args.threshold_mm,
            blind: args.blind.then_some(true),
            max_iterations: args.max_iterations,
            controller: args.controller,
            dry_run: args.dry_run.then_some(true),
            keep_out: None,
            record: args.record.then_some(true),
        })
        .err();
    let json = args.socket.json;
    let live = !json && std::io::stderr().is_terminal();
    loop {
        let reply = match c.next_reply() {
            Ok(r) => r,
            Err(e) => match unsent {
                Some(unsent) => return Err(unsent.into()),
                None => return Ok(lost_during_motion(e, json)),
            },
        };
        match reply {
            Reply::Progress(p) => {
                if !json {
                    let sigma = p
                        .measured_sigma_mm
                        .map(|s| format!(" ± {s:.4}"))
                        .unwrap_or_default();
                    // Blind, the residual is the model's prediction: say so.
                    let what = match p.source.as_deref() {
                        Some("model") => "predicted residual (model, not measured)",
                        Some("camera+model") => "residual carried over the move by the model",
                        _ => "measured residual",
                    };
                    let line = format!(
                        "iteration {:>3}: {what} {:.4}{sigma} mm",
                        p.iteration, p.measured_residual_mm
                    );
                    if live {
                        eprint!("\r{line}   ");
                    } else {
                        eprintln!("{line}");
                    }
                }
            }
            Reply::Reach(r) => {
                if live {
                    eprintln!();
                }
                if json {
                    println!("{}", serde_json::to_string(&r).context("encode result")?);
                } else {
                    let what = match r.mode {
                        Mode::Blind => "predicted residual (blind: the model's, not measured)",
                        Mode::Stereo => "measured residual",
                    };
                    let verdict = match (&r.not_confirmed, r.ok) {
                        (_, true) => "reached",
                        (Some(_), false) => "NOT confirmed",
                        (None, false) => "NOT reached",
                    };
                    println!(
                        "{verdict} after {} iterations: {what} {:.4} mm (threshold {:.4} mm, {} mode) in {:.2} s",
                        r.iterations,
                        r.measured_residual_mm,
                        r.threshold_mm,
                        r.mode,
                        r.elapsed_s
                    );
                    if let Some(why) = &r.not_confirmed {
                        println!(
                            "not confirmed: {why}; the tip may be farther off than measured: \
                             look at it, or reach again (`hpctl reach`) from a new start"
                        );
                    }
                    println!(
                        "reach {}: `hpctl journal --reach {}` shows it iteration by iteration",
                        r.reach_id, r.reach_id
                    );
                    if let Some(path) = &r.recording {
                        println!("recording: {path} (open it in Foxglove)");
                    }
                }
                return Ok(ExitCode::from(if r.ok { 0 } else { 1 }));
            }
            Reply::Plan(p) => {
                if json {
                    println!("{}", serde_json::to_string(&p).context("encode plan")?);
                } else {
                    print!("{}", plan_table(&p));
                }
                return Ok(ExitCode::SUCCESS);
            }
            Reply::Error {
                code,
                message,
                refused,
                recording,
            } => {
                if live {
                    eprintln!();
                }
                if let Some(path) = &recording {
                    eprintln!("hpctl: the failed reach's recording: {path}");
                }
                return Ok(report_error_recorded(
                    &code,
                    &message,
                    refused,
                    json,
                    recording.as_deref(),
                ));
            }
            other => bail!("unexpected reply from hpd: {other:?}"),
        }
    }
}

/// A dry run's plan for people: one row per waypoint (joints in °, tip in mm, blend in
/// mm), then the checks passed and how close the path came to each limit.
fn plan_table(p: &PlanReport) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let t = p.target_mm;
    let face = p
        .face_of
        .as_ref()
        .map(|f| format!(", on the face of keep-out box '{f}'"))
        .unwrap_or_default();
    let _ = writeln!(
        out,
        "dry run: nothing moved. Coarse approach to ({:.1}, {:.1}, {:.1}) mm: {}{face}",
        t[0], t[1], t[2], p.approach
    );
    let _ = writeln!(
        out,
        "{:>4} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>7}",
        "#", "q1°", "q2°", "q3°", "q4°", "q5°", "q6°", "tip x mm", "tip y mm", "tip z mm", "blend"
    );
    for (k, w) in p.waypoints.iter().enumerate() {
        let label = if k == 0 {
            "now".to_string()
        } else {
            k.to_string()
        };
        let q = w.q_deg;
        let blend = if k == 0 || k + 1 == p.waypoints.len() {
            "—".to_string()
        } else if w.blend_mm > 0.0 {
            format!("{:.1}", w.blend_mm)
        } else {
            "stop".to_string()
        };
        let _ = writeln!(
            out,
            "{label:>4} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9.1} {:>9.1} {:>9.1} {blend:>7}",
            q[0], q[1], q[2], q[3], q[4], q[5], w.tip_mm[0], w.tip_mm[1], w.tip_mm[2]
        );
    }
    let _ = writeln!(out, "checks passed: {}", p.checks.join(", "));
    for c in &p.clearance {
        let _ = writeln!(
            out,
            "  {} '{}': closest {:.1} mm ({})",
            c.rule, c.limit, c.closest_mm, c.part
        );
    }
    if p.samples > 0 {
        let _ = writeln!(
            out,
            "  along the path: {} configurations checked, no point crosses a limit by more than {:.1} mm between them",
            p.samples, p.margin_mm
        );
    }
    out
}

/// Sends `req` to hpd and waits for its answer, progress skipped: the reply, or the exit
/// code of an error reply or of a connection lost during a motion, already reported.
fn exchange(socket: &SocketArgs, req: &Request) -> Result<Result<Reply, ExitCode>> {
    let moves = matches!(
        req,
        Request::Home
            | Request::MoveJoints { .. }
            | Request::RecoveryHome
            | Request::Recover { power_on: true, .. }
    );
    let mut c = Connection::open(&socket.socket)?;
    // A refused connection (too many open) may be closed before the request is sent; the
    // reason is still there to read.
    let unsent = c.send(req).err();
    loop {
        let reply = match c.next_reply() {
            Ok(r) => r,
            Err(e) => match unsent {
                Some(unsent) => return Err(unsent.into()),
                None if moves => return Ok(Err(lost_during_motion(e, socket.json))),
                None => return Err(e.into()),
            },
        };
        match reply {
            Reply::Progress(_) => continue,
            Reply::Error {
                code,
                message,
                refused,
                ..
            } => return Ok(Err(report_error(&code, &message, refused, socket.json))),
            other => return Ok(Ok(other)),
        }
    }
}

/// One request, its answer printed.
fn one_shot(socket: &SocketArgs, req: Request) -> Result<ExitCode> {
    let reply = match exchange(socket, &req)? {
        Ok(reply) => reply,
        Err(code) => return Ok(code),
    };
    match reply {
        Reply::Status(s) => {
            if socket.json {
                println!("{}", serde_json::to_string(&s).context("encode status")?);
            } else {
                println!("hpd {}: {}", s.version, s.activity);
                let age = s.state_age_s.unwrap_or(f64::NAN);
                let link = if s.robot_connected {
                    format!("connected (state {:.0} ms old)", age * 1e3)
                } else {
                    format!(
                        "STALE: the newest state is {age:.1} s old, hpd moves nothing until \
                         the RTDE stream delivers again (check the network and the controller)"
                    )
                };
                match s.q_deg {
                    Some(q) => println!(
                        "robot: {link}, q = [{}] deg, robot mode {}, safety mode {}",
                        joints_deg(&q),
                        s.robot_mode.map_or("unknown".into(), |v| format!(
                            "{} ({v})",
                            hp_rtde::RobotMode::from_value(v)
                        )),
                        s.safety_mode.map_or("unknown".into(), |v| format!(
                            "{} ({v})",
                            hp_rtde::SafetyMode::from_value(v)
                        ))
                    ),
                    None => println!("robot: not connected"),
                }
                print_pose(&s);
                let robot = s.robot_mode.map(hp_rtde::RobotMode::from_value);
                let safety = s.safety_mode.map(hp_rtde::SafetyMode::from_value);
                if let Some(m) = safety.filter(|m| *m != hp_rtde::SafetyMode::Normal) {
                    println!("STOPPED: {}; `hpctl recover` says what to do", m.describe());
                } else if let Some(m) = robot.filter(|m| *m != hp_rtde::RobotMode::Running) {
                    println!(
                        "NOT RUNNING: {}; `hpctl recover` says what to do",
                        m.describe()
                    );
                }
                println!("learner: {}", s.learner);
                println!(
                    "resolution {}°, default threshold {:.3} mm, {} mode by default, {} reaches",
                    s.resolution_deg,
                    s.threshold_mm,
                    if s.blind_default { "blind" } else { "stereo" },
                    s.reaches
                );
                if let Some(addr) = &s.record.live_addr {
                    println!(
                        "live view: ws://{addr} ({} viewers; Foxglove: Open connection)",
                        s.record.live_clients.unwrap_or(0)
                    );
                }
                if s.record.dropped + s.record.rtde_dropped > 0 {
                    println!(
                        "recorder: {} values and {} RTDE samples dropped since start (the \
                         writer fell behind: check the disk)",
                        s.record.dropped, s.record.rtde_dropped
                    );
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Reply::Done { what, q_deg } => Ok(print_done(&what, q_deg, socket.json)),
        Reply::Recovery(r) => {
            if socket.json {
                println!("{}", serde_json::to_string(&r).context("encode report")?);
            } else {
                println!("before: {}", r.before.words);
                for a in &r.actions {
                    println!("did: {a}");
                }
                println!("now: {}", r.after.words);
                if r.ready {
                    println!("ready: hpd moves the arm again");
                }
            }
            if let Some(t) = &r.to_do {
                eprintln!("hpctl: not ready: {t}");
            }
            Ok(ExitCode::from(if r.ready { 0 } else { 1 }))
        }
        Reply::RecoveryHome { steps, q_deg } => {
            if socket.json {
                println!(
                    "{}",
                    serde_json::json!({"ok": true, "done": "recovery_home", "steps": steps, "q_deg": q_deg})
                );
            } else {
                let inside = steps.iter().position(|s| s.inside_working_ranges);
                println!(
                    "home from outside the working ranges: {} gated steps{}, q = [{}] deg",
                    steps.len(),
                    inside.map_or(String::new(), |i| format!(
                        ", inside the working ranges from step {}",
                        i + 1
                    )),
                    joints_deg(&q_deg)
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        other => bail!("unexpected reply from hpd: {other:?}"),
    }
}

/// `hpctl recover`.
pub fn recover(args: RecoverArgs) -> Result<ExitCode> {
    one_shot(
        &args.socket,
        Request::Recover {
            unlock_protective_stop: args.unlock,
            power_on: args.power_on,
        },
    )
}

/// A `done` reply: what was done and where the arm is.
fn print_done(what: &str, q_deg: Option<[f64; 6]>, json: bool) -> ExitCode {
    if json {
        println!(
            "{}",
            serde_json::json!({"ok": true, "done": what, "q_deg": q_deg})
        );
    } else {
        match q_deg {
            Some(q) => println!("{what}: done, q = [{}] deg", joints_deg(&q)),
            None => println!("{what}: done"),
        }
    }
    ExitCode::SUCCESS
}

/// The tip, the flange and the modes in words, as hpd's model puts them (`status` and
/// `where`): mm and degrees, rounded to what they mean.
fn print_pose(s: &hp_daemon::protocol::StatusReport) {
    let v3 = |v: &[f64; 3], digits: usize| {
        v.iter()
            .map(|x| fixed(*x, digits))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if let Some(t) = &s.tip_mm {
        println!("tip: [{}] mm (base frame)", v3(t, 2));
    }
    if let (Some(f), Some(r)) = (&s.flange_mm, &s.flange_rotvec_deg) {
        println!(
            "flange: [{}] mm, rotation vector [{}] deg",
            v3(f, 2),
            v3(r, 3)
        );
    }
    if let Some(n) = &s.tip_in_flange_mm {
        println!("needle: tip at [{}] mm in the flange frame", v3(n, 2));
    }
}

/// `x` with `digits` decimals and no "-0.000" for a value that rounds to zero.
fn fixed(x: f64, digits: usize) -> String {
    let p = 10f64.powi(digits as i32);
    format!("{:.*}", digits, (x * p).round() / p + 0.0)
}

/// A joint list in degrees as every command prints it: 3 decimals, no "-0.000".
fn joints_deg(q: &[f64]) -> String {
    q.iter()
        .map(|v| fixed(*v, 3))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `hpctl where`: the joints, the tip and the flange, and the modes in words.
pub fn where_is(socket: SocketArgs) -> Result<ExitCode> {
    let s = match exchange(&socket, &Request::Status)? {
        Ok(Reply::Status(s)) => s,
        Ok(other) => bail!("unexpected reply from hpd: {other:?}"),
        Err(code) => return Ok(code),
    };
    let Some(q) = s.q_deg else {
        return Ok(report_error(
            "no_state",
            "hpd has no robot state yet: is the robot connected? (`hpctl status`)",
            true,
            socket.json,
        ));
    };
    let robot = s.robot_mode.map(hp_rtde::RobotMode::from_value);
    let safety = s.safety_mode.map(hp_rtde::SafetyMode::from_value);
    if socket.json {
        println!(
            "{}",
            serde_json::json!({
                "ok": true, "q_deg": q, "tip_mm": s.tip_mm, "flange_mm": s.flange_mm,
                "flange_rotvec_deg": s.flange_rotvec_deg, "tip_in_flange_mm": s.tip_in_flange_mm,
                "robot_mode": robot.map(|m| m.describe()),
                "safety_mode": safety.map(|m| m.describe()),
                "state_age_s": s.state_age_s, "stale": !s.robot_connected,
            })
        );
    } else {
        println!(
            "joints: [{}] deg{}",
            joints_deg(&q),
            if s.robot_connected { "" } else { " (STALE)" }
        );
        print_pose(&s);
        if let Some(m) = robot {
            println!("robot: {}", m.describe());
        }
        if let Some(m) = safety {
            println!("safety: {}", m.describe());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `hpctl status`.
pub fn status(socket: SocketArgs) -> Result<ExitCode> {
    one_shot(&socket, Request::Status)
}

/// `hpctl stop`: through hpd's stop socket, which no number of open control connections
/// can block.
pub fn stop(socket: SocketArgs) -> Result<ExitCode> {
    let reply = hp_daemon::client::stop(&socket.socket, std::time::Duration::from_secs(10))?;
    match reply {
        Reply::Error {
            code,
            message,
            refused,
            ..
        } => Ok(report_error(&code, &message, refused, socket.json)),
        Reply::Done { what, q_deg } => Ok(print_done(&what, q_deg, socket.json)),
        other => bail!("unexpected reply from hpd's stop socket: {other:?}"),
    }
}

/// `hpctl home` (`--from-outside`: the gated recovery home).
pub fn home(args: HomeArgs) -> Result<ExitCode> {
    let req = if args.from_outside {
        Request::RecoveryHome
    } else {
        Request::Home
    };
    one_shot(&args.socket, req)
}

/// `hpctl move-joints`.
pub fn move_joints(args: MoveJointsArgs) -> Result<ExitCode> {
    finite("joint targets", &args.q_deg)?;
    one_shot(&args.socket, Request::MoveJoints { q_deg: args.q_deg })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{BufRead, BufReader, Write};

    /// A hpd that takes the request, reports one iteration and dies.
    fn dying_hpd(dir: &std::path::Path) -> PathBuf {
        let path = dir.join("hpd.sock");
        let listener = std::os::unix::net::UnixListener::bind(&path).unwrap();
        std::thread::spawn(move || {
            let (s, _) = listener.accept().unwrap();
            let mut line = String::new();
            BufReader::new(&s).read_line(&mut line).unwrap();
            let mut w = &s;
            let progress = r#"{"event":"progress","iteration":0,"measured_residual_mm":4.0}"#;
            writeln!(w, "{progress}").unwrap();
        });
        path
    }

    fn code(c: ExitCode) -> String {
        format!("{c:?}")
    }

    #[test]
    fn printed_figures_are_rounded_to_what_they_mean() {
        assert_eq!(fixed(-2.54e-14, 3), "0.000");
        assert_eq!(fixed(1.000_000_000_000_001_3, 3), "1.000");
        assert_eq!(fixed(-412.4149, 2), "-412.41");
        assert_eq!(
            joints_deg(&[-0.0004, 90.0, -45.1236]),
            "0.000, 90.000, -45.124"
        );
    }

    #[test]
    fn a_hpd_that_dies_during_a_motion_is_exit_1_not_a_refusal() {
        let dir = tempfile::tempdir().unwrap();
        let socket = SocketArgs {
            socket: dying_hpd(dir.path()),
            json: true,
        };
        let args = ReachArgs {
            x_or_name: "250".into(),
            y_mm: Some(-410.0),
            z_mm: Some(160.0),
            resolution: None,
            threshold_mm: None,
            blind: false,
            max_iterations: None,
            controller: None,
            dry_run: false,
            record: false,
            socket,
        };
        assert_eq!(code(reach(args).unwrap()), code(ExitCode::from(1)));
    }

    #[test]
    fn a_hpd_that_dies_during_home_is_exit_1_and_during_status_an_error() {
        for (req, moves) in [(Request::Home, true), (Request::Status, false)] {
            let dir = tempfile::tempdir().unwrap();
            let socket = SocketArgs {
                socket: dying_hpd(dir.path()),
                json: true,
            };
            match one_shot(&socket, req) {
                Ok(c) => {
                    assert!(moves);
                    assert_eq!(code(c), code(ExitCode::from(1)));
                }
                Err(e) => {
                    assert!(!moves, "{e}");
                    assert!(e.to_string().contains("closed"), "{e}");
                }
            }
        }
    }
}
