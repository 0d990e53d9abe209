//! `mock-ur3 bench`: runs a mock as a child process, streams RTDE from it with the ur_rtde
//! receive recipe, and reports the mock's CPU use and the package interval statistics.
//!
//! Beside the stream it can run, for the whole measurement: ur_rtde's own
//! RTDEControlInterface with a servoJ loop at the controller rate (`--ur-rtde-python`, the
//! control script then runs in the mock), and hp-learner and hpd connected to the mock
//! (`--with-cell`). A bare SCHED_FIFO thread sleeping to the controller's deadlines runs
//! through the same window, so a loaded machine shows as the machine's lateness next to the
//! mock's jitter.

use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::process::Stdio;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hp_rtde::rtde::{
    self, ClientPackage, ControllerPackage, GetUrControlVersion, ProtocolVersion, Recipe,
    RequestProtocolVersion, SetupOutputs, Start,
};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

/// The ur_rtde RTDEReceiveInterface default recipe (5.11), the heaviest common client.
const RECIPE: &[&str] = &rtde::UR_RTDE_RECEIVE_RECIPE;

/// Arguments of `mock-ur3 bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Model of the mock under test.
    #[arg(long, default_value = "ur3e")]
    model: String,
    /// Streaming time (s).
    #[arg(long, default_value_t = 60.0)]
    duration: f64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// A Python interpreter with ur_rtde (e.g. .venv/bin/python): runs RTDEControlInterface
    /// and a servoJ loop at the controller rate against the mock for the whole measurement.
    /// The mock then listens on UR's ports of a loopback address of its own.
    #[arg(long)]
    ur_rtde_python: Option<PathBuf>,
    /// Runs hp-learner serve (with this model file) and hpd, connected to the mock, beside
    /// it for the whole measurement.
    #[arg(long)]
    with_cell: Option<PathBuf>,
    /// Where hp-learner and hpd are (default: next to mock-ur3).
    #[arg(long)]
    cell_bin_dir: Option<PathBuf>,
}

/// ur_rtde's side of the bench: RTDEControlInterface, then servoJ at the controller rate
/// (a slow sine on the base around the start) paced by initPeriod / waitPeriod until the
/// time is up; one JSON line when ready, one with the counts at the end.
const UR_RTDE_SERVO_LOOP: &str = r#"
import json, math, sys, time
import rtde_control
host, seconds, period = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
q0 = [float(v) for v in sys.argv[4].split(",")]
c = rtde_control.RTDEControlInterface(host)
print(json.dumps({"ready": c.isProgramRunning()}), flush=True)
calls = failed = 0
end = time.monotonic() + seconds
while time.monotonic() < end:
    t = c.initPeriod()
    q = list(q0)
    q[0] = q0[0] + 0.1 * math.sin(2 * math.pi * 0.25 * calls * period)
    if not c.servoJ(q, 0.5, 0.5, period, 0.1, 300):
        failed += 1
    calls += 1
    c.waitPeriod(t)
c.servoStop(4.0)
running = c.isProgramRunning()
c.stopScript()
c.disconnect()
print(json.dumps({"servoj_calls": calls, "servoj_failed": failed, "script_running_at_end": running}), flush=True)
"#;

/// Children killed when the bench ends, and a temp dir removed.
struct Beside {
    children: Vec<tokio::process::Child>,
    dir: Option<PathBuf>,
}

