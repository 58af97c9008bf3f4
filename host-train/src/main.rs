//! `aerocharge`: the command line over `aerocharge-train`. It parses
//! arguments, dispatches, and turns every error into one line on stderr
//! and a non-zero exit.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use aerocharge_train::{bench, evaluate, policy, scenario_file, trace};
use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "aerocharge",
    version,
    about = "UAV wireless power transfer and data collection from batteryless sensors"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the effective scenario as TOML, every default included.
    Scenario {
        /// Scenario TOML (missing keys take MODEL.md's defaults).
        #[arg(long)]
        scenario: Option<PathBuf>,
    },
    /// Run one episode from an action CSV (header u1,u2,u3) and write a per-slot CSV.
    Trace {
        /// Scenario TOML.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Action CSV, one row per slot, values in [-1, 1].
        #[arg(long)]
        actions: PathBuf,
        /// Episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output CSV (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Evaluate a policy over episodes and print mean and 95 % CI of each metric.
    Evaluate {
        /// Policy: tour, greedy, random or hover.
        #[arg(long)]
        policy: String,
        /// Number of episodes (seeds seed, seed+1, ...).
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// Scenario TOML.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// First episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Write the summary and every episode as JSON.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Throughput benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Environment steps per second, single-threaded (N = 20, expected channel, paper observation by default).
    Env {
        /// Scenario TOML.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Steps to time.
        #[arg(long, default_value_t = 5_000_000)]
        steps: u64,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Scenario { scenario } => {
            let s = scenario_file::load(scenario.as_deref())?;
            print!("{}", scenario_file::to_toml(&s));
        }
        Command::Trace {
            scenario,
            actions,
            seed,
            out,
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            let a = trace::read_actions(&actions)?;
            let m = match &out {
                Some(path) => {
                    let file = std::fs::File::create(path)
                        .with_context(|| format!("{}: cannot create", path.display()))?;
                    trace::run_trace(&s, &a, seed, file, &actions, path)?
                }
                None => trace::run_trace(
                    &s,
                    &a,
                    seed,
                    std::io::stdout().lock(),
                    &actions,
                    Path::new("stdout"),
                )?,
            };
            eprintln!(
                "{} slots: f1 = {:.1} bit, f2 = {:.1} J, f1/f2 = {:.4} bit/J, data = {:.1} bit, jain = {:.4}",
                m.slots, m.f1, m.f2, m.f1_over_f2, m.total_data_bits, m.final_jain
            );
        }
        Command::Evaluate {
            policy: name,
            episodes,
            scenario,
            seed,
            out,
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            let Some(mut p) = policy::baseline(&name) else {
                bail!(
                    "--policy `{name}`: unknown policy; choose one of {}",
                    policy::BASELINES.join(", ")
                );
            };
            if episodes == 0 {
                bail!("--episodes must be at least 1");
            }
            let bar = progress(episodes as u64, "episodes");
            let e = evaluate::evaluate(&s, &name, p.as_mut(), episodes, seed, || bar.inc(1))?;
            bar.finish_and_clear();
            print!("{}", e.table());
            if let Some(path) = out {
                let json = serde_json::to_string_pretty(&e)?;
                std::fs::write(&path, json)
                    .with_context(|| format!("{}: cannot write", path.display()))?;
            }
        }
        Command::Bench {
            what: BenchCommand::Env { scenario, steps },
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            if steps == 0 {
                bail!("--steps must be at least 1");
            }
            let b = bench::env_steps(&s, steps)?;
            println!(
                "env: {} steps in {:.3} s = {:.0} steps/s ({:.1} ns/step), N = {}, channel {:?}, observation {:?}",
                b.steps, b.seconds, b.steps_per_s, b.ns_per_step, s.n_sensors, s.channel, s.observation
            );
        }
    }
    Ok(())
}

fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{bar:40}} {{pos}}/{{len}} {what} ({{per_sec}}, ETA {{eta}})"
        ))
        .expect("a valid template"),
    );
    bar
}
