//! `hpctl rtde watch` (stream RTDE outputs as JSON lines, then a summary) and
//! `hpctl rtde send-script` (send a URScript file on the primary interface and report what
//! the controller said). Glue only: the protocols live in hp-rtde.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use hp_rtde::client::{LinkState, PrimaryClient, RtdeClient, RtdeConfig, WaitFor};
use hp_rtde::primary::PRIMARY_PORT;
use hp_rtde::rtde::{field_type, Value, RTDE_PORT};
use hp_rtde::script::ScriptText;
use serde_json::{json, Map};

/// `hpctl rtde …`
#[derive(Debug, Subcommand)]
pub enum RtdeCommand {
    /// Stream RTDE output fields: one JSON object a line, then a summary line
    /// {"received","expected","skipped","p99_interval_ms"}. Values in RTDE's own units:
    /// rad, m, s (not the degrees and millimetres of the rest of hpctl).
    Watch(WatchArgs),
    /// Send a URScript program file on the primary interface and wait until it ended (or
    /// started, or failed with line and column).
    SendScript(SendScriptArgs),
}

/// Arguments of `hpctl rtde watch`.
#[derive(Debug, Args)]
pub struct WatchArgs {
    /// Controller host name or address.
    #[arg(long)]
    host: String,
    /// RTDE port.
    #[arg(long, default_value_t = RTDE_PORT)]
    port: u16,
    /// Output fields, comma-separated (e.g. timestamp,actual_q,robot_mode).
    #[arg(long, value_delimiter = ',', required = true)]
    fields: Vec<String>,
    /// Output frequency in Hz (default: the controller's maximum, 125 CB3 / 500 e-Series).
    #[arg(long)]
    frequency: Option<f64>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// JSON lines (the default output is also JSON; this flag is accepted for scripts).
    #[arg(long)]
    json: bool,
}

/// When `send-script` returns.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum WaitArg {
    /// When the controller reports the program started.
    Started,
    /// When the controller reports the program stopped.
    Ended,
}