impl Drop for Beside {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.start_kill();
        }
        if let Some(d) = &self.dir {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

async fn first_line(child: &mut tokio::process::Child, what: &str) -> Result<String> {
    let out = child
        .stdout
        .take()
        .with_context(|| format!("{what}: stdout"))?;
    let mut line = String::new();
    let mut rd = BufReader::new(out);
    tokio::time::timeout(Duration::from_secs(60), rd.read_line(&mut line))
        .await
        .with_context(|| format!("{what} did not start within 60 s"))??;
    // Keep reading (and dropping) the rest so the child never blocks on a full pipe.
    child.stdout = None;
    tokio::spawn(async move {
        let mut rest = String::new();
        while rd.read_line(&mut rest).await.is_ok_and(|n| n > 0) {
            rest.clear();
        }
    });
    Ok(line)
}

/// A loopback address of the bench's own (127.x.y.z) for a mock on UR's fixed ports.
fn private_loopback() -> IpAddr {
    let n = std::process::id();
    IpAddr::V4(Ipv4Addr::new(
        127,
        ((n >> 16) % 254 + 1) as u8,
        ((n >> 8) % 255) as u8,
        (n % 253 + 2) as u8,
    ))
}

/// Starts hp-learner serve and hpd connected to the mock.
async fn start_cell(
    args: &BenchArgs,
    model: &std::path::Path,
    host: IpAddr,
    ports: &serde_json::Value,
    beside: &mut Beside,
) -> Result<()> {
    let bin = match &args.cell_bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()?
            .parent()
            .context("mock-ur3's directory")?
            .to_path_buf(),
    };
    let dir = std::env::temp_dir().join(format!("mock-ur3-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).context("bench temp dir")?;
    beside.dir = Some(dir.clone());
    let prefix = format!("bench{}", std::process::id());
    let mut learner = tokio::process::Command::new(bin.join("hp-learner"))
        .arg("serve")
        .arg("--model")
        .arg(model)
        .args(["--ipc-prefix", &prefix, "--ipc-root"])
        .arg(dir.join("iox"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .with_context(|| format!("starting {}", bin.join("hp-learner").display()))?;
    first_line(&mut learner, "hp-learner serve").await?;
    beside.children.push(learner);
    let config = dir.join("hpd.toml");
    std::fs::write(&config, format!("[robot]\nmodel = \"{}\"\n", args.model))
        .context("writing hpd.toml")?;
    let port = |k: &str| {
        ports[k]
            .as_u64()
            .map(|p| p.to_string())
            .with_context(|| format!("{k} port"))
    };
    let hpd = tokio::process::Command::new(bin.join("hpd"))
        .arg("--config")
        .arg(&config)
        .arg("--socket")
        .arg(dir.join("hpd.sock"))
        .arg("--journal")
        .arg(dir.join("journal.jsonl"))
        .args(["--robot-host", &host.to_string()])
        .args(["--rtde-port", &port("rtde")?])
        .args(["--script-port", &port("primary")?])
        .args(["--dashboard-port", &port("dashboard")?])
        .args(["--ipc-prefix", &prefix, "--ipc-root"])
        .arg(dir.join("iox"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .with_context(|| format!("starting {}", bin.join("hpd").display()))?;
    beside.children.push(hpd);
    // The measurement starts once hpd reports the robot connected on its control socket.
    let socket = dir.join("hpd.sock");
    let start = Instant::now();
    loop {
        if hpd_connected(&socket).await {
            return Ok(());
        }
        if start.elapsed() > Duration::from_secs(60) {
            bail!("hpd did not connect to the mock within 60 s");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Whether hpd's status says the robot is connected.
async fn hpd_connected(socket: &std::path::Path) -> bool {
    let Ok(s) = tokio::net::UnixStream::connect(socket).await else {
        return false;
    };
    let (rd, mut wr) = s.into_split();
    if wr.write_all(b"{\"cmd\":\"status\"}\n").await.is_err() {
        return false;
    }
    let mut line = String::new();
    let mut rd = BufReader::new(rd);
    let read = rd.read_line(&mut line);
    if !matches!(tokio::time::timeout(Duration::from_secs(2), read).await, Ok(Ok(n)) if n > 0) {
        return false;
    }
    serde_json::from_str::<serde_json::Value>(&line)
        .is_ok_and(|v| v["robot_connected"] == serde_json::Value::Bool(true))
}

fn cpu_ticks(pid: u32) -> Result<u64> {
    let stat =
        std::fs::read_to_string(format!("/proc/{pid}/stat")).context("reading /proc stat")?;
    // Fields after the ")" of the command name: state is field 3; utime 14, stime 15.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: u64 = f.get(11).and_then(|v| v.parse().ok()).context("utime")?;
    let stime: u64 = f.get(12).and_then(|v| v.parse().ok()).context("stime")?;
    Ok(utime + stime)
}

async fn request(
    s: &mut TcpStream,
    buf: &mut Vec<u8>,
    p: ClientPackage,
) -> Result<ControllerPackage> {
    let mut out = Vec::new();
    p.encode(ProtocolVersion::V2, &mut out)?;
    s.write_all(&out).await?;
    read_package(s, buf).await
}

async fn read_package(s: &mut TcpStream, buf: &mut Vec<u8>) -> Result<ControllerPackage> {
    let mut chunk = [0u8; 16384];
    loop {
        match rtde::parse(buf) {
            Ok((frame, used)) => {
                let pkg = ControllerPackage::decode(frame, ProtocolVersion::V2)?;
                buf.drain(..used);
                return Ok(pkg);
            }
            Err(hp_rtde::Error::Incomplete) => {}
            Err(e) => return Err(e.into()),
        }
        let n = s.read(&mut chunk).await?;
        if n == 0 {
            bail!("the mock closed the RTDE connection");
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

async fn control(host: IpAddr, port: u16, request: &str) -> Result<serde_json::Value> {
    let s = TcpStream::connect((host, port)).await?;
    let (rd, mut wr) = s.into_split();
    wr.write_all(format!("{request}\n").as_bytes()).await?;
    let mut line = String::new();
    BufReader::new(rd).read_line(&mut line).await?;
    Ok(serde_json::from_str(&line)?)
}

/// Runs the bench.
pub async fn run(args: BenchArgs) -> Result<()> {
    let exe = std::env::current_exe().context("finding the mock-ur3 binary")?;
    let host = if args.ur_rtde_python.is_some() {
        private_loopback()
    } else {
        IpAddr::V4(Ipv4Addr::LOCALHOST)
    };
    let ports_mode = if args.ur_rtde_python.is_some() {
        "default"
    } else {
        "auto"
    };
    let host_arg = host.to_string();
    let mut child = tokio::process::Command::new(exe)
        .args([
            "--model",
            &args.model,
            "--ports",
            ports_mode,
            "--listen",
            &host_arg,
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .context("starting the mock")?;
    let pid = child.id().context("mock pid")?;
    let stdout = child.stdout.take().context("mock stdout")?;
    let mut ready = String::new();
    tokio::time::timeout(
        Duration::from_secs(10),
        BufReader::new(stdout).read_line(&mut ready),
    )
    .await
    .context("waiting for the ready line")??;
    let ports: serde_json::Value =
        serde_json::from_str(&ready).context("parsing the ready line")?;
    let port = ports["rtde"].as_u64().context("rtde port")? as u16;
    let control_port = ports["control"].as_u64().context("control port")? as u16;

    let mut beside = Beside {
        children: Vec::new(),
        dir: None,
    };
    if let Some(model) = &args.with_cell {
        start_cell(&args, model, host, &ports, &mut beside).await?;
    }

    let mut s = TcpStream::connect((host, port)).await?;
    s.set_nodelay(true)?;
    let mut buf = Vec::new();
    request(
        &mut s,
        &mut buf,
        ClientPackage::RequestProtocolVersion(RequestProtocolVersion { version: 2 }),
    )
    .await?;
    let ControllerPackage::UrControlVersion(v) = request(
        &mut s,
        &mut buf,
        ClientPackage::GetUrControlVersion(GetUrControlVersion),
    )
    .await?
    else {
        bail!("no version reply");
    };
    let frequency = v.max_frequency();
    let names: Vec<String> = RECIPE.iter().map(|s| s.to_string()).collect();
    let ControllerPackage::SetupOutputsReply(reply) = request(
        &mut s,
        &mut buf,
        ClientPackage::SetupOutputs(SetupOutputs {
            frequency: Some(frequency),
            names: names.clone(),
        }),
    )
    .await?
    else {
        bail!("no setup reply");
    };
    let recipe = Recipe::from_reply(&names, &reply.types)?;
    let mut values = recipe.zero_values();
    request(&mut s, &mut buf, ClientPackage::Start(Start)).await?;

    let period = 1.0 / frequency;
    let mut ur_rtde = None;
    if let Some(python) = &args.ur_rtde_python {
        let truth = control(host, control_port, r#"{"cmd":"truth"}"#).await?;
        let q0: Vec<String> = truth["q_deg"]
            .as_array()
            .context("truth q_deg")?
            .iter()
            .map(|v| v.as_f64().unwrap_or(0.0).to_radians().to_string())
            .collect();
        let mut py = tokio::process::Command::new(python)
            .arg("-c")
            .arg(UR_RTDE_SERVO_LOOP)
            .arg(&host_arg)
            .arg((args.duration + 2.0).to_string())
            .arg(period.to_string())
            .arg(q0.join(","))
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("starting {}", python.display()))?;
        let out = py.stdout.take().context("ur_rtde stdout")?;
        let mut lines = BufReader::new(out).lines();
        // The stream must be read while ur_rtde starts, or the mock drops this client.
        let ready = loop {
            tokio::select! {
                l = lines.next_line() => break l?,
                p = read_package(&mut s, &mut buf) => { p?; }
            }
        };
        let ready: serde_json::Value =
            serde_json::from_str(ready.as_deref().unwrap_or("")).context("ur_rtde's ready line")?;
        if ready["ready"] != serde_json::Value::Bool(true) {
            bail!("ur_rtde's control script does not run on the mock");
        }
        ur_rtde = Some((py, lines));
    }

    // Warm up, then measure.
    let warmup = Instant::now();
    while warmup.elapsed() < Duration::from_secs(1) {
        read_package(&mut s, &mut buf).await?;
    }
    control(host, control_port, r#"{"cmd":"clock","record":true}"#).await?;
    // What this machine's scheduler allows anyone, through the same window: a bare thread
    // sleeping to absolute deadlines at the same period with the clock thread's priority.
    let window = Duration::from_secs_f64(args.duration);
    let sleeper = std::thread::spawn(move || {
        hp_mock_robot::set_realtime_priority();
        hp_mock_robot::sleep_lateness(period, window)
    });
    let cpu0 = cpu_ticks(pid)?;
    let t0 = Instant::now();
    let mut intervals = Vec::new();
    let mut last_arrival: Option<Instant> = None;
    let mut last_stamp: Option<f64> = None;
    let (mut received, mut lost) = (0u64, 0u64);
    while t0.elapsed().as_secs_f64() < args.duration {
        let pkg = read_package(&mut s, &mut buf).await?;
        let now = Instant::now();
        let ControllerPackage::Data(d) = pkg else {
            continue;
        };
        d.decode_values(&recipe, &mut values)?;
        let stamp = values[0].as_f64().unwrap_or(0.0);
        if let Some(prev) = last_stamp {
            let steps = ((stamp - prev) / period).round() as i64;
            lost += (steps - 1).max(0) as u64;
        }
        if let Some(prev) = last_arrival {
            intervals.push((now - prev).as_secs_f64());
        }
        last_stamp = Some(stamp);
        last_arrival = Some(now);
        received += 1;
    }
    let wall = t0.elapsed().as_secs_f64();
    let cpu1 = cpu_ticks(pid)?;
    let clock = control(host, control_port, r#"{"cmd":"clock","record":false}"#).await?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    let cpu_percent = (cpu1 - cpu0) as f64 / hz / wall * 100.0;
    let ur_rtde_report = match ur_rtde.take() {
        Some((mut py, mut lines)) => {
            let last = tokio::time::timeout(Duration::from_secs(30), async {
                loop {
                    tokio::select! {
                        l = lines.next_line() => break l,
                        p = read_package(&mut s, &mut buf) => {
                            if p.is_err() {
                                break Ok(None);
                            }
                        }
                    }
                }
            })
            .await
            .context("ur_rtde did not finish its servoJ loop")??;
            let _ = py.wait().await;
            serde_json::from_str(last.as_deref().unwrap_or("null"))
                .unwrap_or(serde_json::Value::Null)
        }
        None => serde_json::Value::Null,
    };
    let _ = child.kill().await;
    drop(beside);

    let mut dev: Vec<f64> = intervals.iter().map(|i| (i - period).abs()).collect();
    dev.sort_by(f64::total_cmp);
    let mut sorted = intervals.clone();
    sorted.sort_by(f64::total_cmp);
    let pct = |v: &[f64], p: f64| {
        v.get(((v.len() as f64 - 1.0) * p) as usize)
            .copied()
            .unwrap_or(0.0)
    };
    let expected = (wall * frequency).round() as u64;
    let sleep = sleeper.join().unwrap_or(hp_mock_robot::SleepStats {
        late_p99_us: u64::MAX,
        late_max_us: u64::MAX,
        jitter_p99_us: u64::MAX,
    });
    let result = serde_json::json!({
        "model": args.model,
        "frequency_hz": frequency,
        "duration_s": wall,
        "fields": RECIPE.len(),
        "received": received,
        "expected": expected,
        "lost_by_timestamp": lost,
        "interval_p1_ms": pct(&sorted, 0.01) * 1e3,
        "interval_p50_ms": pct(&sorted, 0.5) * 1e3,
        "interval_p99_ms": pct(&sorted, 0.99) * 1e3,
        "interval_max_ms": sorted.last().copied().unwrap_or(0.0) * 1e3,
        "jitter_p99_ms": pct(&dev, 0.99) * 1e3,
        "mock_cpu_percent": cpu_percent,
        "clock_interval_p50_us": clock["interval_p50_us"],
        "clock_interval_p99_us": clock["interval_p99_us"],
        "clock_interval_max_us": clock["interval_max_us"],
        "machine_sleep_late_p99_us": sleep.late_p99_us,
        "machine_sleep_late_max_us": sleep.late_max_us,
        "machine_sleep_jitter_p99_ms": sleep.jitter_p99_us as f64 * 1e-3,
        "ur_rtde_servoj": ur_rtde_report,
        "with_cell": args.with_cell.is_some(),
    });
    if args.json {
        println!("{result}");
    } else {
        println!("{}", serde_json::to_string_pretty(&result)?);
    }
    Ok(())
}
