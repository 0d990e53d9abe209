//! hpd: the hpreach cell daemon. Owns the robot (RTDE, URScript, dashboard), publishes its
//! state over iceoryx2, asks hp-learner for reach steps, and serves hpctl on a Unix socket.
//!
//! Glue only: parse flags, load and validate the config, build the parts, run until
//! SIGTERM/Ctrl-C, stop the arm, exit.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use hp_daemon::camera::{Camera, StereoMeasure};
use hp_daemon::journal::Journal;
use hp_daemon::robot::{Measure, StepSource};
use hp_daemon::shutdown::Shutdown;
use hp_daemon::ur::{SharedUr, UrRobot};
use hp_daemon::{notify, server, Config, Daemon};

#[derive(Debug, Parser)]
#[command(
    name = "hpd",
    version,
    about = "The hpreach cell daemon (robot, camera, reach loop, control socket)"
)]
struct Args {
    /// Configuration file (TOML). Default: /etc/hpreach/hpd.toml if it exists, else the
    /// built-in defaults (the mock UR3 on localhost).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Control socket path (overrides control.socket).
    #[arg(long)]
    socket: Option<PathBuf>,
    /// Reach journal path (overrides journal.path).
    #[arg(long)]
    journal: Option<PathBuf>,
    /// Named targets file (overrides targets.path).
    #[arg(long)]
    targets: Option<PathBuf>,
    /// Robot host (overrides robot.host).
    #[arg(long)]
    robot_host: Option<String>,
    /// RTDE port (overrides robot.rtde_port).
    #[arg(long)]
    rtde_port: Option<u16>,
    /// URScript port (overrides robot.script_port).
    #[arg(long)]
    script_port: Option<u16>,
    /// Dashboard port (overrides robot.dashboard_port).
    #[arg(long)]
    dashboard_port: Option<u16>,
    /// iceoryx2 service prefix (overrides ipc.prefix).
    #[arg(long)]
    ipc_prefix: Option<String>,
    /// iceoryx2 root directory (overrides ipc.root_dir).
    #[arg(long)]
    ipc_root: Option<PathBuf>,
    /// Camera frame server host:port, the mock ZED Mini (overrides camera.address).
    #[arg(long, conflicts_with = "camera_device")]
    camera: Option<String>,
    /// ZED camera on V4L2, /dev/videoN (overrides camera.device).
    #[arg(long)]
    camera_device: Option<String>,
    /// Calibration file with stereo and hand-eye sections (overrides camera.calibration).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Frames averaged per measurement (overrides camera.frames).
    #[arg(long)]
    camera_frames: Option<u32>,
    /// Frames discarded before measuring (overrides camera.discard).
    #[arg(long)]
    camera_discard: Option<u32>,
    /// Check the configuration, print it and exit.
    #[arg(long)]
    check_config: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let journald = init_tracing();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            // Once: to the journal (with its priority) under systemd, else on stderr.
            if journald {
                tracing::error!("{}", chain.join(": "));
            } else {
                eprintln!("hpd: {}", chain.join(": "));
            }
            ExitCode::from(1)
        }
    }
}

/// Logs to the journal under systemd, to stderr otherwise (`RUST_LOG` filters); true when
/// the journal it is.
fn init_tracing() -> bool {
    use tracing_subscriber::prelude::*;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let under_systemd =
        std::env::var_os("JOURNAL_STREAM").is_some() || std::env::var_os("NOTIFY_SOCKET").is_some();
    if under_systemd {
        if let Ok(journald) = tracing_journald::layer() {
            let _ = tracing_subscriber::registry()
                .with(filter)
                .with(journald)
                .try_init();
            return true;
        }
    }
    let _ = tracing_subscriber::registry()
        .with(filter)
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr())),
        )
        .try_init();
    false
}

