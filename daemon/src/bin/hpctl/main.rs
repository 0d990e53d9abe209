//! hpctl: the command line of hpreach, for people and scripts.
//!
//! Glue only: each subcommand parses into typed values, runs, and maps the outcome to an
//! exit code — 0 success, 1 "done but not good enough" (e.g. a reach that missed its
//! threshold), 2 a refused or malformed request, with a one-line reason on stderr.

mod bench_reach;
mod bench_stereo;
mod calib;
mod calib_live;
mod control;
mod dashboard;
mod kin;
mod rtde;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Exit code for a request refused before anything ran (bad input, unknown model …).
pub const EXIT_REFUSED: u8 = 2;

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
    /// Stereo, hand-eye and needle-tip calibration from recorded data.
    #[command(subcommand)]
    Calib(calib::CalibCommand),
    /// Benchmarks with known truth (mock renders).
    #[command(subcommand)]
    Bench(bench_reach::BenchCommand),
    /// Put the needle tip on a target (millimetres, robot base frame), through hpd.
    Reach(control::ReachArgs),
    /// hpd's state: robot, learner, activity.
    Status(control::SocketArgs),
    /// Stop any motion or reach at once (stopj).
    Stop(control::SocketArgs),
    /// Move to hpd's configured home position (gated, in steps of at most 10°).
    Home(control::SocketArgs),
    /// Move to six joint positions (degrees), gated.
    MoveJoints(control::MoveJointsArgs),
    /// Talk RTDE (30004) or send URScript (30001) directly to a controller.
    #[command(subcommand)]
    Rtde(rtde::RtdeCommand),
    /// One dashboard (29999) command, its reply on stdout.
    Dashboard(dashboard::DashboardArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) => return report_parse_error(err),
    };
    let result = match cli.command {
        Command::Kin(cmd) => kin::run(cmd),
        Command::Calib(cmd) => calib::run(cmd),
        Command::Bench(cmd) => bench_reach::run(cmd),
        Command::Reach(args) => control::reach(args),
        Command::Status(args) => control::status(args),
        Command::Stop(args) => control::stop(args),
        Command::Home(args) => control::home(args),
        Command::MoveJoints(args) => control::move_joints(args),
        Command::Rtde(cmd) => rtde::run(cmd),
        Command::Dashboard(args) => dashboard::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            // One line: the error and its causes, outermost first.
            let chain: Vec<String> = err.chain().map(|c| c.to_string()).collect();
            eprintln!("hpctl: {}", chain.join(": "));
            ExitCode::from(EXIT_REFUSED)
        }
    }
}

/// Help and version go to stdout with exit 0; a malformed command line is one line on
/// stderr and exit code 2, so scripts can rely on both.
fn report_parse_error(err: clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    match err.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            let _ = err.print();
            ExitCode::SUCCESS
        }
        ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            // `hpctl` alone, or a command group without its subcommand: help, but an error.
            eprint!("{}", err.render());
            ExitCode::from(EXIT_REFUSED)
        }
        _ => {
            let text = err.to_string();
            let first = text
                .lines()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("invalid command line");
            eprintln!("hpctl: {}", first.trim_start_matches("error: "));
            ExitCode::from(EXIT_REFUSED)
        }
    }
}
