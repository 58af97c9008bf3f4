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
        /// A constant action `u1,u2,u3` instead of uniform random ones
        /// (`python/bench.py` steps 0.3,-0.2,1.0).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        action: Option<Vec<f32>>,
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
            action,
        } => {
            let s = load_scenario(&path)?;
            let action = match action.as_deref() {
                None => None,
                Some(&[a, b, c]) if [a, b, c].iter().all(|x| x.is_finite()) => Some([a, b, c]),
                Some(v) => anyhow::bail!("--action {v:?}: allowed three finite numbers u1,u2,u3"),
            };
            let b = bench::env_steps(&s, steps, action)?;
            let acted = action.map_or("uniform random actions".to_owned(), |a| {
                format!("the constant action {a:?}")
            });
            emitln(&format!(
                "env: {} steps in {:.3} s = {:.0} steps/s ({:.1} ns/step), N = {}, channel {:?}, observation {:?}, {acted}",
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