fn apply_overrides(mut config: Config, args: &Args) -> Result<Config> {
    if let Some(s) = &args.socket {
        config.control.socket = std::path::absolute(s).context("--socket")?;
    }
    if let Some(j) = &args.journal {
        config.journal.path = std::path::absolute(j).context("--journal")?;
    }
    if let Some(t) = &args.targets {
        config.targets.path = std::path::absolute(t).context("--targets")?;
    }
    if let Some(h) = &args.robot_host {
        config.robot.host = h.clone();
    }
    for (flag, v, slot) in [
        ("--rtde-port", args.rtde_port, &mut config.robot.rtde_port),
        (
            "--script-port",
            args.script_port,
            &mut config.robot.script_port,
        ),
        (
            "--dashboard-port",
            args.dashboard_port,
            &mut config.robot.dashboard_port,
        ),
    ] {
        if let Some(p) = v {
            anyhow::ensure!(p != 0, "{flag} must be a port in 1..=65535");
            *slot = p;
        }
    }
    if let Some(p) = &args.ipc_prefix {
        hp_ipc::Domain::new(p).context("--ipc-prefix")?;
        config.ipc.prefix = p.clone();
    }
    if let Some(r) = &args.ipc_root {
        config.ipc.root_dir = Some(std::path::absolute(r).context("--ipc-root")?);
    }
    if let Some(a) = &args.camera {
        config.camera.source = Some(hp_daemon::parse_camera_address("--camera", a)?);
    }
    if let Some(d) = &args.camera_device {
        config.camera.source = Some(hp_daemon::parse_camera_device("--camera-device", d)?);
    }
    if let Some(c) = &args.calibration {
        config.camera.calibration = Some(std::path::absolute(c).context("--calibration")?);
    }
    if let Some(n) = args.camera_frames {
        anyhow::ensure!((1..=100).contains(&n), "--camera-frames must be in 1..=100");
        config.camera.frames = n as usize;
    }
    if let Some(n) = args.camera_discard {
        anyhow::ensure!(n <= 100, "--camera-discard must be in 0..=100");
        config.camera.discard = n as usize;
    }
    config.camera.validate()?;
    Ok(config)
}

fn run(args: Args) -> Result<()> {
    let (config, path) = Config::load(args.config.as_deref()).context("configuration")?;
    let config = apply_overrides(config, &args)?;
    if args.check_config {
        // A one-shot printer: `hpd --check-config | head` ends quietly at a closed pipe, as
        // other tools do (the daemon itself keeps SIGPIPE ignored for its sockets).
        // SAFETY: no other thread runs yet, and SIG_DFL is a valid disposition.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
        check_files(&config)?;
        // The effective configuration, in the file's own keys and units.
        println!(
            "# effective configuration\n{}",
            toml::to_string(&config).context("print the configuration as TOML")?
        );
        return Ok(());
    }
    match &path {
        Some(p) => tracing::info!("configuration {}", p.display()),
        None => tracing::info!("no configuration file: built-in defaults (mock UR3 on localhost)"),
    }
    let loopback = config.robot.host == "localhost"
        || config
            .robot
            .host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|a| a.is_loopback());
    if loopback {
        tracing::warn!(
            "robot.host is {}: hpd drives a controller on this PC (a mock UR3); for a robot, \
             set [robot] host in {}",
            config.robot.host,
            path.as_deref()
                .unwrap_or(std::path::Path::new(hp_daemon::DEFAULT_CONFIG_PATH))
                .display()
        );
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("start the tokio runtime")?;
    runtime.block_on(serve(config))
}

