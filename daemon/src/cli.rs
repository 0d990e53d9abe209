//! The exit-code contract of hpreach's command lines (hpctl, hpreach-sim): 0 success,
//! 1 "done but not good enough" (e.g. a reach that missed its threshold), 2 a refused or
//! malformed request, with a one-line reason on stderr. One place, so every command line
//! keeps it the same way.

use std::process::ExitCode;

use clap::Parser;

/// Exit code for a request refused before anything ran (bad input, unknown model …).
pub const EXIT_REFUSED: u8 = 2;

/// Parses the command line as `C`, runs it, and maps the outcome to an exit code; an
/// error is one line on stderr, `name: ` and the error with its causes, outermost first.
pub fn run<C: Parser>(name: &str, run: impl FnOnce(C) -> anyhow::Result<ExitCode>) -> ExitCode {
    let cli = match C::try_parse() {
        Ok(cli) => cli,
        Err(err) => return report_parse_error(name, err),
    };
    match run(cli) {
        Ok(code) => code,
        Err(err) => {
            let chain: Vec<String> = err.chain().map(|c| c.to_string()).collect();
            eprintln!("{name}: {}", chain.join(": "));
            ExitCode::from(EXIT_REFUSED)
        }
    }
}

/// Help and version go to stdout with exit 0; a malformed command line is clap's message on
/// stderr (its first line starts with `name: `) and exit code 2, so scripts can rely on both.
fn report_parse_error(name: &str, err: clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    match err.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            let _ = err.print();
            ExitCode::SUCCESS
        }
        ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            // The command alone, or a command group without its subcommand: help, but an
            // error.
            eprint!("{}", err.render());
            ExitCode::from(EXIT_REFUSED)
        }
        _ => {
            // clap's whole message: what is wrong, the argument it names, its "did you
            // mean" or "to pass '-inf' as a value" tip and the usage line.
            let text = err.to_string();
            let text = text.trim();
            eprintln!("{name}: {}", text.strip_prefix("error: ").unwrap_or(text));
            ExitCode::from(EXIT_REFUSED)
        }
    }
}
