//! `mock-ur3 bench`: runs a mock as a child process, streams RTDE from it with the ur_rtde
//! receive recipe, and reports the mock's CPU use and the package interval statistics.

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

async fn control(port: u16, request: &str) -> Result<serde_json::Value> {
    let s = TcpStream::connect(("127.0.0.1", port)).await?;
    let (rd, mut wr) = s.into_split();
    wr.write_all(format!("{request}\n").as_bytes()).await?;
    let mut line = String::new();
    BufReader::new(rd).read_line(&mut line).await?;
    Ok(serde_json::from_str(&line)?)
}

/// Runs the bench.
pub async fn run(args: BenchArgs) -> Result<()> {
    let exe = std::env::current_exe().context("finding the mock-ur3 binary")?;
    let mut child = tokio::process::Command::new(exe)
        .args(["--model", &args.model, "--ports", "auto"])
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

    let mut s = TcpStream::connect(("127.0.0.1", port)).await?;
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

    // Warm up, then measure.
    let warmup = Instant::now();
    while warmup.elapsed() < Duration::from_secs(1) {
        read_package(&mut s, &mut buf).await?;
    }
    control(control_port, r#"{"cmd":"clock","record":true}"#).await?;
    let cpu0 = cpu_ticks(pid)?;
    let t0 = Instant::now();
    let period = 1.0 / frequency;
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
    let clock = control(control_port, r#"{"cmd":"clock","record":false}"#).await?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    let cpu_percent = (cpu1 - cpu0) as f64 / hz / wall * 100.0;
    let _ = child.kill().await;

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
    // What this machine's scheduler allows anyone: a bare thread sleeping to absolute
    // deadlines at the same period with the clock thread's priority, 5 s, nothing else
    // to do.
    let (late_p99_us, late_max_us) = tokio::task::spawn_blocking(move || {
        std::thread::spawn(move || {
            hp_mock_robot::set_realtime_priority();
            hp_mock_robot::sleep_lateness(period, Duration::from_secs(5))
        })
        .join()
        .unwrap_or((u64::MAX, u64::MAX))
    })
    .await
    .context("the sleep baseline thread")?;
    let result = serde_json::json!({
        "model": args.model,
        "frequency_hz": frequency,
        "duration_s": wall,
        "fields": RECIPE.len(),
        "received": received,
        "expected": expected,
        "lost_by_timestamp": lost,
        "interval_p50_ms": pct(&sorted, 0.5) * 1e3,
        "interval_p99_ms": pct(&sorted, 0.99) * 1e3,
        "interval_max_ms": sorted.last().copied().unwrap_or(0.0) * 1e3,
        "jitter_p99_ms": pct(&dev, 0.99) * 1e3,
        "mock_cpu_percent": cpu_percent,
        "clock_interval_p50_us": clock["interval_p50_us"],
        "clock_interval_p99_us": clock["interval_p99_us"],
        "clock_interval_max_us": clock["interval_max_us"],
        "machine_sleep_late_p99_us": late_p99_us,
        "machine_sleep_late_max_us": late_max_us,
    });
    if args.json {
        println!("{result}");
    } else {
        println!("{}", serde_json::to_string_pretty(&result)?);
    }
    Ok(())
}