/// `--check-config`: opens every file the configuration names, as the user hpd runs as, so
/// that a file hpd cannot read (or a folder it cannot write) fails here and not at start.
fn check_files(config: &Config) -> Result<()> {
    if let Some(path) = &config.camera.calibration {
        // Its error names the key and the file.
        hp_daemon::camera::load_calibration(path)?;
        println!("ok  camera.calibration {} (read)", path.display());
    }
    if let Some(hp_daemon::CameraSource::V4l2(n)) = &config.camera.source {
        let dev = format!("/dev/video{n}");
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&dev)
            .with_context(|| format!("camera.device {dev}: open read-write"))?;
        println!("ok  camera.device {dev} (opened)");
    }
    let journal = &config.journal.path;
    if journal.exists() {
        std::fs::OpenOptions::new()
            .append(true)
            .open(journal)
            .with_context(|| format!("journal.path {}: open for appending", journal.display()))?;
        println!("ok  journal.path {} (appendable)", journal.display());
    } else {
        writable_dir("journal.path", journal)?;
    }
    writable_dir("control.socket", &config.control.socket)?;
    // With every reach recorded, record.dir must take files (it is made at the first
    // recording: else the folder it will be made in must).
    let recordings = &config.record.dir;
    if config.record.enabled {
        if recordings.is_dir() {
            writable_dir("record.dir", &recordings.join("recording.mcap"))?;
        } else {
            writable_dir("record.dir", recordings)?;
        }
    }
    let targets = &config.targets.path;
    if targets.exists() {
        let n = hp_daemon::targets::TargetStore::new(targets)
            .list()
            .context("targets.path")?
            .len();
        println!("ok  targets.path {} ({n} targets)", targets.display());
    } else {
        writable_dir("targets.path", targets)?;
    }
    Ok(())
}

/// The folder of `path` exists and this user can create a file in it.
fn writable_dir(key: &str, path: &std::path::Path) -> Result<()> {
    let dir = path
        .parent()
        .with_context(|| format!("{key} {}: no folder", path.display()))?;
    let probe = dir.join(format!(".hpd-check-config.{}", std::process::id()));
    std::fs::File::create(&probe).with_context(|| {
        format!(
            "{key} {}: create a file in {}",
            path.display(),
            dir.display()
        )
    })?;
    let _ = std::fs::remove_file(&probe);
    println!("ok  {key} {} (folder writable)", path.display());
    Ok(())
}