/// Arguments of `hpctl rtde send-script`.
#[derive(Debug, Args)]
pub struct SendScriptArgs {
    /// Controller host name or address.
    #[arg(long)]
    host: String,
    /// Primary interface port (30001 reports errors; 30002 does not).
    #[arg(long, default_value_t = PRIMARY_PORT)]
    port: u16,
    /// Seconds to wait for the controller's answer.
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
    /// Return when the program started or when it ended.
    #[arg(long, value_enum, default_value = "ended")]
    wait: WaitArg,
    /// The URScript program: `def name():` in column 0, indented body, `end`.
    file: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `hpctl rtde …`.
pub fn run(cmd: RtdeCommand) -> Result<ExitCode> {
    match cmd {
        RtdeCommand::Watch(a) => {
            let cfg = watch_config(&a)?;
            runtime()?.block_on(watch(cfg, a.duration))
        }
        RtdeCommand::SendScript(a) => {
            let timeout = seconds("--timeout", a.timeout)?;
            let text = std::fs::read_to_string(&a.file)
                .with_context(|| format!("cannot read {}", a.file.display()))?;
            let script =
                ScriptText::parse(&text).with_context(|| format!("{}", a.file.display()))?;
            runtime()?.block_on(send_script(&a, script, timeout))
        }
    }
}

pub(crate) fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

pub(crate) fn seconds(flag: &str, s: f64) -> Result<Duration> {
    if !s.is_finite() || s <= 0.0 || s > 1e6 {
        bail!("{flag} {s} is invalid: give a number of seconds > 0");
    }
    Ok(Duration::from_secs_f64(s))
}

/// Validates everything before any socket is opened.
fn watch_config(a: &WatchArgs) -> Result<RtdeConfig> {
    let unknown: Vec<&str> = a
        .fields
        .iter()
        .map(|f| f.trim())
        .filter(|f| field_type(f).is_none())
        .collect();
    if !unknown.is_empty() {
        bail!(
            "unknown RTDE field(s) {} (names are case-sensitive, e.g. actual_TCP_pose)",
            unknown.join(", ")
        );
    }
    if let Some(f) = a.frequency {
        if !f.is_finite() || f <= 0.0 {
            bail!("--frequency {f} is invalid: give Hz > 0 (at most 125 on CB3, 500 on e-Series)");
        }
    }
    if let Some(d) = a.duration {
        seconds("--duration", d)?;
    }
    let fields: Vec<&str> = a.fields.iter().map(|f| f.trim()).collect();
    let mut cfg = RtdeConfig::new(&a.host, &fields);
    cfg.port = a.port;
    cfg.frequency = a.frequency;
    Ok(cfg)
}

fn to_json(v: &Value) -> serde_json::Value {
    let f = |x: f64| {
        serde_json::Number::from_f64(x)
            .map(serde_json::Value::Number)
            .unwrap_or(serde_json::Value::Null)
    };
    match *v {
        Value::Bool(b) => json!(b),
        Value::Uint8(x) => json!(x),
        Value::Uint32(x) => json!(x),
        Value::Uint64(x) => json!(x),
        Value::Int32(x) => json!(x),
        Value::Double(x) => f(x),
        Value::Vector3d(a) => a.iter().map(|x| f(*x)).collect(),
        Value::Vector6d(a) => a.iter().map(|x| f(*x)).collect(),
        Value::Vector6Int32(a) => json!(a),
        Value::Vector6Uint32(a) => json!(a),
    }
}

/// The 99th percentile of the intervals (ms), nearest-rank.
fn p99_ms(intervals: &mut [f64]) -> Option<f64> {
    if intervals.is_empty() {
        return None;
    }
    intervals.sort_by(f64::total_cmp);
    let rank = ((0.99 * intervals.len() as f64).ceil() as usize).clamp(1, intervals.len());
    Some(intervals[rank - 1])
}

async fn watch(cfg: RtdeConfig, duration: Option<f64>) -> Result<ExitCode> {
    let mut client = RtdeClient::connect(cfg).await?;
    let info = client.info();
    if !info.outputs.dropped.is_empty() {
        eprintln!(
            "hpctl: controller lacks {}",
            info.outputs.dropped.join(", ")
        );
    }
    let names: Vec<String> = info.outputs.recipe.names().map(str::to_string).collect();
    let hz = info.outputs.frequency;
    eprintln!(
        "hpctl: RTDE's own fields and units: joint angles and rotations in rad, positions in m, \
         speeds per s (the UR RTDE guide lists each field)"
    );
    let t0 = Instant::now();
    let end = duration.map(|d| t0 + Duration::from_secs_f64(d));
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let (mut received, mut first_seq, mut last_seq) = (0u64, None, 0u64);
    let mut last_at: Option<Instant> = None;
    let mut intervals = Vec::new();
    let mut last_flush = Instant::now();
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut stop_error = None;
    loop {
        let sleep_until = end.map(tokio::time::Instant::from_std);
        let sample = tokio::select! {
            _ = &mut ctrl_c => break,
            _ = async { match sleep_until { Some(t) => tokio::time::sleep_until(t).await, None => std::future::pending().await } } => break,
            s = client.recv() => s,
        };
        let s = match sample {
            Ok(s) => s,
            Err(e) => {
                // The client re-runs the whole handshake after a drop; keep watching.
                if matches!(
                    *client.link_state().borrow(),
                    LinkState::Reconnecting { .. }
                ) {
                    eprintln!("hpctl: reconnecting: {e}");
                    continue;
                }
                stop_error = Some(e);
                break;
            }
        };
        first_seq.get_or_insert(s.seq);
        last_seq = s.seq;
        received += 1;
        if let Some(prev) = last_at {
            intervals.push(s.received_at.duration_since(prev).as_secs_f64() * 1e3);
        }
        last_at = Some(s.received_at);
        let mut obj = Map::new();
        obj.insert("seq".into(), json!(s.seq));
        for (n, v) in names.iter().zip(&s.values) {
            obj.insert(n.clone(), to_json(v));
        }
        if writeln!(out, "{}", serde_json::Value::Object(obj)).is_err() {
            return Ok(ExitCode::SUCCESS); // reader went away (e.g. `| head`)
        }
        if last_flush.elapsed() > Duration::from_millis(100) {
            if out.flush().is_err() {
                return Ok(ExitCode::SUCCESS);
            }
            last_flush = Instant::now();
        }
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let seen = first_seq.map(|f| last_seq - f + 1).unwrap_or(0);
    let summary = json!({
        "received": received,
        "expected": (elapsed * hz).round() as u64,
        "skipped": seen.saturating_sub(received),
        "p99_interval_ms": p99_ms(&mut intervals),
        "frequency_hz": hz,
        "duration_s": elapsed,
        "controller": info.controller.to_string(),
    });
    let _ = writeln!(out, "{summary}");
    let _ = out.flush();
    match stop_error {
        Some(e) => Err(e.into()),
        None => Ok(ExitCode::SUCCESS),
    }
}

async fn send_script(
    a: &SendScriptArgs,
    script: ScriptText,
    timeout: Duration,
) -> Result<ExitCode> {
    let mut c = PrimaryClient::connect(&a.host, a.port, timeout).await?;
    let controller = c.version().map(|v| v.to_string()).unwrap_or_default();
    let until = match a.wait {
        WaitArg::Started => WaitFor::Started,
        WaitArg::Ended => WaitFor::Ended,
    };
    match c.run_program(&script, until, timeout).await {
        Ok(r) => {
            if a.json {
                println!(
                    "{}",
                    json!({
                        "program": r.name,
                        "controller": controller,
                        "started": r.started,
                        "ended": r.ended,
                        "texts": r.texts,
                        "elapsed_s": r.elapsed.as_secs_f64(),
                    })
                );
            } else {
                let what = if r.ended { "ended" } else { "started" };
                println!(
                    "program {} {what} on {controller} after {:.3} s",
                    r.name,
                    r.elapsed.as_secs_f64()
                );
                for t in &r.texts {
                    println!("  {t}");
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e)
            if matches!(
                e.kind(),
                hp_rtde::Error::RuntimeException { .. } | hp_rtde::Error::ControllerError { .. }
            ) =>
        {
            eprintln!("hpctl: {e}");
            Ok(ExitCode::from(1))
        }
        Err(e) => Err(e.into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn p99_is_nearest_rank() {
        let mut v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(p99_ms(&mut v), Some(99.0));
        assert_eq!(p99_ms(&mut []), None);
        assert_eq!(p99_ms(&mut [2.0]), Some(2.0));
    }
}
