//! The `wac` binary: parse the command line, run, print one-line errors, exit with a code.
//!
//! Exit codes: 0 success, 1 failure, 2 bad usage, configuration or input. A closed output pipe
//! (`wac sim | head`) counts as success.

use std::process::ExitCode;

fn main() -> ExitCode {
    match wac::cli::run() {
        Ok(code) => code,
        Err(wac::Error::Io { source, .. }) if source.kind() == std::io::ErrorKind::BrokenPipe => {
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("wac: error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
