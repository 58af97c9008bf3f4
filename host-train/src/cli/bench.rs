//! `bench env` and `bench train`: throughput, printed as measured.

use std::path::PathBuf;

use aerocharge_train::bench;
use anyhow::Result;
use clap::Subcommand;

use super::{emitln, load_scenario, train::AlgoName};

/// What `bench` measures.
#[derive(Subcommand)]
pub enum BenchCommand {
    /// Environment steps per second, single-threaded (N = 20, expected channel, paper observation by default).
    Env {
        /// Scenario TOML.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Steps to time.
        #[arg(long, default_value_t = 5_000_000, value_parser = clap::value_parser!(u64).range(1..))]
        steps: u64,
    },
    /// Updates per second at 256-256 and 64-64 (batch 256): SAC-PPV with GFLOP/s
    /// and end-to-end env steps/s, or another algorithm.
    Train {
        /// The algorithm.
        #[arg(long, value_enum, default_value = "sac-ppv")]
        algo: AlgoName,
        /// Updates to time per configuration.
        #[arg(long, default_value_t = 300)]
        updates: u64,
        /// Only these hidden widths (default: 256,256 then 64,64).
        #[arg(long, value_delimiter = ',')]
        hidden: Option<Vec<usize>>,
        /// Only this many threads (default: 1 then 2).
        #[arg(long)]
        threads: Option<usize>,
    },
}

/// Runs the benchmark.
pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Env {
            scenario: path,
            steps,
        } => {
            let s = load_scenario(&path)?;
            let b = bench::env_steps(&s, steps)?;
            emitln(&format!(
                "env: {} steps in {:.3} s = {:.0} steps/s ({:.1} ns/step), N = {}, channel {:?}, observation {:?}",
                b.steps, b.seconds, b.steps_per_s, b.ns_per_step, s.n_sensors, s.channel, s.observation
            ))
        }
        BenchCommand::Train {
            algo,
            updates,
            hidden,
            threads,
        } => {
            // the whole suite only when nothing narrows it
            let end_to_end = hidden.is_none() && threads.is_none();
            let threads = threads.map_or(vec![1, 2], |t| vec![t]);
            let widths = hidden.map_or(vec![vec![256, 256], vec![64, 64]], |h| vec![h]);
            let mut failed = Ok(());
            bench::train_suite(algo.preset(), updates, &widths, &threads, end_to_end, |l| {
                if failed.is_ok() {
                    failed = emitln(&l);
                }
            })?;
            failed
        }
    }
}