async fn serve(config: Config) -> Result<()> {
    let shutdown = Shutdown::new();
    let domain = config.domain().context("iceoryx2 domain")?;
    let wait = if config.ipc.busy_poll {
        hp_ipc::Wait::BusyPoll
    } else {
        hp_ipc::Wait::Events
    };
    let learner =
        hp_ipc::AsyncStepClient::spawn_with_wait(&domain, wait).context("open reach/step")?;
    let state_pub = hp_ipc::StatePublisher::new(&domain).context("open robot/state")?;
    let journal = Journal::open(&config.journal.path).context("reach journal")?;
    let files =
        server::ensure_file_limit(config.control.max_connections).context("control socket")?;
    tracing::debug!(file_limit = files, "file limit");
    let listener = server::bind(&config.control.socket).context("control socket")?;
    let stop_socket = hp_daemon::protocol::stop_socket_path(&config.control.socket);
    let stop_listener = server::bind(&stop_socket).context("stop socket")?;

    let ur = UrRobot::new(config.robot.clone());
    let connect = {
        let ur = Arc::clone(&ur);
        let token = shutdown.token();
        tokio::spawn(async move { ur.connect_rtde(token).await })
    };
    if config.robot.startup_sequence {
        let (host, port) = (config.robot.host.clone(), config.robot.dashboard_port);
        tokio::spawn(async move {
            let step = Duration::from_secs(60);
            if let Err(e) = hp_daemon::startup::startup_sequence(&host, port, step).await {
                tracing::error!("dashboard start-up sequence failed: {e}");
                notify::status(&format!("start-up sequence failed: {e}"));
            }
        });
    }
    // The calibration is read once: its eye size picks the camera mode, its needle tip is
    // the tool of the model kinematics, and stereo reaches need all of it.
    let calibration = match &config.camera.calibration {
        Some(path) => Some((
            path.as_path(),
            hp_daemon::camera::load_calibration(path).context("stereo camera")?,
        )),
        None => None,
    };
    let tip = calibration
        .as_ref()
        .and_then(|(_, f)| hp_daemon::camera::calibrated_tip_in_flange(f));
    let tool = match tip {
        Some(t) => {
            let nominal = hp_arm::Tool::default().tip_offset();
            tracing::info!(
                tip_in_flange_mm = ?(t * 1e3).as_slice(),
                from_nominal_mm = (t - nominal).norm() * 1e3,
                "model kinematics carry the calibrated needle"
            );
            hp_arm::Tool {
                flange_to_tip: hp_arm::Isometry3::translation(t.x, t.y, t.z),
            }
        }
        None => hp_arm::Tool::default(),
    };
    let arm = hp_arm::Arm::new(config.robot.model.nominal_dh(), tool);
    // The camera serves calibration captures with or without a calibration; stereo
    // reaches need the calibration too.
    let camera = config.camera.source.is_some().then(|| {
        let size = calibration
            .as_ref()
            .and_then(|(_, f)| hp_daemon::camera::calibrated_eye_size(f))
            .unwrap_or(hp_daemon::camera::DEFAULT_EYE_SIZE);
        Arc::new(Camera::new(&config.camera, size))
    });
    let stereo: Option<Arc<dyn Measure>> = match (&camera, &calibration) {
        (Some(camera), Some((path, file))) => {
            let m = StereoMeasure::from_file(Arc::clone(camera), file, path, arm)
                .context("stereo camera")?;
            tracing::info!(calibration = %path.display(), source = ?config.camera.source, "stereo mode available");
            Some(Arc::new(m))
        }
        (Some(_), None) => {
            tracing::info!(source = ?config.camera.source, "camera without calibration: captures for `hpctl calib`, blind reaches only");
            None
        }
        _ => {
            tracing::info!("no camera configured: blind reaches only");
            None
        }
    };
    let daemon = Daemon::new(
        config.clone(),
        Arc::new(SharedUr(Arc::clone(&ur))),
        Arc::new(learner.clone()) as Arc<dyn StepSource>,
        stereo,
        journal,
        shutdown.token(),
    )
    .with_arm(arm)
    .with_targets(targets(&config.targets.path));
    let daemon = match calibration
        .as_ref()
        .and_then(|(_, f)| f.flange_from_camera())
    {
        Some(x) => daemon.with_recorded_camera(x),
        None => daemon,
    };
    let daemon = Arc::new(match camera {
        Some(c) => daemon.with_camera(c),
        None => daemon,
    });
    if config.record.live {
        let d = Arc::clone(&daemon);
        tokio::task::spawn_blocking(move || d.recorder().start_live())
            .await
            .context("start the live view")?
            .context("live view (record.live)")?;
    }
    tokio::spawn(publish_state(Arc::clone(&ur), state_pub, shutdown.guard()));
    tokio::spawn(record_states(
        Arc::clone(&ur),
        Arc::clone(&daemon),
        shutdown.guard(),
    ));
    tokio::spawn(watchdog(Arc::clone(&daemon), shutdown.guard()));
    let server_task = tokio::spawn(server::run(listener, Arc::clone(&daemon), shutdown.guard()));
    let stop_task = tokio::spawn(server::run_stop(
        stop_listener,
        Arc::clone(&daemon),
        shutdown.guard(),
    ));
    tracing::info!(socket = %config.control.socket.display(), stop_socket = %stop_socket.display(), prefix = %config.ipc.prefix, "hpd ready");
    notify::ready("ready");

    let why = hp_daemon::shutdown::signal()
        .await
        .context("install signal handlers")?;
    tracing::info!("{why}: stopping the arm and shutting down");
    notify::stopping();
    // The one shutdown path: stop the arm first, then the tasks.
    if let Err(e) = daemon.stop().await {
        tracing::warn!("stop on shutdown: {e}");
    }
    shutdown.trigger();
    let _ = tokio::time::timeout(Duration::from_secs(5), server_task).await;
    let _ = tokio::time::timeout(Duration::from_secs(5), stop_task).await;
    let _ = connect.await;
    drop(daemon);
    let _ = tokio::time::timeout(Duration::from_secs(5), shutdown.complete()).await;
    let _ = std::fs::remove_file(&config.control.socket);
    let _ = std::fs::remove_file(&stop_socket);
    tracing::info!("hpd stopped");
    Ok(())
}

/// The targets file, read once at start to say what it holds: a file that cannot be read
/// does not stop hpd (it refuses target commands, naming the file and the line, until the
/// file is fixed).
fn targets(path: &std::path::Path) -> hp_daemon::targets::TargetStore {
    let store = hp_daemon::targets::TargetStore::new(path);
    match store.list() {
        Ok(t) => tracing::info!(file = %path.display(), count = t.len(), "named targets"),
        Err(e) => {
            tracing::error!("{e}");
            notify::status(&format!("targets file unreadable: {e}"));
        }
    }
    store
}

