//! `aerocharge`: the command line over `aerocharge-train`. It parses
//! arguments, dispatches to one function per subcommand ([`cli`]), and turns
//! every error into one line on stderr and a non-zero exit.

use std::process::ExitCode;

use clap::Parser;

mod cli;

fn main() -> ExitCode {
    match cli::run(cli::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
