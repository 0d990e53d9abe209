//! `hpreach-sim bench reach`: reaches against the mock with known truth. Each target is placed
//! through the mock-only control port, reached from a coarse estimate (the true position
//! plus a few millimetres of error, like the paper's RGB-D camera), and the true final
//! error is read back from the mock. With `--spawn` it starts its own mock-ur3,
//! hp-learner serve and hpd (isolated: temp dir, free ports, own iceoryx2 prefix and root)
//! and stops them afterwards.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use hp_arm::{sample_configuration, Arm, JointLimits};
use hp_daemon::client::Connection;
use hp_daemon::protocol::{Controller, ReachResult, Reply, Request};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

/// `hpreach-sim bench …`: the stereo bench and the reach bench.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Accuracy and speed of the stereo measurement on mock renders.
    Stereo(crate::bench_stereo::BenchStereoArgs),
    /// Reaches against the mock, with the true final error read from it.
    Reach(BenchReachArgs),
}

/// Runs `hpreach-sim bench …`.
pub fn run(cmd: BenchCommand) -> Result<ExitCode> {
    match cmd {
        BenchCommand::Stereo(a) => {
            crate::bench_stereo::run(crate::bench_stereo::BenchCommand::Stereo(a))
        }
        BenchCommand::Reach(a) => reach(a),
    }
}