/// Mirrors every RTDE sample onto iceoryx2 `robot/state` (latest-wins for readers).
async fn publish_state(
    ur: Arc<UrRobot>,
    publisher: hp_ipc::StatePublisher,
    guard: hp_daemon::shutdown::ShutdownGuard,
) {
    let mut rx = loop {
        if let Some(rx) = ur.subscribe() {
            break rx;
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
            _ = guard.triggered() => return,
        }
    };
    loop {
        tokio::select! {
            r = rx.changed() => if r.is_err() { return },
            _ = guard.triggered() => return,
        }
        let Some(s) = ur.state() else { continue };
        let msg = ipc_state(&s, hp_ipc::now_ns());
        if let Err(e) = publisher.publish(&msg) {
            tracing::debug!("robot/state: {e}");
        }
    }
}

/// A decoded RTDE state as the robot-state message of iceoryx2 and the recorder, stamped
/// `stamp_ns` (host clock).
fn ipc_state(s: &hp_daemon::ur::UrState, stamp_ns: u64) -> hp_ipc::RobotState {
    hp_ipc::RobotState {
        seq: s.seq,
        stamp_ns,
        controller_time_s: s.timestamp_s,
        q: s.live.q,
        qd: s.qd,
        target_q: s.target_q,
        tcp_pose: s.tcp_pose,
        robot_mode: s.live.robot_mode.value(),
        safety_mode: s.live.safety_mode.value(),
        runtime_state: s.live.runtime_state.value(),
        flags: hp_ipc::RobotState::FLAG_CONNECTED,
    }
}

/// Samples the RTDE tap may hold for the recorder: seconds at 500 Hz.
const RTDE_TAP: usize = 4096;

/// Hands every RTDE sample (the tap of the RTDE client, not the newest-wins watch) to the
/// recorder, which keeps it for the reach's recording and the live view. Never waits on
/// the control path: the tap and the recorder's queue drop and count when full.
async fn record_states(
    ur: Arc<UrRobot>,
    daemon: Arc<Daemon>,
    guard: hp_daemon::shutdown::ShutdownGuard,
) {
    let mut tap = loop {
        if let Some(tap) = ur.tap(RTDE_TAP).await {
            break tap;
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
            _ = guard.triggered() => return,
        }
    };
    daemon.recorder().count_rtde_drops(tap.dropped_counter());
    let mut last_stamp_ns = 0;
    loop {
        let sample = tokio::select! {
            s = tap.recv() => match s { Some(s) => s, None => return },
            _ = guard.triggered() => return,
        };
        let Some(s) = ur.decode(&sample) else {
            continue;
        };
        // Stamped when it was decoded, not when this task got to it (and in order: the
        // two clocks read apart may disagree by a few ns).
        let age_ns = sample.received_at.elapsed().as_nanos() as u64;
        last_stamp_ns = hp_ipc::now_ns()
            .saturating_sub(age_ns)
            .max(last_stamp_ns + 1);
        let msg = ipc_state(&s, last_stamp_ns);
        daemon.record_state(&msg);
    }
}

/// sd_notify WATCHDOG pings (only while the runtime is responsive) and a STATUS line.
async fn watchdog(daemon: Arc<Daemon>, guard: hp_daemon::shutdown::ShutdownGuard) {
    let period = notify::watchdog_interval().unwrap_or(Duration::from_secs(5));
    let mut last = String::new();
    loop {
        tokio::select! {
            _ = tokio::time::sleep(period) => {}
            _ = guard.triggered() => return,
        }
        notify::watchdog();
        let s = daemon.status();
        let line = format!(
            "{}; robot {}; learner {}",
            s.activity,
            if s.robot_connected {
                "connected"
            } else {
                "not connected"
            },
            s.learner
        );
        if line != last {
            notify::status(&line);
            last = line;
        }
    }
}
