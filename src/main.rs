//! The `rally` binary: parse the command line, run it, and turn any error into one line
//! `rally: ...` on stderr with exit code 2. A closed stdout (`rally eval | head`) is not an error.

use std::io::{self, Write};
use std::process::ExitCode;

use clap::Parser;
use rally::cli::{self, Cli};

fn main() -> ExitCode {
    let parsed = match Cli::try_parse() {
        Ok(parsed) => parsed,
        Err(err) => {
            let (msg, code) = cli::clap_error_message(&err);
            if code == 0 {
                let _ = write!(io::stdout(), "{msg}");
            } else {
                let _ = writeln!(io::stderr(), "{}", msg.trim_end());
            }
            return ExitCode::from(code);
        }
    };
    match cli::run(parsed) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) if cli::is_broken_pipe(&err) => ExitCode::SUCCESS,
        Err(err) => {
            let _ = writeln!(io::stderr(), "rally: {}", rally::check::one_line(&format!("{err:#}")));
            ExitCode::from(2)
        }
    }
}
