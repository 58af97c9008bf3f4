//! What the CLI test files share.

use std::process::{Command, Output};

/// Runs the `aerocharge` binary with `args` and waits for it.
pub fn aerocharge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aerocharge"))
        .args(args)
        .output()
        .expect("the binary runs")
}
