//! hpctl: the command line of hpreach, for people and scripts.
//!
//! Glue only: each subcommand parses into typed values, runs, and maps the outcome to an
//! exit code — 0 success, 1 "done but not good enough" (e.g. a reach that missed its
//! threshold), 2 a refused or malformed request, with a one-line reason on stderr.

mod kin;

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
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) => return report_parse_error(err),
    };
    let result = match cli.command {
        Command::Kin(cmd) => kin::run(cmd),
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
