//! hpctl: the command line of hpreach, for people and scripts.
//!
//! Glue only: each subcommand parses into typed values, runs, and maps the outcome to an
//! exit code (see `hp_daemon::cli`) — 0 success, 1 "done but not good enough" (e.g. a
//! reach that missed its threshold), 2 a refused or malformed request, with a one-line
//! reason on stderr. The benches and recordings on the simulated cell are `hpreach-sim`'s
//! (crate `hp-sim`): hpctl contains no simulator.

mod calib;
mod calib_live;
mod calib_pictures;
mod calib_zed;
mod camera;
mod control;
mod dashboard;
mod doctor;
mod journal;
mod journal_plot;
mod kin;
mod mark;
mod rtde;
mod target;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "hpctl",
    version,
    about = "Command line of hpreach: high-precision reaching with a UR3 and a stereo camera"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Offline kinematics of the arm model (degrees in, millimetres out).
    #[command(subcommand)]
    Kin(kin::KinCommand),
    /// Stereo, hand-eye and needle-tip calibration from recorded data, or the stereo part
    /// from a ZED's factory file.
    #[command(subcommand)]
    Calib(calib::CalibCommand),
    /// The camera through hpd: `snapshot` writes both eyes as PNG, with --overlay the
    /// detection drawn on them (also from a capture folder with --from).
    #[command(subcommand)]
    Camera(camera::CameraCommand),
    /// Put the needle tip on a target (X Y Z in millimetres, robot base frame, or the NAME
    /// of a target taught with `hpctl target add`), through hpd.
    Reach(control::ReachArgs),
    /// Named targets (add, list, remove, kept by hpd) and the printable mark (print).
    #[command(subcommand)]
    Target(target::TargetCommand),
    /// hpd's state: robot, learner, activity.
    Status(control::SocketArgs),
    /// Where the needle tip is: the joints (°), the tip and the flange (mm, base frame, hpd's
    /// model with the calibrated needle) and the modes in words.
    Where(control::SocketArgs),
    /// Stop any motion or reach at once (stopj).
    Stop(control::SocketArgs),
    /// Move to hpd's configured home position (gated, in steps of at most 10°);
    /// `--from-outside` when the arm is outside the working ranges.
    Home(control::HomeArgs),
    /// Move to six joint positions (degrees), gated.
    MoveJoints(control::MoveJointsArgs),
    /// After a stop: the controller's state in words, what hpd did about it (unlock with
    /// --unlock, power on with --power-on), and whether hpd is ready; exit 1 when a person
    /// must act, and what they must do.
    Recover(control::RecoverArgs),
    /// Talk RTDE (30004) or send URScript (30001) directly to a controller.
    #[command(subcommand)]
    Rtde(rtde::RtdeCommand),
    /// One dashboard (29999) command, its reply on stdout.
    Dashboard(dashboard::DashboardArgs),
    /// Bring-up check of the cell, step by step: the robot's ports and modes, the speed
    /// slider, then hpd's camera, calibration, learner, journal and limits; one line each
    /// (ok, warn, skip or FAIL, with what to do); exit 1 when any check failed.
    Doctor(doctor::DoctorArgs),
    /// The reach journal: the last reaches, or one iteration by iteration, or `plot` one
    /// (read from the file, so it works while hpd is down).
    Journal(journal::JournalArgs),
}

fn main() -> ExitCode {
    hp_daemon::cli::run("hpctl", |cli: Cli| match cli.command {
        Command::Kin(cmd) => kin::run(cmd),
        Command::Calib(cmd) => calib::run(cmd),
        Command::Camera(cmd) => camera::run(cmd),
        Command::Reach(args) => control::reach(args),
        Command::Target(cmd) => target::run(cmd),
        Command::Status(args) => control::status(args),
        Command::Where(args) => control::where_is(args),
        Command::Stop(args) => control::stop(args),
        Command::Home(args) => control::home(args),
        Command::Recover(args) => control::recover(args),
        Command::MoveJoints(args) => control::move_joints(args),
        Command::Rtde(cmd) => rtde::run(cmd),
        Command::Dashboard(args) => dashboard::run(args),
        Command::Doctor(args) => doctor::run(args),
        Command::Journal(args) => journal::run(args),
    })
}
