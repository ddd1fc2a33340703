//! `tosc`: the TOSC Inspector command line (and, later, the app).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = tosc::cli::Cli::parse();
    tosc::cli::init_logging(&cli.global);
    match tosc::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // The whole context chain on one line: "cannot read X: malformed ...".
            eprintln!("error: {}", tosc::cli::error_message(&err));
            ExitCode::FAILURE
        }
    }
}
