//! `mock-ur3`: runs the simulated UR3 controller, or measures it (`mock-ur3 bench`).

use std::io::Write;
use std::net::IpAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use hp_arm::{Resolution, RobotModel};
use hp_mock_robot::sim::datasheet_repeatability_m;
use hp_mock_robot::world::World;
use hp_mock_robot::{MockConfig, MockUr3, PortMode};

mod bench;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ModelArg {
    /// UR3, CB3 3.15 (125 Hz).
    Ur3,
    /// UR3e, e-Series 5.11 (500 Hz).
    Ur3e,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum PortsArg {
    /// UR's ports (30004, 30001, 30002, 29999; control 30020).
    Default,
    /// Free ports chosen by the OS.
    Auto,
}

/// A simulated UR3 controller that real UR clients accept.
///
/// When ready it prints one JSON line with its ports on stdout:
/// {"rtde","primary","secondary","realtime","dashboard","control","camera"}. Logs go to stderr
/// (RUST_LOG). Default ports: UR's 30004, 30001, 30002, 30003, 29999; control 30020, camera
/// 30030.
#[derive(Debug, Parser)]
#[command(name = "mock-ur3", version)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Debug, Clone, clap::Args)]
struct RunArgs {
    /// Robot model: ur3 (CB3, 125 Hz) or ur3e (e-Series, 500 Hz).
    #[arg(long, value_enum, default_value = "ur3")]
    model: ModelArg,
    /// Joint resolution grid (degrees) commanded positions snap to.
    #[arg(long, default_value_t = 0.01)]
    resolution: f64,
    /// Seed of the calibration error and the repeatability noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// World file (TOML); the embedded default world otherwise.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Address to listen on (loopback by default; 127.0.0.2 … for several mocks on UR ports).
    #[arg(long, default_value = "127.0.0.1")]
    listen: IpAddr,
    /// UR's default ports or free ones.
    #[arg(long, value_enum, default_value = "default")]
    ports: PortsArg,
    /// Mean flange error of the true kinematics against the nominal ones (mm).
    #[arg(long, default_value_t = 1.0)]
    calibration_error_mm: f64,
    /// Largest tip effect of the per-move repeatability noise (mm); datasheet by default
    /// (0.1 ur3, 0.03 ur3e).
    #[arg(long)]
    repeatability_mm: Option<f64>,
    /// Start powered off (POWER_OFF) instead of running.
    #[arg(long)]
    power_off: bool,
    /// Start out of remote control (programs refused with C210).
    #[arg(long)]
    local_control: bool,
    /// Connections each port serves at once; more are closed at once.
    #[arg(long, default_value_t = hp_mock_robot::AcceptPolicy::DEFAULT_MAX_CONNECTIONS)]
    max_connections: usize,
    /// Connections one peer address may hold on each port.
    #[arg(long, default_value_t = hp_mock_robot::AcceptPolicy::DEFAULT_MAX_PER_PEER)]
    max_connections_per_peer: usize,
    /// Seconds without data either way after which a connection is closed.
    #[arg(long, default_value_t = hp_mock_robot::AcceptPolicy::DEFAULT_IDLE_TIMEOUT_S)]
    idle_timeout_s: f64,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Runs a mock as a child process, streams RTDE from it and reports its CPU use and the
    /// package interval statistics.
    Bench(bench::BenchArgs),
}

fn config(args: &RunArgs) -> Result<MockConfig> {
    let model = match args.model {
        ModelArg::Ur3 => RobotModel::Ur3,
        ModelArg::Ur3e => RobotModel::Ur3e,
    };
    let resolution = Resolution::from_deg(args.resolution)
        .with_context(|| format!("--resolution {}", args.resolution))?;
    if !args.calibration_error_mm.is_finite() || !(0.0..=20.0).contains(&args.calibration_error_mm)
    {
        bail!(
            "--calibration-error-mm {} must be between 0 and 20",
            args.calibration_error_mm
        );
    }
    let repeatability_m = match args.repeatability_mm {
        Some(r) if r.is_finite() && (0.0..=5.0).contains(&r) => r * 1e-3,
        Some(r) => bail!("--repeatability-mm {r} must be between 0 and 5"),
        None => datasheet_repeatability_m(model),
    };
    let world = match &args.world {
        Some(path) => World::from_file(path).context("reading --world")?,
        None => World::default_world(),
    };
    if !(args.idle_timeout_s.is_finite() && args.idle_timeout_s > 0.0 && args.idle_timeout_s <= 1e6)
    {
        bail!(
            "--idle-timeout-s {} must be a positive number of seconds (at most 1e6)",
            args.idle_timeout_s
        );
    }
    let accept = hp_mock_robot::AcceptPolicy {
        max_connections: args.max_connections,
        max_per_peer: args.max_connections_per_peer,
        idle_timeout: std::time::Duration::from_secs_f64(args.idle_timeout_s),
    };
    accept
        .validate()
        .map_err(|e| anyhow::anyhow!("--max-connections / --max-connections-per-peer: {e}"))?;
    let mut config = MockConfig::for_tests(model);
    config.accept = accept;
    config.world = world;
    config.sim.resolution = resolution;
    config.sim.seed = args.seed;
    config.sim.calibration_error_m = args.calibration_error_mm * 1e-3;
    config.sim.repeatability_m = repeatability_m;
    config.sim.initial_q = hp_arm::joints_from_deg(&config.world.start.q_deg);
    config.sim.start_running = !args.power_off;
    config.sim.remote_control = !args.local_control;
    config.listen = args.listen;
    config.realtime_clock = true;
    config.ports = match args.ports {
        PortsArg::Default => PortMode::Default,
        PortsArg::Auto => PortMode::Auto,
    };
    Ok(config)
}

async fn run(args: RunArgs) -> Result<()> {
    let config = config(&args)?;
    let mock = MockUr3::start(config).await.context("starting mock-ur3")?;
    {
        let mut stdout = std::io::stdout().lock();
        writeln!(stdout, "{}", mock.ready_json()).context("writing the ready line")?;
        stdout.flush().context("flushing the ready line")?;
    }
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r.context("waiting for SIGINT")?,
        _ = term.recv() => {}
    }
    tracing::info!("signal received; shutting down");
    mock.shutdown().await;
    Ok(())
}

/// SCHED_FIFO priority of the protocol threads: below the controller clock (20), above
/// every normal process, so a busy machine delays the packages no more than the ticks.
const IO_PRIORITY: i32 = 10;

/// Gives a runtime thread (the protocol servers; the bench's client) real-time priority
/// when the OS allows it; without the privilege they run normally.
fn io_realtime_priority() {
    let param = libc::sched_param {
        sched_priority: IO_PRIORITY,
    };
    // SAFETY: sets the scheduling policy of the calling thread with a valid parameter.
    let r = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if r != 0 {
        tracing::debug!(errno = r, "no real-time priority for a protocol thread");
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .on_thread_start(io_realtime_priority)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("mock-ur3: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = runtime.block_on(async {
        match cli.command {
            None => run(cli.run).await,
            Some(Command::Bench(args)) => {
                // The bench's client runs on this thread: as real-time as the mock's servers,
                // so its lateness is not counted against the mock.
                io_realtime_priority();
                bench::run(args).await
            }
        }
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mock-ur3: {e:#}");
            ExitCode::FAILURE
        }
    }
}
