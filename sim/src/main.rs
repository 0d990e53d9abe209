//! hpreach-sim: the tools that need the simulated cell (mock-ur3 and its ZED Mini), kept
//! out of hpd and hpctl so a cell PC carries no simulated UR3.
//!
//! - `bench reach`: reaches through hpd against the mock, the true final error read back
//!   from it (`--spawn` starts an isolated mock-ur3, hp-learner serve and hpd); `--plot`
//!   draws it.
//! - `bench stereo`: the stereo measurement on mock renders with known truth.
//! - `calib record-mock`: a capture folder from mock renders, for `hpctl calib`.
//!
//! Exit codes as hpctl's (see `hp_daemon::cli`): 0 success, 1 done but not good enough,
//! 2 refused, with a one-line reason on stderr.

mod bench_plot;
mod bench_reach;
mod bench_stereo;
mod calib;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "hpreach-sim",
    version,
    about = "hpreach on the simulated cell: benches with known truth and mock calibration recordings"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
// Parsed once per run: the size of the bench's options costs nothing.
#[allow(clippy::large_enum_variant)]
enum Command {
    /// Benchmarks with known truth (mock renders).
    #[command(subcommand)]
    Bench(bench_reach::BenchCommand),
    /// Calibration data recorded on the simulated cell.
    #[command(subcommand)]
    Calib(calib::CalibCommand),
}

fn main() -> ExitCode {
    hp_daemon::cli::run("hpreach-sim", |cli: Cli| match cli.command {
        Command::Bench(cmd) => bench_reach::run(cmd),
        Command::Calib(cmd) => calib::run(cmd),
    })
}
