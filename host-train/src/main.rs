//! `aerocharge`: the command line over `aerocharge-train`. It parses
//! arguments, dispatches to one function per subcommand ([`cli`]), and turns
//! every error into one line on stderr and a non-zero exit.

use std::process::ExitCode;

use aerocharge_train::experiment::{ExperimentError, RESUMABLE};
use clap::Parser;

mod cli;

fn main() -> ExitCode {
    match cli::run(cli::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            // a grid cell stopped by a signal and checkpointed: 75
            // (EX_TEMPFAIL), so that a job script can tell "resume me" from
            // a failure
            let resumable = e
                .downcast_ref::<ExperimentError>()
                .is_some_and(|x| matches!(x, ExperimentError::Interrupted { .. }));
            if resumable {
                ExitCode::from(RESUMABLE)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
