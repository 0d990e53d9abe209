//! mock-ur3: a simulated UR3 controller (and, in [`camera`], a ZED Mini) that speaks the real
//! UR protocols, for tests, the demo, and anyone without a robot or URSim at hand.
//!
//! # Layout
//! - [`sim`]: the simulated controller, stepped tick by tick without sockets: true
//!   kinematics (nominal DH + a seeded calibration error), movej profiles under speed and
//!   acceleration limits, the joint-resolution grid, repeatability noise, hardware limits →
//!   protective stop, the power / brake / safety / program state machines, registers.
//! - [`script`]: the URScript subset: tokenizer, parser, stepped interpreter.
//! - [`world`]: blocks with target marks and a calibration board (TOML), the default world.
//! - [`recording`]: calibration recordings (board views, needle frames, pivot poses) with
//!   known truth, for `hpreach-sim calib record-mock`.
//! - [`MockUr3`]: binds the ports and runs the controller clock and the servers: RTDE
//!   (30004), primary (30001) and secondary (30002), dashboard (29999), all on the rtde
//!   crate's codec, the mock-only control port, and the camera's frame server, which renders
//!   the true scene (true flange pose, needle, blocks, board) whenever a frame is asked for.
//!   Every port admits clients under one [`AcceptPolicy`]: a cap per port and per peer
//!   address and an idle timeout, so a client that floods or holds connections keeps the
//!   others served.
//!
//! # The control port (JSON lines, loopback)
//! One JSON object per line in, one per line out (`"ok": true|false`, `"error"` on failure):
//! - `{"cmd":"truth"}` → `q_deg` (encoder joints = `actual_q`), `deflection_deg` (the hidden
//!   repeatability deflection), `tip_mm` (true needle tip: true kinematics at q + deflection),
//!   `flange_mm`, `targets` [`{id, block, position_mm, distance_mm}`], `nearest_target`,
//!   `nearest_target_distance_mm`, `robot_mode`, `safety_mode`, `program_state`, `timestamp`.
//! - `{"cmd":"world"}` → the whole world; `{"cmd":"dh"}` → nominal and true DH (θ, a, d, α).
//! - `{"cmd":"place_target","id":"a1","position_mm":[x,y,z]}`: moves a target (its block
//!   moves with it) or adds one on a new block.
//! - `{"cmd":"teleport","q_deg":[…6]}`: puts the arm there at once (tests only).
//! - Faults: `{"cmd":"drop_rtde"}` closes every RTDE connection; `{"cmd":"stall_rtde","ms":N}`
//!   suspends RTDE streaming for N ms (packages are skipped, not queued);
//!   `{"cmd":"protective_stop"}`; `{"cmd":"emergency_stop"}` / `{"cmd":"release_emergency_stop"}`;
//!   `{"cmd":"remote_control","on":false}` refuses programs (ERROR_CODE C210);
//!   `{"cmd":"speed_slider","fraction":0.5}` moves the pendant's speed slider.
//! - `{"cmd":"scripts"}` → the last 32 scripts received.
//!
//! # What the mock simplifies
//! Programs replaced or stopped by a fault stop the arm at once; a protective stop can be
//! unlocked at once (no 5 s wait), and is released 0.3 s after the unlock (programs are
//! refused until then, as on a controller); `movej` takes joint lists (no inverse kinematics); the
//! ERROR_CODE for "robot not ready" uses code 211, chosen by the mock.
//!
//! # Running and measuring it
//! `mock-ur3 --model ur3e --ports auto` prints its ports as one JSON line when ready and stops
//! on SIGINT/SIGTERM; `mock-ur3 bench --model ur3e --duration 60 --json` runs a mock as a
//! child process, streams the ur_rtde receive recipe at 500 Hz from it and reports the mock's
//! CPU use, packages lost, the client-side interval percentiles and the clock's own tick
//! intervals (the clock thread asks for SCHED_FIFO in the binary).
//!
//! # Example
//! ```no_run
//! # async fn demo() -> Result<(), hp_mock_robot::MockError> {
//! use hp_mock_robot::{MockConfig, MockUr3};
//! let mock = MockUr3::start(MockConfig::for_tests(hp_arm::RobotModel::Ur3e)).await?;
//! println!("{}", mock.ready_json()); // {"rtde":…,"primary":…,…}
//! mock.shutdown().await;
//! # Ok(()) }
//! ```
#![deny(missing_docs)]

mod accept;
pub mod camera;
mod camera_link;
mod control;
mod dashboard;
mod error;
mod primary;
pub mod realtime;
pub mod recording;
mod rtde_server;
pub mod script;
mod server;
pub mod sim;
pub mod world;

pub use accept::AcceptPolicy;
pub use camera_link::scene as world_scene;
pub use dashboard::{polyscope_version, SERIAL_NUMBER};
pub use error::MockError;
pub use primary::{kinematics_info, FramingError, ScriptFramer};
pub use server::{
    set_realtime_priority, sleep_lateness, urcontrol_version, ClockStats, MockConfig, MockUr3,
    PortMode, Ports, SleepStats, DEFAULT_CAMERA_PORT, DEFAULT_CONTROL_PORT,
};