/// Arguments of `hpreach-sim bench reach`.
#[derive(Debug, Args)]
pub struct BenchReachArgs {
    /// Number of targets.
    #[arg(long, default_value_t = 20)]
    targets: usize,
    /// Joint resolution (degrees).
    #[arg(long, default_value_t = 1.0)]
    resolution: f64,
    /// Seed of the targets and the estimate errors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Blind mode (model kinematics close the loop).
    #[arg(long)]
    blind: bool,
    /// `pbvs`: reach every target twice from the same start pose, with hp-learner's steps
    /// and with position-based visual servoing (the model Jacobian's damped pseudo-inverse
    /// rounded to the grid: the classical peer), and print the two side by side.
    /// `learned` (the default): the learner only.
    #[arg(long, default_value = "learned")]
    controller: Controller,
    /// Largest error of the coarse target estimate (mm).
    #[arg(long, default_value_t = 3.0)]
    estimate_error_mm: f64,
    /// Largest tilt of the needle from straight down at the targets (degrees): the marks
    /// face up on their blocks, as on a table, and the needle comes at them from above.
    /// 180 samples the whole working range.
    #[arg(long, default_value_t = 20.0)]
    tilt_deg: f64,
    /// Start an isolated mock-ur3, hp-learner serve and hpd, and stop them afterwards.
    #[arg(long)]
    spawn: bool,
    /// The model hp-learner serves (with --spawn).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Stereo mode with --spawn: hpd's calibration file. Default: one made in the temp dir
    /// by `hpreach-sim calib record-mock` + `hpctl calib stereo` + `calib handeye` +
    /// `calib tip` on mock renders.
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// hpd's reach journal with --spawn (default: in the temp dir, gone afterwards); keep
    /// it to see every iteration's measured and predicted residual.
    #[arg(long)]
    journal: Option<PathBuf>,
    /// The mock's control port (without --spawn).
    #[arg(long)]
    control_port: Option<u16>,
    /// hpd's control socket (without --spawn).
    #[arg(long, env = "HPREACH_SOCKET", default_value = hp_daemon::DEFAULT_SOCKET)]
    socket: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Record every reach that fails (an error, not reached, or a true error at or above
    /// the minimum displacement) in DIR, one MCAP file per reach named by its reach id,
    /// with the mock's truth beside hpd's view (with --spawn); the others' files are
    /// deleted.
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
    /// With --record: keep every reach's recording, not only the failed ones.
    #[arg(long, requires = "record")]
    record_all: bool,
    /// With --record: what recording costs. Each target is reached twice from the same
    /// start pose, recorded and not (in turn first), and the JSON's `record_budget` gives
    /// the median reach time of each and their ratio (the budget: at most 1.05).
    #[arg(long, requires = "record")]
    record_budget: bool,
    /// With --spawn: hpd serves the live view on an ephemeral loopback port, the bench
    /// prints `live: ws://ADDR` on stderr and waits (up to 120 s) until N viewers are
    /// connected before the first reach; the JSON's `recorder` gives hpd's recorder
    /// counters at the end.
    #[arg(long, value_name = "N", requires = "spawn")]
    live_viewers: Option<usize>,
    /// Also draw the bench (.png or .svg): the distribution of the true final error against
    /// the minimum displacement, and the success rate within each iteration count.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// The mock camera's photometric effects with --spawn: "off" (the ideal renderer) or
    /// "realistic" (a ZED Mini in a lit cell), the world file's `[camera] preset`.
    #[arg(long, default_value = "off")]
    camera: String,
}

/// Child processes stopped (SIGTERM by pid, then SIGKILL) on drop.
struct Spawned {
    children: Vec<Child>,
    _dir: tempfile::TempDir,
}

impl Drop for Spawned {
    fn drop(&mut self) {
        for c in self.children.iter_mut().rev() {
            // SAFETY: kill(2) on a child this process started.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            let deadline = Instant::now() + Duration::from_secs(5);
            while Instant::now() < deadline && matches!(c.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("hpreach-sim's path")?;
    let p = exe.parent().context("hpreach-sim's directory")?.join(name);
    if !p.exists() {
        bail!(
            "{} not found next to hpreach-sim (build it first)",
            p.display()
        );
    }
    Ok(p)
}

fn first_line(child: &mut Child, what: &str) -> Result<String> {
    let out = child.stdout.take().context("piped stdout")?;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(out).read_line(&mut line);
        let _ = tx.send(line);
    });
    rx.recv_timeout(Duration::from_secs(60))
        .with_context(|| format!("{what} did not start within 60 s"))
}

/// The mock world of the reach bench: the default start pose and tool, one 40 mm block
/// with a cross mark (placed at each target), no board.
const BENCH_WORLD: &str = r#"
[tool]
needle_length_mm = 84.8

[start]
q_deg = [-45.0, -135.0, -45.0, -90.0, 90.0, 135.0]

[[blocks]]
id = "block-a"
top_center_mm = [356.6, -249.4, 196.2]
size_mm = [40.0, 40.0, 196.2]
[[blocks.targets]]
id = "a1"
offset_mm = [0.0, 0.0]
cross_arm_mm = 8.0
line_width_mm = 1.0
"#;

/// The bench world with the mock camera's `[camera] preset`.
fn bench_world(camera: &str) -> Result<String> {
    hp_mock_robot::world::CameraSpec::from_settings(Some(camera), &[])
        .map_err(|e| anyhow::anyhow!("--camera: {e}"))?;
    Ok(format!(
        "{BENCH_WORLD}\n[camera]\npreset = {}\n",
        toml_string(camera)
    ))
}

/// The lowest a bench target may be (mm above the table): the top of a block that a mark
/// stands on, with the needle's camera and flange clear of the table above it.
const MIN_TARGET_HEIGHT_MM: f64 = 30.0;

fn spawn_cell(args: &BenchReachArgs) -> Result<(Spawned, u16, PathBuf)> {
    let model = args
        .model
        .as_ref()
        .context("--spawn needs --model (a pretrained model)")?;
    let dir = tempfile::tempdir().context("temp dir")?;
    let mut spawned = Spawned {
        children: Vec::new(),
        _dir: dir,
    };
    let root = spawned._dir.path().to_path_buf();
    let prefix = format!("bench{}", std::process::id());
    // One block, moved to each target in turn: the default world's other blocks would
    // stand in its way wherever a target falls into them.
    let world = root.join("world.toml");
    std::fs::write(&world, bench_world(&args.camera)?).context("write the bench world")?;
    let mut mock = Command::new(sibling("mock-ur3")?)
        .args([
            "--ports",
            "auto",
            "--seed",
            &args.seed.to_string(),
            "--resolution",
            &args.resolution.to_string(),
        ])
        .arg("--world")
        .arg(&world)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .context("start mock-ur3")?;
    let line = first_line(&mut mock, "mock-ur3")?;
    spawned.children.push(mock);
    let ports: Value = serde_json::from_str(&line).context("mock-ur3's port line")?;
    let port = |k: &str| ports[k].as_u64().map(|p| p.to_string()).context("a port");
    let mut learner = Command::new(sibling("hp-learner")?)
        .arg("serve")
        .arg("--model")
        .arg(model)
        .args(["--ipc-prefix", &prefix, "--ipc-root"])
        .arg(root.join("iox"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .context("start hp-learner serve")?;
    first_line(&mut learner, "hp-learner serve")?;
    spawned.children.push(learner);
    let config = root.join("hpd.toml");
    // The table under the bench's block; the block itself moves with each target, so each
    // reach request carries it (see `block_at`).
    let mut toml = format!(
        "[motion]\nresolution_deg = {}\n[limits]\n\
         planes = [{{ name = \"table\", normal = [0.0, 0.0, 1.0], offset_mm = 0.0 }}]\n",
        args.resolution
    );
    if let Some(dir) = &args.record {
        // Recordings straight into DIR, with the mock's truth (its control port).
        let dir = std::path::absolute(dir).context("--record")?;
        toml.push_str(&format!(
            "[record]\ndir = {}\ntruth = \"127.0.0.1:{}\"\n",
            toml_string(&dir.display().to_string()),
            port("control")?
        ));
    }
    if args.live_viewers.is_some() {
        if args.record.is_none() {
            toml.push_str("[record]\n");
        }
        toml.push_str("live = true\nlive_bind = \"127.0.0.1:0\"\n");
    }
    std::fs::write(&config, toml).context("write config")?;
    let socket = root.join("hpd.sock");
    let mut hpd = Command::new(sibling("hpd")?);
    if !args.blind {
        let calib = match &args.calibration {
            Some(c) => c.clone(),
            None => calibrate_on_mock(&root)?,
        };
        // The mock renders the scene of the moment it is asked: no stale frames.
        hpd.arg("--camera")
            .arg(format!("127.0.0.1:{}", port("camera")?))
            .arg("--calibration")
            .arg(calib)
            .args(["--camera-frames", "3", "--camera-discard", "0"]);
    }
    let hpd = hpd
        .arg("--config")
        .arg(&config)
        .arg("--socket")
        .arg(&socket)
        .arg("--journal")
        .arg(
            args.journal
                .clone()
                .unwrap_or_else(|| root.join("journal.jsonl")),
        )
        .args([
            "--rtde-port",
            &port("rtde")?,
            "--script-port",
            &port("primary")?,
            "--dashboard-port",
            &port("dashboard")?,
        ])
        .args(["--ipc-prefix", &prefix, "--ipc-root"])
        .arg(root.join("iox"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("start hpd")?;
    spawned.children.push(hpd);
    let control = ports["control"]
        .as_u64()
        .and_then(|p| u16::try_from(p).ok())
        .context("control port")?;
    // Wait for hpd to see the robot.
    let start = Instant::now();
    loop {
        if let Ok(Reply::Status(s)) = request(&socket, &Request::Status).map(|mut r| r.remove(0)) {
            if s.robot_connected {
                break;
            }
        }
        if start.elapsed() > Duration::from_secs(60) {
            bail!("hpd did not connect to the mock within 60 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    if let Some(n) = args.live_viewers {
        wait_for_viewers(&socket, n)?;
    }
    Ok((spawned, control, socket))
}

/// A calibration file from the real pipeline on recorded mock renders (8 views each):
/// stereo, hand-eye and the needle tip, recorded by `hpreach-sim calib record-mock` and
/// calibrated by `hpctl calib`.
fn calibrate_on_mock(root: &Path) -> Result<PathBuf> {
    let sim = std::env::current_exe().context("hpreach-sim's path")?;
    let hpctl = sibling("hpctl")?;
    let calib = root.join("calibration.json");
    let (st, he, tip) = (root.join("stereo"), root.join("handeye"), root.join("tip"));
    // Record all three folders first, then calibrate in order: stereo, hand-eye, tip.
    let folders = [("stereo", &st), ("handeye", &he), ("tip", &tip)];
    let mut steps: Vec<(&Path, Vec<std::ffi::OsString>)> = Vec::new();
    for (kind, dir) in folders {
        steps.push((
            &sim,
            vec![
                "calib".into(),
                "record-mock".into(),
                kind.into(),
                "--dir".into(),
                dir.into(),
                "--views".into(),
                "8".into(),
            ],
        ));
    }
    for (kind, dir) in folders {
        steps.push((
            &hpctl,
            vec![
                "calib".into(),
                kind.into(),
                "--dir".into(),
                dir.into(),
                "--calib".into(),
                calib.clone().into(),
                "--json".into(),
                "--no-pictures".into(),
            ],
        ));
    }
    for (program, step) in steps {
        let name = program.file_name().unwrap_or_default().to_string_lossy();
        let out = Command::new(program)
            .args(&step)
            .output()
            .with_context(|| format!("run {name} calib"))?;
        if !out.status.success() {
            bail!(
                "{name} {step:?} failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
    }
    Ok(calib)
}

/// `s` as a TOML basic string.
fn toml_string(s: &str) -> String {
    serde_json::Value::from(s).to_string()
}

/// After a recorded reach: keeps its file in `--record DIR` when the reach failed (or with
/// --record-all), deletes it otherwise.
fn keep_or_delete(args: &BenchReachArgs, recording: Option<&str>, failed: bool) -> Result<()> {
    let (Some(dir), Some(file)) = (&args.record, recording) else {
        return Ok(());
    };
    let file = Path::new(file);
    if !(failed || args.record_all) {
        return std::fs::remove_file(file)
            .with_context(|| format!("delete the recording {}", file.display()));
    }
    let name = file.file_name().context("the recording's name")?;
    let kept = dir.join(name);
    if kept != file {
        // Without --spawn hpd writes into its own record.dir: bring the file here.
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
        if std::fs::rename(file, &kept).is_err() {
            std::fs::copy(file, &kept)
                .with_context(|| format!("copy the recording to {}", kept.display()))?;
            std::fs::remove_file(file)
                .with_context(|| format!("delete the recording {}", file.display()))?;
        }
    }
    if !args.json {
        eprintln!("recording: {}", kept.display());
    }
    Ok(())
}

fn mock(port: u16, req: Value) -> Result<Value> {
    let mut s =
        std::net::TcpStream::connect(("127.0.0.1", port)).context("the mock's control port")?;
    writeln!(s, "{req}").context("send to the mock")?;
    let mut line = String::new();
    BufReader::new(s)
        .read_line(&mut line)
        .context("read from the mock")?;
    let v: Value = serde_json::from_str(&line).context("the mock's reply")?;
    if v["ok"] != true {
        bail!("the mock refused {req}: {v}");
    }
    Ok(v)
}

/// hpd's status.
fn status(socket: &Path) -> Result<hp_daemon::protocol::StatusReport> {
    match request(socket, &Request::Status)?.pop() {
        Some(Reply::Status(s)) => Ok(s),
        other => bail!("hpd answered status with {other:?}"),
    }
}

/// Prints the live view's address and waits until `n` viewers are connected to it.
fn wait_for_viewers(socket: &Path, n: usize) -> Result<()> {
    let addr = status(socket)?
        .record
        .live_addr
        .context("hpd serves no live view (record.live)")?;
    eprintln!("live: ws://{addr}");
    let start = Instant::now();
    while status(socket)?.record.live_clients.unwrap_or(0) < n {
        if start.elapsed() > Duration::from_secs(120) {
            bail!("fewer than {n} viewers connected to ws://{addr} within 120 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}

/// Every reply of one request, the last being the final one.
fn request(socket: &Path, req: &Request) -> Result<Vec<Reply>> {
    let mut c = Connection::open(socket)?;
    c.send(req)?;
    let mut replies = Vec::new();
    loop {
        let r = c.next_reply()?;
        let last = !matches!(r, Reply::Progress(_));
        replies.push(r);
        if last {
            return Ok(replies);
        }
    }
}

fn vec3(v: &Value) -> Result<[f64; 3]> {
    let a = v.as_array().context("an array")?;
    if a.len() != 3 {
        bail!("expected 3 numbers");
    }
    Ok([
        a[0].as_f64().context("n")?,
        a[1].as_f64().context("n")?,
        a[2].as_f64().context("n")?,
    ])
}

fn reach(args: BenchReachArgs) -> Result<ExitCode> {
    if !(args.resolution.is_finite() && args.resolution > 0.0 && args.resolution <= 10.0) {
        bail!("--resolution must be in (0, 10] degrees");
    }
    if !(args.estimate_error_mm.is_finite() && args.estimate_error_mm >= 0.0) {
        bail!("--estimate-error-mm must be a finite number >= 0");
    }
    // A plot that cannot be written is refused before the bench runs.
    if let Some(plot) = &args.plot {
        hp_daemon::plot::Format::of(plot)?;
        if let Some(dir) = plot.parent().filter(|d| !d.as_os_str().is_empty()) {
            if !dir.is_dir() {
                bail!("--plot {}: no folder {}", plot.display(), dir.display());
            }
        }
    }
    let (_spawned, control, socket) = if args.spawn {
        let (s, c, p) = spawn_cell(&args)?;
        (Some(s), c, p)
    } else {
        (
            None,
            args.control_port
                .context("--control-port is needed without --spawn")?,
            args.socket.clone(),
        )
    };
    let min_disp_mm = args.resolution.to_radians() * hp_arm::DEFAULT_LEVER_M * 1e3;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let arm = Arm::default();
    // Targets inside the working ranges, away from their edges.
    let wr = JointLimits::working_range();
    let inner = JointLimits::new(
        std::array::from_fn(|i| wr.lower()[i] + 10f64.to_radians()),
        std::array::from_fn(|i| wr.upper()[i] - 10f64.to_radians()),
    )
    .context("inner working range")?;
    if !(args.tilt_deg.is_finite() && args.tilt_deg >= 0.0) {
        bail!("--tilt-deg must be a finite number >= 0");
    }
    // A configuration whose needle is at most --tilt-deg from straight down, over the table.
    let down = -nalgebra::Vector3::z();
    let tilt =
        |q: &hp_arm::Joints| (arm.tip_pose(q).rotation * nalgebra::Vector3::z()).angle(&down);
    let max_tilt = args.tilt_deg.to_radians();
    // The mark stands on a block on the table: a tip below it is no target (hpd refuses it).
    let on_a_block = |q: &hp_arm::Joints| {
        tilt(q) <= max_tilt && arm.tip_position(q).z * 1e3 >= MIN_TARGET_HEIGHT_MM
    };
    let sample = |rng: &mut ChaCha8Rng| -> Result<hp_arm::Joints> {
        for _ in 0..100_000 {
            let mut q = sample_configuration(rng, &inner);
            if on_a_block(&q) {
                return Ok(q);
            }
            // Most samples point elsewhere: wrists 1 and 2 turn the needle down
            // (q2 + q3 + q4 = -270°, q5 = 90°), give or take the tilt.
            let t = args.tilt_deg.min(30.0);
            q[3] = (-270f64 + rng.gen_range(-t..=t)).to_radians() - q[1] - q[2];
            q[4] = (90f64 + rng.gen_range(-t..=t)).to_radians();
            if inner.contains(&q) && on_a_block(&q) {
                return Ok(q);
            }
        }
        bail!(
            "no configuration with the needle within {}° of straight down and the tip at \
             least {MIN_TARGET_HEIGHT_MM} mm above the table",
            args.tilt_deg
        )
    };
    let controllers: Vec<Controller> = match args.controller {
        Controller::Pbvs => vec![Controller::Learned, Controller::Pbvs],
        Controller::Learned => vec![Controller::Learned],
    };
    // Each target's reaches: a controller and whether the reach is recorded.
    let runs: Vec<(Controller, bool)> = if args.record_budget {
        if controllers.len() > 1 {
            bail!(
                "--record-budget compares one controller with itself: leave out --controller pbvs"
            );
        }
        vec![(controllers[0], false), (controllers[0], true)]
    } else {
        controllers
            .iter()
            .map(|c| (*c, args.record.is_some()))
            .collect()
    };
    let mut tallies: Vec<Tally> = runs.iter().map(|_| Tally::default()).collect();
    let bench = Bench {
        args: &args,
        socket: &socket,
        control,
        min_disp_mm,
    };
    let mut skipped = 0usize;
    for k in 0..args.targets {
        // A target whose block stands where hpd finds no way onto its face that clears the
        // cell's limits (a tall block against the arm) is drawn again, and counted.
        let truth_mm = loop {
            let q = sample(&mut rng)?;
            let p = arm.tip_position(&q) * 1e3;
            let truth_mm = [p.x, p.y, p.z];
            make_room(&socket, &arm, &truth_mm)?;
            if has_a_way(&socket, &truth_mm)? {
                break truth_mm;
            }
            skipped += 1;
            if skipped > 10 * args.targets {
                bail!("no way onto the face of {skipped} targets' blocks: is the cell blocked?");
            }
            if !args.json {
                eprintln!(
                    "target {:>3}: no safe way onto this block's face; drawn again",
                    k + 1
                );
            }
        };
        mock(
            control,
            json!({"cmd": "place_target", "id": "a1", "position_mm": truth_mm}),
        )?;
        let dir = loop {
            let d: [f64; 3] = std::array::from_fn(|_| rng.gen_range(-1.0..=1.0));
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if n > 1e-3 && n <= 1.0 {
                // The estimate is off in any direction but into the block: a target taught
                // with the tip above its mark. hpd refuses one inside the block's keep-out
                // box deeper than the face allowance.
                break [d[0] / n, d[1] / n, d[2].abs() / n];
            }
        };
        let e = args.estimate_error_mm * rng.gen_range(0.0..=1.0f64);
        let estimate: Vec<f64> = (0..3).map(|i| truth_mm[i] + dir[i] * e).collect();
        // Every controller starts this target from the same pose, on the grid.
        let start_deg = start_pose(&socket, args.resolution)?;
        // With --record-budget the recorded reach goes first on every other target, so
        // that neither kind always comes second.
        let mut order: Vec<usize> = (0..runs.len()).collect();
        if args.record_budget && k % 2 == 1 {
            order.reverse();
        }
        for (n, &i) in order.iter().enumerate() {
            let (c, record) = runs[i];
            if n > 0 {
                move_to(&socket, &start_deg)?;
            }
            let label = if args.record_budget {
                let what = if record { "recorded" } else { "plain" };
                format!("target {:>3} {what:>8}", k + 1)
            } else if controllers.len() > 1 {
                format!("target {:>3} {c:>7}", k + 1)
            } else {
                format!("target {:>3}", k + 1)
            };
            let target = BenchTarget {
                estimate: &estimate,
                truth_mm,
            };
            reach_one(&bench, (c, record), &target, &label, &mut tallies[i])?;
        }
    }
    let reports: Vec<(Controller, Value)> = runs
        .iter()
        .zip(&tallies)
        .map(|((c, _), t)| (*c, t.report(&args, min_disp_mm)))
        .collect();
    let mut result = reports[0].1.clone();
    if args.record_budget {
        result["record_budget"] = record_budget(&tallies[0], &tallies[1], &reports);
    }
    if args.live_viewers.is_some() {
        let r = status(&socket)?.record;
        result["recorder"] = serde_json::to_value(&r).context("encode the recorder")?;
    }
    // Targets drawn again because hpd found no way onto their block's face.
    result["skipped_targets"] = skipped.into();
    if controllers.len() > 1 {
        result["controllers"] = reports
            .iter()
            .map(|(c, r)| (c.name().to_string(), r.clone()))
            .collect::<serde_json::Map<_, _>>()
            .into();
    }
    if let Some(path) = &args.plot {
        let chart = crate::bench_plot::BenchChart {
            title: format!(
                "reach bench: {} targets, {}°, {}, seed {}, coarse estimate within {} mm",
                args.targets,
                args.resolution,
                if args.blind { "blind" } else { "stereo" },
                args.seed,
                args.estimate_error_mm
            ),
            min_displacement_mm: min_disp_mm,
            series: runs
                .iter()
                .zip(&tallies)
                .map(|((c, record), t)| crate::bench_plot::Series {
                    name: if args.record_budget {
                        format!(
                            "{} {}",
                            c.name(),
                            if *record { "recorded" } else { "plain" }
                        )
                    } else {
                        c.name().to_string()
                    },
                    errors_mm: t.errors_mm.clone(),
                    iterations: t.iterations.iter().map(|i| *i as u32).collect(),
                })
                .collect(),
        };
        hp_daemon::plot::save(&chart, path)?;
        if !args.json {
            eprintln!("plot written to {}", path.display());
        }
    }
    if args.json {
        println!("{result}");
    } else if controllers.len() > 1 {
        print_side_by_side(&reports);
    } else {
        println!(
            "{}",
            serde_json::to_string_pretty(&result).context("encode")?
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// One controller's reaches: what the bench reports of them.
#[derive(Debug, Default)]
struct Tally {
    errors_mm: Vec<f64>,
    reach_s: Vec<f64>,
    iterations: Vec<f64>,
    ok: usize,
    failed: usize,
    /// Reaches hpd declared reached whose true error is over the threshold.
    false_successes: usize,
    /// Reaches hpd ended "not confirmed" (a residual below the threshold it did not
    /// believe).
    not_confirmed: usize,
    /// Reaches hpd declared reached.
    declared: usize,
    /// Reaches refused before motion because the goal on the grid lies inside the target's
    /// block (beyond the face allowance).
    refused: usize,
    /// Per reach that ended with a result: seconds moving, measuring, computing, waiting.
    phases: Vec<[f64; 4]>,
    /// Per reach: the motion time over the time-optimal profile of its moves.
    motion_over_optimal: Vec<f64>,
    /// Per reach: the share of its time the arm was not moving.
    non_motion_share: Vec<f64>,
}

impl Tally {
    fn add_result(&mut self, r: &ReachResult) {
        let t = &r.times;
        self.phases
            .push([t.moving_s, t.measuring_s, t.computing_s, t.waiting_s]);
        if r.optimal_motion_s > 0.0 {
            self.motion_over_optimal
                .push(t.moving_s / r.optimal_motion_s);
        }
        if r.elapsed_s > 0.0 {
            self.non_motion_share.push(1.0 - t.moving_s / r.elapsed_s);
        }
    }

    fn report(&self, args: &BenchReachArgs, min_disp_mm: f64) -> Value {
        let n = self.errors_mm.len().max(1) as f64;
        let phase = |i: usize| median(&self.phases.iter().map(|p| p[i]).collect::<Vec<_>>());
        json!({
            "targets": self.errors_mm.len(),
            "resolution_deg": args.resolution,
            "mode": if args.blind { "blind" } else { "stereo" },
            "min_displacement_mm": min_disp_mm,
            "mean_true_mm": self.errors_mm.iter().sum::<f64>() / n,
            "median_true_mm": median(&self.errors_mm),
            "worst_true_mm": self.errors_mm.iter().cloned().fold(0.0, f64::max),
            "success_rate": self.ok as f64 / n,
            "mean_iterations": self.iterations.iter().sum::<f64>() / n,
            "failed_reaches": self.failed,
            "declared_reached": self.declared,
            "false_successes": self.false_successes,
            "not_confirmed": self.not_confirmed,
            "refused_goal_in_block": self.refused,
            "median_reach_s": median(&self.reach_s),
            "mean_reach_s": self.reach_s.iter().sum::<f64>() / n,
            "median_moving_s": phase(0),
            "median_measuring_s": phase(1),
            "median_computing_s": phase(2),
            "median_waiting_s": phase(3),
            "median_motion_over_optimal": median(&self.motion_over_optimal),
            "median_non_motion_share": median(&self.non_motion_share),
        })
    }
}

/// What recording costs: the reach times of the same targets from the same start poses,
/// recorded and not.
fn record_budget(plain: &Tally, recorded: &Tally, reports: &[(Controller, Value)]) -> Value {
    let (p, r) = (median(&plain.reach_s), median(&recorded.reach_s));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    // Target by target (both reaches of a target moved from the same pose to the same
    // mark), the ratio's median: less sensitive to one long reach than the medians' ratio.
    let paired: Vec<f64> = plain
        .reach_s
        .iter()
        .zip(&recorded.reach_s)
        .map(|(a, b)| b / a)
        .collect();
    json!({
        "median_reach_s_plain": p,
        "median_reach_s_recorded": r,
        "median_ratio": r / p,
        "mean_reach_s_plain": mean(&plain.reach_s),
        "mean_reach_s_recorded": mean(&recorded.reach_s),
        "mean_ratio": mean(&recorded.reach_s) / mean(&plain.reach_s),
        // Only when no reach of either kind was refused (else the pairs would not match).
        "median_paired_ratio": (plain.reach_s.len() == recorded.reach_s.len()).then(|| median(&paired)),
        "mean_iterations_plain": reports[0].1["mean_iterations"],
        "mean_iterations_recorded": reports[1].1["mean_iterations"],
        "budget_ratio": 1.05,
    })
}

/// The median, NaN of nothing.
fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The arm's joints now, on the bench's grid (°), through hpd.
fn start_pose(socket: &Path, resolution_deg: f64) -> Result<Vec<f64>> {
    let replies = request(socket, &Request::Status)?;
    let Some(Reply::Status(s)) = replies.last() else {
        bail!("hpd answered status with {:?}", replies.last());
    };
    let q = s.q_deg.context("hpd has no robot state")?;
    Ok(q.iter()
        .map(|v| (v / resolution_deg).round() * resolution_deg)
        .collect())
}

/// Sends the arm home (a gated move) when the block about to be put under `truth_mm` would
/// stand where a part of the tool is now: the mock moves blocks through arms, a cell
/// does not.
fn make_room(socket: &Path, arm: &Arm, truth_mm: &[f64; 3]) -> Result<()> {
    let replies = request(socket, &Request::Status)?;
    let Some(Reply::Status(s)) = replies.last() else {
        bail!("hpd answered status with {:?}", replies.last());
    };
    let q = hp_arm::joints_from_deg(&s.q_deg.context("hpd has no robot state")?);
    let config = hp_daemon::LimitsConfig {
        keep_out: vec![block_at(truth_mm)],
        ..Default::default()
    };
    let limits = hp_daemon::limits::CartesianLimits::new(&config, *arm);
    if limits.check_target(&q, &q).is_ok() {
        return Ok(());
    }
    match request(socket, &Request::Home)?.last() {
        Some(Reply::Done { .. }) => Ok(()),
        other => bail!("homing to make room for the next block: {other:?}"),
    }
}

/// Whether hpd plans a way onto the mark at `truth_mm` with its block in place (a dry run:
/// nothing moves); a refusal by the gate's Cartesian rules is no way.
fn has_a_way(socket: &Path, truth_mm: &[f64; 3]) -> Result<bool> {
    let replies = request(
        socket,
        &Request::Reach {
            target_mm: truth_mm.to_vec(),
            target: None,
            resolution_deg: None,
            threshold_mm: None,
            blind: Some(true),
            max_iterations: None,
            controller: None,
            dry_run: Some(true),
            keep_out: Some(vec![block_at(truth_mm)]),
            record: None,
        },
    )?;
    match replies.last() {
        Some(Reply::Plan(_)) => Ok(true),
        Some(Reply::Error { message, .. })
            if ["safety-plane", "keep-in", "keep-out"]
                .iter()
                .any(|r| message.contains(&format!("rule {r}"))) =>
        {
            Ok(false)
        }
        other => bail!("planning a target: {other:?}"),
    }
}

/// Back to `q_deg` through hpd (a gated move-joints).
fn move_to(socket: &Path, q_deg: &[f64]) -> Result<()> {
    let replies = request(
        socket,
        &Request::MoveJoints {
            q_deg: q_deg.to_vec(),
        },
    )?;
    match replies.last() {
        Some(Reply::Done { .. }) => Ok(()),
        other => bail!("moving back to the start pose {q_deg:?}: {other:?}"),
    }
}

/// What every reach of a bench shares.
struct Bench<'a> {
    args: &'a BenchReachArgs,
    socket: &'a Path,
    /// The mock's control port.
    control: u16,
    min_disp_mm: f64,
}

/// The bench world's block with its mark at `truth_mm` (the mock moves it there with the
/// target): 40 mm square, standing on the table. Sent with each reach as a keep-out box.
fn block_at(truth_mm: &[f64; 3]) -> hp_daemon::BoxSpec {
    let h = truth_mm[2].max(1.0) * 1e-3;
    hp_daemon::BoxSpec {
        name: "block-a".into(),
        center_m: [
            truth_mm[0] * 1e-3,
            truth_mm[1] * 1e-3,
            truth_mm[2] * 1e-3 - h / 2.0,
        ],
        size_m: [0.04, 0.04, h],
        yaw_rad: 0.0,
    }
}

/// A target: where hpd is told it is, and where the mock put it.
struct BenchTarget<'a> {
    estimate: &'a [f64],
    truth_mm: [f64; 3],
}

/// One reach of `target` from its estimate, with its true error.
fn reach_one(
    bench: &Bench<'_>,
    (controller, record): (Controller, bool),
    target: &BenchTarget<'_>,
    label: &str,
    tally: &mut Tally,
) -> Result<()> {
    let Bench {
        args,
        socket,
        control,
        min_disp_mm,
    } = *bench;
    let (estimate, truth_mm) = (target.estimate, &target.truth_mm);
    let t0 = Instant::now();
    let replies = request(
        socket,
        &Request::Reach {
            target_mm: estimate.to_vec(),
            target: None,
            resolution_deg: Some(args.resolution),
            threshold_mm: None,
            blind: args.blind.then_some(true),
            max_iterations: None,
            controller: Some(controller),
            dry_run: None,
            keep_out: Some(vec![block_at(truth_mm)]),
            record: record.then_some(true),
        },
    )?;
    let took = t0.elapsed().as_secs_f64();
    let mut measured_mm = None;
    let mut recording: Option<String> = None;
    let mut failed;
    let mut declared = false;
    match replies.last() {
        Some(Reply::Reach(r)) => {
            tally.iterations.push(f64::from(r.iterations));
            measured_mm = Some(r.measured_residual_mm);
            tally.add_result(r);
            recording.clone_from(&r.recording);
            failed = !r.ok;
            declared = r.ok;
            tally.declared += usize::from(r.ok);
            tally.not_confirmed += usize::from(r.not_confirmed.is_some());
        }
        Some(Reply::Error {
            message,
            refused,
            recording: recorded,
            ..
        }) => {
            recording.clone_from(recorded);
            if *refused && !message.contains("rule keep-out: the target") {
                bail!("{label}: {message}");
            }
            if *refused {
                // The goal on the grid, not the estimate, inside the block beyond the face
                // allowance (the 1° grid is coarse): refused before any motion, counted
                // apart, no true error.
                tally.refused += 1;
                if !args.json {
                    eprintln!("{label}: refused before motion: {message}");
                }
                return Ok(());
            }
            // A reach that moved and then failed counts, with its true error.
            failed = true;
            tally.failed += 1;
            tally.iterations.push(0.0);
            if !args.json {
                eprintln!("{label}: {message}");
            }
        }
        other => bail!("{label}: unexpected reply {other:?}"),
    }
    let truth = mock(control, json!({"cmd": "truth"}))?;
    if !args.json && matches!(replies.last(), Some(Reply::Error { .. })) {
        // Where it stopped, to replay the failed measurement on a mock render.
        eprintln!(
            "{label}: stopped at q_deg {} flange_mm {} with the target at {:?} mm",
            truth["q_deg"], truth["flange_mm"], truth_mm
        );
    }
    let tip = vec3(&truth["tip_mm"])?;
    let err = (0..3)
        .map(|i| (tip[i] - truth_mm[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    if err < min_disp_mm {
        tally.ok += 1;
    } else {
        failed = true;
        if declared {
            // Declared reached, truly not: the one outcome worse than a failure.
            tally.false_successes += 1;
            if !args.json {
                eprintln!("{label}: FALSE SUCCESS: declared reached, true error {err:.3} mm");
            }
        }
    }
    keep_or_delete(args, recording.as_deref(), failed)?;
    tally.errors_mm.push(err);
    tally.reach_s.push(took);
    if !args.json {
        // The measured residual beside the true error: a gap between them is the
        // camera's (or, blind, the model's) error; equal ones are where the loop stopped.
        let measured = measured_mm.map_or("—".to_string(), |m| format!("{m:.3} mm"));
        // Blind, hpd's residual is the model's prediction, not a measurement.
        let what = if args.blind { "predicted" } else { "measured" };
        eprintln!("{label}: true error {err:.3} mm, {what} {measured}, in {took:.2} s");
    }
    Ok(())
}

/// The controllers' figures in columns, one row a figure.
fn print_side_by_side(reports: &[(Controller, Value)]) {
    let rows = [
        ("mean true error (mm)", "mean_true_mm", 3),
        ("median true error (mm)", "median_true_mm", 3),
        ("worst true error (mm)", "worst_true_mm", 3),
        ("success rate", "success_rate", 3),
        ("failed reaches", "failed_reaches", 0),
        ("false successes", "false_successes", 0),
        ("not confirmed", "not_confirmed", 0),
        ("mean iterations", "mean_iterations", 2),
        ("median reach (s)", "median_reach_s", 2),
        ("median moving (s)", "median_moving_s", 2),
        ("median measuring (s)", "median_measuring_s", 2),
        ("median computing (s)", "median_computing_s", 3),
        ("median waiting (s)", "median_waiting_s", 3),
        ("motion / time-optimal", "median_motion_over_optimal", 2),
        ("share not moving", "median_non_motion_share", 2),
    ];
    print!("{:<24}", "");
    for (c, _) in reports {
        print!("{:>12}", c.name());
    }
    println!();
    for (name, key, digits) in rows {
        print!("{name:<24}");
        for (_, r) in reports {
            let v = r[key].as_f64().unwrap_or(f64::NAN);
            print!("{v:>12.digits$}");
        }
        println!();
    }
}
